"""Actuator speed and effort-rate limits: constraints of the OCP that hold between the
samples, measured here by evaluating the interpolants densely (not by the product's own
peak formulas), and that bind when they are tight."""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

from climbot.gait.steps import paper_gait
from climbot.io.actuators import LIMIT_SLACK, actuator_report
from climbot.model.kinematics import EFFORT_COORDINATE, EFFORTS
from climbot.model.params import CollisionModel, Limits, Params
from climbot.runtime.errors import InputError
from ocp.problem import OCPOptions, gait_problem
from ocp.transcription import effort_rates, speed_control_points

PARAMS = Params(collision=CollisionModel(enabled=False))
GAIT = paper_gait(PARAMS)
TIGHT = dict(jack_speed_max=0.17, motor_speed_max=3.5, jack_force_rate_max=380.0,
             motor_torque_rate_max=45.0)


def dense_peaks(seg, per_interval: int = 400):
    """(|q̇| peak (9,), |du/dt| peak (6,)) over the quadratics through each interval's node,
    midpoint and node, fitted and evaluated at `per_interval` points (numpy's polyfit)."""
    n = (len(seg.t) - 1) // 2
    h = seg.t[2] - seg.t[0]
    s = np.linspace(0.0, 1.0, per_interval)
    speed, rate = np.zeros(9), np.zeros(6)
    for i in range(n):
        pts = slice(2 * i, 2 * i + 3)
        for c in range(9):
            coef = np.polyfit([0.0, 0.5, 1.0], seg.qd[pts, c], 2)
            speed[c] = max(speed[c], np.abs(np.polyval(coef, s)).max())
        for j in range(6):
            coef = np.polyder(np.polyfit([0.0, 0.5, 1.0], seg.u[pts, j], 2))
            rate[j] = max(rate[j], np.abs(np.polyval(coef, s)).max() / h)
    return speed, rate


@pytest.fixture(scope="module")
def step1():
    """Step 1 at N = 10 with the defaults and with tight speeds and rates."""
    problem = gait_problem(GAIT, 0, 0, OCPOptions(N=10), PARAMS.collision)
    tight = dataclasses.replace(PARAMS, limits=dataclasses.replace(PARAMS.limits, **TIGHT))
    free = dataclasses.replace(PARAMS, limits=dataclasses.replace(
        PARAMS.limits, **{k: math.inf for k in TIGHT}))
    out = {}
    for name, params in (("free", free), ("tight", tight)):
        res = problem.solve(("tau_e",), params, GAIT)
        assert res.valid, (name, res.status)
        out[name] = (res, params)
    return out


def test_tight_speed_and_rate_limits_hold_between_the_samples_and_bind(step1):
    (free, _), (tight, params) = step1["free"], step1["tight"]
    seg_free, seg = free.trajectory.segments[0], tight.trajectory.segments[0]
    speed_free, rate_free = dense_peaks(seg_free)
    speed, rate = dense_peaks(seg)
    v_max, r_max = params.limits.speed_limits(), np.array(params.limits.rate_limits())
    joints = [EFFORT_COORDINATE[n] for n in EFFORTS]
    # unlimited, the motion passes every tight limit somewhere: the test can fail
    assert np.any(speed_free[joints] > 1.05 * v_max[joints])
    assert np.any(rate_free > 1.05 * r_max)
    # limited, it keeps them between the samples too
    assert np.all(speed[joints] <= v_max[joints] * (1 + LIMIT_SLACK))
    assert np.all(rate <= r_max * (1 + LIMIT_SLACK))
    assert np.any(speed[joints] >= 0.99 * v_max[joints])  # and they bind
    assert np.any(rate >= 0.99 * r_max)
    assert tight.cost > free.cost * 1.001
    # the report's exact peaks are the dense ones
    report = actuator_report(tight.trajectory, params.limits)["actuators"]
    for j, n in enumerate(EFFORTS):
        assert report[n]["peak_rate"] == pytest.approx(rate[j], rel=1e-6)
        assert report[n]["peak_speed_between"] == pytest.approx(speed[joints[j]], rel=1e-4)
        assert not report[n]["over_speed"] and not report[n]["over_rate"]


def test_the_rows_are_the_interpolants_slopes_and_bounds_of_their_speed():
    """The NLP's rate rows are the effort quadratic's slope at both ends of each interval;
    its speed rows, with the samples, bound the velocity quadratic (polyfit's, here)
    everywhere in the interval, and not by much more than its peak."""
    rng = np.random.default_rng(3)
    w, v = rng.normal(size=(6, 7)), rng.normal(size=(6, 7))
    rates = np.asarray(effort_rates(ca.DM(w)))
    control = np.asarray(speed_control_points(ca.DM(v)))
    s = np.linspace(0, 1, 2001)
    for i in range(3):
        for j in range(6):
            cw = np.polyfit([0, 0.5, 1], w[j, 2 * i:2 * i + 3], 2)
            assert rates[j, i] == pytest.approx(np.polyval(np.polyder(cw), 0.0))
            assert rates[6 + j, i] == pytest.approx(np.polyval(np.polyder(cw), 1.0))
            cv = np.polyfit([0, 0.5, 1], v[j, 2 * i:2 * i + 3], 2)
            peak = np.abs(np.polyval(cv, s)).max()
            bound = max(np.abs(v[j, 2 * i:2 * i + 3]).max(), abs(control[j, i]),
                        abs(control[6 + j, i]))
            assert peak <= bound * (1 + 1e-12)
            assert bound - peak <= abs(2 * cv[0]) / 32 + 1e-12


@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, "fast", True])
def test_a_bad_speed_or_rate_is_refused_naming_it(value):
    with pytest.raises(InputError, match=r"Limits.motor_speed_max = .* is invalid: it must "
                                         r"be a number > 0 \(inf lifts the limit\)"):
        Limits(motor_speed_max=value)


def test_inf_lifts_a_limit():
    lim = Limits(jack_speed_max=math.inf, motor_torque_rate_max=math.inf)
    assert np.isinf(lim.speed_limits()[3:6]).all() and math.isinf(lim.rate_limits()[5])


@pytest.mark.parametrize("value", [-0.001, math.nan, 0.05, "wide"])
def test_a_margin_that_leaves_no_stroke_is_refused_naming_it(value):
    with pytest.raises(InputError, match=r"Limits.margin = "):
        Limits(margin=value)


def test_the_stroke_and_range_margin_binds_and_every_sample_keeps_it():
    """Step 1 at N = 10: without a margin its motion between the ends comes nearer a stop
    than 6 mm; with a 6 mm (6 mrad) margin every sample, the ends included, keeps it,
    and the grasps stay exact."""
    from climbot.gait.boundary import boundary_configurations
    from climbot.model.dynamics import model_for
    from climbot.model.kinematics import joint_bounds

    problem = gait_problem(GAIT, 0, 0, OCPOptions(N=10), PARAMS.collision)
    depth = {}
    for margin in (0.0, 0.006):
        params = dataclasses.replace(PARAMS, limits=dataclasses.replace(PARAMS.limits,
                                                                        margin=margin))
        res = problem.solve(("tau_e",), params, paper_gait(params))
        assert res.valid, (margin, res.status)
        seg = res.trajectory.segments[0]
        lo, hi = joint_bounds(params.limits, margin=False)
        inside = np.minimum(seg.q[:, 3:] - lo[3:], hi[3:] - seg.q[:, 3:])
        depth[margin] = (float(inside.min()), float(inside[1:-1].min()))
        start = boundary_configurations(params, paper_gait(params))[0]
        assert np.allclose(seg.q[0], start, atol=1e-9)
        grip = np.asarray(model_for(params).grippers(seg.q[0]))
        assert np.allclose(grip[:, :2].T.ravel(), [0.0, 0.0, 0.4, 0.0], atol=1e-9)
    assert depth[0.0][1] < 0.006 - 1e-3
    assert depth[0.006][0] >= 0.006 - 1e-9
