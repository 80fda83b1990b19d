"""Closed-loop simulation of the manipulation phase (paper Sec. 5-6.2, Eq. 28-29).

Grippers a and b hold the truss at the home grasp.  Gripper c follows the
desired path (V_x = c t², V_y = 0, ω = 0) against a task wrench that no
controller knows.  Motor e is passive, as in Table II's manipulation column.

The state is x = (q, q̇, q_ref, F̂), 30 numbers:
  * q, q̇ — the plant (climbot's partitioned forward dynamics, with the
    plant's own parameters, so a mass mismatch is a different model);
  * q_ref — the joint reference, integrated from the pseudo-inverse rates of
    the desired end-point velocity (`climbot.model.redundancy`, paper metric);
  * F̂ — the adaptive controller's wrench estimate (constant for the others).

The integrator is the classical fixed-step RK4 on this closed-loop ODE.
The controller is evaluated at every stage, so there is no zero-order hold;
dt is also the control period (1 ms = a 1 kHz rate).  Its global error is
O(dt⁴), and `check_convergence` measures it.  One RK4 step is a CasADi SX
Function built once.  The whole horizon is its `mapaccum`, optionally
compiled (`climbot.runtime.compiled`), so a run costs a single call.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from functools import lru_cache

import casadi as ca
import numpy as np

from climbot.control.laws import (MANIPULATION_CONTROLLERS, Gains, adaptive, computed_torque,
                                  feedback_linearisation)
from climbot.model.closure import home_pose
from climbot.model.dynamics import model_for
from climbot.model.kinematics import EFFORTS, NQ
from climbot.model.params import Params
from climbot.model.redundancy import resolver
from climbot.model.trajectory import Segment, Trajectory
from climbot.runtime.caps import check_count
from climbot.runtime.errors import InputError

"""fbl: Eq. 15; adaptive: Eq. 18-27; ctm: computed torque without the load;
ctm_known: computed torque with the true load (Eq. 17), a check."""
LOADS = ("paper", "constant", "none")
PAIR, PASSIVE = "ab", "tau_e"


class DivergedError(InputError):
    """The closed loop's state became non-finite (a step too large for its poles)."""


@dataclass(frozen=True)
class ManipulationSetup:
    """A manipulation run.

    Attributes:
        T: horizon, s.
        dt: RK4 step and control period, s.
        path_coeff: c in V_x = c t² (m/s³); the paper's 0.0064.
        load: "paper" (Fx = 10 sin(t/3) N, Fy = 20 sin(t/5) N, Mz = 30 N·m),
            "constant" (constant_load) or "none".
        constant_load: (Fx, Fy, Mz) of the constant-load run, N and N·m.
        mismatch: plant masses and inertias are the model's × (1 + mismatch).
        gains: controller gains.
        sample_every: RK4 steps between written samples.
        large: allow more control steps than `climbot.runtime.caps.CAPS` does.
    """

    T: float = 3.0
    dt: float = 1e-3
    path_coeff: float = 0.0064
    load: str = "paper"
    constant_load: tuple = (10.0, 20.0, 30.0)
    mismatch: float = 0.0
    gains: Gains = field(default_factory=Gains)
    sample_every: int = 10
    large: bool = False

    def __post_init__(self):
        if not (math.isfinite(self.T) and self.T > 0):
            raise InputError(f"T = {self.T!r} s is invalid: it must be > 0", "T")
        if not (math.isfinite(self.dt) and 0 < self.dt <= self.T):
            raise InputError(f"dt = {self.dt!r} s is invalid: it must lie in (0, T]", "dt")
        steps = self.T / self.dt
        if abs(steps - round(steps)) > 1e-6:
            raise InputError(f"T = {self.T} s is not a whole number of steps dt = {self.dt} s",
                             ("T", "dt"))
        check_count("manipulation control steps", int(round(steps)), "T", f"{self.T:g} s at "
                    f"dt = {self.dt:g} s", self.large)
        if self.load not in LOADS:
            raise InputError(f"load = {self.load!r} is invalid: use one of {', '.join(LOADS)}")
        if not (math.isfinite(self.mismatch) and -0.9 < self.mismatch < 10):
            raise InputError(f"mismatch = {self.mismatch!r} is invalid: use a fraction in "
                             f"(-0.9, 10), e.g. 0.1 for plant masses 10 % above the model's",
                             "mismatch")
        if not (isinstance(self.sample_every, int) and self.sample_every >= 1):
            raise InputError(f"sample_every = {self.sample_every!r} must be an integer >= 1")

    @property
    def steps(self) -> int:
        return int(round(self.T / self.dt))


def true_load(t, scenario: ManipulationSetup):
    """The wrench (Fx, Fy, Mz) the end point exerts at time t (SX or float)."""
    if scenario.load == "paper":
        return ca.vertcat(10 * ca.sin(t / 3), 20 * ca.sin(t / 5), 30)
    if scenario.load == "constant":
        return ca.DM(scenario.constant_load)
    return ca.DM.zeros(3)


def _plant_params(params: Params, scenario: ManipulationSetup) -> Params:
    if scenario.mismatch == 0.0:
        return params
    return replace(params, robot=params.robot.scaled_masses(1.0 + scenario.mismatch))


@dataclass
class ClosedLoop:
    """The built Functions of one controller and scenario structure.

    rhs(x, t) -> xdot; step(x, t) -> x after dt; outputs(x, t) -> u (6), qdd (9),
    ee (3), ee_ref (3), F (3), F_hat (3), V (Lyapunov function of Eq. 23, adaptive only),
    Vdot (−SᵀK_D S, adaptive only).
    """

    controller: str
    rhs: ca.Function
    step: ca.Function
    outputs: ca.Function
    K_D: np.ndarray


def build_closed_loop(params: Params, scenario: ManipulationSetup, controller: str) -> ClosedLoop:
    """Build the closed-loop Functions (once per parameters, scenario and controller)."""
    if controller not in MANIPULATION_CONTROLLERS:
        raise InputError(f"controller = {controller!r} is invalid: use one of "
                         f"{', '.join(MANIPULATION_CONTROLLERS)}")
    model = model_for(params)
    plant = model_for(_plant_params(params, scenario))
    red = model.reduced_function(PAIR, PASSIVE)
    res = resolver(model, PAIR, PASSIVE, "paper")
    fd = plant.forward_dynamics_function(PAIR, PASSIVE)
    ee = model.end_effector("c")
    ind = model.independent_indices(PASSIVE)
    active = [j for j, n in enumerate(EFFORTS) if n != PASSIVE]
    gains = scenario.gains
    q0 = home_pose(params)
    D0, _, _, _, J0, _ = (np.asarray(v) for v in red(q0, np.zeros(NQ)))
    K_D = gains.kd * D0
    gamma_inv = gains.gamma_inv(D0, J0)

    x = ca.SX.sym("x", 30)
    t = ca.SX.sym("t")
    q, qd, q_ref, f_hat = x[0:9], x[9:18], x[18:27], x[27:30]
    c = scenario.path_coeff
    v = ca.vertcat(c * t ** 2, 0, 0)
    a = ca.vertcat(2 * c * t, 0, 0)
    qd_ref = res.rates(q_ref, v)[1]
    qdd_ref = res.accelerations(q_ref, qd_ref, v, a)[1]
    D, C, g, _, J, _ = red(q, qd)
    qn, qdn = q[ind], qd[ind]
    qn_d, qdn_d, qddn_d = q_ref[ind], qd_ref[ind], qdd_ref[ind]
    load = true_load(t, scenario)
    f_hat_dot = ca.SX.zeros(3)
    V = ca.SX(0)
    dissipation = ca.SX(0)
    if controller == "fbl":
        tau = feedback_linearisation(D, C, g, qdn, qddn_d, qn - qn_d, qdn - qdn_d, gains.omega)
    elif controller == "ctm":
        tau = computed_torque(D, C, g, J, qddn_d, qdn, ca.DM.zeros(3))
    elif controller == "ctm_known":
        tau = computed_torque(D, C, g, J, qddn_d, qdn, load)
    else:
        tau, f_hat_dot, s = adaptive(D, C, g, J, qn, qdn, qn_d, qdn_d, qddn_d, f_hat,
                                     ca.DM(K_D), gamma_inv, gains)
        f_err = f_hat - load
        V = 0.5 * s.T @ D @ s + 0.5 * f_err.T @ ca.DM(np.linalg.inv(gamma_inv)) @ f_err
        dissipation = -s.T @ ca.DM(K_D) @ s
    u = ca.SX.zeros(6)
    for i, j in enumerate(active):
        u[j] = tau[i]
    qdd = fd(q, qd, u, load)
    xdot = ca.vertcat(qd, qdd, qd_ref, f_hat_dot)
    rhs = ca.Function(f"closed_loop_{controller}", [x, t], [xdot], ["x", "t"], ["xdot"])
    h = scenario.dt
    k1 = rhs(x, t)
    k2 = rhs(x + h / 2 * k1, t + h / 2)
    k3 = rhs(x + h / 2 * k2, t + h / 2)
    k4 = rhs(x + h * k3, t + h)
    step = ca.Function(f"rk4_{controller}", [x, t], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)],
                       ["x", "t"], ["x_next"])
    pose = ee(q, qd)[0]
    pose_ref = ee(q_ref, qd_ref)[0]
    outputs = ca.Function(f"outputs_{controller}", [x, t],
                          [u, qdd, pose, pose_ref, load, f_hat, V, dissipation],
                          ["x", "t"], ["u", "qdd", "ee", "ee_ref", "F", "F_hat", "V", "Vdot"])
    return ClosedLoop(controller, rhs, step, outputs, K_D)


@lru_cache(maxsize=32)
def closed_loop(params: Params, scenario: ManipulationSetup, controller: str) -> ClosedLoop:
    return build_closed_loop(params, scenario, controller)


@lru_cache(maxsize=32)
def _horizon(params: Params, scenario: ManipulationSetup, controller: str, compiled: bool):
    loop = closed_loop(params, scenario, controller)
    sim = loop.step.mapaccum(f"horizon_{controller}", scenario.steps)
    if compiled:
        from climbot.runtime.compiled import compile_function
        sim = compile_function(sim)
    return sim


@lru_cache(maxsize=32)
def _outputs(params: Params, scenario: ManipulationSetup, controller: str, compiled: bool, n: int):
    fn = closed_loop(params, scenario, controller).outputs.map(n)
    if compiled:
        from climbot.runtime.compiled import compile_function
        fn = compile_function(fn)
    return fn


@dataclass
class SimResult:
    """A simulated run: samples every `sample_every` steps, t = 0 included.

    Attributes:
        controller, scenario: what was run.
        t (n,), x (n, 30): time and closed-loop state.
        u (n, 6), qdd (n, 9), ee, ee_ref, F, F_hat (n, 3), V (n,): outputs at the samples.
        Vdot (n,): −SᵀK_D S, what Eq. 26 says dV/dt is under a constant load.
        wall_time: seconds spent integrating (excluding the build).
    """

    controller: str
    scenario: ManipulationSetup
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    qdd: np.ndarray
    ee: np.ndarray
    ee_ref: np.ndarray
    F: np.ndarray
    F_hat: np.ndarray
    V: np.ndarray
    Vdot: np.ndarray
    wall_time: float

    def tracking_error(self) -> np.ndarray:
        """End-point position error |ee − ee_ref| per sample, m."""
        return np.hypot(*(self.ee[:, :2] - self.ee_ref[:, :2]).T)

    def trajectory(self) -> Trajectory:
        """docs/model.md trajectory (step 0 = manipulation) with the load columns."""
        q, qd = self.x[:, 0:9], self.x[:, 9:18]
        hat = self.F_hat if self.controller == "adaptive" else np.full_like(self.F_hat, np.nan)
        extra = {"ee_x": self.ee[:, 0], "ee_y": self.ee[:, 1], "ee_phi": self.ee[:, 2],
                 "ee_x_ref": self.ee_ref[:, 0], "ee_y_ref": self.ee_ref[:, 1],
                 "ee_phi_ref": self.ee_ref[:, 2], "Fx": self.F[:, 0], "Fy": self.F[:, 1],
                 "Mz": self.F[:, 2], "Fx_hat": hat[:, 0], "Fy_hat": hat[:, 1],
                 "Mz_hat": hat[:, 2]}
        seg = Segment(0, PAIR, "c", PASSIVE, self.t, q, qd, self.qdd, self.u, extra=extra,
                      info={"controller": self.controller})
        return Trajectory((seg,))


def simulate(params: Params, scenario: ManipulationSetup, controller: str, compiled: bool = False
             ) -> SimResult:
    """Run one controller on the scenario from the home pose at rest."""
    params = params or Params()
    q0 = home_pose(params)
    x0 = np.concatenate([q0, np.zeros(NQ), q0, np.zeros(3)])
    n = scenario.steps
    times = scenario.dt * np.arange(n)
    sim = _horizon(params, scenario, controller, compiled)
    t0 = time.perf_counter()
    states = np.asarray(sim(x0, times.reshape(1, -1)))
    wall = time.perf_counter() - t0
    every = scenario.sample_every
    idx = np.arange(every - 1, n, every)
    xs = np.vstack([x0, states[:, idx].T])
    ts = np.concatenate([[0.0], scenario.dt * (idx + 1)])
    if not np.all(np.isfinite(xs)):
        bad = int(np.argmax(~np.all(np.isfinite(xs), axis=1)))
        raise DivergedError(f"{controller}: the closed loop diverged before t = {ts[bad]:.3f} s "
                            f"(non-finite state) with dt = {scenario.dt:g} s and mismatch "
                            f"{scenario.mismatch:g}; the feedback poles are at 50 rad/s, so "
                            f"steps above about 0.005 s diverge (default 0.001)")
    outs = _outputs(params, scenario, controller, compiled, len(ts))(xs.T, ts.reshape(1, -1))
    u, qdd, ee, ee_ref, F, F_hat, V, vdot = (np.asarray(o).T for o in outs)
    return SimResult(controller, scenario, ts, xs, u, qdd, ee, ee_ref, F, F_hat, V.ravel(),
                     vdot.ravel(), wall)


def check_convergence(params: Params, scenario: ManipulationSetup, controller: str) -> dict:
    """Largest change between dt and dt/2 at the common samples.

    Returns {"q": m or rad, "qd": m/s or rad/s, "F_hat": N or N·m, "ee": m}.
    """
    fine = replace(scenario, dt=scenario.dt / 2, sample_every=2 * scenario.sample_every)
    a = simulate(params, scenario, controller)
    b = simulate(params, fine, controller)
    d = np.abs(a.x - b.x)
    return {"q": float(d[:, 0:9].max()), "qd": float(d[:, 9:18].max()),
            "F_hat": float(d[:, 27:30].max()),
            "ee": float(np.abs(a.ee[:, :2] - b.ee[:, :2]).max())}
