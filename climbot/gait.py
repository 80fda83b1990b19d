"""The truss gait: steps, the paper's five-step cycle, quintic profiles, boundary poses.

A `Step` says which grippers grasp, which limb moves and where to, how long
it takes and which effort is passive.  `paper_gait(params)` is MODEL.md's
table; everything is computed from the truss, so other spacings work alike.

`boundary_configurations(params)` gives the six closed, consistent
configurations C0..C5 between the steps (C0 = home, C5 = home + (0, h)).
The consistent baseline interpolates between them, and the optimiser starts
from them.  C1, C2 and C3 are the poses nearest their predecessors (in a
weighted joint-space norm) that put all three grippers on their sites, with
every jack inside its stroke and every motor inside its range (a small
IPOPT problem).  C4 keeps C3's chassis and raises limb c vertically,
retracted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from .closure import home_anchors, home_pose
from .dynamics import model_for, moving_limb, normalise_pair, normalise_passive
from .kinematics import NQ, jack_index, motor_index
from .params import LIMBS, Params


@dataclass(frozen=True)
class Step:
    """One step of a gait.

    Attributes:
        index: 1-based step number within the cycle.
        grasping: the pair holding the truss, e.g. "ab".
        passive: the paper's passive effort, e.g. "tau_e".
        duration: seconds.
        target: world position (m) the moving gripper grasps at the end,
            or None when the moving limb is only repositioned (step 4) or held (step 5).
        description: what the step does, for humans.
    """

    index: int
    grasping: str
    passive: str
    duration: float
    target: tuple[float, float] | None
    description: str

    def __post_init__(self):
        object.__setattr__(self, "grasping", normalise_pair(self.grasping))
        normalise_passive(self.passive)
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"step {self.index}: duration = {self.duration!r} s must be > 0")

    @property
    def moving(self) -> str:
        return moving_limb(self.grasping)

    def anchors(self, grippers: dict[str, tuple[float, float]]) -> np.ndarray:
        """Anchor vector (4,) of this step's grasping pair from gripper positions."""
        return np.array([*grippers[self.grasping[0]], *grippers[self.grasping[1]]], float)


@dataclass(frozen=True)
class Gait:
    """An ordered tuple of steps forming one cycle."""

    steps: tuple[Step, ...]

    @property
    def duration(self) -> float:
        return sum(s.duration for s in self.steps)

    def start_times(self) -> list[float]:
        out, t = [], 0.0
        for s in self.steps:
            out.append(t)
            t += s.duration
        return out


PAPER_PASSIVE = ("tau_e", "tau_f", "tau_f", "tau_e", "tau_e")
"""The paper's passive motor per step (Table II, MODEL.md)."""


def paper_gait(params: Params | None = None, step_duration: float = 1.0) -> Gait:
    """The paper's five-step cycle on `params.truss` (MODEL.md's gait table)."""
    t = (params or Params()).truss
    return Gait((
        Step(1, "ab", PAPER_PASSIVE[0], step_duration, (t.W, t.H),
             "gripper c goes to the right pole at height H and grasps"),
        Step(2, "bc", PAPER_PASSIVE[1], step_duration, (0.0, t.h),
             "gripper a moves up its pole by h and grasps"),
        Step(3, "ac", PAPER_PASSIVE[2], step_duration, (t.W, t.h),
             "gripper b moves up its pole by h and grasps"),
        Step(4, "ab", PAPER_PASSIVE[3], step_duration, None,
             "gripper c lets go and returns near its home place"),
        Step(5, "ab", PAPER_PASSIVE[4], step_duration, None,
             "the chassis is pulled up to the home pose raised by h"),
    ))


def quintic(tau):
    """Normalised quintic rest-to-rest profile s(τ), s'(τ), s''(τ) for τ in [0, 1] (Eq. 7-9).

    s(0) = 0, s(1) = 1, with zero first and second derivatives at both ends:
    the coefficients (6, -15, 10) solve Eq. 9 with ΔP = 1.
    """
    tau = np.asarray(tau, dtype=float)
    s = tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
    ds = 30 * tau ** 2 * (1 - tau) ** 2
    dds = 60 * tau * (1 - tau) * (1 - 2 * tau)
    return s, ds, dds


def grippers_after(params: Params, step_index: int) -> dict[str, tuple[float, float]]:
    """Grasp sites of the three grippers at the end of step `step_index` (0 = home).

    Gripper c's entry after step 4 is its (free) home place, shifted by h.
    """
    t = params.truss
    a, b = (0.0, 0.0), (t.W, 0.0)
    c = (t.W, t.H)
    if step_index == 0:
        q = home_pose(params)
        c = tuple(np.asarray(model_for(params).grippers(q))[:, 2])
    if step_index >= 2:
        a = (0.0, t.h)
    if step_index >= 3:
        b = (t.W, t.h)
    return {"a": a, "b": b, "c": c}


class BoundaryError(ValueError):
    """No reachable boundary configuration satisfies the step's grasps and limits."""


def _nearest_pose_solver(params: Params):
    """IPOPT problem: the pose nearest q_prev with all three grippers at given sites."""
    model = model_for(params)
    q = ca.SX.sym("q", NQ)
    p = ca.SX.sym("p", NQ + 6)
    q_prev, sites = p[:NQ], p[NQ:]
    grippers = model.grippers(q)
    g = ca.vertcat(*[grippers[:, i] - sites[2 * i:2 * i + 2] for i in range(3)])
    # A chassis turn swings the heaviest body: 1 m per rad; a motor turn swings a limb (0.2 m).
    scale = np.array([1, 1, 1, 1, 1, 1, 0.2, 0.2, 0.2])
    f = ca.sumsqr((q - q_prev) * scale)
    return ca.nlpsol("nearest_pose", "ipopt", {"x": q, "p": p, "f": f, "g": g},
                     {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-12,
                      "ipopt.sb": "yes", "ipopt.bound_relax_factor": 0.0})


def _bounds(params: Params) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = np.full(NQ, -np.inf), np.full(NQ, np.inf)
    lim = params.limits
    for k in LIMBS:
        lo[jack_index(k)], hi[jack_index(k)] = lim.d_min, lim.d_max
        lo[motor_index(k)], hi[motor_index(k)] = lim.motor_range(k)
    return lo, hi


@lru_cache(maxsize=32)
def boundary_configurations(params: Params | None = None) -> tuple[np.ndarray, ...]:
    """C0..C5: closed configurations at the start and end of each step (see module doc).

    Raises:
        BoundaryError: a boundary pose is unreachable within the strokes and motor
            ranges; the message names the step and the truss.
    """
    params = params or Params()
    truss = params.truss
    c0 = home_pose(params)
    lo, hi = _bounds(params)
    solver = _nearest_pose_solver(params)
    configs = [c0]
    for step in (1, 2, 3):
        sites = grippers_after(params, step)
        p = np.concatenate([configs[-1], *[sites[k] for k in LIMBS]])
        sol = solver(x0=configs[-1], p=p, lbx=lo, ubx=hi, lbg=0, ubg=0)
        status = solver.stats()["return_status"]
        q = np.asarray(sol["x"]).ravel()
        viol = float(np.abs(np.asarray(sol["g"])).max())
        if not solver.stats()["success"] or viol > 1e-9:
            raise BoundaryError(
                f"step {step}: no pose puts the grippers at {sites} within the jack strokes "
                f"[{params.limits.d_min}, {params.limits.d_max}] m and motor ranges on truss "
                f"W = {truss.W} m, h = {truss.h} m, H = {truss.H} m (IPOPT: {status}, "
                f"grasp violation {viol:.2e} m)")
        configs.append(q)
    # C4: C3's chassis and grasping limbs, limb c retracted and vertical.
    c4 = configs[3].copy()
    c4[jack_index("c")] = 0.0
    c4[motor_index("c")] = math.pi / 2 - c4[2]
    _check_inside(c4, lo, hi, 4, truss)
    c5 = home_pose(params, lift=truss.h)
    configs += [c4, c5]
    return tuple(configs)


def _check_inside(q, lo, hi, step, truss) -> None:
    bad = np.flatnonzero((q < lo - 1e-12) | (q > hi + 1e-12))
    if bad.size:
        from .kinematics import COORDINATES
        names = ", ".join(f"{COORDINATES[i]} = {q[i]:.4f} (range [{lo[i]:.4f}, {hi[i]:.4f}])"
                          for i in bad)
        raise BoundaryError(f"step {step}: the boundary pose on truss W = {truss.W} m, "
                            f"H = {truss.H} m leaves the joint ranges: {names}")


__all__ = ["Step", "Gait", "paper_gait", "quintic", "boundary_configurations", "BoundaryError",
           "grippers_after", "PAPER_PASSIVE", "home_anchors"]
