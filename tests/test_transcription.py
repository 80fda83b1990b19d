"""The NLP's rows and objective against an independent evaluation, without a solve.

The transcription (ocp.transcription) is checked here row by row, against this file's own
reading of the equations in its module doc: the Lagrangian M and h of the model (which
the MuJoCo tests check) in place of the virtual-work force the NLP uses, the
Hermite-Simpson defects and Simpson's rule written out, the grasp pins from the model's
gripper positions, and the separating lines from the segments' closest points.

Two phases of a small problem (N = 3) are enough to reach every kind of row: the switch
point they share, a moving gripper pinned at its target, a fixed start and end.  These tests are
the ones scripts/mutation.py runs on the transcription's mutants, so each is fast.
"""

import casadi as ca
import numpy as np
import pytest

from climbot import Params, home_pose, model_for
from climbot.model.closure import close_chain_newton
from climbot.model.collision import segment_distance, segment_polygon_distance
from climbot.model.kinematics import EFFORT_COORDINATE, EFFORTS, MOTOR_OF, motor_index
from climbot.model.params import LIMBS, RobotParams
from ocp.transcription import (DYNAMICS_SCALE, REACTION_SCALE, CollisionStructure, PhaseDef,
                               Transcription, separation_function)

N = 3
NPP = 2 * N + 1
S = 2 * NPP - 1  # state points of two phases (the switch point shared)
DURATIONS = (0.7, 0.9)
# phase 0 grasps with a and b and moves c onto slot 2; phase 1 grasps with b and c and
# moves a onto slot 3
PHASES = (PhaseDef("ab", (("a", 0), ("b", 1)), end_sites=(("c", 2),), end_angle=True),
          PhaseDef("bc", (("b", 1), ("c", 2)), end_sites=(("a", 3),)))
PINNED = [("a", "b")] * (NPP - 1) + [("a", "b", "c")] + [("b", "c")] * (NPP - 2) + [("a", "b", "c")]
"""The grippers pinned at each state point, as the phases above define them."""
FIXED = (0, S - 1)
"""The fixed configurations (start and end): they have no pin or margin rows."""
SLOT = {"a": 0, "b": 1, "c": 2}
ROBOT = RobotParams(m_piston=2.6, L2=0.12, I_chassis=0.004)
"""Not the default robot, so that a parameter read from the wrong place shows."""


@pytest.fixture(scope="module", params=["separated", "lagrangian"])
def nlp(request):
    return Transcription(PHASES, N, n_slots=4, fixed=FIXED, backend="sx", form=request.param)


@pytest.fixture(scope="module")
def robot():
    params = Params(robot=ROBOT)
    return params, model_for(params)


def _p(nlp, params, sites):
    return nlp.layout.pack(theta=params.robot.vector(), u_ref=params.limits.ratings(),
                           durations=DURATIONS, sites=np.asarray(sites).ravel(),
                           limb_gap=0.05, obstacle_gap=0.03, obstacles=[])


def _columns(x, offset, rows, cols):
    """rows x cols block stored column by column from x[offset] (the module doc's layout)."""
    return x[offset:offset + rows * cols].reshape(cols, rows).T, offset + rows * cols


def _blocks(x, measures=False):
    """Q, V (9 x S) and per phase A (9 x NPP), W (6 x NPP), R (4 x NPP), read from x; with
    the measures also T (1 x P), Z (1 x P NPP), C (2 x (P N + 1)) and per phase S (6 x NPP)."""
    Q, o = _columns(x, 0, 9, S)
    V, o = _columns(x, o, 9, S)
    per_phase = []
    for _ in PHASES:
        A, o = _columns(x, o, 9, NPP)
        W, o = _columns(x, o, 6, NPP)
        R, o = _columns(x, o, 4, NPP)
        per_phase.append((A, W, R))
    if not measures:
        assert o == x.size
        return Q, V, per_phase
    P = len(PHASES)
    T, o = _columns(x, o, 1, P)
    Z, o = _columns(x, o, 1, P * NPP)
    C, o = _columns(x, o, 2, P * N + 1)
    slack = []
    for _ in PHASES:
        s, o = _columns(x, o, 6, NPP)
        slack.append(s)
    assert o == x.size
    return Q, V, per_phase, (T, Z, C, slack)


def _vec(m):
    return np.asarray(m).T.ravel()  # column-major, as casadi's vec


def expected_rows(model, params, x, sites, measures=None):
    """Every row of g and the objective, evaluated here from the equations (numpy).
    measures: (weights, drives) of a problem with the measures (module doc)."""
    Q, V, per_phase, *extra = _blocks(x, measures is not None)
    u_ref = np.array(params.limits.ratings())
    rows, cost = [], 0.0
    for k, ph in enumerate(PHASES):
        cols = range(k * 2 * N, k * 2 * N + NPP)
        q, v = Q[:, cols], V[:, cols]
        A, W, R = per_phase[k]
        grasp = model.grasp(ph.pair)
        dyn, acc, vel, det = [], [], [], []
        for j in range(NPP):
            qj, vj = q[:, j], v[:, j]
            jac = np.asarray(grasp.jacobian(qj))
            force = (np.asarray(model.mass_matrix(qj)) @ A[:, j]
                     + np.asarray(model.bias(qj, vj)).ravel())
            resid = force - model.B @ (W[:, j] * u_ref) - jac.T @ (REACTION_SCALE * R[:, j])
            dyn.append(resid / DYNAMICS_SCALE)
            acc.append(jac @ A[:, j] + np.asarray(grasp.drift(qj, vj)).ravel())
            vel.append(jac @ vj)
            if k * 2 * N + j not in FIXED:
                det.append([np.linalg.det(jac[:, [0, 1, 2, motor_index(m)]]) for m in ph.pair])
        rows += [np.ravel(dyn), np.ravel(acc), np.ravel(vel[1:-1])]
        h = (extra[0][0][0, k] if extra else DURATIONS[k]) / N
        dep = EFFORT_COORDINATE[MOTOR_OF[ph.pair[1]]]
        ind = [i for i in range(3, 9) if i != dep]
        n0, nm, n1 = slice(0, NPP - 1, 2), slice(1, NPP, 2), slice(2, NPP, 2)
        qi, vi, ai = q[ind], v[ind], A[ind]
        rows.append(_vec(qi[:, nm] - (qi[:, n0] + qi[:, n1]) / 2 - h / 8 * (vi[:, n0] - vi[:, n1])))
        rows.append(_vec(vi[:, nm] - (vi[:, n0] + vi[:, n1]) / 2 - h / 8 * (ai[:, n0] - ai[:, n1])))
        rows.append(_vec(qi[:, n1] - qi[:, n0] - h / 6 * (vi[:, n0] + 4 * vi[:, nm] + vi[:, n1])))
        rows.append(_vec(vi[:, n1] - vi[:, n0] - h / 6 * (ai[:, n0] + 4 * ai[:, nm] + ai[:, n1])))
        # the efforts' quadratic's slope at both ends of each interval, per second; the
        # velocity quadratic's Bézier control points on the interval's two halves
        w0, wm, w1 = W[:, n0], W[:, nm], W[:, n1]
        rows.append(_vec(np.vstack([-3 * w0 + 4 * wm - w1, w0 - 4 * wm + 3 * w1]) / h))
        j0, jm, j1 = v[3:, n0], v[3:, nm], v[3:, n1]
        rows.append(_vec(np.vstack([j0 / 4 + jm - j1 / 4, -j0 / 4 + jm + j1 / 4])))
        rows.append(np.ravel(det))
        effort = (W ** 2).sum(axis=0)
        cost += h / 6 * sum(effort[i] + 4 * effort[i + 1] + effort[i + 2]
                            for i in range(0, NPP - 1, 2))
        if extra:
            rows += _measure_rows(k, v, W, u_ref, h, effort, extra[0], measures[1])
        if ph.end_angle:
            rows.append([q[2, -1] + q[motor_index(ph.moving), -1]])
    for limb in LIMBS:
        pts = [s for s in range(S) if s not in FIXED and limb in PINNED[s]]
        grip = [np.asarray(model.grippers(Q[:, s]))[:, LIMBS.index(limb)] - sites[SLOT[limb]]
                for s in pts]
        if grip:
            rows.append(np.ravel(grip))
    if extra:
        T, Z, C, _ = extra[0]
        rows += [np.diff(Z[0]), [T.sum()]]  # one peak (every copy equal), the time
        cost = float(np.dot(measures[0], [C[0, -1], C[1, -1], Z[0, 0], T.sum()]))
    return np.concatenate(rows), cost


def _measure_rows(k, v, W, u_ref, h, effort, blocks, drives):
    """Phase k's rows of the measures: drawn power under its slack, |w| under the peak's
    copies, and the running sums of effort and drawn energy from node to node."""
    T, Z, C, slack = blocks
    u = W * u_ref[:, None]
    rates = v[[EFFORT_COORDINATE[n] for n in EFFORTS]]
    k_const, resist, regen = np.asarray(drives[:6]), np.asarray(drives[6:12]), drives[12]
    power = resist[:, None] * (u / k_const[:, None]) ** 2 + u * rates
    z = Z[:, k * NPP:(k + 1) * NPP]
    drawn = slack[k] + regen * power
    rate = np.vstack([effort, drawn.sum(axis=0)])
    inc = h / 6 * (rate[:, 0:NPP - 1:2] + 4 * rate[:, 1:NPP:2] + rate[:, 2:NPP:2])
    c = C[:, k * N:k * N + N + 1]
    return [_vec(power - slack[k]), _vec(W - z), _vec(-W - z), _vec(c[:, 1:] - c[:, :N] - inc)]


def consistent_motion(model, rng):
    """A two-phase motion that satisfies every equality of the discrete problem exactly:
    the independent coordinates are cubic in time with rest at both ends (which
    Hermite-Simpson integrates exactly), the dependent ones close the chain at every
    point, the velocities and accelerations satisfy the grasps, and the efforts and
    reactions solve the equations of motion (the least-norm solution of 9 equations in
    10 unknowns).  Returns (q, v, a, w, r) per phase and the three sites."""
    q_start = home_pose()
    q_start[3:6] = [0.03, 0.04, 0.02]
    g0 = np.asarray(model.grippers(q_start))
    sites = [g0[:, 0], g0[:, 1], None, None]
    out, q_from = [], q_start
    u_ref = np.array(Params(robot=ROBOT).limits.ratings())
    for k, ph in enumerate(PHASES):
        grasp = model.grasp(ph.pair)
        anchors = np.concatenate([sites[SLOT[limb]] for limb in ph.pair])
        partition = MOTOR_OF[ph.pair[1]]
        dep = [0, 1, 2, EFFORT_COORDINATE[partition]]
        ind = [i for i in range(3, 9) if i != dep[3]]
        step = np.array([0.02, -0.015, 0.01, 0.25, -0.2]) * rng.uniform(0.5, 1.0, 5)
        T = DURATIONS[k]
        q_ph, v_ph, a_ph, w_ph, r_ph = [], [], [], [], []
        for j in range(NPP):
            s = j / (NPP - 1)
            q = q_from.copy()
            q[ind] = q_from[ind] + step * (3 * s ** 2 - 2 * s ** 3)
            q = close_chain_newton(model, ph.pair, anchors, q, partition)
            jac = np.asarray(grasp.jacobian(q))
            solve = np.linalg.inv(jac[:, dep])
            v = np.zeros(9)
            v[ind] = step * (6 * s - 6 * s ** 2) / T
            v[dep] = -solve @ (jac[:, ind] @ v[ind])
            a = np.zeros(9)
            a[ind] = step * (6 - 12 * s) / T ** 2
            a[dep] = -solve @ (jac[:, ind] @ a[ind] + np.asarray(grasp.drift(q, v)).ravel())
            force = (np.asarray(model.mass_matrix(q)) @ a
                     + np.asarray(model.bias(q, v)).ravel())
            sol = np.linalg.lstsq(np.hstack([model.B * u_ref, jac.T]), force, rcond=None)[0]
            for lst, val in zip((q_ph, v_ph, a_ph, w_ph, r_ph), (q, v, a, sol[:6], sol[6:])):
                lst.append(val)
        moving = "abc".replace(ph.pair[0], "").replace(ph.pair[1], "")
        sites[2 + k] = np.asarray(model.grippers(q_ph[-1]))[:, LIMBS.index(moving)]
        q_from = q_ph[-1]
        out.append(tuple(np.array(m) for m in (q_ph, v_ph, a_ph, w_ph, r_ph)))
    return out, np.array(sites)


def test_the_rows_and_the_objective_are_the_documented_equations_at_any_point(nlp, robot):
    """At a random decision vector (no motion at all), every row of g and the objective
    equal this file's own evaluation of the equations: the dynamics (scaled), the grasps
    at acceleration and velocity level, the four Hermite-Simpson defects on the
    independent coordinates, the singularity margins' determinants and the pins, in the
    module doc's order."""
    params, model = robot
    rng = np.random.default_rng(3)
    sites = rng.uniform(-0.5, 0.5, (4, 2))
    x = rng.normal(size=nlp.nx) * 0.3
    Q, _, _ = _blocks(x)
    Q += home_pose()[:, None]  # x's Q block is a view of x
    f, g = nlp.nlp_function(x, _p(nlp, params, sites))
    rows, cost = expected_rows(model, params, x, sites)
    g = np.asarray(g).ravel()
    assert g.size == rows.size
    assert np.max(np.abs(g - rows)) < 1e-9 * max(1.0, np.max(np.abs(rows)))
    assert float(f) == pytest.approx(cost, rel=1e-12)


def test_a_motion_that_solves_the_equations_satisfies_every_row_exactly(nlp, robot):
    """The discrete problem's equalities hold, to round-off, on a motion built to solve
    them; its bounds: rest at every phase boundary, the grasps pinned at their sites."""
    params, model = robot
    phases, sites = consistent_motion(model, np.random.default_rng(7))
    x = nlp.pack(*[[ph[i] for ph in phases] for i in range(5)])
    p = _p(nlp, params, sites)
    f, g = nlp.nlp_function(x, p)
    g = np.asarray(g).ravel()
    eq = nlp.lbg == nlp.ubg
    limits = _limit_rows(nlp, g.size)
    assert eq.sum() > 0.9 * (g.size - limits.sum())
    assert np.max(np.abs(g[eq])) < 1e-9
    assert np.all(nlp.lbg[eq] == 0.0)
    assert np.all(np.isinf(nlp.lbg[limits]))  # the speeds and rates: bounded at solve time
    dets = ~eq & ~limits  # the margins' determinants: bounded at solve time, free here
    assert np.all(np.isinf(nlp.lbg[dets])) and np.all(np.isinf(nlp.ubg[dets]))
    assert np.min(np.abs(g[dets])) > 1e-3  # well clear of a singular pose
    # rest where the gripper changes: V is pinned to zero at s = 0, 2N and 4N only
    Vb = np.arange(9 * S, 18 * S).reshape(S, 9)
    pinned = [s for s in range(S) if nlp.lbx[Vb[s]].max() == 0 == nlp.ubx[Vb[s]].min()]
    assert pinned == [0, 2 * N, 4 * N]
    free = np.isinf(nlp.lbx) & np.isinf(nlp.ubx)
    assert free.sum() == nlp.nx - 3 * 9
    expected = sum(h / 6 * sum(ph[3][i] @ ph[3][i] * wt for i, wt in
                               enumerate([1] + [4, 2] * (N - 1) + [4, 1]))
                   for h, ph in zip(np.array(DURATIONS) / N, phases))
    assert float(f) == pytest.approx(expected, rel=1e-12)


def _limit_rows(tr, size: int) -> np.ndarray:
    """Which g rows are the speed and rate limits' (`PhaseVars.limit_rows`)."""
    out = np.zeros(size, bool)
    for pv, n in zip(tr.vars, tr.Ns):
        for rows in pv.limit_rows(n):
            out[rows] = True
    return out


def test_every_variable_enters_a_row_and_no_row_is_redundant(nlp, robot):
    """The equality rows' Jacobian at the consistent motion has full row rank (the module
    doc: no equation is redundant), and every variable that is not pinned by a bound
    enters some row."""
    params, model = robot
    phases, sites = consistent_motion(model, np.random.default_rng(7))
    x = nlp.pack(*[[ph[i] for ph in phases] for i in range(5)])
    xs = ca.SX.sym("x", nlp.nx)
    _, g = nlp.nlp_function(xs, _p(nlp, params, sites))
    jac = np.asarray(ca.Function("j", [xs], [ca.jacobian(g, xs)])(x))
    eq = nlp.lbg == nlp.ubg
    free = nlp.lbx != nlp.ubx
    free[:9] = free[9 * (S - 1):9 * S] = False  # the fixed configurations, set at solve time
    sv = np.linalg.svd(jac[eq][:, free], compute_uv=False)
    assert sv.min() > 1e-8 * sv.max()
    assert np.all(np.abs(jac[:, free]).max(axis=0) > 0)


def _optimal_line(p0, p1, q0, q1):
    """The line halfway between two segments, normal to their closest points' offset,
    as (angle of the normal pointing to p, offset)."""
    d, cp, cq = segment_distance(p0, p1, q0, q1)
    n = (cp - cq) / d
    return np.arctan2(n[1], n[0]), n @ (cp + cq) / 2, d


def test_the_separating_rows_are_the_axis_distance_less_the_gap():
    """With the line halfway between two limb axes, the smallest row of each side is half
    their distance less half the gap; with the line through an obstacle's closest
    point, the obstacle's smallest row is zero and the limb's the distance less the gap.
    So the rows are non-negative exactly when the axes are the gap apart."""
    model = model_for()
    rng = np.random.default_rng(11)
    obstacles = [np.array([[0.6, 0.2], [0.9, 0.25], [0.8, 0.6]]),
                 np.array([[-0.6, 0.1], [-0.4, 0.1], [-0.4, 0.3], [-0.6, 0.3]])]
    fn = separation_function(CollisionStructure(True, (3, 4)))
    limb_gap, ob_gap = 0.05, 0.03
    for _ in range(20):
        q = home_pose()
        q[2] = rng.uniform(-0.4, 0.4)
        q[6:9] += rng.uniform(-0.5, 0.5, 3)
        q[3:6] = rng.uniform(0.0, 0.1, 3)
        ends = {k: (np.asarray(model.vertices(q))[:, i], np.asarray(model.grippers(q))[:, i])
                for i, k in enumerate(LIMBS)}
        lines, expect = [], []
        for i, j in (("a", "b"), ("a", "c"), ("b", "c")):
            alpha, c, d = _optimal_line(*ends[i], *ends[j])
            lines += [alpha, c]
            expect.append(((d - limb_gap) / 2, (d - limb_gap) / 2))
        for obstacle in obstacles:
            for k in LIMBS:
                d, cp, cq = segment_polygon_distance(*ends[k], obstacle)
                n = (cq - cp) / d  # from the limb to the obstacle
                lines += [np.arctan2(n[1], n[0]), n @ cq]
                expect.append((0.0, d - ob_gap))
        rows = np.asarray(fn(q, lines, ROBOT_DEFAULT, limb_gap, ob_gap,
                             np.concatenate([o.ravel() for o in obstacles]))).ravel()
        got = [(rows[4 * m:4 * m + 2].min(), rows[4 * m + 2:4 * m + 4].min()) for m in range(3)]
        start = 12
        for obstacle in obstacles:
            for _ in LIMBS:
                n = len(obstacle)
                got.append((rows[start:start + n].min(), rows[start + n:start + n + 2].min()))
                start += n + 2
        assert rows.size == start
        np.testing.assert_allclose(got, expect, atol=1e-9)


ROBOT_DEFAULT = RobotParams().vector()


def test_the_measures_rows_and_objective_are_the_documented_equations(robot):
    """With the measures (energy, peak, free time): the power under its slack, |w| under
    the peak's copies, the running sums of effort and drawn energy (Simpson on each
    interval, with the decided durations), one peak, the time row, and the weighted
    objective, all at a random point, against this file's own evaluation."""
    params, model = robot
    tr = Transcription(PHASES, N, n_slots=4, fixed=FIXED, backend="sx", measures=True)
    rng = np.random.default_rng(5)
    sites = rng.uniform(-0.5, 0.5, (4, 2))
    weights = np.array([0.3, 0.02, 1.5, 0.7])
    drives = np.array([*params.drives.vector()[:12], 1.0])  # with regeneration: S + P drawn
    x = rng.normal(size=tr.nx) * 0.3
    Q, *_ = _blocks(x, measures=True)
    Q += home_pose()[:, None]
    p = tr.layout.pack(theta=params.robot.vector(), u_ref=params.limits.ratings(),
                       durations=DURATIONS, sites=sites.ravel(), limb_gap=0.05,
                       obstacle_gap=0.03, obstacles=[], weights=weights, drives=drives)
    f, g = tr.nlp_function(x, p)
    rows, cost = expected_rows(model, params, x, sites, (weights, drives))
    g = np.asarray(g).ravel()
    assert g.size == rows.size
    assert np.max(np.abs(g - rows)) < 1e-9 * max(1.0, np.max(np.abs(rows)))
    assert float(f) == pytest.approx(cost, rel=1e-12)


def test_the_decision_vector_unpacks_to_what_was_packed(nlp, robot):
    """pack then unpack (the values Function that the result is read through) gives back
    every quantity at every point, the reactions in N."""
    params, model = robot
    phases, sites = consistent_motion(model, np.random.default_rng(7))
    x = nlp.pack(*[[ph[i] for ph in phases] for i in range(5)])
    back = nlp.unpack(x, _p(nlp, params, sites))
    for got, want in zip(back, phases):
        for a, b in zip(got, want):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_each_margin_row_is_its_motors_determinant(nlp, robot):
    """The bounds of the singularity margin are set at solve time through
    `vars[k].margin_rows`: each (motor, row) must be that motor's det A[:, (x, y, psi,
    phi)] at that point, and the fixed points have none."""
    params, model = robot
    phases, sites = consistent_motion(model, np.random.default_rng(7))
    x = nlp.pack(*[[ph[i] for ph in phases] for i in range(5)])
    g = np.asarray(nlp.nlp_function(x, _p(nlp, params, sites))[1]).ravel()
    limb_of = {"tau_d": "a", "tau_e": "b", "tau_f": "c"}
    for k, ph in enumerate(PHASES):
        jac = model.grasp(ph.pair).jacobian
        for j, rows in enumerate(nlp.vars[k].margin_rows):
            s = k * 2 * N + j
            if s in FIXED:
                assert rows == []
                continue
            assert sorted(m for m, _ in rows) == sorted(MOTOR_OF[limb] for limb in ph.pair)
            a = np.asarray(jac(phases[k][0][j]))
            for motor, row in rows:
                cols = [0, 1, 2, motor_index(limb_of[motor])]
                assert g[row] == pytest.approx(np.linalg.det(a[:, cols]), rel=1e-12)


def test_the_parameter_vector_is_laid_out_as_documented():
    """p = (theta, u_ref, durations, sites, limb gap, obstacle gap, obstacle vertices
    [, weights, drives]): consecutive slices from 0, each of its documented size."""
    from climbot.model.measures import MEASURES
    from climbot.model.params import ROBOT_FIELDS
    from ocp.transcription import ParameterLayout
    for measures in (False, True):
        layout = ParameterLayout(2, 3, CollisionStructure(True, (3, 4)), measures)
        sizes = [("theta", len(ROBOT_FIELDS)), ("u_ref", 6), ("durations", 2), ("sites", 6),
                 ("limb_gap", 1), ("obstacle_gap", 1), ("obstacles", 14)]
        sizes += [("weights", len(MEASURES)), ("drives", 13)] if measures else []
        assert list(layout.slices) == [name for name, _ in sizes]
        start = 0
        for name, size in sizes:
            assert layout.slices[name] == slice(start, start + size)
            start += size
        assert layout.size == start
        p = layout.pack(sites=np.arange(6.0), limb_gap=0.5)
        assert p[layout.slices["sites"]].tolist() == list(range(6))
        assert p[layout.slices["limb_gap"]] == 0.5 and p.sum() == 15.5
        with pytest.raises(ValueError, match="p.sites: 5 values, expected 6"):
            layout.pack(sites=np.arange(5.0))


def test_a_limb_that_no_phase_holds_has_no_pin_rows_and_the_others_keep_theirs():
    """One phase grasping with b and c, start and end fixed: b and c are pinned at the
    2N - 1 points between, a at none.  The row count is the module doc's, kind by kind."""
    n = 2
    npp = 2 * n + 1
    tr = Transcription([PhaseDef("bc", (("b", 0), ("c", 1)))], n, n_slots=2,
                       fixed=(0, 2 * n), backend="sx")
    free = npp - 2
    rows = (9 * npp + 4 * npp + 4 * (npp - 2)  # dynamics, acceleration, velocity
            + 4 * 5 * n                       # four defects on five coordinates
            + 12 * n + 12 * n                 # effort rates and speed control points
            + 2 * free                        # two margin determinants per free point
            + 2 * 2 * free)                   # b and c pinned at each free point
    assert tr.nlp_size == (2 * 9 * npp + (9 + 6 + 4) * npp, rows)
    assert [dict(p) for p in tr.pins] == [{"b": 0, "c": 1}] * npp


def test_a_gripper_let_go_of_or_landed_is_pinned_at_that_point_only():
    """A phase's start_sites pin a gripper at its first point (the site a planner's
    transition lets go of), its end_sites at its last (the target)."""
    n = 2
    held = (("b", 0), ("c", 1))
    start = Transcription([PhaseDef("bc", held, start_sites=(("a", 2),))], n, n_slots=3,
                          backend="sx")
    end = Transcription([PhaseDef("bc", held, end_sites=(("a", 2),))], n, n_slots=3,
                        backend="sx")
    both = {"a": 2, "b": 0, "c": 1}
    assert [dict(p) for p in start.pins] == [both] + [{"b": 0, "c": 1}] * (2 * n)
    assert [dict(p) for p in end.pins] == [{"b": 0, "c": 1}] * (2 * n) + [both]
    assert start.nlp_size[1] == end.nlp_size[1]


def test_the_reduced_form_is_satisfied_by_the_same_exact_motion(robot):
    """The reduced form (the dependent velocities, accelerations and reactions
    eliminated through the grasps) has every equality row zero on the motion that solves
    the separated form's equations, and the same Simpson objective."""
    params, model = robot
    phases, sites = consistent_motion(model, np.random.default_rng(7))
    tr = Transcription(PHASES, N, n_slots=4, fixed=FIXED, backend="sx", form="reduced")
    sep = Transcription(PHASES, N, n_slots=4, fixed=FIXED, backend="sx")
    p = _p(tr, params, sites)
    f, g = tr.nlp_function(tr.pack(*[[ph[i] for ph in phases] for i in range(5)]), p)
    g = np.asarray(g).ravel()
    eq = tr.lbg == tr.ubg
    assert eq.sum() > 0.5 * (g.size - _limit_rows(tr, g.size).sum())
    assert np.max(np.abs(g[eq])) < 1e-9
    f_sep, _ = sep.nlp_function(sep.pack(*[[ph[i] for ph in phases] for i in range(5)]), p)
    assert float(f) == pytest.approx(float(f_sep), rel=1e-12)
    assert tr.nx < 0.6 * sep.nx
