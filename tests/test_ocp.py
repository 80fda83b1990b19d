"""Optimal control: constraints hold, physics is exact at the points, the grid converges."""

import numpy as np
import pytest

import climbot
from climbot.baseline import BaselineOptions, plan_baseline
from climbot.gait import grippers_after
from climbot.kinematics import EFFORTS
from climbot.params import Params
from climbot.trajectory import trajectory_effort
from ocp.search import schedules_for, search
from ocp.step import GaitProblem, OCPOptions, approach_angle, gait_problem

PARAMS = Params()


@pytest.fixture(scope="module")
def step1():
    """Step 1 at N = 40.  (At N <= 20 spurious optima with the chassis flipped appear.)"""
    problem = gait_problem(PARAMS, (1,), OCPOptions(N=40))
    return problem, problem.solve(("tau_e",))


def test_step_solution_is_valid_and_beats_both_baselines(step1):
    _, res = step1
    assert res.valid, res.status
    eff = trajectory_effort(res.trajectory)
    for variant in ("literal", "consistent"):
        base = trajectory_effort(plan_baseline(PARAMS, BaselineOptions(variant)))
        assert eff["J"] < base["steps"][0]["J"]


def test_step_solution_respects_grasps_target_limits_and_passive(step1):
    problem, res = step1
    model = problem.model
    seg = res.trajectory.segments[0]
    grip = np.array([np.asarray(model.grippers(q)) for q in seg.q])
    assert np.abs(grip[:, :, 0] - [0.0, 0.0]).max() < 1e-9
    assert np.abs(grip[:, :, 1] - [PARAMS.truss.W, 0.0]).max() < 1e-9
    assert np.abs(grip[-1, :, 2] - grippers_after(PARAMS, 1)["c"]).max() < 1e-9
    assert seg.q[-1, 2] + seg.q[-1, 8] == pytest.approx(approach_angle(PARAMS), abs=1e-9)
    assert np.all(seg.qd[0] == 0) and np.all(seg.qd[-1] == 0)
    lim = PARAMS.limits
    assert seg.q[:, 3:6].min() >= lim.d_min - 1e-9 and seg.q[:, 3:6].max() <= lim.d_max + 1e-9
    for i, limb in enumerate("abc"):
        lo, hi = lim.motor_range(limb)
        assert lo - 1e-9 <= seg.q[:, 6 + i].min() and seg.q[:, 6 + i].max() <= hi + 1e-9
    assert np.all(seg.u[:, EFFORTS.index("tau_e")] == 0.0)


def test_efforts_are_the_inverse_dynamics_of_the_states(step1):
    _, res = step1
    seg = res.trajectory.segments[0]
    for k in range(0, len(seg.t), 7):
        u = climbot.inverse_dynamics(seg.q[k], seg.qd[k], seg.qdd[k], "ab", "tau_e")
        assert np.allclose(u, seg.u[k], atol=1e-6 * np.abs(seg.u).max())


def _interval_replay_error(problem, seg, N):
    """Integrate each interval from its node with the HS-interpolated efforts (RK4)."""
    fd = problem.model.forward_dynamics_function(seg.grasping)
    worst = 0.0
    for i in range(N):
        t0, h = seg.t[2 * i], seg.t[2 * i + 2] - seg.t[2 * i]
        u0, um, u1 = seg.u[2 * i], seg.u[2 * i + 1], seg.u[2 * i + 2]

        def f(x, t):
            s = (t - t0) / h
            u = u0 * (1 - s) * (1 - 2 * s) + um * 4 * s * (1 - s) + u1 * s * (2 * s - 1)
            return np.concatenate([x[9:], np.asarray(fd(x[:9], x[9:], u, np.zeros(3))[0])
                                   .ravel()])

        x, t, n = np.concatenate([seg.q[2 * i], seg.qd[2 * i]]), t0, 20
        for _ in range(n):
            dt = h / n
            k1 = f(x, t)
            k2 = f(x + dt / 2 * k1, t + dt / 2)
            k3 = f(x + dt / 2 * k2, t + dt / 2)
            k4 = f(x + dt * k3, t + dt)
            x, t = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), t + dt
        worst = max(worst, float(np.abs(x[:9] - seg.q[2 * i + 2]).max()))
    return worst


def test_grid_refinement_converges_in_j_and_at_fifth_order_locally(step1):
    """J changes < 1 % from N to 2N; the efforts replayed through climbot's forward
    dynamics reproduce each interval, with an error shrinking at HS's fifth order."""
    fine_problem, fine = step1
    coarse_problem = gait_problem(PARAMS, (1,), OCPOptions(N=20))
    coarse = coarse_problem.solve(("tau_e",))
    assert abs(fine.cost - coarse.cost) / fine.cost < 0.01
    e20 = _interval_replay_error(coarse_problem, coarse.trajectory.segments[0], 20)
    e40 = _interval_replay_error(fine_problem, fine.trajectory.segments[0], 40)
    assert e40 < 1e-4
    assert e20 / e40 > 16  # order >= 4 in the step size


def test_sx_and_mx_backends_build_the_same_nlp():
    sx = gait_problem(PARAMS, (1,), OCPOptions(N=20)).solve(("tau_e",))
    mx = GaitProblem(PARAMS, (1,), OCPOptions(N=20, backend="mx")).solve(("tau_e",))
    assert sx.valid and mx.valid
    assert mx.cost == pytest.approx(sx.cost, rel=1e-7)
    assert np.allclose(mx.x, sx.x, atol=1e-6)


def test_all_active_is_a_lower_bound_for_each_passive_choice(step1):
    problem, res = step1
    relaxed = problem.solve(("",))
    others = [problem.solve((c,)) for c in ("tau_d", "F_a", "F_b")]
    assert relaxed.valid
    for r in [res, *others]:
        assert r.valid
        assert relaxed.cost <= r.cost + 1e-7


def test_solves_are_deterministic(step1):
    problem, res = step1
    again = problem.solve(("tau_e",))
    assert np.array_equal(again.x, res.x)


def test_a_failed_solve_is_recorded_not_passed_off(tmp_path):
    opts = OCPOptions(N=20, ipopt=(("ipopt.max_iter", 3),))
    found = search(PARAMS, opts, (1,), [("tau_e",), ("tau_d",)], tmp_path, relaxation=False,
                   progress=None)
    assert found["best"] is None and found["best_trajectory"] is None
    for record in found["candidates"]:
        assert record["status"] == "Maximum_Iterations_Exceeded"
        assert record["valid"] is False and record["constraint_violation"] > 0


def test_search_resumes_from_its_records(tmp_path):
    opts = OCPOptions(N=40)
    first = search(PARAMS, opts, (1,), [("tau_e",)], tmp_path, relaxation=False, progress=None)
    assert first["best"]["valid"]
    files = sorted(p.name for p in tmp_path.iterdir())
    assert len(files) == 2  # one record and its trajectory arrays
    second = search(PARAMS, opts, (1,), [("tau_e",)], tmp_path, relaxation=False,
                    progress=None)
    assert second["best"] == first["best"]  # loaded, same solve time and all
    assert np.array_equal(second["best_trajectory"].segments[0].u,
                          first["best_trajectory"].segments[0].u)


def test_bad_choices_get_clear_errors():
    with pytest.raises(ValueError, match=r"N = 1 is invalid"):
        OCPOptions(N=1)
    with pytest.raises(ValueError, match=r"design_space = 'huge' is invalid"):
        OCPOptions(design_space="huge")
    from climbot.gait import paper_gait
    with pytest.raises(ValueError, match=r"step 1: --passive 'tau_f' is not an actuator of the "
                                         r"grasping limbs ab; choose from tau_d, tau_e, F_a, F_b"):
        schedules_for((1,), "paper", paper_gait(PARAMS), "tau_f")
    problem = gait_problem(PARAMS, (1,), OCPOptions(N=40))
    with pytest.raises(ValueError, match=r"step 1: passive = 'tau_x' is not an actuator"):
        problem.solve(("tau_x",))


def test_schedules_in_the_paper_space_are_the_32_combinations():
    from climbot.gait import paper_gait
    schedules = schedules_for((1, 2, 3, 4, 5), "paper", paper_gait(PARAMS))
    assert len(schedules) == 32 and len(set(schedules)) == 32
    assert ("tau_e", "tau_f", "tau_f", "tau_e", "tau_e") in schedules


def test_cycle_closes_at_the_raised_home_pose_at_rest_between_steps():
    problem = gait_problem(PARAMS, (1, 2, 3, 4, 5), OCPOptions(N=20))
    res = problem.solve(("tau_e", "tau_f", "tau_f", "tau_e", "tau_e"))
    assert res.valid, res.status
    segs = res.trajectory.segments
    model = problem.model
    assert np.array_equal(segs[0].q[0], climbot.home_pose(PARAMS))
    assert np.allclose(segs[-1].q[-1], climbot.home_pose(PARAMS, lift=PARAMS.truss.h),
                       atol=1e-12)
    for before, after in zip(segs, segs[1:]):
        assert np.array_equal(before.q[-1], after.q[0])
        assert np.all(before.qd[-1] == 0) and np.all(after.qd[0] == 0)
    for seg in segs:
        sites = grippers_after(PARAMS, seg.step - 1)
        for limb in seg.grasping:
            pos = np.array([np.asarray(model.grippers(q))[:, "abc".index(limb)]
                            for q in seg.q])
            assert np.abs(pos - sites[limb]).max() < 1e-9, (seg.step, limb)
    literal = trajectory_effort(plan_baseline(PARAMS, BaselineOptions("literal")))
    assert trajectory_effort(res.trajectory)["J"] < 0.6 * literal["J"]


def test_extended_step_search_solves_five_candidates_and_keeps_the_relaxation(tmp_path):
    from ocp.run import optimise
    summary = optimise(PARAMS, OCPOptions(N=40, design_space="extended"), tmp_path, step=2,
                       progress=False, animate=False)
    labels = sorted(c["label"] for c in summary["candidates"])
    assert labels == sorted(["tau_e", "tau_f", "F_b", "F_c", "all"])
    assert all(c["valid"] for c in summary["candidates"])
    best = summary["best"]
    assert best["label"] == "all"
    assert best["J"] == min(c["J"] for c in summary["candidates"])
