"""How well a written motion is resolved between its samples: the a-posteriori
discretisation error of a collocation result, as GPOPS-II, ICLOCS2 and PSOPT estimate it.

A step sampled at its collocation nodes and midpoints (an odd number of equally spaced
samples, `climbot.model.trajectory.simpson_grid`) is cut into intervals from one node to
the next (samples 2i, 2i+1, 2i+2).  Each interval is integrated from its first node,
with the efforts interpolated quadratically through the node, midpoint and node
(Hermite-Simpson's own effort interpolant), through climbot's forward dynamics with the
step's two grasps rigid, by CVODES (relative tolerance 1e-10).  The miss is the
difference from the next node: in q (m and rad) and in q̇ (m/s and rad/s), and the
held grippers' drift from where the next node holds them (m).

A motion whose efforts produce it between the samples misses by little (the consistent
baseline, 7e-8); a coarse optimum that chatters between its samples misses by a lot.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from climbot.model.dynamics import model_for, symbolic_model
from climbot.model.kinematics import NQ
from climbot.model.params import LIMBS, ROBOT_FIELDS, Params
from climbot.model.trajectory import Segment, Trajectory, simpson_grid

TOLERANCE = 1e-4
"""The miss (m, rad) per interval above which a step is called unresolved."""
FLOWN = ("track", "manipulate")
"""The commands whose files are a plant's own integration at its control rate, not a
planned motion's samples: the estimate is not made for them."""


def planned(summary: dict | None) -> bool:
    """Whether the run of this summary.json (None: no summary) is a planned motion, whose
    samples the estimate judges."""
    return (summary or {}).get("command") not in FLOWN


@lru_cache(maxsize=None)
def interval_flow(pair: str) -> ca.Function:
    """flow_<pair>(x0 (18), p (29)) -> xf (18): one interval's end state (q, q̇) from its
    start, p = (u0, um, u1 (6 each: the efforts at the node, midpoint and node), h (s),
    theta (the robot, ROBOT_FIELDS order))."""
    sym = symbolic_model()
    fd = sym.forward_dynamics_function(pair)
    x, s = ca.SX.sym("x", 2 * NQ), ca.SX.sym("s")
    u0, um, u1 = (ca.SX.sym(n, 6) for n in ("u0", "um", "u1"))
    h, theta = ca.SX.sym("h"), ca.SX.sym("theta", len(ROBOT_FIELDS))
    u = u0 * (1 - s) * (1 - 2 * s) + um * 4 * s * (1 - s) + u1 * s * (2 * s - 1)
    qdd = fd(x[:NQ], x[NQ:], u, ca.DM.zeros(3), theta)[0]
    dae = {"x": x, "t": s, "p": ca.vertcat(u0, um, u1, h, theta),
           "ode": h * ca.vertcat(x[NQ:], qdd)}
    integ = ca.integrator(f"interval_{pair}", "cvodes", dae, 0.0, 1.0,
                          {"abstol": 1e-12, "reltol": 1e-10, "max_num_steps": 100000})
    x0, p = ca.MX.sym("x0", 2 * NQ), ca.MX.sym("p", 29)
    return ca.Function(f"flow_{pair}", [x0, p], [integ(x0=x0, p=p)["xf"]], ["x0", "p"],
                       ["xf"])


@dataclass(frozen=True)
class StepResolution:
    """The misses of one step's intervals (largest over the intervals).

    Attributes:
        step, cycle: which step.
        intervals: how many were integrated.
        q_miss: largest |q(end) − q_node| over coordinates and intervals (m, rad).
        qd_miss: the same for q̇ (m/s, rad/s).
        grasp_drift: largest distance of a held gripper from where the next node holds it (m).
        worst_interval: index of the interval with the largest q miss.
        over: how many intervals miss by more than the tolerance in q.
        q_misses: per interval, the largest |q miss| (m, rad).
    """

    step: int
    cycle: int
    intervals: int
    q_miss: float
    qd_miss: float
    grasp_drift: float
    worst_interval: int
    over: int
    q_misses: tuple

    def as_dict(self) -> dict:
        return {"step": self.step, "cycle": self.cycle, "intervals": self.intervals,
                "q_miss": self.q_miss, "qd_miss": self.qd_miss,
                "grasp_drift_m": self.grasp_drift, "worst_interval": self.worst_interval,
                "intervals_over_tolerance": self.over}


def step_resolution(seg: Segment, params: Params,
                    tolerance: float = TOLERANCE) -> StepResolution | None:
    """The step's misses (see the module doc); None when its samples are not a
    collocation grid (an odd number of equally spaced samples)."""
    if not simpson_grid(seg.t):
        return None
    n = (len(seg.t) - 1) // 2
    theta = np.asarray(params.robot.vector(), float)
    h = (seg.t[-1] - seg.t[0]) / n
    x0 = np.hstack([seg.q[0:-1:2], seg.qd[0:-1:2]]).T  # 18 x n
    p = np.vstack([seg.u[0:-1:2].T, seg.u[1::2].T, seg.u[2::2].T, np.full((1, n), h),
                   np.tile(theta[:, None], (1, n))])
    xf = np.asarray(interval_flow(seg.grasping).map(n)(x0, p))
    q_end, qd_end = xf[:NQ].T, xf[NQ:].T
    q_err = np.abs(q_end - seg.q[2::2]).max(axis=1)
    qd_err = np.abs(qd_end - seg.qd[2::2]).max(axis=1)
    grippers = model_for(params).grippers.map(n)
    held = [LIMBS.index(k) for k in seg.grasping]
    flown = np.asarray(grippers(q_end.T)).reshape(2, 3, n, order="F")[:, held]
    planned = np.asarray(grippers(seg.q[2::2].T)).reshape(2, 3, n, order="F")[:, held]
    drift = float(np.linalg.norm(flown - planned, axis=0).max())
    return StepResolution(seg.step, seg.cycle, n, float(q_err.max()), float(qd_err.max()),
                          drift, int(np.argmax(q_err)), int((q_err > tolerance).sum()),
                          tuple(q_err.tolist()))


def resolution(traj: Trajectory, params: Params, tolerance: float = TOLERANCE) -> dict:
    """summary.json's "resolution" record: per step its misses, the largest over the
    steps, and whether every interval is within the tolerance."""
    steps = [step_resolution(seg, params, tolerance) for seg in traj.segments]
    found = [s for s in steps if s is not None]
    return {"tolerance": tolerance,
            "method": "each interval integrated from its node (CVODES, rtol 1e-10) with "
                      "the efforts' quadratic interpolant; miss at the next node",
            "steps": [s.as_dict() for s in found],
            "q_miss": max((s.q_miss for s in found), default=None),
            "qd_miss": max((s.qd_miss for s in found), default=None),
            "grasp_drift_m": max((s.grasp_drift for s in found), default=None),
            "resolved": bool(found) and all(s.over == 0 for s in found)}


def resolution_line(res: dict) -> str:
    """One line of a resolution record (climbot.model.resolution); None: a flown file."""
    if res is None:
        return "between samples: a flown file, the plant's own integration (not judged)"
    if not res["steps"]:
        return "between samples: no step is sampled on a collocation grid (no estimate)"
    worst = max(res["steps"], key=lambda s: s["q_miss"])
    over = sum(s["intervals_over_tolerance"] for s in res["steps"])
    total = sum(s["intervals"] for s in res["steps"])
    return (f"between samples: largest miss {res['q_miss']:.1e} in q (step {worst['step']}, "
            f"interval {worst['worst_interval'] + 1} of {worst['intervals']}), "
            f"{res['qd_miss']:.1e} in q̇, grasps {res['grasp_drift_m']:.0e} m; {over} of "
            f"{total} intervals over {res['tolerance']:g}")
