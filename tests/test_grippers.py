"""Grippers that can slip: the grasp reactions of a motion, recomputed here by least
squares from the file's samples (not by the product's KKT solve), against what each
gripper holds along and across its member; the OCP keeps them there, verify and the
scenario refuse what breaks them."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from climbot.cli import main
from climbot.gait.steps import paper_gait
from climbot.io.files import read_trajectory
from climbot.io.reports import run_summary, write_run
from climbot.model.dynamics import model_for
from climbot.model.params import CollisionModel, Grippers, Params
from climbot.runtime.errors import InputError
from climbot.scenario import ScenarioError, from_dict
from ocp.problem import OCPOptions, gait_problem

PARAMS = Params(collision=CollisionModel(enabled=False))
GAIT = paper_gait(PARAMS)


def least_squares_reactions(seg, params):
    """(n, 4) reactions from Aᵀ λ = M q̈ + h − B u at each sample (numpy's lstsq)."""
    model = model_for(params)
    out = []
    for q, qd, qdd, u in zip(seg.q, seg.qd, seg.qdd, seg.u):
        rhs = (np.asarray(model.mass_matrix(q)) @ qdd + np.asarray(model.bias(q, qd)).ravel()
               - model.B @ u)
        a = np.asarray(model.grasp(seg.grasping).jacobian(q))
        out.append(np.linalg.lstsq(a.T, rhs, rcond=None)[0])
    return np.array(out)


@pytest.fixture(scope="module")
def step1():
    """Step 1 at N = 10: with the default grippers, and with grippers that hold 80 N
    along a pole (the default motion asks about 100 N of each)."""
    problem = gait_problem(GAIT, 0, 0, OCPOptions(N=10), PARAMS.collision)
    weak = dataclasses.replace(PARAMS, grippers=Grippers(clamp_force=160.0, friction=0.5))
    out = {}
    for name, params in (("default", PARAMS), ("weak", weak)):
        res = problem.solve(("tau_e",), params, GAIT)
        assert res.valid, (name, res.status)
        out[name] = (res, params)
    return out


def test_the_files_reactions_are_the_dynamics_and_the_ocps_own(step1, tmp_path):
    res, params = step1["default"]
    write_run(tmp_path, res.trajectory, run_summary(res.trajectory, params, "test"))
    seg = read_trajectory(tmp_path / "trajectory.csv").segments[0]
    text = (tmp_path / "trajectory.csv").read_text().splitlines()
    header = text[0].split(",")
    cols = [header.index(c) for c in ("R_a_x", "R_a_y", "R_b_x", "R_b_y")]
    filed = np.array([[float(row.split(",")[i]) for i in cols] for row in text[1:]])
    assert all(row.split(",")[header.index("R_c_x")] == "" for row in text[1:])  # c: free
    ls = least_squares_reactions(seg, params)
    np.testing.assert_allclose(filed, ls, atol=1e-6 * np.abs(ls).max())
    # and the NLP's own reaction variables at the same samples
    tr = gait_problem(GAIT, 0, 0, OCPOptions(N=10), PARAMS.collision).transcription
    r = tr.unpack(res.x, gait_problem(GAIT, 0, 0, OCPOptions(N=10), PARAMS.collision)
                  .p(params, GAIT))[0][4]
    np.testing.assert_allclose(filed, r, atol=1e-5 * np.abs(ls).max())


def test_weak_grippers_change_the_motion_and_hold(step1):
    (free, _), (weak, params) = step1["default"], step1["weak"]
    limit = params.grippers.along_limit
    along = lambda res: np.abs(least_squares_reactions(  # noqa: E731
        res.trajectory.segments[0], params)[:, [1, 3]]).max()
    assert along(free) > 1.1 * limit  # the default motion would slip: the test can fail
    assert along(weak) <= limit * (1 + 1e-6)
    assert along(weak) >= 0.99 * limit  # the bound binds
    assert weak.cost > free.cost


def test_verify_fails_a_grasp_beyond_its_gripper(step1, tmp_path, capsys):
    pytest.importorskip("mujoco")
    res, _ = step1["default"]
    weak = step1["weak"][1]
    for name, params in (("holds", PARAMS), ("slips", weak)):
        write_run(tmp_path / name, res.trajectory, run_summary(res.trajectory, params, "t"))
    assert main(["verify", str(tmp_path / "slips")]) == 1
    out = capsys.readouterr().out
    assert "SLIP OR BREAK" in out
    assert "SLIPS OR BREAKS" in (tmp_path / "slips" / "actuators.md").read_text()
    assert main(["verify", str(tmp_path / "holds")]) in (0, 1)  # N = 10 may be unresolved
    assert "every grasp holds" in capsys.readouterr().out


def test_a_rung_is_held_along_x():
    grip = Grippers(clamp_force=200.0, friction=0.5, across_rating=700.0, rungs=("1:0.4",))
    assert grip.limits_xy(1, 0.4) == (100.0, 700.0)
    assert grip.limits_xy(0, 0.4) == (700.0, 100.0)


@pytest.mark.parametrize("kwargs, words", [
    (dict(clamp_force=0.0), "Grippers.clamp_force = 0.0 is invalid"),
    (dict(friction=-0.2), "Grippers.friction = -0.2 is invalid"),
    (dict(across_rating=math.nan), "Grippers.across_rating = nan is invalid"),
    (dict(rungs=("2:0.1",)), "Grippers.rungs: '2:0.1' is invalid: give sites as POLE:HEIGHT"),
    (dict(rungs=("0:high",)), "Grippers.rungs: '0:high' is invalid"),
])
def test_bad_gripper_values_are_refused_naming_them(kwargs, words):
    with pytest.raises(InputError, match=words):
        Grippers(**kwargs)


def test_a_gripper_that_cannot_hold_the_robot_at_home_is_refused_with_the_force_needed(
        tmp_path, capsys):
    with pytest.raises(ScenarioError, match=r"against the robot's weight of 157.0 N; give a "
                                            r"clamp_force of at least 157.0 N"):
        from_dict({"grippers": {"clamp_force": 100.0}}, "s.toml")
    path = tmp_path / "weak.toml"
    path.write_text("[grippers]\nclamp_force = 100.0\n")
    assert main(["optimise", "--config", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "clamp_force of at least 157.0 N" in err[0]
    assert not (tmp_path / "o").exists()
