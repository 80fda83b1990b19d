"""The paper's cycle: quintic planner, pseudo-inverse, computed torque, both variants."""

import math
from dataclasses import replace

import numpy as np
import pytest

import climbot
from climbot.gait.boundary import BoundaryError
from climbot.gait.steps import paper_gait, quintic
from climbot.model.closure import UnreachableError
from climbot.model.kinematics import EFFORTS
from climbot.model.params import Limits, Params, Truss
from climbot.model.trajectory import trajectory_effort
from climbot.sim.baseline import (BaselineOptions, limit_violations, paper_delta_p, paper_pull_up,
                                  plan_baseline)


@pytest.fixture(scope="module")
def cycles():
    params = Params()
    return {v: plan_baseline(params, BaselineOptions(variant=v, samples=101))
            for v in ("literal", "consistent")}


def test_quintic_coefficients_solve_eq_9():
    a = np.linalg.solve([[1, 1, 1], [5, 4, 3], [20, 12, 6]], [1, 0, 0])
    tau = np.linspace(0, 1, 7)
    assert np.allclose(quintic(tau)[0], a[0] * tau ** 5 + a[1] * tau ** 4 + a[2] * tau ** 3)
    s, ds, dds = quintic(np.array([0.0, 1.0]))
    assert np.allclose(s, [0, 1]) and np.allclose(ds, 0) and np.allclose(dds, 0)


def test_eq_10_in_the_paper_frames_matches_its_printed_numbers():
    """Our ΔP_i in the rotated frames (0°, 90°, ≈143°, 0°) equal Eq. 10's expressions."""
    s60 = math.sin(math.pi / 3)
    eq10 = [
        (0.2, 0.2 - 0.4 * s60, -math.atan(0.2 / (0.4 - 0.4 * s60))),
        (0.1, 0.0, math.pi / 3 - math.atan(0.2 / (0.4 - 0.4 * s60))),
        (0.1 * math.sin(math.atan(4 / 3) + math.pi / 2),
         0.1 * math.cos(math.atan(4 / 3) + math.pi / 2),
         math.pi / 3 - math.atan(2 * s60 - 1)),
        (-0.2, 0.4 * s60 - 0.2, math.atan(0.2 / (0.4 - 0.4 * s60))),
    ]
    ours = paper_delta_p(Params(limits=Limits(margin=0.0)))  # the paper's home: d = 0
    for mine, theirs in zip(ours, eq10):
        assert np.allclose(mine["local"], theirs, atol=1e-4)
    assert math.degrees(ours[2]["frame"]) == pytest.approx(143.13, abs=0.01)


def test_eq_11_increments():
    dd_a, dd_b, dgamma = paper_pull_up()
    assert dd_a == dd_b == pytest.approx(0.0761, abs=1e-4)
    assert math.degrees(dgamma) == pytest.approx(-23.79, abs=0.01)


@pytest.mark.parametrize("variant", ["literal", "consistent"])
def test_grasped_grippers_stay_put_and_passive_efforts_are_zero(cycles, variant):
    model = climbot.model_for()
    params = Params()
    gait = paper_gait(params)
    for seg in cycles[variant].segments:
        sites = {k: site.position(params.truss) for k, site in gait.steps[seg.step - 1].holds}
        for k in seg.grasping:
            pos = np.array([np.asarray(model.grippers(q))[:, "abc".index(k)] for q in seg.q])
            assert np.abs(pos - np.array(sites[k])).max() < 1e-9, (variant, seg.step, k)
            vel = np.array([np.asarray(model.grasp(seg.grasping).jacobian(q)) @ qd
                            for q, qd in zip(seg.q, seg.qd)])
            assert np.abs(vel).max() < 1e-9
        assert np.all(seg.u[:, EFFORTS.index(seg.passive)] == 0.0)


@pytest.mark.parametrize("variant", ["literal", "consistent"])
def test_moving_gripper_reaches_its_site_at_rest(cycles, variant):
    model = climbot.model_for()
    params = Params()
    for seg in cycles[variant].segments[:3]:
        ee = model.end_effector(seg.moving)
        pose, jac, jdot_qd = (np.asarray(v).ravel() if i != 1 else np.asarray(v)
                              for i, v in enumerate(ee(seg.q[-1], seg.qd[-1])))
        target = paper_gait(params).steps[seg.step - 1].target.position(params.truss)
        assert np.allclose(pose[:2], target, atol=1e-9), (variant, seg.step)
        assert np.abs(jac @ seg.qd[-1]).max() < 1e-12
        assert np.abs(jac @ seg.qdd[-1] + jdot_qd).max() < 1e-9


def test_literal_gripper_tracks_the_quintic_line(cycles):
    """Integration accuracy: the moving gripper follows start + ΔP s(t) at every sample."""
    model = climbot.model_for()
    for seg, delta in zip(cycles["literal"].segments[:4], paper_delta_p(Params())):
        ee = model.end_effector(seg.moving)
        poses = np.array([np.asarray(ee(q, np.zeros(9))[0]).ravel() for q in seg.q])
        s = quintic((seg.t - seg.t[0]) / (seg.t[-1] - seg.t[0]))[0]
        expected = poses[0] + np.outer(s, delta["global"])
        assert np.abs(poses - expected).max() < 1e-8


def test_exported_efforts_equal_the_public_inverse_dynamics(cycles):
    for seg in cycles["literal"].segments:
        for k in (0, len(seg.t) // 3, len(seg.t) - 1):
            u = climbot.inverse_dynamics(seg.q[k], seg.qd[k], seg.qdd[k], seg.grasping,
                                         seg.passive)
            assert np.allclose(u, seg.u[k], rtol=1e-12, atol=1e-10)


def test_literal_cycle_misses_home_and_leaves_the_strokes_consistent_does_not(cycles):
    lit, con = cycles["literal"], cycles["consistent"]
    assert lit.info["closure_error"]["chassis_position_m"] > 1e-3
    assert con.info["closure_error"]["chassis_position_m"] < 1e-12
    params = Params()
    assert max(limit_violations(lit, params).values()) > 0.01
    assert max(limit_violations(con, params).values()) < 1e-12


def test_effort_measures_are_consistent_with_their_definition(cycles):
    eff = trajectory_effort(cycles["consistent"])
    seg = cycles["consistent"].segments[0]
    ratings = np.array(Params().limits.ratings())
    integrand = np.sum((seg.u / ratings) ** 2, axis=1)
    # an odd number of equally spaced samples: composite Simpson, weights 1 4 2 4 ... 4 1
    assert len(seg.t) % 2 == 1 and np.allclose(np.diff(seg.t), seg.t[1] - seg.t[0])
    weights = np.ones(len(seg.t))
    weights[1:-1:2], weights[2:-1:2] = 4.0, 2.0
    simpson = (seg.t[1] - seg.t[0]) / 3 * weights @ integrand
    assert eff["steps"][0]["J"] == pytest.approx(simpson, rel=1e-12)
    assert eff["steps"][0]["J_trapezoid"] == pytest.approx(np.trapezoid(integrand, seg.t),
                                                           rel=1e-12)
    assert eff["J"] == pytest.approx(sum(s["J"] for s in eff["steps"]))


def test_more_samples_change_the_effort_little(paper_baselines):
    coarse = trajectory_effort(plan_baseline(Params(), BaselineOptions("consistent", 51)))
    fine = trajectory_effort(paper_baselines["consistent"])  # 201 samples per step
    assert len(paper_baselines["consistent"].segments[0].t) == 201
    assert abs(coarse["J"] - fine["J"]) / fine["J"] < 1e-3


def test_a_truss_too_wide_is_refused():
    with pytest.raises(UnreachableError, match=r"W = 1\.0000 m is unreachable"):
        plan_baseline(Params(truss=Truss(W=1.0)))


def test_a_grasp_height_out_of_reach_names_step_1():
    with pytest.raises(BoundaryError, match=r"step 1: no pose puts the grippers a at 0:0, b at "
                                            r"1:0, c at 1:0.7 within .*\(IPOPT: Infeasible"):
        plan_baseline(Params(truss=Truss(H=0.7)), BaselineOptions("consistent"))


def test_unknown_variant_is_refused():
    with pytest.raises(ValueError, match=r"variant = 'fancy' is invalid: use one of literal"):
        BaselineOptions(variant="fancy")


def test_other_trusses_work_the_same_way():
    params = Params(truss=Truss(W=0.38, h=0.08, H=0.38))
    traj = plan_baseline(params, BaselineOptions("consistent", 51))
    assert traj.info["closure_error"]["chassis_position_m"] < 1e-12
    assert len(paper_gait(params).steps) == 5


def test_the_comparisons_baseline_is_kept_on_disk_and_loads_as_planned(tmp_path, monkeypatch):
    """`ocp.optimisation.cached_baseline`: the first call plans and stores the baseline,
    the second loads the same arrays bit for bit without planning, another robot plans
    its own, and a damaged record is set aside and planned again."""
    import ocp.optimisation as optimisation
    from climbot.sim.baseline import plan_baseline
    monkeypatch.setenv("CLIMBOT_CACHE", str(tmp_path))
    params, opts = Params(), BaselineOptions(variant="consistent")
    gait = paper_gait(params)
    planned = []

    def counting(*args):
        planned.append(args[0])
        return plan_baseline(*args)
    monkeypatch.setattr(optimisation, "plan_baseline", counting)
    first = optimisation.cached_baseline(params, opts, gait)
    second = optimisation.cached_baseline(params, opts, gait)
    assert len(planned) == 1
    assert second.info == first.info and first.info
    for a, b in zip(first.segments, second.segments, strict=True):
        assert (a.step, a.grasping, a.passive, a.info) == (b.step, b.grasping, b.passive, b.info)
        for name in ("t", "q", "qd", "qdd", "u"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
    heavier = replace(params, robot=replace(params.robot, m_piston=3.0))
    other = optimisation.cached_baseline(heavier, opts, paper_gait(heavier))
    assert len(planned) == 2
    assert not np.array_equal(other.segments[0].u, first.segments[0].u)
    npz = next((tmp_path / "baselines").glob("*.npz"))
    npz.write_bytes(npz.read_bytes()[:100])
    optimisation.cached_baseline(params, opts, gait)
    optimisation.cached_baseline(heavier, opts, paper_gait(heavier))
    assert len(planned) == 3  # the damaged one planned again, the other loaded
