"""The collision check against fixtures built to break it, and against brute force.

Each fixture breaks one part of the check on purpose: capsules that overlap while their
axes stay apart, limbs that cross only between two samples, an axis wholly inside an
obstacle.  The distances are compared with a brute-force minimum over points spread
along the segments."""

import dataclasses

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from climbot.model.collision import (Clearances, clearances, dense_configurations,
                                     inside_polygon, limb_axes, segment_distance,
                                     segment_distance_sx, segment_polygon_distance,
                                     separating_line)
from climbot.model.params import CollisionModel, Obstacle
from climbot.model.trajectory import Segment, Trajectory

R = CollisionModel().limb_radius


class _Limbs:
    """A stand-in for the robot model whose limb axes are read straight off q (world
    frame, m): limb k runs from (q[2k], q[2k+1] - 0.1) to (q[2k], q[2k+1] + 0.1) for a
    vertical one, or horizontally when q[6 + k] = 1.  It has what `clearances` needs:
    `vertices` and `grippers`, each q (9) -> 2 x 3."""

    def __init__(self):
        q = ca.SX.sym("q", 9)
        starts, ends = [], []
        for k in range(3):
            x, y, flat = q[2 * k], q[2 * k + 1], q[6 + k]
            starts.append(ca.vertcat(x - 0.1 * flat, y - 0.1 * (1 - flat)))
            ends.append(ca.vertcat(x + 0.1 * flat, y + 0.1 * (1 - flat)))
        self.vertices = ca.Function("vertices", [q], [ca.horzcat(*starts)])
        self.grippers = ca.Function("grippers", [q], [ca.horzcat(*ends)])


def _segment(t, q, qd):
    n = len(t)
    return Segment(1, "bc", "a", "", np.asarray(t, float), np.asarray(q, float),
                   np.asarray(qd, float), np.zeros((n, 9)), np.zeros((n, 6)))


def _far_apart(q):
    """Limbs b and c far from a and from each other, all vertical."""
    q = np.array(q, float)
    q[2:6] = [5.0, 0.0, 10.0, 0.0]
    return q


def test_capsules_overlap_while_their_axes_stay_one_to_two_radii_apart():
    """Two parallel axes 1.5 radii apart: the capsules (radius R each) overlap by half a
    radius, so the check must call it a crossing although the axes never touch."""
    q = _far_apart(np.zeros(9))
    q[2:4] = [1.5 * R, 0.0]  # limb b beside limb a, both vertical
    traj = Trajectory((_segment([0.0, 1.0], [q, q], np.zeros((2, 9))),))
    clear = clearances(_Limbs(), traj, CollisionModel())
    assert clear.limb_limb == pytest.approx(1.5 * R, rel=1e-9)
    assert clear.crossing() and clear.as_dict()["capsules_overlap"]
    record = clear.as_dict()
    assert record["min_limb_limb_m"] == pytest.approx(1.5 * R, rel=1e-9)
    assert record["min_limb_obstacle_m"] is None  # no obstacle: no distance, not inf
    assert clear.reason().startswith("limbs a and b overlap at t = 0 s")
    q[2] = 2.5 * R  # 2.5 radii: the capsules are apart
    traj = Trajectory((_segment([0.0, 1.0], [q, q], np.zeros((2, 9))),))
    apart = clearances(_Limbs(), traj, CollisionModel())
    assert not apart.crossing() and apart.reason() == ""


@pytest.mark.parametrize("gap_over_r, overlaps", [(0.5, True), (1.0, True), (1.9, True),
                                                  (2.0, True), (2.1, False), (3.0, False)])
def test_the_overlap_threshold_is_two_radii_for_limbs_and_one_for_obstacles(gap_over_r,
                                                                             overlaps):
    inf = float("inf")
    limbs = Clearances(gap_over_r * R, (0.5, "ab"), inf, (), 2 * R, R, R)
    assert limbs.crossing() is overlaps
    assert limbs.reason() == ("limbs a and b overlap at t = 0.5 s (axes "
                              f"{gap_over_r * R:.4g} m apart, two radii 0.04 m)"
                              if overlaps else "")
    obstacle = Clearances(inf, (), gap_over_r / 2 * R, (0.25, "c", "clamp"), 2 * R, R, R)
    assert obstacle.crossing() is overlaps
    assert obstacle.reason() == ("limb c enters obstacle 'clamp' at t = 0.25 s (axis "
                                 f"{gap_over_r / 2 * R:.4g} m from it, radius 0.02 m)"
                                 if overlaps else "")


def test_limbs_that_cross_only_between_two_samples_are_found():
    """Limb a (horizontal) sweeps from x = 0 to x = 1 between two samples, through limb b
    (vertical, at x = 0.5).  At both samples the axes are 0.4 m apart; halfway they
    cross.  A check of the samples alone would pass this motion."""
    q0 = _far_apart(np.zeros(9))
    q0[2:4] = [0.5, 0.0]
    q0[6] = 1.0  # limb a horizontal
    q1 = q0.copy()
    q1[0] = 1.0
    qd = np.zeros((2, 9))
    qd[:, 0] = 1.0  # the motion between the samples: x of limb a at 1 m/s
    traj = Trajectory((_segment([0.0, 1.0], [q0, q1], qd),))
    at_samples = min(segment_distance(*_axes(q, "a"), *_axes(q, "b"))[0] for q in (q0, q1))
    assert at_samples == pytest.approx(0.4, abs=1e-12)
    clear = clearances(_Limbs(), traj, CollisionModel())
    assert clear.limb_limb == 0.0 and clear.limb_limb_at[1] == "ab"
    assert 0.0 < clear.limb_limb_at[0] < 1.0 and clear.crossing()


def test_the_check_looks_at_eight_points_per_interval():
    """The default density, as docs/model.md states it: the check looks at t_k + j h / 8.
    Limb a (horizontal) sweeps past limb b at 14/3 m/s, so their capsules overlap only
    while t is within 0.03 h of 3/8 h: found at 8 points per interval, missed at 6, 7 or
    9 (no point of theirs falls in the window)."""
    v, t_cross = 14 / 3, 0.375
    q0 = _far_apart(np.zeros(9))
    q0[2:4] = [0.0, 0.0]  # limb b vertical at the origin
    q0[6] = 1.0  # limb a horizontal, on the line y = 0
    q0[0] = -v * t_cross
    q1 = q0.copy()
    q1[0] += v
    qd = np.zeros((2, 9))
    qd[:, 0] = v
    traj = Trajectory((_segment([0.0, 1.0], [q0, q1], qd),))
    found = clearances(_Limbs(), traj, CollisionModel())
    assert found.crossing() and found.limb_limb_at == (pytest.approx(t_cross), "ab")
    for density in (6, 7, 9):
        assert not clearances(_Limbs(), traj, CollisionModel(), density).crossing(), density
    times, _ = dense_configurations([0.0, 1.0], [q0, q1], qd)
    assert np.allclose(times, np.arange(9) / 8)


def test_the_interpolation_between_samples_is_cubic_hermite_in_q_and_qdot():
    """dense_configurations reproduces a cubic exactly from its ends' values and
    slopes: the motion the check looks at between samples is the one the states imply."""
    t = np.array([0.0, 0.7, 1.5])
    coeff = np.array([0.3, -1.2, 0.8, 0.5])
    q = np.polyval(coeff, t)[:, None] * np.ones(9)
    qd = np.polyval(np.polyder(coeff), t)[:, None] * np.ones(9)
    times, qs = dense_configurations(t, q, qd, per_interval=8)
    assert len(times) == 17 and np.all(np.diff(times) > 0)
    assert np.allclose(qs[:, 4], np.polyval(coeff, times), atol=1e-12)


def test_a_repeated_sample_time_is_not_interpolated_across():
    """Two samples at one time (a jump in q) are not an interval: nothing is drawn between
    them, so no configuration blends the two."""
    t = np.array([0.0, 1.0, 1.0, 2.0])
    q = np.array([0.0, 1.0, 5.0, 6.0])[:, None] * np.ones(9)
    qd = np.ones((4, 9))
    times, qs = dense_configurations(t, q, qd, per_interval=4)
    assert len(times) == 9 and np.all(np.diff(times) >= 0)
    assert not np.any((qs[:, 0] > 1.0 + 1e-12) & (qs[:, 0] < 5.0 - 1e-12))


@pytest.mark.parametrize("p, q", [((0.3, 0.1), (0.1, -0.2)), ((-0.05, 0.02), (0.04, 0.01)),
                                  ((2.0, 1.0), (-1.0, 3.0)), ((0.3, 0.1), (0.3, 0.1))])
def test_the_separating_line_guess_lies_halfway_with_p_on_its_positive_side(p, q):
    """The OCP's starting line between two closest points: its normal points to p, and p
    and q lie half their distance on either side (the module's convention).  For one
    point twice, the line is the vertical one through it (normal +x)."""
    alpha, c = separating_line(p, q)
    n = np.array([np.cos(alpha), np.sin(alpha)])
    half = np.linalg.norm(np.subtract(p, q)) / 2
    assert n @ p - c == pytest.approx(half, abs=1e-12)
    assert c - n @ q == pytest.approx(half, abs=1e-12)
    if half == 0:
        assert (alpha, c) == (0.0, p[0])


def test_limb_axes_run_from_each_vertex_to_its_gripper():
    q = _far_apart(np.zeros(9))
    q[0:2] = [0.3, -0.2]
    axes = limb_axes(_Limbs(), q)
    for limb in "abc":
        np.testing.assert_array_equal(np.array(axes[limb]), np.array(_axes(q, limb)))


def test_an_axis_wholly_inside_an_obstacle_is_inside_it():
    """No edge of the obstacle meets the axis, so only the inside test finds it."""
    box = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
    d, on_axis, on_box = segment_polygon_distance((-0.2, 0.0), (0.3, 0.1), box)
    assert d == 0.0
    # the closest points (which seed the OCP's separating line) are on the axis and on
    # the box's boundary, even inside it
    assert on_axis[1] == pytest.approx(0.2 * (on_axis[0] + 0.2), abs=1e-12)
    assert np.max(np.abs(on_box)) == pytest.approx(1.0, abs=1e-12)
    assert inside_polygon((0.0, -1.0), box) and inside_polygon((1.0, 1.0), box[::-1])  # edges
    assert segment_polygon_distance((0.5, 2.0), (0.5, 3.0), box)[0] == pytest.approx(1.0)
    q = _far_apart(np.zeros(9))
    traj = Trajectory((_segment([0.0, 1.0], [q, q], np.zeros((2, 9))),))
    model = CollisionModel(obstacles=(Obstacle("block", tuple(box)),))
    clear = clearances(_Limbs(), traj, model)
    assert clear.limb_obstacle == 0.0 and clear.limb_obstacle_at[1:] == ("a", "block")
    assert clear.crossing()


def test_a_clearance_record_cannot_be_changed():
    clear = Clearances(1.0, (0.0, "ab"), 2.0, (), 0.05, 0.03, 0.02)
    with pytest.raises(dataclasses.FrozenInstanceError):
        clear.limb_limb = 0.0


def _axes(q, limb):
    m = _Limbs()
    k = "abc".index(limb)
    return (np.asarray(m.vertices(q))[:, k], np.asarray(m.grippers(q))[:, k])


def _brute(p0, p1, q0, q1, n=401):
    s = np.linspace(0.0, 1.0, n)[:, None]
    a = p0 + s * (p1 - p0)
    b = q0 + s * (q1 - q0)
    return float(np.min(np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)))


point = st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)).map(np.array)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(point, point, point, point)
def test_segment_distance_is_the_brute_force_minimum(p0, p1, q0, q1):
    d, cp, cq = segment_distance(p0, p1, q0, q1)
    brute = _brute(p0, p1, q0, q1)
    step = (np.linalg.norm(p1 - p0) + np.linalg.norm(q1 - q0)) / 400
    assert d <= brute + 1e-9  # never more than some pair of points
    assert brute <= d + step + 1e-9  # and the grid comes within its spacing of it
    if d > 0:
        assert np.linalg.norm(cp - cq) == pytest.approx(d, abs=1e-9)


_SX_DISTANCE = ca.Function("d", (p := [ca.SX.sym(n, 2) for n in "abcd"]),
                           [segment_distance_sx(*p)])


@settings(max_examples=300, deadline=None, derandomize=True)
@given(point, point, point, point)
def test_the_symbolic_segment_distance_is_the_brute_force_minimum(p0, p1, q0, q1):
    """What the MPC constrains (`segment_distance_sx`, SX with fmin/fmax and if_else)
    against the brute-force minimum over points of both segments, as the numeric one;
    and its gradient against central differences where the distance is positive."""
    if min(np.linalg.norm(p1 - p0), np.linalg.norm(q1 - q0)) < 1e-3:
        return
    d = float(_SX_DISTANCE(p0, p1, q0, q1))
    brute = _brute(p0, p1, q0, q1)
    step = (np.linalg.norm(p1 - p0) + np.linalg.norm(q1 - q0)) / 400
    assert d <= brute + 2e-9 and brute <= d + step + 2e-9
    if d > 1e-3:
        args = [ca.SX.sym(n, 2) for n in "abcd"]
        grad = ca.Function("g", args, [ca.gradient(segment_distance_sx(*args), args[0])])
        fd = [(float(_SX_DISTANCE(p0 + e, p1, q0, q1)) - float(_SX_DISTANCE(p0 - e, p1, q0,
                                                                            q1))) / 2e-7
              for e in (np.array([1e-7, 0.0]), np.array([0.0, 1e-7]))]
        assert np.allclose(np.asarray(grad(p0, p1, q0, q1)).ravel(), fd, atol=1e-5)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(point, point, st.floats(0.05, 0.8), st.floats(0.05, 0.8), point)
def test_polygon_distance_is_the_brute_force_minimum(p0, p1, w, h, centre):
    box = [centre + [-w, -h], centre + [w, -h], centre + [w, h], centre + [-w, h]]
    d = segment_polygon_distance(p0, p1, box)[0]
    s = np.linspace(0.0, 1.0, 801)[:, None]
    pts = p0 + s * (p1 - p0)
    outside = np.maximum(np.abs(pts - centre) - [w, h], 0.0)  # distance to a box, per point
    brute = float(np.min(np.linalg.norm(outside, axis=1)))
    assert d == pytest.approx(brute, abs=np.linalg.norm(p1 - p0) / 800 + 1e-9)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(point, st.floats(0.1, 3.0), st.floats(0.1, 3.0), st.floats(0.0, np.pi),
       st.floats(0.1, 0.9), st.floats(0.1, 0.9))
def test_segments_that_cross_are_exactly_zero_apart(x, a, b, angle, s, t):
    """Two segments through one point x, at an angle, each reaching past it: their
    distance is exactly 0 (not Ericson's round-off), and moved apart along the first's
    normal by more than their reach they are not."""
    u = np.array([1.0, 0.0])
    v = np.array([np.cos(angle + 0.05), np.sin(angle + 0.05)])
    p0, p1 = x - s * a * u, x + (1 - s) * a * u
    q0, q1 = x - t * b * v, x + (1 - t) * b * v
    if abs(u[0] * v[1] - u[1] * v[0]) < 1e-3:
        return  # nearly parallel: crossing is ill-conditioned
    assert segment_distance(p0, p1, q0, q1)[0] == 0.0
    shift = np.array([0.0, 2 * b + 1.0])
    assert segment_distance(p0 + shift, p1 + shift, q0, q1)[0] > 0.0


@settings(max_examples=300, deadline=None, derandomize=True)
@given(point, point, point, point)
def test_inside_a_triangle_is_the_barycentric_test(a, b, c, x):
    """inside_polygon against barycentric coordinates, either winding, edges included."""
    m = np.column_stack([b - a, c - a])
    if abs(np.linalg.det(m)) < 1e-3:
        return  # a degenerate triangle
    lam = np.linalg.solve(m, x - a)
    inside = bool(lam.min() >= 1e-9 and lam.sum() <= 1 - 1e-9)
    outside = bool(lam.min() < -1e-9 or lam.sum() > 1 + 1e-9)
    if inside or outside:
        assert inside_polygon(x, [a, b, c]) is inside
        assert inside_polygon(x, [c, b, a]) is inside
