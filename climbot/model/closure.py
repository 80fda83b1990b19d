"""The closed chain: dependent coordinates from the active ones (paper Eq. 1-2).

With grippers i and j pinned to anchors P_i and P_j, five coordinates are
free.  Given the active ones, the four others follow from the grasp
constraints.  Two independent solutions:

* `close_chain_closed_form`: the paper's construction generalised to any
  pair.  With the motor of grasping limb s active, the vector w from gripper
  s to the other grasping vertex o is fixed in the chassis frame by d_s and
  phi_s, so vertex o lies on a circle of radius |w| about P_s and on one of
  radius l_o = L1 + L2 + d_o about P_o.  The two intersections are the
  paper's ± branch; the one nearer the reference configuration is taken.
* `close_chain_newton`: Newton's method on the grasp constraints of
  `RobotModel.grasp`.

Both take a 9-vector whose active coordinates are kept and whose dependent
coordinates are a guess (Newton) or the branch reference (closed form).
"""

from __future__ import annotations

import math

import numpy as np

from climbot.model.dynamics import (RobotModel, SingularActiveSet, model_for, normalise_pair,
                                    normalise_passive)
from climbot.model.kinematics import EFFORT_COORDINATE, MOTOR_OF, NQ, jack_index, motor_index
from climbot.model.params import VERTEX_ANGLES, Params, Truss
from climbot.runtime.errors import InputError


class UnreachableError(InputError):
    """The requested grasp geometry cannot be reached by the robot."""


def dependent_indices(passive) -> list[int]:
    """Indices in q of the dependent coordinates for a passive effort: x, y, psi, and its own."""
    names = normalise_passive(passive)
    if len(names) != 1:
        raise InputError(
            f"passive = {passive!r}: the closed chain needs exactly one passive effort")
    return [0, 1, 2, EFFORT_COORDINATE[names[0]]]


def _unwrap_near(angle: float, reference: float) -> float:
    return reference + math.remainder(angle - reference, 2.0 * math.pi)


def _rot(psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s], [s, c]])


def close_chain_closed_form(model: RobotModel, grasping: str, anchors, q_ref,
                            passive) -> np.ndarray:
    """Consistent configuration from the active coordinates of `q_ref`, in closed form.

    Args:
        model: the robot model (its geometry is used).
        grasping: grasping pair, e.g. "ab".
        anchors: (4,) world positions (m) of the pair's grippers, in the pair's order.
        q_ref: (9,) canonical configuration; its active coordinates are kept,
            its dependent ones choose the branch and the angle unwrapping.
        passive: the passive motor; must be the motor of a grasping limb.

    Raises:
        UnreachableError: the limbs cannot span the anchors' spacing.
    """
    pair = normalise_pair(grasping)
    names = normalise_passive(passive)
    grasp_motors = {MOTOR_OF[k]: k for k in pair}
    if len(names) != 1 or names[0] not in grasp_motors:
        raise InputError(
            f"passive = {passive!r}: the closed form needs one passive motor of the grasping "
            f"limbs ({', '.join(grasp_motors)}); use close_chain_newton for other choices"
        )
    robot = model.robot
    q_ref = np.asarray(q_ref, dtype=float).reshape(NQ)
    anchors = np.asarray(anchors, dtype=float).reshape(2, 2)
    other = grasp_motors[names[0]]
    driven = pair[0] if pair[1] == other else pair[1]
    p_s = anchors[pair.index(driven)]
    p_o = anchors[pair.index(other)]
    l_s = robot.base_length + q_ref[jack_index(driven)]
    l_o = robot.base_length + q_ref[jack_index(other)]
    phi_s = q_ref[motor_index(driven)]
    r0 = robot.vertex_radius

    def vertex(limb):
        a = VERTEX_ANGLES[limb]
        return r0 * np.array([math.cos(a), math.sin(a)])

    w = vertex(other) - vertex(driven) - l_s * np.array([math.cos(phi_s), math.sin(phi_s)])
    r = float(np.hypot(*w))
    span_vec = p_o - p_s
    span = float(np.hypot(*span_vec))
    if span == 0.0:
        raise UnreachableError(f"the two anchors of pair {pair} coincide at {p_s.tolist()}")
    along = (r * r - l_o * l_o + span * span) / (2.0 * span)
    perp_sq = r * r - along * along
    if perp_sq < 0.0:
        raise UnreachableError(
            f"pair {pair}: limb {other} of length {l_o:.4f} m and the {r:.4f} m reach from "
            f"gripper {driven} to vertex {other} (limb {driven} of length {l_s:.4f} m at "
            f"phi_{driven} = {math.degrees(phi_s):.1f}°) cannot span the anchors' "
            f"spacing of {span:.4f} m"
        )
    u = span_vec / span
    n = np.array([-u[1], u[0]])
    candidates = [p_s + along * u + sign * math.sqrt(perp_sq) * n for sign in (1.0, -1.0)]
    chassis_ref = _rot(q_ref[2]) @ vertex(other) + q_ref[:2]
    v_o = min(candidates, key=lambda c: float(np.hypot(*(c - chassis_ref))))
    psi = math.atan2(*(v_o - p_s)[::-1]) - math.atan2(w[1], w[0])
    psi = _unwrap_near(psi, q_ref[2])
    centroid = v_o - _rot(psi) @ vertex(other)
    to_grip = p_o - v_o
    phi_o = _unwrap_near(math.atan2(to_grip[1], to_grip[0]) - psi, q_ref[motor_index(other)])
    q = q_ref.copy()
    q[0:2] = centroid
    q[2] = psi
    q[motor_index(other)] = phi_o
    return q


def close_chain_newton(model: RobotModel, grasping: str, anchors, q_guess, passive=None, *,
                       unknowns=None, tol: float = 1e-13, max_iter: int = 50) -> np.ndarray:
    """Consistent configuration by Newton's method on the grasp constraints.

    Args:
        unknowns: indices in q to solve for (four of them); by default the
            dependent coordinates of `passive` (x, y, psi and its own).
        tol: tolerance on the constraint residual, m.

    Raises:
        UnreachableError: Newton did not converge (no nearby solution).
        SingularActiveSet: the constraint Jacobian on the unknowns is singular.
    """
    pair = normalise_pair(grasping)
    idx = list(unknowns) if unknowns is not None else dependent_indices(passive)
    if len(idx) != 4:
        raise ValueError(f"unknowns = {idx!r}: the two grasps fix exactly four coordinates")
    grasp = model.grasp(pair)
    anchors = np.asarray(anchors, dtype=float).reshape(4)
    q = np.asarray(q_guess, dtype=float).reshape(NQ).copy()
    for _ in range(max_iter):
        res = np.asarray(grasp.constraint(q, anchors)).ravel()
        if np.max(np.abs(res)) < tol:
            return q
        a = np.asarray(grasp.jacobian(q))[:, idx]
        if abs(np.linalg.det(a)) < 1e-14:
            raise SingularActiveSet(
                f"pair {pair}: the grasp Jacobian is singular in coordinates "
                f"{idx} at q = {np.round(q, 6).tolist()}")
        step = np.linalg.solve(a, res)
        q[idx] -= step
    raise UnreachableError(
        f"pair {pair}: Newton on the grasp constraints did not converge from "
        f"q = {np.round(np.asarray(q_guess, dtype=float), 6).tolist()} to anchors "
        f"{anchors.tolist()} (residual {np.max(np.abs(res)):.3e} m)")


def home_pose(params: Params | None = None, *, lift: float = 0.0) -> np.ndarray:
    """The home configuration of docs/model.md on a truss, raised by `lift` metres.

    Grippers a at (0, lift) and b at (W, lift), psi = 0, all jacks at
    `limits.d_home` (d_min + margin: 0 for the paper's robot without a margin), limb c
    straight up; mirror-symmetric about x = W/2.

    Raises:
        UnreachableError: W is too large or too small for the limbs at home.
    """
    params = params or Params()
    robot, truss = params.robot, params.truss
    half_gap = truss.W / 2.0 - robot.b / 2.0
    d_home = params.limits.d_home
    reach = robot.base_length + d_home
    if abs(half_gap) >= reach:
        raise UnreachableError(
            f"home pose: with limbs at home of length L1 + L2 + d_home = {reach:.4f} m and "
            f"chassis side b = {robot.b:.4f} m, pole spacing W = {truss.W:.4f} m is "
            f"unreachable; "
            f"W must lie in ({max(0.0, robot.b - 2 * reach):.4f}, {robot.b + 2 * reach:.4f}) m")
    height = math.sqrt(reach * reach - half_gap * half_gap)
    phi_a = math.atan2(-height, -half_gap) % (2.0 * math.pi)
    q = np.zeros(NQ)
    q[3:6] = d_home
    q[0] = truss.W / 2.0
    q[1] = lift + height + robot.vertex_radius / 2.0
    q[motor_index("a")] = phi_a
    q[motor_index("b")] = 3.0 * math.pi - phi_a
    q[motor_index("c")] = math.pi / 2.0
    model = model_for(params)
    anchors = home_anchors(truss, lift)
    q = close_chain_newton(model, "ab", anchors, q, unknowns=[0, 1, 6, 7])
    return q


def home_anchors(truss: Truss, lift: float = 0.0) -> np.ndarray:
    """Anchors (a then b) of the home grasp: (0, lift) and (W, lift), m."""
    return np.array([0.0, lift, truss.W, lift])


def paper_coordinates(q) -> np.ndarray:
    """The paper's independent coordinates (d1, d2, γ, θ3, d3) for supports (a, b).

    γ is the interior angle at vertex a between limb a and side a→b
    (2π − phi_a); θ3 = psi + phi_c is absolute, as in Eq. 3.
    """
    q = np.asarray(q, dtype=float).reshape(NQ)
    return np.array([q[3], q[4], 2.0 * math.pi - q[6], q[2] + q[8], q[5]])


__all__ = ["UnreachableError", "close_chain_closed_form", "close_chain_newton", "home_pose",
           "home_anchors", "paper_coordinates", "dependent_indices"]
