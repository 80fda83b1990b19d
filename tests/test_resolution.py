"""The discretisation error estimate (climbot.model.resolution) against an independent
replay, on every step of a cycle and of a free-time solve, in q, q̇ and the grasps.

The replay here is fixed-step RK4 on the robot's bound forward dynamics, interval by
interval from each node with Hermite-Simpson's quadratic effort interpolant; the
product integrates the same intervals with CVODES through the symbolic model.  They
must agree to well below the misses they report, and the misses must be what the
motion is: tiny for a motion built to satisfy its dynamics (the consistent baseline),
and large for one whose efforts do not produce it between the samples."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import rk4_misses
from climbot.gait.steps import paper_gait
from climbot.model.params import CollisionModel, Params
from climbot.model.trajectory import Trajectory
from climbot.sim.baseline import BaselineOptions, plan_baseline
from climbot.model.resolution import TOLERANCE, resolution, step_resolution
from ocp.objectives import Objective
from ocp.problem import GaitProblem, OCPOptions, gait_problem

PARAMS = Params(collision=CollisionModel(enabled=False))
GAIT = paper_gait(PARAMS)
SCHEDULE = ("tau_d", "tau_e", "tau_d", "tau_d", "tau_d")


@pytest.fixture(scope="module")
def cycle():
    """The paper's cycle at N = 10, the main job's schedule: coarse enough that its
    efforts do not resolve the motion everywhere."""
    res = gait_problem(GAIT, 0, 4, OCPOptions(N=10), PARAMS.collision).solve(
        SCHEDULE, PARAMS, GAIT)
    assert res.valid, res.status
    return res.trajectory


def _agree(seg, params):
    est = step_resolution(seg, params)
    replay = rk4_misses(seg, params)
    assert est.intervals == len(replay)
    np.testing.assert_allclose(est.q_misses, replay[:, 0], rtol=1e-3, atol=1e-9)
    assert est.q_miss == pytest.approx(replay[:, 0].max(), rel=1e-3, abs=1e-9)
    assert est.qd_miss == pytest.approx(replay[:, 1].max(), rel=1e-3, abs=1e-8)
    # the grasps hold between the samples in both (rigid in the dynamics): what drift
    # there is, is each integrator's own (CVODES's is the smaller)
    assert est.grasp_drift < 1e-8 and replay[:, 2].max() < 1e-6
    assert est.worst_interval == int(np.argmax(replay[:, 0]))
    assert est.over == int((replay[:, 0] > TOLERANCE).sum())
    return est


def test_the_estimate_is_the_replay_on_every_step_of_a_cycle(cycle):
    """Every step of the cycle, every interval: the product's misses are the replay's.
    At N = 10 some intervals miss by more than the tolerance: the estimate says so."""
    ests = [_agree(seg, PARAMS) for seg in cycle.segments]
    record = resolution(cycle, PARAMS)
    assert [s["step"] for s in record["steps"]] == [1, 2, 3, 4, 5]
    assert record["q_miss"] == max(e.q_miss for e in ests)
    assert record["resolved"] is (sum(e.over for e in ests) == 0)
    assert not record["resolved"]  # N = 10 does not resolve this cycle


def test_the_estimate_is_the_replay_on_a_free_time_step():
    """A step whose duration the solver chose (the fastest within 1.2 times the fixed-
    time effort): its samples' spacing is the decided one, and the estimate follows."""
    problem = GaitProblem(GAIT, 0, 0, OCPOptions(N=10, objective=Objective()),
                          PARAMS.collision)
    fixed = problem.solve(("tau_e",), PARAMS, GAIT, objective=Objective())
    fast = problem.solve(("tau_e",), PARAMS, GAIT, x0=fixed.x, objective=Objective(
        "time", max_effort=1.2 * fixed.measures["effort"]))
    assert fast.valid, fast.status
    seg = fast.trajectory.segments[0]
    assert seg.t[-1] - seg.t[0] < 0.99 * (fixed.trajectory.segments[0].t[-1])
    _agree(seg, PARAMS)


def test_a_motion_built_on_its_dynamics_is_resolved_and_one_on_another_robots_is_not():
    """The consistent baseline's efforts are its motion's inverse dynamics at 101 samples
    a step: it misses by less than 1e-6 everywhere and its grasps hold.  The same file
    read as a robot with pistons twice as heavy (its efforts now too weak) misses by
    more than the tolerance: the estimate is of the motion against the robot named."""
    base = plan_baseline(PARAMS, BaselineOptions("consistent"))
    first = Trajectory(base.segments[:1])
    good = resolution(first, PARAMS)
    assert good["resolved"] and good["q_miss"] < 1e-6 and good["grasp_drift_m"] < 1e-9
    heavy = dataclasses.replace(PARAMS, robot=dataclasses.replace(PARAMS.robot,
                                                                  m_piston=4.0))
    bad = resolution(first, heavy)
    assert not bad["resolved"] and bad["q_miss"] > 10 * TOLERANCE
    assert bad["grasp_drift_m"] < 1e-9  # the other robot's grasps hold: rigid in the model


def test_samples_off_a_collocation_grid_have_no_estimate():
    """An even number of samples, or unequal spacing, is not a collocation step."""
    seg = plan_baseline(PARAMS, BaselineOptions("consistent")).segments[0]
    even = dataclasses.replace(seg, t=seg.t[:-1], q=seg.q[:-1], qd=seg.qd[:-1],
                               qdd=seg.qdd[:-1], u=seg.u[:-1])
    assert step_resolution(even, PARAMS) is None
    t = seg.t.copy()
    t[3] += 0.3 * (t[4] - t[3])
    assert step_resolution(dataclasses.replace(seg, t=t), PARAMS) is None
    assert resolution(Trajectory((even,)), PARAMS)["resolved"] is False


def test_refinement_adds_intervals_where_the_cycle_misses_until_it_is_resolved(
        cycle, tmp_path, monkeypatch):
    """The N = 10 cycle refined: the steps that missed get more intervals, the others keep
    10, and the refined motion is resolved by the independent RK4 replay too.  Its solves
    are kept: a rerun on the same store solves nothing and gives the same motion."""
    from climbot.runtime.store import RecordStore
    from ocp.refine import refine
    before = resolution(cycle, PARAMS)
    ref = refine(PARAMS, GAIT, OCPOptions(N=10), (0, 4), SCHEDULE, cycle,
                 store=RecordStore(tmp_path))
    assert ref.resolved, ref.reason
    assert ref.result is not None and ref.result.valid
    for step, n, seg in zip(before["steps"], ref.mesh, ref.trajectory.segments):
        assert (n > 10) is (step["intervals_over_tolerance"] > 0)
        assert len(seg.t) == 2 * n + 1
        assert rk4_misses(seg, PARAMS)[:, 0].max() <= TOLERANCE
    assert ref.resolution["resolved"] and ref.rounds[-1]["intervals_over"] == 0
    # the same schedule on a finer mesh: its J moves by the discretisation (the coarse
    # motion's J is 3.3 % below what the motion costs resolved), not more
    from climbot.model.trajectory import trajectory_effort
    coarse = trajectory_effort(cycle, PARAMS.limits)["J"]
    assert ref.result.cost == pytest.approx(coarse, rel=0.05)
    assert ref.result.cost == pytest.approx(ref.rounds[-1]["J"])
    assert len(list(tmp_path.glob("*.npz"))) == len(ref.rounds) >= 1  # a record per solve
    import ocp.problem
    solved = []
    real = ocp.problem.GaitProblem.solve
    monkeypatch.setattr(ocp.problem.GaitProblem, "solve",
                        lambda *a, **k: solved.append(1) or real(*a, **k))
    again = refine(PARAMS, GAIT, OCPOptions(N=10), (0, 4), SCHEDULE, cycle,
                   store=RecordStore(tmp_path))
    assert solved == [] and again.mesh == ref.mesh
    for a, b in zip(again.trajectory.segments, ref.trajectory.segments):
        assert np.array_equal(a.q, b.q) and np.array_equal(a.u, b.u)
    assert again.result.cost == ref.result.cost and again.result.valid


def test_the_next_mesh_grows_only_the_steps_over_the_tolerance():
    from climbot.runtime.caps import MAX_N
    from ocp.refine import next_mesh
    res = {"steps": [{"q_miss": 1e-5, "intervals_over_tolerance": 0},
                     {"q_miss": 8e-4, "intervals_over_tolerance": 3},
                     {"q_miss": 1.0, "intervals_over_tolerance": 9},
                     {"q_miss": 1.2e-4, "intervals_over_tolerance": 1}]}
    assert next_mesh((20, 20, 20, 20), res) == (20, 40, 80, 40)
    assert next_mesh((20, MAX_N, 20, 20), res)[1] == MAX_N


def test_verify_fails_a_file_consistent_at_its_samples_but_not_between_them(tmp_path):
    """The consistent baseline at 5 samples a step: each sample is its own inverse
    dynamics, so MuJoCo agrees at every sample, but the efforts' quadratics through them
    do not make the motion between them.  verify fails it, and says why."""
    from climbot.io.reports import run_summary, write_run
    from climbot.sim.verify import verify_file
    coarse = plan_baseline(PARAMS, BaselineOptions("consistent", samples=5))
    write_run(tmp_path, coarse, run_summary(coarse, PARAMS, "baseline"))
    rep = verify_file(tmp_path / "trajectory.csv", plot=False)
    assert rep.max_relative < 1e-6 and rep.coverage_gap is None
    assert not rep.resolution["resolved"] and rep.resolution["q_miss"] > 10 * TOLERANCE
    assert not rep.passed
    fine = plan_baseline(PARAMS, BaselineOptions("consistent"))
    write_run(tmp_path / "fine", fine, run_summary(fine, PARAMS, "baseline"))
    assert verify_file(tmp_path / "fine" / "trajectory.csv", plot=False).passed


def test_a_refined_solve_that_fails_from_the_motion_starts_again_from_the_baseline(
        monkeypatch):
    """A chattering coarse motion can be a start that IPOPT does not recover from (the plan
    to 0.3 m at N = 20 ran out of iterations from one).  Poisoned here, the warm start
    fails, and the round is solved again from the consistent baseline, and resolves."""
    import ocp.refine as refine_module
    problem = gait_problem(GAIT, 0, 0, OCPOptions(N=4), PARAMS.collision)
    coarse = problem.solve(("tau_e",), PARAMS, GAIT)
    assert coarse.valid and not resolution(coarse.trajectory, PARAMS)["resolved"]
    real = refine_module.resample

    def poisoned(traj, params, mesh):
        guess = real(traj, params, mesh)
        guess.q[0][:] = np.nan
        return guess

    monkeypatch.setattr(refine_module, "resample", poisoned)
    ref = refine_module.refine(PARAMS, GAIT, OCPOptions(N=4), (0, 0), ("tau_e",),
                               coarse.trajectory)
    first, second = ref.rounds[0], ref.rounds[1]
    assert first["start"] == "the last motion" and not first["valid"]
    assert second["start"] == "the consistent baseline" and second["valid"]
    assert ref.resolved, ref.reason



def test_a_large_refined_mesh_is_solved_on_mx_with_the_same_result(cycle, monkeypatch):
    """Above SX_INTERVALS intervals in all, an "auto" refinement builds the "mx" graph,
    whose memory does not grow with the mesh, not the flat SX one; both give one motion.
    Here the bound is lowered below the N = 10 cycle's refined mesh."""
    import ocp.refine
    from ocp.refine import refine, refine_backend
    assert refine_backend("auto", (60,) * 5) == "sx" and refine_backend("auto", (61,) * 5) == "mx"
    assert refine_backend("compiled", (400,) * 5) == "compiled"
    built = []
    real = ocp.refine.gait_problem

    def spy(*args, **kw):
        problem = real(*args, **kw)
        built.append(problem.transcription.backend)
        return problem
    monkeypatch.setattr(ocp.refine, "gait_problem", spy)
    flat = refine(PARAMS, GAIT, OCPOptions(N=10), (0, 4), SCHEDULE, cycle)
    monkeypatch.setattr(ocp.refine, "SX_INTERVALS", 50)
    mapped = refine(PARAMS, GAIT, OCPOptions(N=10), (0, 4), SCHEDULE, cycle)
    assert built[:len(flat.rounds)] == ["sx"] * len(flat.rounds)
    assert built[len(flat.rounds):] == ["mx"] * len(mapped.rounds)
    assert mapped.resolved and mapped.mesh == flat.mesh
    assert mapped.result.cost == pytest.approx(flat.result.cost, rel=1e-7)
