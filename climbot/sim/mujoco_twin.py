"""The same mechanism built in MuJoCo, as an independent check of climbot's dynamics.

The paper checks its MATLAB model against MSC-ADAMS; we check ours against
MuJoCo.  Nothing here uses climbot's symbolic model: the MJCF is written
from the parameters alone, and MuJoCo computes its own mass matrix, bias
forces, constraint Jacobian and its time derivative.

MuJoCo's equality constraints are soft (its solver regularises them), so
plain mj_forward differs from a rigid pin by about 1e-2 here.  The
accelerations are therefore taken from a rigid KKT solve built from
MuJoCo's own pieces:

    [ M   -Jᵀ ] [qacc]   [ qfrc_applied - qfrc_bias ]
    [ J    0  ] [ λ  ] = [ -J̇ qvel                  ]

with M from mj_fullM, qfrc_bias from mj_forward, J the x, y rows of efc_J
of the two `connect` constraints and J̇ from mj_jacDot.

Requires the `mujoco` package (the test extra).
"""

from __future__ import annotations

import numpy as np

from climbot.model.kinematics import COORDINATES, EFFORT_COORDINATE, EFFORTS, NQ
from climbot.model.params import LIMBS, VERTEX_ANGLES, RobotParams
from climbot.runtime.errors import InputError


def require_mujoco(what: str = "the MuJoCo twin"):
    """The mujoco module, or an InputError that names the extra that installs it."""
    try:
        import mujoco
    except ImportError:
        raise InputError(f"{what} needs MuJoCo, which is not installed: pip install "
                         f"'climbot[mujoco]'") from None
    return mujoco


def mjcf(robot: RobotParams, grasping: str, timestep: float = 0.002,
         solref: tuple | None = None, solimp: tuple | None = None) -> str:
    """MJCF text of the planar robot with the grippers of `grasping` pinned.

    The robot moves in MuJoCo's x-y plane, gravity along -y.  The chassis has
    slide joints x, y and a hinge psi about z at its centroid; each limb a
    hinge phi_k at its vertex (zero along the chassis x axis, so its angle is
    phi_k) and a piston sliding along the limb by d_k.  Each pin is a `connect`
    to the world at the gripper's position in the reference pose (qpos0); a
    simulation moves it with eq_data[3:6].  timestep (s), solref and solimp
    (MuJoCo's constraint softness; its defaults when None) matter only to a
    simulation with mj_step.
    """
    r = robot.vertex_radius
    inertia = lambda i: f"{i:.17g} {i:.17g} {i:.17g}"  # noqa: E731 - only Izz acts in the plane
    limbs = []
    for k in LIMBS:
        vx, vy = r * np.cos(VERTEX_ANGLES[k]), r * np.sin(VERTEX_ANGLES[k])
        limbs.append(f"""
      <body name="cylinder_{k}" pos="{vx:.17g} {vy:.17g} 0">
        <joint name="phi_{k}" type="hinge" axis="0 0 1"/>
        <inertial pos="{robot.L1 / 2:.17g} 0 0" mass="{robot.m_cylinder:.17g}"
                  diaginertia="{inertia(robot.I_cylinder)}"/>
        <body name="piston_{k}">
          <joint name="d_{k}" type="slide" axis="1 0 0"/>
          <inertial pos="{robot.L1 + robot.L2 / 2:.17g} 0 0" mass="{robot.m_piston:.17g}"
                    diaginertia="{inertia(robot.I_piston)}"/>
          <site name="gripper_{k}" pos="{robot.L1 + robot.L2:.17g} 0 0"/>
        </body>
      </body>""")
    grip = robot.L1 + robot.L2
    soft = ""
    if solref is not None:
        soft += ' solref="' + " ".join(f"{v:.17g}" for v in solref) + '"'
    if solimp is not None:
        soft += ' solimp="' + " ".join(f"{v:.17g}" for v in solimp) + '"'
    pins = "\n".join(
        f'    <connect name="grasp_{k}" body1="piston_{k}" body2="world" '
        f'anchor="{grip:.17g} 0 0"{soft}/>' for k in grasping)
    return f"""<mujoco model="climbot">
  <option timestep="{timestep:.17g}" gravity="0 {-robot.gravity:.17g} 0" jacobian="dense"
          integrator="RK4">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="chassis">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <joint name="psi" type="hinge" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="{robot.m_chassis:.17g}" diaginertia="{inertia(robot.I_chassis)}"/>
      {''.join(limbs)}
    </body>
  </worldbody>
  <equality>
{pins}
  </equality>
</mujoco>"""


def _full_mass_matrix(mj, m, d) -> np.ndarray:
    """Dense mass matrix; mj_fullM takes (m, d, dst) from MuJoCo 4 on, (m, dst, qM) before."""
    mass = np.zeros((m.nv, m.nv))
    if hasattr(d, "qM"):
        mj.mj_fullM(m, mass, d.qM)
    else:
        mj.mj_fullM(m, d, mass)
    return mass


class MujocoReplica:
    """MuJoCo twin of the grasped robot; canonical coordinates in and out.

    Args:
        robot: the robot's parameters.
        grasping: the grasping pair, e.g. "ab".
    """

    def __init__(self, robot: RobotParams, grasping: str):
        mujoco = require_mujoco()
        self._mj = mujoco
        self.grasping = grasping
        self.moving = next(k for k in LIMBS if k not in grasping)
        self.model = mujoco.MjModel.from_xml_string(mjcf(robot, grasping))
        self.data = mujoco.MjData(self.model)
        if self.model.nv != NQ:
            raise RuntimeError(f"MuJoCo model has {self.model.nv} dofs, expected {NQ}")
        # perm[i] = MuJoCo dof index of canonical coordinate i
        self.perm = np.array([self.model.jnt_dofadr[self.model.joint(name).id]
                              for name in COORDINATES])
        self._sites = [self.model.site(f"gripper_{k}").id for k in grasping]
        self._moving_site = self.model.site(f"gripper_{self.moving}").id

    def _load(self, q, qd, u, F):
        d = self.data
        d.qpos[self.perm] = q
        d.qvel[self.perm] = qd
        d.qacc[:] = 0.0
        d.qfrc_applied[:] = 0.0
        for j, name in enumerate(EFFORTS):
            d.qfrc_applied[self.perm[EFFORT_COORDINATE[name]]] = u[j]
        self._mj.mj_forward(self.model, d)
        if F is not None and np.any(F):
            site = self._moving_site
            body = self.model.site_bodyid[site]
            self._mj.mj_applyFT(self.model, d, -np.array([F[0], F[1], 0.0]),
                                -np.array([0.0, 0.0, F[2]]), d.site_xpos[site].copy(), body,
                                d.qfrc_applied)

    def rigid_accelerations(self, q, qd, u, F=None) -> np.ndarray:
        """Canonical accelerations (9,) under efforts u (6,) with rigid pins."""
        return self.rigid_solution(q, qd, u, F)[0]

    def rigid_solution(self, q, qd, u, F=None) -> tuple[np.ndarray, np.ndarray]:
        """(canonical accelerations (9,), pin forces (4,)) under efforts u (6,) with rigid
        pins: the forces are what each grasped gripper's pin exerts on it, world x and y
        (N), the grasping pair's first gripper first."""
        mj, m, d = self._mj, self.model, self.data
        self._load(np.asarray(q, float), np.asarray(qd, float), np.asarray(u, float), F)
        nv = m.nv
        mass = _full_mass_matrix(mj, m, d)
        efc_j = np.asarray(d.efc_J).reshape(-1, nv)
        rows, drift = [], []
        for n, site in enumerate(self._sites):
            rows.append(efc_j[3 * n:3 * n + 2])
            jacp = np.zeros((3, nv))
            mj.mj_jacDot(m, d, jacp, None, d.site_xpos[site].copy(), m.site_bodyid[site])
            drift.append((jacp @ d.qvel)[:2])
        jac = np.vstack(rows)
        kkt = np.block([[mass, -jac.T], [jac, np.zeros((4, 4))]])
        rhs = np.concatenate([d.qfrc_applied - d.qfrc_bias, -np.concatenate(drift)])
        sol = np.linalg.solve(kkt, rhs)
        return sol[:nv][self.perm], sol[nv:]

    def gripper_positions(self, q) -> np.ndarray:
        """World positions (2x3, columns a, b, c) of the grippers at canonical q."""
        mj, d = self._mj, self.data
        d.qpos[self.perm] = q
        mj.mj_kinematics(self.model, d)
        return np.column_stack([d.site_xpos[self.model.site(f"gripper_{k}").id][:2]
                                for k in LIMBS])
