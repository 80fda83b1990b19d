"""Objectives beside J (energy, peak, time), their bounds, the measures and the Pareto front.

Everything here is step 1 of the paper's cycle at N = 20, one problem with the measures
built once per module, or closed forms."""

from __future__ import annotations

import io

import numpy as np
import pytest

from conftest import assert_picture, assert_tables
from climbot.gait.steps import paper_gait
from climbot.model.measures import run_measures
from climbot.model.params import Drives, Params
from climbot.model.trajectory import Segment, Trajectory
from climbot.runtime.errors import InputError
from ocp.objectives import Objective
from ocp.problem import GaitProblem, OCPOptions

PARAMS = Params()
GAIT = paper_gait(PARAMS)
OPTS = OCPOptions(N=20)


@pytest.fixture(scope="module")
def problem():
    from dataclasses import replace
    return GaitProblem(GAIT, 0, 0, replace(OPTS, objective=Objective()), PARAMS.collision)


@pytest.fixture(scope="module")
def effort_optimum(problem):
    res = problem.solve(("tau_e",), PARAMS, GAIT, objective=Objective())
    assert res.valid
    return res


def test_the_problem_with_the_measures_has_the_plain_problems_optimum(effort_optimum):
    plain = GaitProblem(GAIT, 0, 0, OPTS, PARAMS.collision).solve(("tau_e",), PARAMS, GAIT)
    assert plain.valid
    assert effort_optimum.measures["effort"] == pytest.approx(plain.cost, abs=1e-7)
    assert effort_optimum.measures["time"] == pytest.approx(1.0)
    # the NLP's measures (Simpson at the points) against the report's (samples)
    report = run_measures(effort_optimum.trajectory, PARAMS)
    assert report["peak"] == pytest.approx(effort_optimum.measures["peak"], rel=1e-9)
    assert report["time"] == pytest.approx(1.0)


def test_the_peak_objective_lowers_the_peak_at_a_price_in_effort(problem, effort_optimum):
    res = problem.solve(("tau_e",), PARAMS, GAIT, objective=Objective("peak"))
    assert res.valid, res.status
    assert res.measures["peak"] < effort_optimum.measures["peak"] - 0.05
    assert res.measures["effort"] > effort_optimum.measures["effort"]
    w = np.abs(res.trajectory.segments[0].u / np.array(PARAMS.limits.ratings()))
    assert w.max() == pytest.approx(res.measures["peak"], rel=1e-6)


def test_the_energy_objective_lowers_the_energy_and_regeneration_lowers_it_more(
        problem, effort_optimum):
    res = problem.solve(("tau_e",), PARAMS, GAIT, objective=Objective("energy"))
    assert res.valid, res.status
    assert res.measures["energy"] < 0.5 * effort_optimum.measures["energy"]
    from dataclasses import replace
    regen = replace(PARAMS, drives=replace(PARAMS.drives, regeneration=True))
    back = problem.solve(("tau_e",), regen, GAIT, x0=res.x, objective=Objective("energy"))
    assert back.valid, back.status
    assert back.measures["energy"] <= res.measures["energy"] + 1e-6


def test_a_time_bound_holds_and_the_samples_follow_the_decided_durations(problem):
    res = problem.solve(("tau_e",), PARAMS, GAIT, objective=Objective("effort",
                                                                       max_time=0.5))
    assert res.valid, res.status
    seg = res.trajectory.segments[0]
    assert res.measures["time"] <= 0.5 + 1e-7
    assert seg.t[-1] - seg.t[0] == pytest.approx(res.measures["time"], rel=1e-9)
    assert np.allclose(np.diff(seg.t), np.diff(seg.t)[0])
    fastest = problem.solve(("tau_e",), PARAMS, GAIT, x0=res.x,
                            objective=Objective("time", max_effort=1.2 * res.measures[
                                "effort"]))
    assert fastest.valid, fastest.status
    assert fastest.measures["time"] < res.measures["time"]
    assert fastest.measures["effort"] <= 1.2 * res.measures["effort"] + 1e-6


def test_the_measures_of_a_constant_motion_are_their_closed_forms():
    t = np.linspace(0.0, 2.0, 11)
    u = np.tile([100.0, -50.0, 0.0, 2.0, -4.0, 0.0], (11, 1))
    qd = np.zeros((11, 9))
    qd[:, 3:6] = [0.1, 0.1, 0.1]       # jacks extending
    qd[:, 6:9] = [1.0, 1.0, 1.0]       # motors turning
    z = np.zeros((11, 9))
    traj = Trajectory((Segment(1, "ab", "c", "tau_f", t, z, qd, z, u),))
    d = Drives(jack_constant=50.0, jack_resistance=2.0, motor_constant=2.0,
               motor_resistance=0.5)
    from dataclasses import replace
    m = run_measures(traj, replace(PARAMS, drives=d))
    power = [2 * (100 / 50) ** 2 + 10, 2 * (50 / 50) ** 2 - 5, 0.0,
             0.5 * (2 / 2) ** 2 + 2, 0.5 * (4 / 2) ** 2 - 4, 0.0]
    assert m["energy"] == pytest.approx(2.0 * sum(max(p, 0) for p in power))
    assert m["peak"] == pytest.approx(1.0) and m["time"] == pytest.approx(2.0)
    assert m["effort"] == pytest.approx(2.0 * (1 + 0.25 + 0.04 + 0.16))
    regen = run_measures(traj, replace(PARAMS, drives=replace(d, regeneration=True)))
    assert regen["energy"] == pytest.approx(2.0 * sum(power))


@pytest.mark.parametrize("kwargs, words", [
    ({"minimise": "speed"}, "minimise = 'speed' is invalid"),
    ({"max_time": -1.0}, "max_time = -1.0 is invalid"),
    ({"step_time": (2.0, 1.0)}, "step_time = (2.0, 1.0) is invalid"),
])
def test_a_bad_objective_is_refused_naming_it(kwargs, words):
    with pytest.raises(InputError, match=words.replace("(", r"\(").replace(")", r"\)")):
        Objective(**kwargs)


def test_a_time_effort_front_is_monotone_and_dominates_the_baseline(tmp_path,
                                                                     paper_baselines):
    """Eight points on step 1 between its fastest motion and its least effort."""
    from climbot.gait.steps import build_gait, paper_specs
    from ocp.pareto import pareto_front
    gait = build_gait(PARAMS.truss, paper_specs(PARAMS.truss)[:1], closed=False)
    first = paper_baselines["consistent"].segments[:1]
    base = {"baseline step": run_measures(Trajectory(first), PARAMS)}
    summary = pareto_front(PARAMS, gait, OPTS, "time", "effort", 8, tmp_path,
                           schedule=("tau_e",), progress=False, references=base).summary
    assert summary["valid_points"] == 8 and summary["monotone"]
    times = [p["time"] for p in summary["points"]]
    assert max(times) > min(times) * 1.5
    assert summary["references"]["baseline step"]["dominated"]
    assert_picture(tmp_path / "pareto.png")
    assert len((tmp_path / "pareto.csv").read_text().splitlines()) == 9
    assert assert_tables(tmp_path / "points") == 24  # each point's actuators.md: three
    # each end counts its steps at the step-time bounds, as pareto.png names them: one
    # step, at the 0.1 s bound exactly when its time is 0.1 s
    for end in summary["ends"].values():
        assert end["steps"] == 1
        assert end["steps_at_shortest"] == int(abs(end["time"] - 0.1) < 1e-6), end
        assert end["steps_at_longest"] == int(abs(end["time"] - 4.0) < 1e-6), end
    # a rerun loads every finished point instead of solving it again; a point cut by a
    # kill is set aside and solved again, from the point before it, to the same motion,
    # and the points after it are loaded again (one rerun shows both)
    records = sorted((tmp_path / "points").glob("*/point.json"))
    before = {p: p.stat().st_mtime_ns for p in records}
    cut = records[3]
    cut.write_text(cut.read_text()[:40])
    said = io.StringIO()
    again = pareto_front(PARAMS, gait, OPTS, "time", "effort", 8, tmp_path,
                         schedule=("tau_e",), progress=said, references=base).summary
    assert cut.with_name("point.json.corrupt").is_file()
    assert f"pareto point record {cut} could not be read" in said.getvalue(), said.getvalue()
    assert said.getvalue().count(": loaded") == len(records) - 1, said.getvalue()
    assert [p["effort"] for p in again["points"]] == [p["effort"] for p in summary["points"]]
    assert {p: p.stat().st_mtime_ns for p in records if p != cut} == {
        p: t for p, t in before.items() if p != cut}


@pytest.mark.parametrize("argv, words", [
    (["pareto", "--x", "time", "--y", "time"], "--x 'time' --y 'time' are invalid"),
    (["pareto", "--points", "1"], "--points 1 is invalid"),
    (["pareto", "--step-time", "1"], "--step-time '1' is invalid"),
    (["optimise", "--objective", "peak", "--max-time", "-1"], "--max-time -1.0 is invalid"),
])
def test_bad_objective_arguments_exit_2_in_one_line(tmp_path, capsys, argv, words):
    from climbot.cli import main
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0]
