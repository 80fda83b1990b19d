"""The closed configurations between the steps of a gait: its boundary poses.

`boundary_configurations(params, gait)` gives the closed, consistent
configurations C0..Cn between the steps (for the paper's cycle C0 = home,
C5 = home + (0, h)).
The consistent baseline interpolates between them, and the optimiser starts
from them.  C1, C2 and C3 are the poses nearest their predecessors (in a
weighted joint-space norm) that put all three grippers on their sites, with
every jack inside its stroke and every motor inside its range (a small
IPOPT problem).  C4 keeps C3's chassis and raises limb c vertically,
retracted.  The same rules serve any gait (see `boundary_configurations`).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from climbot.gait.steps import Gait, paper_gait
from climbot.model.closure import home_pose
from climbot.model.dynamics import model_for
from climbot.model.kinematics import NQ, jack_index, joint_bounds, motor_index
from climbot.model.params import LIMBS, Params
from climbot.runtime.errors import InputError


class BoundaryError(InputError):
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


def boundary_configurations(params: Params | None = None, gait: Gait | None = None
                            ) -> tuple[np.ndarray, ...]:
    """C0..Cn: closed configurations at the start and end of each step of `gait`.

    C0 is home.  After a step with a target, the pose nearest the previous one
    with all three grippers on their sites, inside the strokes and motor
    ranges.  After a step that ends its cycle, home raised by the cycle's rise.
    After any other step without a target, the previous pose with the moving
    limb retracted and pointing as it does at home.  The default gait is the
    paper's on `params.truss`.  A gait that carries its poses gets them back.

    Raises:
        BoundaryError: a boundary pose is unreachable within the strokes and motor
            ranges; the message names the step and the truss.
    """
    params = params or Params()
    gait = gait or paper_gait(params)
    if gait.truss != params.truss:
        raise ValueError(f"the gait is on truss {gait.truss}, the parameters on {params.truss}")
    return _boundary_configurations(params, gait)


@lru_cache(maxsize=32)
def _boundary_configurations(params: Params, gait: Gait) -> tuple[np.ndarray, ...]:
    truss = params.truss
    if gait.poses is not None:
        if len(gait.poses) != len(gait.steps) + 1:
            raise ValueError(f"the gait gives {len(gait.poses)} poses for {len(gait.steps)} "
                             f"steps: give one more than steps")
        return tuple(np.array(q, float) for q in gait.poses)
    c0 = home_pose(params)
    lo, hi = joint_bounds(params.limits)
    solver = _nearest_pose_solver(params)
    home_dir = {k: c0[2] + c0[motor_index(k)] for k in LIMBS}
    configs = [c0]
    for st in gait.steps:
        if st.target is not None:
            sites = {**dict(st.holds), st.moving: st.target}
            p = np.concatenate([configs[-1], *[sites[k].position(truss) for k in LIMBS]])
            sol = solver(x0=configs[-1], p=p, lbx=lo, ubx=hi, lbg=0, ubg=0)
            status = solver.stats()["return_status"]
            q = np.asarray(sol["x"]).ravel()
            viol = float(np.abs(np.asarray(sol["g"])).max())
            if not solver.stats()["success"] or viol > 1e-9:
                where = ", ".join(f"{k} at {sites[k]}" for k in LIMBS)
                raise BoundaryError(
                    f"step {st.index}: no pose puts the grippers {where} within the jack "
                    f"strokes [{lo[3]:.4g}, {hi[3]:.4g}] m and motor ranges (each "
                    f"{params.limits.margin:g} inside the stops) on truss W = {truss.W} m, "
                    f"h = {truss.h} m (IPOPT: {status}, grasp violation {viol:.2e} m)")
        elif st.ends_cycle:
            q = home_pose(params, lift=st.cycle * gait.rise)
        else:
            q = configs[-1].copy()
            q[jack_index(st.moving)] = params.limits.d_home
            q[motor_index(st.moving)] = home_dir[st.moving] - q[2]
            _check_inside(q, lo, hi, st.index, truss)
        configs.append(q)
    return tuple(configs)


def _check_inside(q, lo, hi, step, truss) -> None:
    bad = np.flatnonzero((q < lo - 1e-12) | (q > hi + 1e-12))
    if bad.size:
        from climbot.model.kinematics import COORDINATES
        names = ", ".join(f"{COORDINATES[i]} = {q[i]:.4f} (range [{lo[i]:.4f}, {hi[i]:.4f}])"
                          for i in bad)
        raise BoundaryError(f"step {step}: the boundary pose on truss W = {truss.W} m, "
                            f"H = {truss.H} m leaves the joint ranges: {names}")
