"""Closed-loop control laws for tracking a climb, step by step, and the plant they drive.

During a step two grippers hold the truss and one effort may be passive.
The laws act in that step's five independent coordinates q_n: the
coordinates of the active efforts, or, when all six are active, of all but
one grasping motor (the better-conditioned one at the step's start).  The
reduced model (`SymbolicModel.reduced_function`) gives D, C, g, G and the
moving gripper's Jacobian J in them, with

    Gᵀ B u = D q̈_n + C q̇_n + g + Jᵀ F

so a law's generalised force τ_n is turned into the six efforts by
u_active = τ_n (one passive effort, u_passive = 0), or by the least
Σ(u/u_ref)² solution of Gᵀ B u = τ_n (all six active: the sharing the
optimiser's effort measure picks).  Laws, with e = q_n − q_n,ref:

  * "ctm": computed torque along the reference with PD feedback,
        τ_n = D(q_ref) q̈_ref + C(q_ref, q̇_ref) q̇_ref + g(q_ref) − K_P e − K_V ė,
    with q_ref's dependent coordinates put on the grasps by one Newton step and
    its full velocity taken as G(q_ref) q̇_n,ref (the interpolated dependent
    coordinates leave the grasps between samples by ~1e-7, which the small motor
    inertias turn into visible feedforward errors),
    K_P = ω² D0, K_V = 2ω D0 with D0 = D at the step's start (constant per step);
  * "fbl": feedback linearisation (paper Eq. 15),
        τ_n = D(q)(q̈_ref − 2ω ė − ω² e) + C(q, q̇) q̇_n + g(q);
  * "adaptive": Slotine-Li (paper Eq. 18-27) with the unknown load as parameters:
    the three masses (chassis, cylinders, pistons; a payload at the chassis
    centroid is a chassis mass error) and the moving gripper's wrench F.
        q̇_r = q̇_ref − Λe, s = q̇_n − q̇_r,
        τ_n = D(q; â) q̈_r + C(q, q̇; â) q̇_r + g(q; â) + Jᵀ F̂ − K_D s,
        d/dt (m̂, F̂) = −Γ Yᵀ s / (1 + sᵀ K_D s / P_a),   Y = [∂τ_free/∂m, Jᵀ],
    exact because the dynamics are linear in the masses.  K_D = kd D0 and
    Γ = ω_a² (Y0ᵀ D0⁻¹ Y0 + 0.01 diag(Y0ᵀ D0⁻¹ Y0))⁻¹ from the regressor at
    rest at the step's start, so each excited parameter channel adapts at
    about ω_a (the same rule as the manipulation study's Γ_F).  The normaliser
    slows the adaptation when the power sᵀ K_D s that the damping spends exceeds
    P_a (`Gains.adapt_power`, 10 W): a model error grows s slowly and stays far
    below it (at most 0.085 W on the main job's plant), while a push makes s jump
    (300-560 W after 6 N·s), and the plain gradient (P_a → ∞, paper Eq. 27) takes it for a
    model error (the chassis estimate reached −552 kg after a 6 N·s push).

The controller is a discrete law at the period dt (1 ms: a 1 kHz loop): it
reads the state at t_k, its command saturates at the actuators' effort
limits and is held for dt (zero-order hold); the adaptive estimate steps by
explicit Euler.  The climbot plant integrates the rigid-grasp forward
dynamics (KKT form) of the *plant's* parameters with classical RK4 over each
period.  Every Function takes both robots' parameters as inputs, so one build
(and one compiled library) serves every model, plant, payload and gain.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from climbot.control.laws import CONTROLLERS, Gains, feedback_linearisation, slotine_li
from climbot.model.dynamics import independent_indices, symbolic_model
from climbot.model.kinematics import EFFORT_COORDINATE, EFFORTS, MOTOR_OF, NQ
from climbot.model.params import ROBOT_FIELDS
from climbot.runtime.errors import InputError

ESTIMATED_MASSES = ("m_chassis", "m_cylinder", "m_piston")
ESTIMATED = (*ESTIMATED_MASSES, "Fx", "Fy", "Mz")
"""The adaptive law's parameters: three masses (kg) and the moving gripper's wrench
(N, N, N·m)."""
NA = len(ESTIMATED)
NX = 2 * NQ + NA
"""Closed-loop state: q (9), q̇ (9), the estimate (6; held constant by ctm and fbl)."""
NREF = 3 * NQ
"""Reference at one time: q, q̇, q̈ (9 each)."""
HOLDS = ("zoh", "continuous")
NOUT = 6 + 6 + NQ + 4
"""Per period: u applied (6), u commanded (6), plant q̈ at t_k (9), grasp reactions (4, N)."""
MASS_INDEX = [ROBOT_FIELDS.index(n) for n in ESTIMATED_MASSES]
"""Where the estimated masses sit in `RobotParams.vector()`."""


@dataclass(frozen=True)
class StepStructure:
    """What a step's Functions depend on: its pair, its passive effort ("" for all six
    active) and the effort whose coordinate is dependent (the passive one, or a grasping
    motor when all are active)."""

    pair: str
    passive: str
    dependent: str

    @property
    def independent(self) -> list[int]:
        return independent_indices(self.dependent)


def structure_for(pair: str, passive: str, q0: np.ndarray, theta: list[float]) -> StepStructure:
    """The step's structure; with all six active, the grasping motor whose elimination is
    better conditioned at q0 (largest |det A[:, (x, y, psi, phi)]|)."""
    if passive:
        return StepStructure(pair, passive, passive)
    jac = np.asarray(symbolic_model().grasp(pair).jacobian(q0, theta))
    best = max((MOTOR_OF[k] for k in pair), key=lambda m: abs(np.linalg.det(
        jac[:, [0, 1, 2, EFFORT_COORDINATE[m]]])))
    return StepStructure(pair, "", best)


def _unpack(c):
    """Constant inputs: theta_m (10), theta_p (10), u_ref (6), u_max (6), F_plant (3),
    K_P, K_V, K_D (25 each), Γ (36), ω, Λ, dt, the grasp sites of the pair (4, m), P_a
    (`Gains.adapt_power`, W)."""
    sizes = [10, 10, 6, 6, 3, 25, 25, 25, NA * NA, 1, 1, 1, 4, 1]
    parts, i = [], 0
    for n in sizes:
        parts.append(c[i:i + n])
        i += n
    th_m, th_p, u_ref, u_max, f_p, kp, kv, kd, gam, omega, lam, dt, sites, power = parts
    return (th_m, th_p, u_ref, u_max, f_p, ca.reshape(kp, 5, 5), ca.reshape(kv, 5, 5),
            ca.reshape(kd, 5, 5), ca.reshape(gam, NA, NA), omega, lam, dt, sites, power)


NC = 10 + 10 + 6 + 6 + 3 + 25 * 3 + NA * NA + 3 + 4 + 1


def pack_constants(theta_m, theta_p, u_ref, u_max, f_plant, kp, kv, kd, gamma, gains: Gains,
                   dt: float, sites) -> np.ndarray:
    """The constant input vector of the Functions (see `_unpack`).

    Long because: it packs every constant of a step's Functions into one vector, in
    `_unpack`'s order.
    """
    return np.concatenate([theta_m, theta_p, u_ref, u_max, f_plant,
                           np.asarray(kp).ravel(order="F"), np.asarray(kv).ravel(order="F"),
                           np.asarray(kd).ravel(order="F"), np.asarray(gamma).ravel(order="F"),
                           [gains.omega, gains.lam, dt], np.asarray(sites).ravel(),
                           [gains.adapt_power]]
                          ).astype(float)


def _efforts(st: StepStructure, tau_n, G, u_ref):
    """The six efforts that produce the generalised force τ_n in the independent coordinates."""
    sym = symbolic_model()
    if st.passive:
        u = ca.SX.zeros(6)
        for i, j in enumerate(j for j, n in enumerate(EFFORTS) if n != st.passive):
            u[j] = tau_n[i]
        return u
    bn = G.T @ ca.DM(sym.B)
    w = ca.diag(u_ref ** 2)
    return w @ bn.T @ ca.solve(bn @ w @ bn.T, tau_n)


@lru_cache(maxsize=None)
def control_function(st: StepStructure, controller: str) -> ca.Function:
    """law(q, qd, ahat, ref, c) -> u (saturated), u_cmd, ahat_dot (SX, built once)."""
    if controller not in CONTROLLERS:
        raise InputError(f"controller = {controller!r} is invalid: use one of "
                         f"{', '.join(CONTROLLERS)}")
    sym = symbolic_model()
    red = sym.reduced_function(st.pair, st.dependent)
    ind = st.independent
    q, qd = ca.SX.sym("q", NQ), ca.SX.sym("qd", NQ)
    ahat, ref, c = ca.SX.sym("ahat", NA), ca.SX.sym("ref", NREF), ca.SX.sym("c", NC)
    th_m, _, u_ref, u_max, _, kp, kv, kd, gam, omega, lam, _, sites, power = _unpack(c)
    q_r, v_r, a_r = ref[0:9], ref[9:18], ref[18:27]
    e, edot = q[ind] - q_r[ind], qd[ind] - v_r[ind]
    ahat_dot = ca.SX.zeros(NA)
    if controller == "ctm":
        grasp = sym.grasp(st.pair)
        dep = [i for i in range(NQ) if i not in ind]
        jac = grasp.jacobian(q_r, th_m)
        q_on = ca.SX(q_r)
        q_on[dep] = q_r[dep] - ca.solve(jac[:, dep], grasp.constraint(q_r, sites, th_m))
        v_on = red(q_on, ca.DM.zeros(NQ), th_m)[3] @ v_r[ind]
        D, C, g, _, _, _ = red(q_on, v_on, th_m)
        tau = D @ a_r[ind] + C @ v_r[ind] + g - kp @ e - kv @ edot
        G = red(q, qd, th_m)[3]
    elif controller == "fbl":
        D, C, g, G, _, _ = red(q, qd, th_m)
        tau = feedback_linearisation(D, C, g, qd[ind], a_r[ind], e, edot, omega)
    else:
        masses = ca.SX.sym("m", len(ESTIMATED_MASSES))
        theta = ca.vertcat(*[masses[MASS_INDEX.index(i)] if i in MASS_INDEX else th_m[i]
                             for i in range(len(ROBOT_FIELDS))])
        D, C, g, G, J, _ = red(q, qd, theta)
        tau, tau_free, s = slotine_li(D, C, g, J, qd[ind], v_r[ind], a_r[ind], e, edot,
                                      ahat[3:6], kd, lam)
        y_m = ca.jacobian(tau_free, masses)
        slowed = 1 / (1 + (s.T @ kd @ s) / power)
        ahat_dot = -slowed * (gam @ (ca.horzcat(y_m, J.T).T @ s))
        subst = lambda expr: ca.substitute(expr, masses, ahat[0:3])  # noqa: E731
        tau, ahat_dot, G = subst(tau), subst(ahat_dot), subst(G)
    u_cmd = _efforts(st, tau, G, u_ref)
    u = ca.fmin(ca.fmax(u_cmd, -u_max), u_max)
    return ca.Function(f"law_{controller}_{st.pair}_{st.passive or 'all'}_{st.dependent}",
                       [q, qd, ahat, ref, c], [u, u_cmd, ahat_dot],
                       ["q", "qd", "ahat", "ref", "c"], ["u", "u_cmd", "ahat_dot"])


@lru_cache(maxsize=None)
def plant_function(pair: str, dependent: str) -> ca.Function:
    """plant(q, qd, u, c) -> q_next, qd_next, qdd (at the start), lam (4, N): RK4 over dt
    with u held, on the rigid-grasp dynamics of the plant's parameters theta_p.

    Every stage solves the equations in the step's independent coordinates
    (`dependent` names the eliminated coordinate's effort: the forward dynamics'
    partitioned form, the KKT system's q̈ at half its work).  The reactions at the
    first stage come from the dependent rows of the equations of motion,
    A[:, dep]ᵀ λ = (M q̈ + h − B u + J_eeᵀ F)[dep], as the inverse dynamics find them."""
    sym = symbolic_model()
    part = sym.forward_dynamics_function(pair, dependent)
    q, qd, u, c = ca.SX.sym("q", NQ), ca.SX.sym("qd", NQ), ca.SX.sym("u", 6), ca.SX.sym("c", NC)
    _, th_p, _, _, f_p, *_, dt, _, _ = _unpack(c)
    acc = lambda qq, vv: part(qq, vv, u, f_p, th_p)  # noqa: E731
    a1 = acc(q, qd)
    dep = [i for i in range(NQ) if i not in independent_indices(dependent)]
    moving = next(k for k in "abc" if k not in pair)
    jee = sym.end_effector(moving)(q, qd, th_p)[1]
    rows = sym.generalised_force(q, qd, a1, th_p) - ca.DM(sym.B) @ u + jee.T @ f_p
    lam = ca.solve(sym.grasp(pair).jacobian(q, th_p)[:, dep].T, rows[dep])
    k1q, k1v = qd, a1
    k2q, k2v = qd + dt / 2 * k1v, acc(q + dt / 2 * k1q, qd + dt / 2 * k1v)
    k3q, k3v = qd + dt / 2 * k2v, acc(q + dt / 2 * k2q, qd + dt / 2 * k2v)
    k4q, k4v = qd + dt * k3v, acc(q + dt * k3q, qd + dt * k3v)
    q_next = q + dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
    qd_next = qd + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return ca.Function(f"plant_{pair}_{dependent}", [q, qd, u, c], [q_next, qd_next, a1, lam],
                       ["q", "qd", "u", "c"], ["q_next", "qd_next", "qdd", "lam"])


@lru_cache(maxsize=None)
def loop_function(st: StepStructure, controller: str, hold: str) -> ca.Function:
    """One control period, law and plant: (x, ref, c, w) -> x_next, out (NOUT).

    ref (81) is the reference at t_k, t_k + dt/2 and t_k + dt.  w (18) is the
    measurement's error over the period: the law reads q + w[:9] and q̇ + w[9:] (m or
    rad, m/s or rad/s; zeros for a perfect sensor), the plant integrates the true state.
    With hold "zoh" the law is evaluated at t_k and its command held (the estimate steps
    by Euler); with "continuous" it is evaluated at every RK4 stage, with the reference
    at the stage's time and the same w, and the estimate is integrated with the state (no
    hold: the limit dt → 0 of a digital loop, what the plant-equals-model check uses)."""
    if hold not in HOLDS:
        raise InputError(f"hold = {hold!r} is invalid: use one of {', '.join(HOLDS)}")
    law, plant = control_function(st, controller), plant_function(st.pair, st.dependent)
    x, ref, c = ca.SX.sym("x", NX), ca.SX.sym("ref", 3 * NREF), ca.SX.sym("c", NC)
    w = ca.SX.sym("w", 2 * NQ)
    q, qd, ahat = x[0:9], x[9:18], x[18:]
    dt = _unpack(c)[11]
    u, u_cmd, ahat_dot = law(q + w[:NQ], qd + w[NQ:], ahat, ref[:NREF], c)
    q_next, qd_next, qdd, lam = plant(q, qd, u, c)
    if hold == "zoh":
        x_next = ca.vertcat(q_next, qd_next, ahat + dt * ahat_dot)
    else:
        fd = symbolic_model().forward_dynamics_function(st.pair, st.dependent)
        th_p, f_p = _unpack(c)[1], _unpack(c)[4]

        def rhs(xx, r):
            uu, _, ad = law(xx[0:9] + w[:NQ], xx[9:18] + w[NQ:], xx[18:], r, c)
            return ca.vertcat(xx[9:18], fd(xx[0:9], xx[9:18], uu, f_p, th_p), ad)
        r0, rm, r1 = ref[:NREF], ref[NREF:2 * NREF], ref[2 * NREF:]
        k1 = rhs(x, r0)
        k2 = rhs(x + dt / 2 * k1, rm)
        k3 = rhs(x + dt / 2 * k2, rm)
        k4 = rhs(x + dt * k3, r1)
        x_next = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(f"loop_{hold}_{controller}_{st.pair}_{st.passive or 'all'}_"
                       f"{st.dependent}", [x, ref, c, w],
                       [x_next, ca.vertcat(u, u_cmd, qdd, lam)],
                       ["x", "ref", "c", "w"], ["x_next", "out"])


CHUNKS = (100, 10, 1)
"""Control periods per call of the horizon Functions, largest first (0.1 s at 1 kHz)."""


@lru_cache(maxsize=None)
def horizon_functions(st: StepStructure, controller: str, hold: str, compiled: bool) -> dict:
    """{periods: Function (x0, refs, c, w) -> X, OUT} for each of CHUNKS (`mapaccum`s of the
    loop), compiled or not."""
    loop = loop_function(st, controller, hold)
    out = {n: loop.mapaccum(f"{loop.name()}_x{n}", n) if n > 1 else loop for n in CHUNKS}
    if compiled:
        from climbot.runtime.compiled import compile_function
        out = {n: compile_function(f) for n, f in out.items()}
    return out


@lru_cache(maxsize=None)
def regressor_function(st: StepStructure) -> ca.Function:
    """regressor(q, theta) -> D (5x5), Y0 (5 x NA): the adaptive law's regressor at rest."""
    sym = symbolic_model()
    red = sym.reduced_function(st.pair, st.dependent)
    q, theta = ca.SX.sym("q", NQ), ca.SX.sym("theta", len(ROBOT_FIELDS))
    masses = ca.SX.sym("m", len(ESTIMATED_MASSES))
    th = ca.vertcat(*[masses[MASS_INDEX.index(i)] if i in MASS_INDEX else theta[i]
                      for i in range(len(ROBOT_FIELDS))])
    D, _, g, _, J, _ = red(q, ca.DM.zeros(NQ), th)
    y = ca.horzcat(ca.jacobian(g, masses), J.T)
    y = ca.substitute(y, masses, theta[MASS_INDEX])
    D = ca.substitute(D, masses, theta[MASS_INDEX])
    return ca.Function(f"regressor_{st.pair}_{st.dependent}", [q, theta], [D, y])


def step_gains(st: StepStructure, q0: np.ndarray, theta_m: list[float], gains: Gains) -> tuple:
    """K_P, K_V, K_D and Γ of a step from the model at its start pose q0 (at rest)."""
    D0, y0 = (np.asarray(v) for v in regressor_function(st)(q0, theta_m))
    kp, kv, kd = gains.omega ** 2 * D0, 2 * gains.omega * D0, gains.kd * D0
    gram = y0.T @ np.linalg.solve(D0, y0)
    gamma = gains.adapt_omega ** 2 * np.linalg.inv(gram + 0.01 * np.diag(np.diag(gram)))
    return kp, kv, kd, gamma
