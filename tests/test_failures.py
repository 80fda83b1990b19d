"""A solver that does not converge is reported, with its status and exit code 1, and is
never written as a result: optimise, plan, pareto and design, each with IPOPT starved
of iterations (three), so that no solve can converge."""

import dataclasses
import json
import re

import pytest

import climbot.api
from climbot.cli import main

STARVED = (("ipopt.max_iter", 3),)


@pytest.fixture
def starved(monkeypatch):
    """Every command's OCP options with IPOPT stopped after three iterations."""
    real = climbot.api.ocp_options

    def options(scenario, objective=None):
        return dataclasses.replace(real(scenario, objective), ipopt=STARVED)

    monkeypatch.setattr(climbot.api, "ocp_options", options)


def _no_result(folder):
    """No file of the folder calls itself a result: no trajectory, and any summary says
    that nothing valid was found."""
    assert not list(folder.rglob("trajectory.csv"))
    for path in folder.rglob("summary.json"):
        summary = json.loads(path.read_text())
        assert not summary.get("best", {}).get("valid", False), path


def test_optimise_that_cannot_converge_exits_1_with_the_status(starved, tmp_path, capsys):
    code = main(["optimise", "--step", "1", "--N", "6", "--policy", "enumerate",
                 "--collisions", "off", "--no-animation", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 1
    assert "Maximum_Iterations_Exceeded" in err
    _no_result(tmp_path)


def test_plan_that_cannot_converge_exits_1_with_the_status(starved, tmp_path, capsys):
    code = main(["plan", "--to-height", "0.1", "--N", "6", "--collisions", "off",
                 "--pictures", "none", "--cache", "none", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 1
    # every transition that was tried failed, each with the starved solver's status
    assert re.search(r"(\d+) transitions failed \(\1 Maximum_Iterations_Exceeded;", err), err
    _no_result(tmp_path)


def test_pareto_that_cannot_converge_exits_1_with_the_status(starved, tmp_path, capsys):
    code = main(["pareto", "--x", "peak", "--y", "effort", "--points", "2", "--N", "6",
                 "--collisions", "off", "--schedule", "tau_d,tau_e,tau_d,tau_d,tau_d",
                 "--out", str(tmp_path)])
    captured = capsys.readouterr()
    assert code == 1
    assert "Maximum_Iterations_Exceeded" in captured.err + captured.out
    _no_result(tmp_path)


def test_design_that_cannot_converge_exits_1_with_the_status(starved, tmp_path, capsys):
    code = main(["design", "--free", "robot.L2", "--N", "6", "--collisions", "off",
                 "--no-pictures", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 1
    assert "Maximum_Iterations_Exceeded" in err, err
    _no_result(tmp_path)


def test_a_tracked_climb_through_an_obstacle_is_reported_as_a_collision():
    """The consistent baseline's first step flown on a plant whose truss has a block at
    gripper a's grasp: the flight itself succeeds, but the limb's axis ends inside the
    block, so the summary's status is "collision" (not ok) and nothing is "climbed".
    Without the block the same flight is ok."""
    from climbot.model.params import Obstacle, Params
    from climbot.model.trajectory import Trajectory
    from climbot.sim.baseline import BaselineOptions, plan_baseline
    from climbot.sim.track import TrackOptions, track
    params = Params()
    first = Trajectory(plan_baseline(params, BaselineOptions("consistent")).segments[:1])
    block = Obstacle("block", ((-0.02, -0.02), (0.02, -0.02), (0.02, 0.02), (-0.02, 0.02)))
    blocked = dataclasses.replace(params, collision=dataclasses.replace(
        params.collision, obstacles=(block,)))
    opts = TrackOptions(compiled=False)
    clear = track(first, params, params, opts).summary()
    assert clear["status"] == "ok" and clear["climbed"]
    hit = track(first, params, blocked, opts).summary()
    assert hit["status"] == "collision" and not hit["climbed"]
    assert hit["clearance"]["min_limb_obstacle_m"] == 0.0
    assert hit["reason"].startswith("limb a enters obstacle 'block' at t = 0 s"), hit["reason"]
