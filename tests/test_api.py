"""The Python facade (climbot.api): the scenario-to-study mappings the command line
shares with it."""

import pytest

import climbot
from climbot.api import baseline_measures, design_cases, plan_options
from climbot.model.params import Params
from climbot.model.trajectory import trajectory_effort
from climbot.runtime.errors import InputError
from ocp.design import DesignSpace

SPACE = DesignSpace.parse("robot.L2", None, "follow", True)


def test_design_cases_span_the_trusses_and_refuse_a_bad_axis():
    scenario = climbot.load_scenario()
    cases = design_cases(scenario, SPACE, "W=0.38,0.42")
    assert [name for name, _, _ in cases] == ["W=0.38", "W=0.42"]
    assert [p.truss.W for _, p, _ in cases] == [0.38, 0.42]
    assert all(g.truss == p.truss for _, p, g in cases)
    with pytest.raises(InputError, match="trusses = 'Q=1' is invalid: write KEY=AXIS with "
                                         "KEY one of W, h, H") as caught:
        design_cases(scenario, SPACE, "Q=1")
    assert caught.value.option == "trusses"


@pytest.mark.parametrize("argv, library, command_line", [
    (["track", "x.csv", "--dt", "-1"], "dt = -1.0 s is invalid", "--dt -1.0 s is invalid"),
    (["design", "--free", "robot.Q"], "free = 'robot.Q' is not", "--free 'robot.Q' is not"),
    (["pareto", "--x", "time", "--y", "time"], "x = 'time' y = 'time' are invalid",
     "--x 'time' --y 'time' are invalid"),
])
def test_the_library_names_its_options_and_the_command_line_its_flags(
        capsys, argv, library, command_line):
    """A Python user reads the option's name; the command line maps it to its flag."""
    from climbot.cli import main
    from climbot.sim.track import TrackOptions
    from ocp.pareto import check_front
    call = {"track": lambda: TrackOptions(dt=-1.0),
            "design": lambda: DesignSpace.parse("robot.Q"),
            "pareto": lambda: check_front("time", "time", 8)}[argv[0]]
    with pytest.raises(InputError, match=library):
        call()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and command_line in err[0], err


def test_the_baselines_measures_are_their_own_effort(paper_baselines):
    params = climbot.load_scenario().params
    refs = baseline_measures(params)
    assert params == Params()  # the scenario's robot is the one paper_baselines planned for
    for variant in ("literal", "consistent"):
        traj = paper_baselines[variant]
        assert refs[f"paper baseline ({variant})"]["effort"] == pytest.approx(
            trajectory_effort(traj, params.limits)["J"], rel=1e-12)


def test_plan_options_take_the_scenario_and_the_flags():
    scenario = climbot.load_scenario("damaged-truss")
    base = plan_options(scenario, 0.3)
    more = plan_options(scenario, 0.3, "1:0.2", max_rise=1)
    assert base.unusable < more.unusable and more.rules.max_rise == 1
    assert base.to_height == 0.3 and base.duration == scenario.step_duration
