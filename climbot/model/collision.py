"""Distances between limbs, and between limbs and obstacles, of sampled trajectories.

Each limb is a capsule about its axis, the segment from its chassis vertex
to its gripper (world frame, m).  This module measures; the OCPs impose the
same model through separating lines (`ocp.transcription`).  Between samples
the configuration is interpolated by cubic Hermite polynomials in (q, q̇),
so a crossing between two samples is found too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from climbot.model.params import LIMBS, CollisionModel

LIMB_PAIRS = (("a", "b"), ("a", "c"), ("b", "c"))
"""The limb pairs that may collide, in the order of the OCP's separating lines."""


def segment_distance(p0, p1, q0, q1) -> tuple[float, np.ndarray, np.ndarray]:
    """Distance between segments p0-p1 and q0-q1, and the closest points on each (m)."""
    p0, p1, q0, q1 = (np.asarray(v, float) for v in (p0, p1, q0, q1))
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    tiny = 1e-18
    if a <= tiny and e <= tiny:  # two points
        s = t = 0.0
    elif a <= tiny:  # p is a point
        s, t = 0.0, float(np.clip(f / e, 0.0, 1.0))
    else:
        c = d1 @ r
        if e <= tiny:  # q is a point
            s, t = float(np.clip(-c / a, 0.0, 1.0)), 0.0
        else:  # Ericson, Real-Time Collision Detection, 5.1.9
            b = d1 @ d2
            denom = a * e - b * b
            s = float(np.clip((b * f - c * e) / denom, 0.0, 1.0)) if denom > tiny else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t, s = 0.0, float(np.clip(-c / a, 0.0, 1.0))
            elif t > 1.0:
                t, s = 1.0, float(np.clip((b - c) / a, 0.0, 1.0))
    cp, cq = p0 + s * d1, q0 + t * d2
    if _segments_cross(p0, p1, q0, q1):
        return 0.0, cp, cq
    return float(np.linalg.norm(cp - cq)), cp, cq


def segment_distance_sx(p0, p1, q0, q1, eps: float = 1e-9):
    """Distance between segments p0-p1 and q0-q1 as an SX expression (m), for constraints:
    `segment_distance`'s closest points (Ericson 5.1.9) for segments of nonzero length,
    their clamping by fmin/fmax and if_else.  Its gradient in the end points is the
    envelope theorem's, nᵀ(∂P/∂· − ∂Q/∂·) at the closest points, almost everywhere; the
    distance is sqrt(|P − Q|² + eps²), so the gradient stays finite where they meet."""
    import casadi as ca
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = ca.dot(d1, d1), ca.dot(d2, d2), ca.dot(d2, r)
    c, b = ca.dot(d1, r), ca.dot(d1, d2)
    denom = a * e - b * b
    clip = lambda v: ca.fmin(ca.fmax(v, 0.0), 1.0)  # noqa: E731
    s = ca.if_else(denom > 1e-18 * a * e, clip((b * f - c * e) / denom), 0.0)
    t = (b * s + f) / e
    s = ca.if_else(t < 0.0, clip(-c / a), ca.if_else(t > 1.0, clip((b - c) / a), s))
    t = clip(t)
    gap = p0 + s * d1 - (q0 + t * d2)
    return ca.sqrt(ca.dot(gap, gap) + eps ** 2)


def _segments_cross(p0, p1, q0, q1) -> bool:
    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    o1, o2 = orient(p0, p1, q0), orient(p0, p1, q1)
    o3, o4 = orient(q0, q1, p0), orient(q0, q1, p1)
    return o1 * o2 < 0 and o3 * o4 < 0


def segment_polygon_distance(p0, p1, vertices) -> tuple[float, np.ndarray, np.ndarray]:
    """Distance from segment p0-p1 to a convex polygon (0 inside or crossing), closest points."""
    verts = np.asarray(vertices, float)
    best = (np.inf, None, None)
    for i in range(len(verts)):
        d = segment_distance(p0, p1, verts[i], verts[(i + 1) % len(verts)])
        if d[0] < best[0]:
            best = d
    if inside_polygon(p0, verts) or inside_polygon(p1, verts):
        return 0.0, best[1], best[2]
    return best


def inside_polygon(point, verts) -> bool:
    """Whether a point lies in (or on) a convex polygon."""
    verts = np.asarray(verts, float)
    point = np.asarray(point, float)
    signs = [np.sign(_cross(verts[(i + 1) % len(verts)] - verts[i], point - verts[i]))
             for i in range(len(verts))]
    return all(s >= 0 for s in signs) or all(s <= 0 for s in signs)


def _cross(u, v) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def limb_axes(model, q) -> dict:
    """Limb name -> (vertex, gripper) world positions (m) at configuration q."""
    return limb_axes_along(model, np.asarray(q, float)[None, :])[0]


def limb_axes_along(model, qs) -> list[dict]:
    """limb_axes at each row of qs (n x 9), in two mapped calls."""
    qs = np.atleast_2d(np.asarray(qs, float))
    n = len(qs)
    v = np.asarray(model.vertices.map(n)(qs.T)).reshape(2, 3, n, order="F")  # 2 x 3n: per q
    g = np.asarray(model.grippers.map(n)(qs.T)).reshape(2, 3, n, order="F")  # its a, b, c
    return [{k: (v[:, i, m], g[:, i, m]) for i, k in enumerate(LIMBS)} for m in range(n)]


def separating_line(p, q) -> tuple[float, float]:
    """(angle, offset) of a line between closest points p (positive side) and q, for a guess."""
    n = np.asarray(p, float) - np.asarray(q, float)
    norm = np.linalg.norm(n)
    n = n / norm if norm > 1e-12 else np.array([1.0, 0.0])
    return float(np.arctan2(n[1], n[0])), float(n @ (np.asarray(p) + np.asarray(q)) / 2)


@dataclass(frozen=True)
class Clearances:
    """Smallest distances of a trajectory (m), and where they occur.

    Attributes:
        limb_limb: smallest distance between two limb axes (inf when not planar).
        limb_limb_at: (t, pair) of it.
        limb_obstacle: smallest distance between a limb axis and an obstacle (inf if none).
        limb_obstacle_at: (t, limb, obstacle) of it.
        required_limb_limb, required_limb_obstacle: the model's gaps.
        radius: the capsules' radius.
    """

    limb_limb: float
    limb_limb_at: tuple
    limb_obstacle: float
    limb_obstacle_at: tuple
    required_limb_limb: float
    required_limb_obstacle: float
    radius: float

    def crossing(self) -> bool:
        """Two capsules overlap or touch (axes no farther than 2 radii apart, or crossing),
        or one reaches an obstacle (axis no farther than one radius from it)."""
        return bool(self.limb_limb <= 2 * self.radius or self.limb_obstacle <= self.radius)

    def reason(self) -> str:
        """What overlaps, and when: one line for a report ("" when nothing does)."""
        if self.limb_obstacle <= self.radius:
            t, limb, name = self.limb_obstacle_at
            return (f"limb {limb} enters obstacle {name!r} at t = {t:g} s (axis "
                    f"{self.limb_obstacle:.4g} m from it, radius {self.radius:g} m)")
        if self.limb_limb <= 2 * self.radius:
            t, pair = self.limb_limb_at
            return (f"limbs {pair[0]} and {pair[1]} overlap at t = {t:g} s (axes "
                    f"{self.limb_limb:.4g} m apart, two radii {2 * self.radius:g} m)")
        return ""

    def as_dict(self) -> dict:
        fin = lambda v: None if not np.isfinite(v) else float(v)  # noqa: E731
        return {"min_limb_limb_m": fin(self.limb_limb),
                "min_limb_limb_at": list(self.limb_limb_at),
                "min_limb_obstacle_m": fin(self.limb_obstacle),
                "min_limb_obstacle_at": list(self.limb_obstacle_at),
                "required_limb_limb_m": self.required_limb_limb,
                "required_limb_obstacle_m": self.required_limb_obstacle,
                "capsules_overlap": self.crossing()}


def dense_configurations(t, q, qd, per_interval: int = 8):
    """(times, configurations) at `per_interval` points in each interval, by cubic Hermite."""
    t, q, qd = np.asarray(t, float), np.asarray(q, float), np.asarray(qd, float)
    ts, qs = [t[:1]], [q[:1]]
    s = np.linspace(0.0, 1.0, per_interval + 1)[1:]
    h00, h10 = 2 * s ** 3 - 3 * s ** 2 + 1, s ** 3 - 2 * s ** 2 + s
    h01, h11 = -2 * s ** 3 + 3 * s ** 2, s ** 3 - s ** 2
    for k in range(len(t) - 1):
        dt = t[k + 1] - t[k]
        if dt <= 0:
            continue
        qs.append(np.outer(h00, q[k]) + np.outer(h10 * dt, qd[k]) + np.outer(h01, q[k + 1])
                  + np.outer(h11 * dt, qd[k + 1]))
        ts.append(t[k] + s * dt)
    return np.concatenate(ts), np.vstack(qs)


def clearances(model, traj, collision: CollisionModel, per_interval: int = 8) -> Clearances:
    """Smallest limb-limb and limb-obstacle distances over a trajectory, between samples too.

    Limb-limb distances are measured whether or not the model is planar; a
    non-planar model only stops the OCPs from imposing them.
    """
    best_ll, at_ll = np.inf, ()
    best_lo, at_lo = np.inf, ()
    for seg in traj.segments:
        times, qs = dense_configurations(seg.t, seg.q, seg.qd, per_interval)
        for t, axes in zip(times, limb_axes_along(model, qs)):
            for i, j in LIMB_PAIRS:
                d = segment_distance(*axes[i], *axes[j])[0]
                if d < best_ll:
                    best_ll, at_ll = d, (float(t), i + j)
            for ob in collision.obstacles:
                for k in LIMBS:
                    d = segment_polygon_distance(*axes[k], ob.vertices)[0]
                    if d < best_lo:
                        best_lo, at_lo = d, (float(t), k, ob.name)
    return Clearances(best_ll, at_ll, best_lo, at_lo, collision.limb_gap,
                      collision.obstacle_gap, collision.limb_radius)
