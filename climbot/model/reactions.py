"""The grasp reactions of a written motion, and what they ask of the grippers.

A grasping gripper is a pin (docs/model.md): the truss exerts a force on it, in the world
frame, and no moment.  Here the force is recomputed from a trajectory's samples: the
rigid-grasp model's equations of motion solved with the file's states, efforts and task
load for the accelerations and the two reactions together (the KKT form of
`climbot.model.dynamics.SymbolicModel.forward_dynamics_function`).  It is then resolved
along and across the member the gripper clamps (`climbot.model.params.Grippers`): slip
along it, bearing across it.

These are the numbers `trajectory.csv` carries (R_a_x ... R_c_y), `actuators.md`'s gripper
table reports and `verify` checks.
"""

from __future__ import annotations

import numpy as np

from climbot.model.dynamics import model_for
from climbot.model.params import LIMBS, Params
from climbot.model.trajectory import Segment, Trajectory

COLUMNS = tuple(f"R_{k}_{c}" for k in LIMBS for c in "xy")
"""The reaction columns of a trajectory file, N, world frame (empty where not grasping)."""
SLACK = 1e-6
"""Relative round-off allowed above a grasp limit."""


def grasp_reactions(seg: Segment, params: Params) -> np.ndarray:
    """(n, 4) reactions of the step's two grippers (the pair's first x, y, then the
    second's), N, world frame: the force the truss exerts on each."""
    model = model_for(params)
    n = len(seg.t)
    load = np.zeros((n, 3))
    if "Fx" in seg.extra:
        load = np.nan_to_num(np.column_stack([seg.extra[c] for c in ("Fx", "Fy", "Mz")]))
    fd = model.forward_dynamics_function(seg.grasping).map(n)
    _, lam = fd(seg.q.T, seg.qd.T, seg.u.T, load.T)
    return np.asarray(lam).T


def with_reactions(traj: Trajectory, params: Params) -> Trajectory:
    """The trajectory with its reaction columns (COLUMNS) in each segment's extra."""
    from dataclasses import replace
    out = []
    for seg in traj.segments:
        lam = grasp_reactions(seg, params)
        cols = {c: np.full(len(seg.t), np.nan) for c in COLUMNS}
        for i, limb in enumerate(seg.grasping):
            cols[f"R_{limb}_x"], cols[f"R_{limb}_y"] = lam[:, 2 * i], lam[:, 2 * i + 1]
        out.append(replace(seg, extra={**seg.extra, **cols}))
    return Trajectory(tuple(out), traj.info)


def site_of(seg: Segment, limb: str, params: Params) -> tuple[int, float]:
    """(pole, height) of the site the held gripper `limb` is on, from its first sample."""
    pos = np.asarray(model_for(params).grippers(seg.q[0]))[:, LIMBS.index(limb)]
    pole = 0 if abs(pos[0]) <= abs(pos[0] - params.truss.W) else 1
    return pole, round(float(pos[1]), 9) + 0.0  # no -0


def gripper_report(traj: Trajectory, params: Params) -> list[dict]:
    """Per step and held gripper: the peak force along and across its member (N), their
    limits, the margin to slip (1 − along / limit) and whether it holds."""
    grip = params.grippers
    rows = []
    for seg in traj.segments:
        if f"R_{seg.grasping[0]}_x" in seg.extra:  # with_reactions' columns
            lam = np.column_stack([seg.extra[f"R_{k}_{c}"] for k in seg.grasping for c in "xy"])
        else:
            lam = grasp_reactions(seg, params)
        for i, limb in enumerate(seg.grasping):
            pole, height = site_of(seg, limb, params)
            rung = grip.on_rung(pole, height)
            along = np.abs(lam[:, 2 * i + (0 if rung else 1)]).max()
            across = np.abs(lam[:, 2 * i + (1 if rung else 0)]).max()
            rows.append({
                "step": seg.step, "cycle": seg.cycle, "gripper": limb,
                "site": f"{pole}:{height:g}", "member": "rung" if rung else "pole",
                "along_N": float(along), "along_limit_N": grip.along_limit,
                "across_N": float(across), "across_limit_N": grip.across_rating,
                "slip_margin": float(1 - along / grip.along_limit),
                "holds": bool(along <= grip.along_limit * (1 + SLACK)
                              and across <= grip.across_rating * (1 + SLACK))})
    return rows


def holding_weight(params: Params) -> tuple[float, float]:
    """(the robot's weight, what the two home grippers can carry of it vertically), N.
    At home a and b hold sites 0:0 and 1:0; between them they carry the weight, each up
    to what it holds vertically: friction times clamp force on a pole, its rating across
    a rung.  Less than the weight, and no motion can hold the robot up."""
    grip = params.grippers
    return params.robot.weight, sum(grip.limits_xy(pole, 0.0)[1] for pole in (0, 1))
