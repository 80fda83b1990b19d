"""Scenario files: round trip, defaults, and a one-line error for each kind of bad input."""

import tomllib

import pytest

from climbot.cli import main
from climbot.gait.steps import Site, paper_gait
from climbot.model.params import Params
from climbot.scenario import Scenario, ScenarioError, from_dict, load, to_toml


def test_the_default_scenario_round_trips_through_its_toml():
    scenario = Scenario()
    again = from_dict(tomllib.loads(to_toml(scenario)))
    assert again.params == scenario.params
    assert again.gait() == scenario.gait() == paper_gait(Params())


def test_config_prints_a_file_that_loads_to_the_defaults(tmp_path, capsys):
    assert main(["config"]) == 0
    path = tmp_path / "default.toml"
    path.write_text(capsys.readouterr().out)
    assert load(path).params == Params()
    assert load(path).gait() == paper_gait(Params())


def test_every_example_scenario_loads():
    from pathlib import Path
    files = sorted((Path(__file__).parent.parent / "scenarios").glob("*.toml"))
    assert len(files) >= 3
    for path in files:
        load(path).climb()


def test_sites_parse_in_metres_and_rungs():
    assert Site.parse("1:0.4", 0.1) == Site(1, 0.4)
    assert Site.parse("0:r3", 0.1) == Site(0, 0.3)
    with pytest.raises(ValueError, match=r"grasp site '2:0.1' is invalid: write POLE:HEIGHT"):
        Site.parse("2:0.1", 0.1)


PAPER_STEPS = [{"grasping": "ab", "target": "1:0.4"}, {"grasping": "bc", "target": "0:0.1"},
               {"grasping": "ac", "target": "1:0.1"}, {"grasping": "ab"}, {"grasping": "ab"}]


@pytest.mark.parametrize("data, message", [
    ({"robot": {"m_pistn": 2.0}},
     r"robot.m_pistn: unknown key; valid keys in \[robot\] are b, L1"),
    ({"robot": {"m_piston": "heavy"}}, r"robot.m_piston = 'heavy' is invalid: it must be a "
                                       r"number"),
    ({"robot": {"m_piston": -1.0}}, r"RobotParams.m_piston = -1.0 is invalid: it must be a "
                                    r"finite number > 0"),
    ({"limits": {"d_min": 0.1, "d_max": 0.1}}, r"Limits.d_min = 0.1 must be below "
                                               r"Limits.d_max = 0.1"),
    ({"limits": {"motor_speed_max": 0.0}}, r"Limits.motor_speed_max = 0.0 is invalid: it must "
                                           r"be a number > 0 \(inf lifts the limit\)"),
    ({"limits": {"jack_force_rate_max": -5.0}}, r"Limits.jack_force_rate_max = -5.0 is "
                                                r"invalid"),
    ({"limits": {"jack_speed_max": "fast"}}, r"limits.jack_speed_max = 'fast' is invalid: it "
                                             r"must be a number"),
    ({"truss": {"W": 1.0}}, r"truss.W = 1.0: home pose: .* W = 1.0000 m is unreachable"),
    ({"options": {"N": 1}}, r"options.N = 1 is invalid: use an integer from 2 to 1000"),
    ({"gait": {"steps": [{"grasping": "bc", "target": "0:0.1"}]}},
     r"step 1: the gait must start from the home stance"),
    ({"gait": {"steps": [{"grasping": "ab"}, {"grasping": "bc", "target": "0:0.1"}]}},
     r"step 2: grasps with bc, but gripper c holds no site"),
    ({"gait": {"steps": [{"grasping": "ab", "target": "1:2.0"}] + PAPER_STEPS[1:]}},
     r"step 1: target 1:2 is 2.040 m from the site 0:0 that gripper a holds, 1.240 m beyond "
     r"the robot's largest gripper spacing"),
    ({"gait": {"steps": PAPER_STEPS[:3]}}, r"the gait ends with a at 0:0.1, b at 1:0.1, c at "
                                           r"1:0.4; it must end in the home stance raised"),
    ({"gait": {"steps": [{"grasping": "ab", "target": "1:0.4", "passive": "tau_f"}]}},
     r"step 1: passive = 'tau_f' is not an actuator of the grasping limbs ab"),
    ({"collision": {"obstacles": [{"name": "clamp", "vertices": [[-0.05, -0.05],
                                                                [0.05, -0.05], [0, 0.05]]}]}},
     r"obstacles 'clamp' covers the grasp site 0:0 that gripper a holds"),
    ({"dynamics": {}}, r"\[dynamics\]: unknown table"),
    ({"gait": {"steps": [{"grasping": "ax"}]}}, r"gait: grasping = 'ax' is invalid: use one "
                                                r"of ab, bc, ac"),
    ({"gait": {"steps": [{"grasping": "ab", "passive": "tau_q"}]}},
     r"step 1: passive = 'tau_q' is not an actuator of the grasping limbs ab"),
])
def test_bad_scenarios_get_one_line_errors_naming_the_key(data, message):
    with pytest.raises(ScenarioError, match=message) as info:
        from_dict(data, "s.toml")
    assert "\n" not in str(info.value)


def test_a_bad_file_exits_2_with_one_line_before_any_work(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("[robot]\nm_piston = -2.0\n")
    assert main(["optimise", "--config", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "m_piston = -2.0 is invalid" in err[0]
    assert not (tmp_path / "o").exists()
    path.write_text("[robot\n")
    assert main(["model", "--config", str(path)]) == 2
    assert "not valid TOML" in capsys.readouterr().err


def test_flags_override_the_file(tmp_path, capsys):
    path = tmp_path / "wide.toml"
    path.write_text("[truss]\nW = 0.44\n")
    assert main(["model", "--config", str(path), "--json", str(tmp_path / "m.json")]) == 0
    assert "W = 0.44 m" in capsys.readouterr().out
    assert main(["model", "--config", str(path), "--W", "0.38"]) == 0
    assert "W = 0.38 m" in capsys.readouterr().out


def test_an_unreachable_grasp_exits_2_before_the_nlp_is_built(tmp_path, capsys, monkeypatch):
    import ocp.search

    def no_build(*args, **kwargs):
        raise AssertionError("the NLP was built for an unreachable scenario")
    monkeypatch.setattr(ocp.search, "gait_problem", no_build)
    assert main(["optimise", "--H", "0.7", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "error: gait step 1: target 1:0.7 is 0.806 m from the site 0:0" in err[-1]
    assert not (tmp_path / "o").exists()


def test_manipulate_and_baseline_honour_the_file(tmp_path):
    import json
    path = tmp_path / "heavy.toml"
    path.write_text("[robot]\nm_piston = 2.5\n")
    assert main(["manipulate", "--config", str(path), "--T", "0.1", "--interpreted",
                 "--out", str(tmp_path / "m")]) == 0
    assert main(["baseline", "--config", str(path), "--variant", "consistent", "--samples",
                 "21", "--out", str(tmp_path / "b")]) == 0
    for name in ("m", "b"):
        saved = json.loads((tmp_path / name / "summary.json").read_text())
        assert saved["params"]["robot"]["m_piston"] == 2.5


def test_every_section_survives_a_round_trip_through_toml():
    """Each table of the file, drives included, is written by to_toml and read back: a
    non-default value in every section comes back the same."""
    base = Scenario()
    changed = base.with_values({"robot.m_piston": 2.5, "limits.d_max": 0.09,
                                "truss.W": 0.42, "collision.clearance": 0.02,
                                "drives.jack_constant": 42.0, "drives.regeneration": True,
                                "options.N": 12, "plan.max_rise": 1})
    again = from_dict(tomllib.loads(to_toml(changed)))
    assert again.params == changed.params
    assert again.options == changed.options and again.plan == changed.plan
    assert again.params.drives.jack_constant == 42.0 and again.params.drives.regeneration
