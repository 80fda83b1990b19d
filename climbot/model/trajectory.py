"""Sampled trajectories and their effort measures (docs/model.md, "Effort").

A `Segment` is one step: constant grasping pair and passive set, sampled at
times t with states q, qd, qdd (n x 9, canonical order) and efforts u
(n x 6: F_a, F_b, F_c in N, tau_d, tau_e, tau_f in N·m).  A `Trajectory` is
a tuple of segments in time order.  Every command (baseline, optimised,
simulated) produces one, and every effort figure is computed by the same
functions below, so the comparisons are like for like.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from climbot.model.kinematics import EFFORT_COORDINATE, EFFORTS
from climbot.model.params import Limits


@dataclass(frozen=True)
class Segment:
    """One step of a trajectory.

    Attributes:
        step: 1-based step number.
        grasping: grasping pair, e.g. "ab".
        moving: the free limb ("" if none moves).
        passive: the passive effort's name ("" if all six are active).
        t: (n,) s, increasing.
        q, qd, qdd: (n, 9) canonical states.
        u: (n, 6) efforts.
        extra: optional named (n,) columns (task load, end-point references).
        info: per-step metadata (solver status, planner notes), JSON-serialisable.
        cycle: 1-based gait cycle of the step (steps count on across cycles).
    """

    step: int
    grasping: str
    moving: str
    passive: str
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    u: np.ndarray
    extra: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    cycle: int = 1

    def __post_init__(self):
        n = len(self.t)
        for name in ("q", "qd", "qdd"):
            if getattr(self, name).shape != (n, 9):
                raise ValueError(f"segment {self.step}: {name} has shape "
                                 f"{getattr(self, name).shape}, expected ({n}, 9)")
        if self.u.shape != (n, 6):
            raise ValueError(f"segment {self.step}: u has shape {self.u.shape}, expected ({n}, 6)")


@dataclass(frozen=True)
class Trajectory:
    segments: tuple[Segment, ...]
    info: dict = field(default_factory=dict)

    @property
    def t(self) -> np.ndarray:
        return np.concatenate([s.t for s in self.segments])


def trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    """∫ y dt by the trapezoidal rule on the samples."""
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def simpson_grid(t: np.ndarray) -> bool:
    """Whether samples t are an odd number (>= 3) of equally spaced times: a collocation
    step's nodes and midpoints, or a uniform baseline."""
    dt = np.diff(np.asarray(t, float))
    return (len(t) >= 3 and len(t) % 2 == 1 and dt[0] > 0
            and bool(np.all(np.abs(dt - dt[0]) <= 1e-6 * dt[0])))


def end_slopes(y):
    """Per interval of a collocation grid, the slopes (per unit of the interval's length)
    of the quadratic through its node, midpoint and node, at its start and at its end:
    two (rows, N) arrays from y (rows, 2N+1), numpy or casadi.  A quadratic's slope is
    linear, so its largest |slope| over the interval is at one of these."""
    y0, ym, y1 = y[:, 0:-1:2], y[:, 1::2], y[:, 2::2]
    return -3 * y0 + 4 * ym - y1, y0 - 4 * ym + 3 * y1


def integral(y: np.ndarray, t: np.ndarray) -> float:
    """∫ y dt over one step's samples, as every report gives it: composite Simpson's rule
    on a `simpson_grid` (on an OCP's step, the nodes and midpoints, this is the NLP's own
    quadrature, so the J reported is the J minimised), else the trapezoidal rule."""
    y, t = np.asarray(y, float), np.asarray(t, float)
    if not simpson_grid(t):
        return trapezoid(y, t)
    h = (t[-1] - t[0]) / (len(t) - 1)
    return float(h / 3 * (y[0] + y[-1] + 4 * y[1:-1:2].sum() + 2 * y[2:-1:2].sum()))


def segment_effort(segment: Segment, limits: Limits | None = None) -> dict:
    """Peak |effort| and signed peak per joint, J and mechanical work of one step.

    J = ∫ Σ_j (u_j / u_ref_j)² dt (dimensionless·s), work = ∫ Σ_j |u_j q̇_j| dt (J),
    both by `integral` over the segment's samples.  J_trapezoid is J by the trapezoidal
    rule on the same samples, kept as a check: the two differ by the trapezoid's error,
    which is small only where the samples resolve the efforts.
    """
    limits = limits or Limits()
    ratings = np.array(limits.ratings())
    u = segment.u
    idx = np.argmax(np.abs(u), axis=0)
    rates = segment.qd[:, [EFFORT_COORDINATE[n] for n in EFFORTS]]
    return {
        "peak_abs": dict(zip(EFFORTS, np.abs(u).max(axis=0).tolist())),
        "peak_signed": dict(zip(EFFORTS, u[idx, range(6)].tolist())),
        "J": integral(np.sum((u / ratings) ** 2, axis=1), segment.t),
        "J_trapezoid": trapezoid(np.sum((u / ratings) ** 2, axis=1), segment.t),
        "work": integral(np.sum(np.abs(u * rates), axis=1), segment.t),
    }


def trajectory_effort(traj: Trajectory, limits: Limits | None = None) -> dict:
    """Per-step efforts and cycle totals (J and work summed, peaks the maximum)."""
    steps = [segment_effort(s, limits) for s in traj.segments]
    peak = {n: max(s["peak_abs"][n] for s in steps) for n in EFFORTS}
    return {"steps": steps, "J": sum(s["J"] for s in steps),
            "work": sum(s["work"] for s in steps), "peak_abs": peak}
