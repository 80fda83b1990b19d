"""Body positions of the robot as CasADi SX expressions of the canonical coordinates.

This is the only place where the robot's geometry is written.  Everything
else (constraints, Jacobians, the Lagrangian) is derived from these
expressions by automatic differentiation.

Canonical coordinates (docs/model.md), world frame x right, y up:
    q = [x, y, psi, d_a, d_b, d_c, phi_a, phi_b, phi_c]
x, y: chassis centroid (m); psi: chassis angle (rad); d_k: jack extension
(m); phi_k: motor angle, the limb's absolute direction minus psi (rad).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from climbot.model.params import LIMBS, ROBOT_FIELDS, VERTEX_ANGLES

COORDINATES = ("x", "y", "psi", "d_a", "d_b", "d_c", "phi_a", "phi_b", "phi_c")
"""Names of the nine canonical coordinates, in order."""

EFFORTS = ("F_a", "F_b", "F_c", "tau_d", "tau_e", "tau_f")
"""Names of the six actuator efforts, in order."""

MOTOR_OF = {"a": "tau_d", "b": "tau_e", "c": "tau_f"}
JACK_OF = {"a": "F_a", "b": "F_b", "c": "F_c"}

EFFORT_COORDINATE = {
    "F_a": 3, "F_b": 4, "F_c": 5, "tau_d": 6, "tau_e": 7, "tau_f": 8,
}
"""Index in q of the coordinate each effort is conjugate to."""

NQ = len(COORDINATES)


def jack_index(limb: str) -> int:
    """Index of d_limb in q."""
    return 3 + LIMBS.index(limb)


def motor_index(limb: str) -> int:
    """Index of phi_limb in q."""
    return 6 + LIMBS.index(limb)


def joint_bounds(limits, *, margin: bool = True) -> tuple:
    """Lower and upper bounds (9,) of q: jack strokes (m) and motor ranges (rad); x, y, psi
    free.  With `margin` (every planned motion) they lie `limits.margin` inside the
    hardware's stops; without it (the flown plant) they are the stops."""
    lo, hi = np.full(NQ, -np.inf), np.full(NQ, np.inf)
    for k in LIMBS:
        lo[jack_index(k)], hi[jack_index(k)] = limits.stroke(margin=margin)
        lo[motor_index(k)], hi[motor_index(k)] = limits.motor_range(k, margin=margin)
    return lo, hi


@dataclass(frozen=True)
class BodyPoint:
    """A rigid body's centre of mass and absolute angle, as SX of q and theta."""

    name: str
    mass: ca.SX  # kg
    inertia: ca.SX  # kg·m² about the CM
    position: ca.SX  # 2x1, world frame, m
    angle: ca.SX  # 1x1, absolute angle, rad


class Kinematics:
    """Symbolic kinematics of the robot, parametric in the robot's parameters.

    Attributes:
        q: the 9x1 SX symbol of canonical coordinates.
        theta: the SX symbol of the robot's parameters, in the order of
            `climbot.model.params.ROBOT_FIELDS` (b, L1, L2, masses, inertias, gravity;
            `RobotParams.vector()` gives the numbers).
        par: field name -> the SX element of theta.
        bodies: the seven rigid bodies (chassis, three cylinders, three pistons).
        vertex[k], gripper[k]: 2x1 SX world positions of limb k's vertex and gripper.
        limb_angle[k]: absolute direction of limb k, psi + phi_k (rad).
    """

    def __init__(self):
        q = ca.SX.sym("q", NQ)
        theta = ca.SX.sym("theta", len(ROBOT_FIELDS))
        self.q, self.theta = q, theta
        robot = _Symbols({name: theta[i] for i, name in enumerate(ROBOT_FIELDS)})
        self.par = robot.__dict__
        x, y, psi = q[0], q[1], q[2]
        centroid = ca.vertcat(x, y)
        rot = ca.vertcat(ca.horzcat(ca.cos(psi), -ca.sin(psi)),
                         ca.horzcat(ca.sin(psi), ca.cos(psi)))
        self.vertex, self.gripper, self.limb_angle = {}, {}, {}
        bodies = [BodyPoint("chassis", robot.m_chassis, robot.I_chassis, centroid, psi)]
        r = robot.b / ca.sqrt(3.0)
        for k in LIMBS:
            alpha = VERTEX_ANGLES[k]
            d = q[jack_index(k)]
            theta = psi + q[motor_index(k)]
            axis = ca.vertcat(ca.cos(theta), ca.sin(theta))
            vertex = centroid + rot @ (r * ca.DM([math.cos(alpha), math.sin(alpha)]))
            self.vertex[k] = vertex
            self.limb_angle[k] = theta
            self.gripper[k] = vertex + (robot.L1 + robot.L2 + d) * axis
            bodies.append(BodyPoint(f"cylinder_{k}", robot.m_cylinder, robot.I_cylinder,
                                    vertex + (robot.L1 / 2) * axis, theta))
            bodies.append(BodyPoint(f"piston_{k}", robot.m_piston, robot.I_piston,
                                    vertex + (robot.L1 + d + robot.L2 / 2) * axis, theta))
        self.bodies = tuple(bodies)

    def potential(self) -> ca.SX:
        """Gravitational potential energy (J), measured from y = 0."""
        return sum(b.mass * self.par["gravity"] * b.position[1] for b in self.bodies)

    def ee_pose(self, limb: str) -> ca.SX:
        """Pose (ee_x, ee_y, ee_phi) of limb's gripper: position (m) and absolute angle (rad)."""
        return ca.vertcat(self.gripper[limb], self.limb_angle[limb])


class _Symbols:
    """Attribute access to the parameter symbols (robot.L1 and so on)."""

    def __init__(self, values: dict):
        self.__dict__.update(values)
