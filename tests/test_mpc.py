"""Model-predictive tracking (`climbot track --controller mpc`): the RTI against IPOPT on
the same NLP, its sensitivities against finite differences, the plant equal to the model,
pushes on both plants, and the failures it must report.

Every run is interpreted (no gcc): one RTI takes about 9 ms, a 5 s cycle about 10 s.
"""

from __future__ import annotations

import numpy as np
import pytest

from climbot.cli import main
from climbot.control.mpc import (RATE_WEIGHT, MpcOptions, MpcStructure, StepMpc,
                                 manifold_function, reduced_indices, sensitivity_function,
                                 step_function)
from climbot.control.tracking import structure_for
from climbot.gait.steps import paper_gait
from climbot.io.files import read_trajectory
from climbot.model.dynamics import symbolic_model
from climbot.model.kinematics import EFFORTS
from climbot.model.params import LIMBS, Params
from climbot.model.trajectory import Trajectory
from climbot.sim.track import TrackOptions, track

PARAMS = Params()
SCHEDULE = ("tau_d", "tau_e", "tau_d", "tau_d", "tau_d")
"""The main job's best schedule (`climbot optimise`, N = 40, collisions on): its cycle is the
one the MPC must fly to 0.1 mm."""


@pytest.fixture(scope="module")
def cycle(tmp_path_factory):
    from ocp.optimisation import optimise
    from ocp.problem import OCPOptions
    out = tmp_path_factory.mktemp("cycle")
    optimise(PARAMS, paper_gait(PARAMS), OCPOptions(), out, schedule=SCHEDULE,
             progress=False, pictures=())
    return out / "trajectory.csv"


def _mpc(**kw) -> TrackOptions:
    return TrackOptions(controller="mpc", compiled=False,
                        mpc=MpcOptions(compiled=False, **kw.pop("mpc", {})), **kw)


def _step_mpc(seg, solver: str) -> StepMpc:
    theta = PARAMS.robot.vector()
    st = structure_for(seg.grasping, seg.passive, seg.q[0], theta)
    return StepMpc(MpcStructure(st.pair, st.dependent, st.passive), seg, theta,
                   PARAMS.limits, MpcOptions(solver=solver, compiled=False))


def test_the_real_time_iteration_converges_to_ipopts_optimum(cycle):
    """From a state 0.01 m/s off the plan (on the grasps, as a grasped robot's), RTI steps
    repeated at one instant converge to IPOPT's optimum of the same multiple-shooting NLP.
    The QP's states are those the grasps leave free, and its nodes hold the grasps, so
    its gaps close in those states; in the dependent ones each stage keeps RK4's own
    drift off the grasps, which IPOPT's full-state nodes follow.  So: the independent
    gaps close to 1e-6, the nodes hold the grasps to 1e-9, each RK4 step's end put back
    on the grasps is the next node to 1e-4 σ (a hundredth of its gap), and the cost and nodes agree with IPOPT's to
    within what that drift allows (1e-3 of the cost: 4e-4 was measured; 0.05 σ).  (RTI's linearisation is RK4's map of the
    midpoint Jacobian, not the exact one: the steps contract linearly, by about 0.65
    each, to a point near the optimum.)"""
    seg = read_trajectory(cycle).segments[0]
    rti, ipopt = _step_mpc(seg, "rti"), _step_mpc(seg, "ipopt")
    t = seg.t[0] + 0.3
    q, qd, _ = rti.ref.at(t)
    x0 = np.r_[q[0], qd[0] + 0.01, np.zeros(rti.nu)]
    held = np.asarray(symbolic_model().grippers(seg.q[0], rti.theta))
    anchors = np.concatenate([held[:, "abc".index(k)] for k in rti.st.pair])
    x0 = np.asarray(manifold_function(rti.st)(x0, rti.theta, anchors)[0]).ravel()[:18]
    x_ref, w = rti.targets(t)
    start = x_ref.copy()
    start[0, :18] = x0
    V0 = np.diff(x_ref[:, 18:], axis=0) / rti.dt
    X, V = start.copy(), V0.copy()
    free = reduced_indices(rti.st)
    grasp = symbolic_model().grasp(rti.st.pair)

    def cost(X, V):
        return 0.5 * np.sum(w[1:, None] * ((X[1:] - x_ref[1:]) / rti.sigma) ** 2) + \
            0.5 * RATE_WEIGHT * np.sum((V / rti.rate_max) ** 2)

    sens = sensitivity_function(rti.st, rti.n, False)

    def gaps_of(X, V):
        F = np.asarray(sens(X[:-1].T, V.T, rti.theta, rti.dt)[0]).T
        return (F - X[1:]) / rti.sigma, F

    def off_grasps(x):
        return max(np.abs(np.asarray(grasp.constraint(x[:9], anchors, rti.theta))).max(),
                   np.abs(np.asarray(grasp.jacobian(x[:9], rti.theta)) @ x[9:18]).max())

    gaps = []
    for _ in range(40):
        X, V, _, status = rti._rti(X, V, x_ref, w)
        assert status == "ok"
        gaps.append(np.abs(gaps_of(X, V)[0][:, free]).max())
    assert gaps[-1] < 1e-6 and gaps[-1] < gaps[10] / 100
    _, F = gaps_of(X, V)
    assert max(off_grasps(x) for x in X) < 1e-9
    assert 1e-9 < max(off_grasps(f) for f in F) < 1e-5  # RK4's drift, m and m/s
    on = np.asarray(manifold_function(rti.st).map(rti.n)(F.T, rti.theta, anchors)[0]).T
    raw, left = (np.abs((y - X[1:]) / rti.sigma).max() for y in (F, on))
    assert left < 1e-4 and left < raw / 100  # the gaps are that drift alone
    Xi, Vi, _, status = ipopt._ipopt(start, V0, x_ref, w)
    assert status == "ok"

    assert np.abs(gaps_of(Xi, Vi)[0]).max() < 1e-8
    assert abs(cost(X, V) - cost(Xi, Vi)) < 1e-3 * cost(Xi, Vi)
    assert np.abs((X - Xi) / rti.sigma).max() < 0.05
    assert np.all(X[0] == start[0])  # the measured state is not moved


def test_the_reduced_states_keep_the_grasps_and_the_projection_restores_them(cycle):
    """The QP's 15 states (`manifold_function`): T spans the states that keep the grasps
    to first order (a step ε T δz leaves the gripper positions and the velocity
    constraint O(ε²) off, not O(ε)), its rows of z are the identity, and a state 1e-4
    off the grasps is put back on them to O(ε²).  A sign flipped in any block of T, or
    the speeds not re-solved, fails one of these."""
    seg = read_trajectory(cycle).segments[1]
    mpc = _step_mpc(seg, "rti")
    st, theta = mpc.st, mpc.theta
    grasp = symbolic_model().grasp(st.pair)
    held = np.asarray(symbolic_model().grippers(seg.q[0], theta))
    anchors = np.concatenate([held[:, "abc".index(k)] for k in st.pair])
    manifold = manifold_function(st)
    q, qd, _ = mpc.ref.at(seg.t[0] + 0.4)
    x = np.r_[q[0], qd[0], np.zeros(mpc.nu)]
    x = np.asarray(manifold(x, theta, anchors)[0]).ravel()

    def off(x):
        return np.r_[np.asarray(grasp.constraint(x[:9], anchors, theta)).ravel(),
                     np.asarray(grasp.jacobian(x[:9], theta)) @ x[9:18]]

    assert np.abs(off(x)).max() < 1e-12
    T = np.asarray(manifold(x, theta, anchors)[1])
    free = reduced_indices(st)
    assert T.shape == (mpc.nx, len(free)) and np.array_equal(T[free], np.eye(len(free)))
    rng = np.random.default_rng(3)
    for dz in rng.normal(size=(4, len(free))):
        first, second = (np.abs(off(x + eps * T @ dz)).max() for eps in (1e-4, 1e-5))
        assert first < 1e-5 and second < first / 50  # O(ε²): a tenth of ε, a hundredth
    shaken = x + 1e-4 * rng.normal(size=x.shape)
    before = np.abs(off(shaken))
    after = np.abs(off(np.asarray(manifold(shaken, theta, anchors)[0]).ravel()))
    assert before.min() > 1e-6 and after[:4].max() < before[:4].max() / 100  # one Newton step
    assert after[4:].max() < 1e-12  # the speeds solved at the projected positions


def test_under_noise_the_nodes_hold_the_grasps_where_the_readings_put_them_on_average(
        cycle):
    """25 solves from readings of one state, each 0.1 mm and 1 mrad off in every
    coordinate: the QP's nodes hold the grasps at the mean of the readings' gripper
    sites, so at the last solve its end node's held grippers lie within a third of one
    reading's error of the true sites (a ninth measured, 1/5 expected).  Anchored at
    each reading alone, they follow that reading's error (1.3 times the mean one)."""
    seg = read_trajectory(cycle).segments[1]
    mpc = _step_mpc(seg, "rti")
    held = [LIMBS.index(k) for k in mpc.st.pair]
    grippers = symbolic_model().grippers

    def sites(q):
        return np.asarray(grippers(q, mpc.theta))[:, held]

    true = sites(seg.q[0])
    x = np.r_[seg.q[0], seg.qd[0]]
    rng = np.random.default_rng(5)
    one = []
    for _ in range(25):
        reading = x + np.r_[np.full(9, 1e-4), np.full(9, 1e-3)] * rng.standard_normal(18)
        one.append(np.abs(sites(reading[:9]) - true).max())
        sol = mpc.solve(float(seg.t[0]), reading)
        assert sol.status == "ok"
    assert np.abs(sites(sol.X[-1, :9]) - true).max() < np.mean(one) / 3


def test_the_stage_sensitivities_match_finite_differences_of_the_rk4_step(cycle):
    """Φ and Γ (RK4's map of the stage-start Jacobian) against central differences of the
    RK4 step itself, on a state of the plan at 10 ms: within 2 % of their largest entry
    (the stage is short: the Jacobian changes little over it)."""
    seg = read_trajectory(cycle).segments[1]
    mpc = _step_mpc(seg, "rti")
    st, theta, h = mpc.st, mpc.theta, mpc.dt
    step, sens = step_function(st, False), sensitivity_function(st, 1, False)
    q, qd, _ = mpc.ref.at(seg.t[0] + 0.4)
    u = np.array([np.interp(seg.t[0] + 0.4, seg.t, seg.u[:, j]) for j in st.active])
    x, v = np.r_[q[0], qd[0], u], np.full(len(st.active), 50.0)
    _, A, B = (np.asarray(m) for m in sens(x, v, theta, h))
    f = lambda xx, vv: np.asarray(step(xx, vv, theta, h)[0]).ravel()  # noqa: E731
    eps = 1e-6
    A_fd = np.column_stack([(f(x + eps * e, v) - f(x - eps * e, v)) / (2 * eps)
                            for e in np.eye(len(x))])
    B_fd = np.column_stack([(f(x, v + eps * e) - f(x, v - eps * e)) / (2 * eps)
                            for e in np.eye(len(v))])
    assert np.abs(A - A_fd).max() < 0.02 * np.abs(A_fd).max()
    assert np.abs(B - B_fd).max() < 0.02 * np.abs(B_fd).max()
    assert np.abs(A - A_fd).max() > 0  # an inexact linearisation, not the step's own


def test_the_mpcs_grasp_reactions_are_the_kkt_systems(cycle):
    """The reactions the MPC bounds (the dependent rows of the equations of motion, in the
    partitioned coordinates) against the full KKT system's (`grasp_reactions`), at the
    file's samples of three steps: the same forces, to 1e-9 N, with their signs."""
    from climbot.control.mpc import reaction_function
    from climbot.model.reactions import grasp_reactions
    theta = PARAMS.robot.vector()
    for seg in read_trajectory(cycle).segments[:3]:
        mpc = _step_mpc(seg, "rti")
        f = reaction_function(mpc.st)
        kkt = grasp_reactions(seg, PARAMS)
        for k in range(0, len(seg.t), 5):
            x = np.r_[seg.q[k], seg.qd[k], seg.u[k, mpc.st.active]]
            lam = np.asarray(f(x, theta)[0]).ravel()
            assert np.abs(lam - kkt[k]).max() < 1e-9
        assert np.abs(kkt).max() > 50


def test_with_the_plant_equal_to_the_model_mpc_flies_the_plan_to_a_tenth_of_a_millimetre(
        cycle):
    """No mismatch, no disturbance: re-planned every 10 ms from the measured state, the
    climb reaches every target and its moving gripper stays within 0.1 mm of the plan's,
    every solve converged, and each step solved once per MPC period."""
    plan = read_trajectory(cycle)
    res = track(plan, PARAMS, PARAMS, _mpc())
    assert res.status == "ok", res.reason
    assert all(s["target_reached"] for s in res.steps)
    assert max(s["gripper_max_m"] for s in res.steps) < 1e-4
    summary = res.summary()
    mpc = summary["mpc"]
    for s in res.steps:
        per = round(s["mpc"]["period_s"] / ((s["t_end"] - s["t_start"]) / s["periods"]))
        assert s["mpc"]["solves"] == -(-s["periods"] // per)
        assert s["mpc"]["failure"] == ""
    assert mpc["solves"] == sum(s["mpc"]["solves"] for s in res.steps)
    assert 0 < mpc["median_ms"] <= mpc["p95_ms"] <= mpc["max_ms"]
    # tracking.png's predicted horizons: two a step, each starting from the gripper error
    # flown at its solve (the prediction starts at the measured state)
    horizons = res.series["mpc_horizons"]
    assert len(horizons) == 2 * len(res.steps)
    t, err = (np.concatenate(res.series[k]) for k in ("t", "grip_err"))
    for times, predicted in horizons:
        k = int(np.argmin(np.abs(t - times[0])))
        assert abs(t[k] - times[0]) < 1e-9
        assert predicted[0] == pytest.approx(err[k], rel=1e-9, abs=1e-12)
        assert len(times) == 21 and np.all(np.diff(times) > 0)


def test_on_mujoco_the_mpc_flies_the_cycle_the_model_and_the_main_jobs_plant(cycle):
    """MuJoCo's plant (its own integrator, grasps held by soft equality constraints, so
    the grippers sit a little off the plan's sites): the MPC, projecting onto where the
    step's readings put the grippers, flies the plan to 0.1 mm when the plant is the
    model, its prediction one period on within 20 µm of where MuJoCo goes in every step
    (6 µm measured; anchored at the plan's sites, 44-64 µm from the first grasp switch
    on), and climbs the main job's flight plant (pistons 10 % heavier, 1 kg it does not
    know of) with every target within the capture distance and every grasp held."""
    pytest.importorskip("mujoco")
    from dataclasses import replace
    from climbot.model.reactions import gripper_report
    from climbot.sim.track import with_payload
    plan = read_trajectory(cycle)
    same = track(plan, PARAMS, PARAMS, _mpc(engine="mujoco"))
    assert same.status == "ok", same.reason
    assert max(s["gripper_max_m"] for s in same.steps) < 1e-4
    assert max(s["mpc"]["prediction_miss_m"] for s in same.steps) < 2e-5
    plant = with_payload(replace(PARAMS, robot=replace(PARAMS.robot, m_piston=2.2)), 1.0)
    other = track(plan, PARAMS, plant, _mpc(engine="mujoco", payload=1.0))
    summary = other.summary()
    assert summary["status"] == "ok" and summary["climbed"], summary["reason"]
    assert all(s["target_reached"] and s["joint_limit_excess"] == 0.0 for s in other.steps)
    assert all(g["holds"] for g in gripper_report(other.trajectory, other.plant))
    assert summary["mpc"]["solves"] == sum(s["mpc"]["solves"] for s in other.steps)


def test_a_failed_solve_stops_the_climb_with_its_status(cycle, monkeypatch):
    """The third solve's QP fails: the climb stops there, in step 1, with HPIPM's status in
    the reason; nothing past it is flown or passed off as a plan."""
    calls = {"n": 0}
    real = StepMpc._rti

    def failing(self, *args):
        calls["n"] += 1
        X, V, it, status = real(self, *args)
        return (X, V, 50, "HPIPM status 1 (maximum iterations)") if calls["n"] == 3 else (
            X, V, it, status)

    monkeypatch.setattr(StepMpc, "_rti", failing)
    plan = read_trajectory(cycle)
    res = track(plan, PARAMS, PARAMS, _mpc())
    assert res.status == "mpc_failed"
    assert res.reason.startswith("step 1: the MPC's solve at t = ")
    assert "HPIPM status 1 (maximum iterations)" in res.reason
    assert len(res.steps) == 1 and not res.steps[0]["target_reached"]
    assert res.steps[0]["mpc"]["solves"] == 3
    assert not res.summary()["climbed"]


def test_a_push_is_the_same_impulse_on_both_plants_and_the_grasps_hold(cycle):
    """The same 2 N·s push at the same state: climbot's plant and MuJoCo's give the same
    velocity after it (their mass matrices and grasp Jacobians are built independently),
    the held grippers do not move, and the chassis gains the impulse's share."""
    pytest.importorskip("mujoco")
    from climbot.model.dynamics import model_for
    from climbot.sim.track import ClimbotPlant, MujocoPlant
    seg = read_trajectory(cycle).segments[0]
    q, qd = seg.q[len(seg.t) // 2], seg.qd[len(seg.t) // 2]
    impulse = np.zeros(9)
    impulse[0:2] = (2.0, -1.0)
    after = {}
    for cls in (ClimbotPlant, MujocoPlant):
        plant = cls(PARAMS, TrackOptions())
        plant.start(q, qd, seg.grasping)
        plant.impulse(impulse)
        after[cls.name] = plant.state()[1]
    assert np.abs(after["climbot"] - after["mujoco"]).max() < 1e-8
    A = np.asarray(model_for(PARAMS).grasp(seg.grasping).jacobian(q))
    assert np.abs(A @ after["climbot"]).max() < 1e-12
    assert np.abs(after["climbot"] - qd).max() > 0.01


def test_a_push_acts_once_at_its_time_and_is_in_the_summary(cycle):
    """--push 3,0.5 on the first step: the flown velocity jumps at the period that starts
    at 0.5 s and nowhere else, and summary.json records the push."""
    plan = Trajectory(read_trajectory(cycle).segments[:1])
    quiet = track(plan, PARAMS, PARAMS, _mpc(sample_every=1))
    pushed = track(plan, PARAMS, PARAMS, _mpc(sample_every=1, push=(3.0, 0.0, 0.5)))
    a, b = quiet.trajectory.segments[0], pushed.trajectory.segments[0]
    before = a.t < 0.5 - 1e-9
    assert np.array_equal(a.qd[before], b.qd[before])
    k = int(np.argmin(np.abs(b.t - 0.5)))
    assert abs(b.t[k] - 0.5) < 1e-9
    assert np.abs(b.qd[k] - a.qd[k]).max() > 0.05
    assert pushed.summary()["push"] == {"impulse_Ns": [3.0, 0.0], "at_s": 0.5}


def test_after_a_push_the_bounds_give_way_to_what_cannot_be_avoided(cycle):
    """A 3 N·s push up the truss in step 1 carries the prediction past a bound whatever the
    efforts do: those solves relax the bound to the coasting prediction, and the QP is
    still solved (without the relaxation the solve at the push fails, even in HPIPM's
    robust mode: minimum step length).  Unpushed, no solve is relaxed.  (The inner law is
    computed torque, exact on this plant: the adaptive law's transient as it starts
    estimating relaxes a bound by 3e-4 (m, rad, m/s or N ...) in one solve.)"""
    plan = Trajectory(read_trajectory(cycle).segments[:1])
    quiet = track(plan, PARAMS, PARAMS, _mpc(mpc={"inner": "ctm"}))
    pushed = track(plan, PARAMS, PARAMS, _mpc(push=(0.0, 3.0, 0.5), mpc={"inner": "ctm"}))
    assert quiet.steps[0]["mpc"]["relaxed_solves"] == 0
    rec = pushed.steps[0]["mpc"]
    assert pushed.status != "mpc_failed", pushed.reason
    assert rec["relaxed_solves"] > 0 and rec["largest_relaxation"] > 1e-6
    assert rec["failure"] == ""


def test_with_estimate_the_mpc_plans_with_the_masses_it_learns(cycle):
    """Pistons 10 % heavier and 1 kg on the chassis, unknown to the model, over the first
    two steps: the adaptive law under the MPC learns the masses (the chassis estimate
    moves towards its true 6 kg).  With --estimate the second step's MPC plans with what
    the first learnt, as its step began; without, it plans with the model's masses."""
    from dataclasses import replace
    from climbot.sim.track import with_payload
    plan = Trajectory(read_trajectory(cycle).segments[:2])
    plant = with_payload(replace(PARAMS, robot=replace(PARAMS.robot, m_piston=2.2)), 1.0)
    plain = track(plan, PARAMS, plant, _mpc(payload=1.0))
    learnt = track(plan, PARAMS, plant, _mpc(payload=1.0, mpc={"estimate": True}))
    assert learnt.status == "ok", learnt.reason
    first, end = learnt.steps
    assert first["estimate_end"]["m_chassis"] > PARAMS.robot.m_chassis + 0.3
    assert first["mpc"]["planned_masses"]["m_chassis"] == PARAMS.robot.m_chassis
    assert end["mpc"]["planned_masses"] == pytest.approx(
        {k: first["estimate_end"][k] for k in end["mpc"]["planned_masses"]}, rel=1e-9)
    assert plain.steps[-1]["mpc"]["planned_masses"]["m_chassis"] == PARAMS.robot.m_chassis


def test_with_learnt_masses_the_plans_efforts_move_to_keep_its_accelerations(cycle):
    """A step's MPC starts from, and weighs its efforts against, the plan's efforts.  Given
    other masses (a chassis 12 kg heavier, pistons half as heavy) they move by what the
    inverse dynamics of the plan's motion gains: under the new masses they give the plan's
    accelerations at every sample to a hundredth of what the plan's own efforts miss them
    by (the sag that sent a 12 kg payload's second step past a jack's stop), the passive
    effort stays 0, and with the model's own masses nothing moves."""
    seg = read_trajectory(cycle).segments[1]
    mpc = _step_mpc(seg, "rti")
    robot = PARAMS.robot
    mpc.set_masses([robot.m_chassis, robot.m_cylinder, robot.m_piston])
    np.testing.assert_array_equal(mpc.plan_u, seg.u)
    theta0 = mpc.theta.copy()
    mpc.set_masses([robot.m_chassis + 12.0, robot.m_cylinder, 0.5 * robot.m_piston])
    assert np.count_nonzero(mpc.theta != theta0) == 2
    fd = symbolic_model().forward_dynamics_function(seg.grasping, mpc.st.dependent)
    none = np.zeros(3)
    for k in range(len(seg.t)):
        planned = np.asarray(fd(seg.q[k], seg.qd[k], seg.u[k], none, theta0)).ravel()
        sag = np.asarray(fd(seg.q[k], seg.qd[k], seg.u[k], none, mpc.theta)).ravel()
        moved = np.asarray(fd(seg.q[k], seg.qd[k], mpc.plan_u[k], none, mpc.theta)).ravel()
        assert np.abs(sag - planned).max() > 0.5
        assert np.abs(moved - planned).max() < np.abs(sag - planned).max() / 100
    assert np.all(mpc.plan_u[:, EFFORTS.index(seg.passive)] == 0.0)


def test_with_estimate_a_heavy_payloads_second_step_stays_on_the_plan(cycle):
    """A 12 kg payload, unknown to the model (the chassis weighs 16 kg, not 4): the first
    step, planned with the model's masses, strays 2.4 mm.  The second, planned with the
    masses it learnt, starts from the efforts that carry them along the plan and stays
    within a millimetre of it; started from the model's efforts, it sagged 20 mm, and
    jack b passed its stop by 2.2 mm (the robustness grid's failure at 2 kg pistons)."""
    from climbot.sim.track import with_payload
    plan = Trajectory(read_trajectory(cycle).segments[:2])
    res = track(plan, PARAMS, with_payload(PARAMS, 12.0),
                _mpc(payload=12.0, mpc={"estimate": True}))
    assert res.status == "ok", res.reason
    first, second = res.steps
    assert second["joint_limit_excess"] == 0.0
    assert second["gripper_max_m"] < 1e-3 < first["gripper_max_m"]


def test_the_adaptive_inner_law_corrects_what_the_mpcs_model_gets_wrong(cycle):
    """The same plant: computed torque of the model under the MPC (mpc_inner = ctm) errs
    by the unmodelled gravity, the adaptive law (the default) learns it, and its gripper
    error is less than half."""
    from dataclasses import replace
    from climbot.sim.track import with_payload
    plan = Trajectory(read_trajectory(cycle).segments[:2])
    plant = with_payload(replace(PARAMS, robot=replace(PARAMS.robot, m_piston=2.2)), 1.0)
    ctm = track(plan, PARAMS, plant, _mpc(payload=1.0, mpc={"inner": "ctm"}))
    adaptive = track(plan, PARAMS, plant, _mpc(payload=1.0))
    rms = lambda r: max(s["gripper_rms_m"] for s in r.steps)  # noqa: E731
    assert adaptive.status == "ok", adaptive.reason
    assert rms(adaptive) < rms(ctm) / 2


def test_the_mpc_keeps_the_grasps_within_what_the_grippers_hold(cycle, monkeypatch):
    """Grippers clamping 410 N (a 205 N hold along a pole), an 8 kg payload, the masses
    learnt (--estimate) and the rates free, over the first two steps: the MPC bounds each
    held gripper's predicted reaction at its site's limits less the margin, and every
    grasp holds, within 3 % of its limit.  Bounded at the limits themselves (grip_margin
    0), the flown reaction passes what it predicted, and the flight slips; unbounded, it
    slips further (step 2's gripper b peaks mid-step, where the rows act, not at the
    grasp switch, whose efforts the plan fixes)."""
    from dataclasses import replace
    from climbot.model.reactions import gripper_report
    from climbot.sim import track as tracking
    weak = replace(PARAMS, grippers=replace(PARAMS.grippers, clamp_force=410.0))
    plan = Trajectory(read_trajectory(cycle).segments[:2])
    plant = tracking.with_payload(weak, 8.0)
    mpc = {"estimate": True, "rate_limits": False}
    res = track(plan, weak, plant, _mpc(payload=8.0, mpc=mpc))
    summary = res.summary()
    assert summary["status"] == "ok", summary["reason"]
    report = gripper_report(res.trajectory, res.plant)
    assert all(g["holds"] for g in report)
    held = max(g["along_N"] for g in report)
    assert held > 0.97 * weak.grippers.along_limit
    edge = track(plan, weak, plant, _mpc(payload=8.0, mpc={**mpc, "grip_margin": 0.0}))
    assert edge.summary()["status"] == "slipped"
    monkeypatch.setattr(tracking._Flight, "_grip_limits", lambda self, seg: None)
    free = track(plan, weak, plant, _mpc(payload=8.0, mpc=mpc))
    assert free.summary()["status"] == "slipped"
    assert max(g["along_N"] for g in gripper_report(free.trajectory, free.plant)) > held + 5


def test_the_horizon_shrinks_to_the_grasp_and_weighs_it_at_the_last_solve(cycle):
    """Weights: none on node 0 (the measurement), 1 up to the step's end, 0 past it, the
    terminal weight at the last node at or before the end; in the last stage, at node 1;
    with node N on the end, at node N; a horizon short of the end has none."""
    from climbot.control.mpc import TERMINAL_WEIGHT
    seg = read_trajectory(cycle).segments[0]
    mpc = _step_mpc(seg, "rti")
    t_end, dt, n = seg.t[-1], mpc.dt, mpc.n
    _, w = mpc.targets(t_end - 0.4 * dt)
    assert w[0] == 0 and w[1] == TERMINAL_WEIGHT and not np.any(w[2:])
    _, w = mpc.targets(t_end - 5.5 * dt)
    assert list(w[:7]) == [0, 1, 1, 1, 1, TERMINAL_WEIGHT, 0] and not np.any(w[7:])
    _, w = mpc.targets(t_end - n * dt)
    assert w[n] == TERMINAL_WEIGHT and np.all(w[1:n] == 1)
    _, w = mpc.targets(seg.t[0])
    assert w[0] == 0 and np.all(w[1:] == 1)


def test_a_solve_after_a_short_period_starts_from_the_efforts_reached(cycle):
    """After a period cut short (at a push), the warm start is the previous solution at
    the new nodes: node 0's efforts are where the ramp has taken them (u0 + v0·e, exact
    for a first-order hold), not the next node's."""
    seg = read_trajectory(cycle).segments[0]
    mpc = _step_mpc(seg, "rti")
    q, qd = seg.q[0], seg.qd[0]
    sol = mpc.solve(seg.t[0], np.r_[q, qd])
    assert sol.status == "ok"
    e = 0.3 * mpc.dt
    X, V = mpc._resampled(seg.t[0] + e)
    u0, v0 = sol.X[0, 18:], sol.V[0]
    assert np.allclose(X[0, 18:], u0 + v0 * e, rtol=1e-12, atol=1e-9)
    # each new stage takes the rate of the old stage its start falls in (the last one's
    # start, 19.3 stages on, is still inside the old horizon)
    assert np.array_equal(V[0], sol.V[0]) and np.array_equal(V[1], sol.V[1])
    assert np.array_equal(V[-1], sol.V[-1])


def test_a_push_in_a_steps_last_period_acts_at_the_next_steps_first(cycle):
    """A push timed after step 1's last period starts is not moved earlier: it acts at
    step 2's first period, and the flown velocity jumps there and not before."""
    plan = Trajectory(read_trajectory(cycle).segments[:2])
    t1 = plan.segments[0].t[-1]
    quiet = track(plan, PARAMS, PARAMS, _fast_law(sample_every=1))
    pushed = track(plan, PARAMS, PARAMS, _fast_law(sample_every=1,
                                                   push=(2.0, 0.0, t1 - 1e-4)))
    a, b = quiet.trajectory.segments, pushed.trajectory.segments
    assert np.array_equal(a[0].qd, b[0].qd)
    assert np.abs(b[1].qd[0] - a[1].qd[0]).max() > 0.05


def _fast_law(**kw) -> TrackOptions:
    return TrackOptions(controller="adaptive", compiled=False, **kw)


def test_the_adaptive_law_does_not_learn_a_push_as_a_change_of_mass(cycle):
    """A 6 N·s push along x at 0.5 s, the plant equal to the model: with the normaliser
    (`Gains.adapt_power`, 10 W) the mass estimates stay within half of the model's and
    the law reaches both targets; the plain gradient (P_a → ∞) takes the push for a model
    error, ends the step with a mass estimate more than twice the model's, and misses
    the next grasp."""
    from climbot.control.laws import Gains
    from climbot.control.tracking import ESTIMATED_MASSES
    plan = Trajectory(read_trajectory(cycle).segments[:2])
    runs = {p: track(plan, PARAMS, PARAMS, _fast_law(push=(6.0, 0.0, 0.5),
                                                     continue_on_miss=True,
                                                     gains=Gains(adapt_power=p)))
            for p in (Gains().adapt_power, 1e12)}
    model = {n: getattr(PARAMS.robot, n) for n in ESTIMATED_MASSES}

    def worst(res):
        return max(abs(s["estimate_end"][n] / model[n] - 1) for s in res.steps
                   for n in ESTIMATED_MASSES)

    slowed, plain = runs.values()
    assert slowed.status == "ok" and all(s["target_reached"] for s in slowed.steps)
    assert worst(slowed) < 0.5
    assert worst(plain) > 1.0
    assert plain.status == "missed_grasp"


def test_the_mpc_keeps_the_limbs_apart_where_the_plan_brings_them_close(cycle):
    """The steps whose plan brings the moving limb within SEP_WATCH of the limb gap (by
    `segment_distance` of the axes at the samples) are the ones whose MPC keeps the
    limbs apart.  On step 2, where limb a passes b at the 0.05 m gap, a 5 N·s push along
    x at 1.3 s carries them 0.9 mm inside it with the OCP's collisions off in the model;
    with them on, the MPC's separation rows hold them at the gap, less the plan's own
    0.11 mm between its samples.  (A 3 N·s push took them 0.5 mm inside with the
    full-state QP, and 0.06 mm with the reduced one, which recovers sooner.)"""
    from dataclasses import replace
    from climbot.control.mpc import SEP_WATCH, keeps_limbs_apart, limb_gap_of
    from climbot.model.collision import clearances, limb_axes_along, segment_distance
    from climbot.model.dynamics import model_for
    plan = read_trajectory(cycle)
    gap = PARAMS.collision.limb_gap
    theta = PARAMS.robot.vector()
    for seg in plan.segments:
        st = structure_for(seg.grasping, seg.passive, seg.q[0], theta)
        moving = next(k for k in "abc" if k not in seg.grasping)
        near = min(segment_distance(*axes[moving], *axes[k])[0]
                   for axes in limb_axes_along(model_for(PARAMS), seg.q) for k in seg.grasping)
        mst = MpcStructure(st.pair, st.dependent, st.passive)
        assert keeps_limbs_apart(mst, seg, theta, gap) == (near < gap + SEP_WATCH)
        assert not keeps_limbs_apart(mst, seg, theta, None)
    assert limb_gap_of(replace(PARAMS.collision, enabled=False)) is None
    step2 = Trajectory(plan.segments[1:2])
    flown = {}
    for on in (True, False):
        model = replace(PARAMS, collision=replace(PARAMS.collision, enabled=on))
        res = track(step2, model, model, _mpc(push=(5.0, 0.0, 1.3)))
        flown[on] = clearances(model_for(PARAMS), res.trajectory, PARAMS.collision).limb_limb
    assert flown[True] > gap - 1.5e-4
    assert flown[False] < gap - 3e-4


def test_noise_is_in_the_reading_only_and_a_seed_repeats_it(cycle):
    """--noise 1e-4,1e-3 with the plant equal to the model: the law reads a state 0.1 mm
    and 1 mm/s off, so the flight leaves the noiseless one by more than the noiseless
    error, but the plant moves with the true state: its held grippers stay on their
    anchors to 1e-9 m (noise added to the plant's state would move them by 0.1 mm).  The
    same seed flies the same climb to the bit, another seed another one."""
    plan = Trajectory(read_trajectory(cycle).segments[:2])
    quiet = track(plan, PARAMS, PARAMS, _fast_law())
    noisy = [track(plan, PARAMS, PARAMS, _fast_law(noise=(1e-4, 1e-3), noise_seed=seed))
             for seed in (0, 0, 1)]
    q = lambda r: np.vstack([s.q for s in r.trajectory.segments])  # noqa: E731
    assert np.array_equal(q(noisy[0]), q(noisy[1]))
    assert np.abs(q(noisy[0]) - q(noisy[2])).max() > 1e-6
    for r in noisy:
        assert r.status == "ok"
        assert max(s["grasp_drift_m"] for s in r.steps) < 1e-9
        assert max(s["gripper_rms_m"] for s in r.steps) > 3 * max(
            s["gripper_rms_m"] for s in quiet.steps)
    assert noisy[2].summary()["noise"] == {"sigma_q": 1e-4, "sigma_v": 1e-3, "seed": 1}
    assert quiet.summary()["noise"] is None


def test_mujocos_law_reads_the_same_noise(cycle):
    """The same seed on MuJoCo's plant: its flight follows climbot's noisy one to 1e-5 m
    (the plants' own agreement), and leaves MuJoCo's noiseless one."""
    pytest.importorskip("mujoco")
    plan = Trajectory(read_trajectory(cycle).segments[:1])
    noise = {"noise": (1e-4, 1e-3), "noise_seed": 3}
    a, b, quiet = (track(plan, PARAMS, PARAMS, _fast_law(engine=e, **kw)) for e, kw in
                   (("climbot", noise), ("mujoco", noise), ("mujoco", {})))
    qa, qb, q0 = (r.trajectory.segments[0].q for r in (a, b, quiet))
    assert np.abs(qa - qb).max() < 1e-5
    assert np.abs(qb - q0).max() > 1e-5


def test_the_mpc_solves_from_the_same_noisy_reading_as_its_inner_law(cycle, monkeypatch):
    """Each MPC solve starts from the plant's state plus that period's draw of the
    noise: the first solve's start is the plan's first state off by the seed's first
    draw, scaled by the standard deviations."""
    starts = []
    real = StepMpc.solve

    def spy(self, t, x):
        starts.append(np.array(x))
        return real(self, t, x)

    monkeypatch.setattr(StepMpc, "solve", spy)
    seg = read_trajectory(cycle).segments[0]
    res = track(Trajectory((seg,)), PARAMS, PARAMS, _mpc(noise=(1e-4, 1e-3), noise_seed=7))
    first = np.random.default_rng(7).standard_normal(18) * np.repeat([1e-4, 1e-3], 9)
    assert np.allclose(starts[0], np.r_[seg.q[0], seg.qd[0]] + first, rtol=0, atol=1e-12)
    assert res.status == "ok", res.reason
    assert res.steps[0]["grasp_drift_m"] < 1e-9


@pytest.mark.parametrize("argv, words", [
    (["--controller", "mpc", "--mpc-rate", "0"], "--mpc-rate 0.0 Hz is invalid"),
    (["--controller", "mpc", "--mpc-rate", "2000"], "--mpc-rate 2000.0 Hz is invalid"),
    (["--controller", "mpc", "--mpc-horizon", "1"], "--mpc-horizon 1 is invalid"),
    (["--controller", "mpc", "--mpc-solver", "osqp"], "invalid choice: 'osqp'"),
    (["--controller", "mpc", "--mpc-grip-margin", "1"], "--mpc-grip-margin 1.0 is invalid"),
    (["--controller", "mpc", "--mpc-inner", "ctm", "--estimate"],
     "--mpc-inner 'ctm' cannot estimate"),
    (["--push", "1"], "--push '1' is invalid"),
    (["--noise", "1e-4"], "--noise '1e-4' is invalid"),
    (["--noise=-1e-4,1e-3"], "--noise '-1e-4,1e-3' is invalid"),
    (["--noise", "1e-4,1e-3", "--noise-seed", "-1"], "--noise-seed -1 is invalid"),
    (["--push=3,-1"], "--push '3,-1' is invalid"),
    (["--push=3,99"], "--push 3,0,99 is invalid: at 99 s it comes after the climb's last"),
])
def test_bad_mpc_input_exits_2_in_one_line(cycle, tmp_path, capsys, argv, words):
    out = tmp_path / "o"
    if "choice" in words:
        with pytest.raises(SystemExit) as exc:
            main(["track", str(cycle), "--interpreted", "--out", str(out), *argv])
        assert exc.value.code == 2
    else:
        assert main(["track", str(cycle), "--interpreted", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert words in err[-1]
    assert not (out / "summary.json").exists()
