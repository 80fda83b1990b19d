"""Model-predictive control of one step: re-plan from the measured state at a fixed rate.

The MPC's model is climbot's rigid-grasp dynamics of the model's parameters θ
(`SymbolicModel.forward_dynamics_function` in the step's partitioned form),
over N stages of length Δ = 1 / rate, integrated by one classical RK4 step per
stage.  Its state is
x = (q, q̇, u_a) (18 + nu): the active efforts u_a (five, or six when none is
passive) are states, and their rates v = u̇_a the controls, held over each
stage (a first-order hold of the efforts).

Objective over the horizon t_k + jΔ, j = 0..N (times in s, SI units):

    Σ_{j=1..N} w_j ‖(x_j − x_ref,j) / σ‖² + w_v Σ_j ‖v_j / v_max‖²

with σ = (σ_q, σ_v, rating / √w_u) per coordinate (m or rad, m/s or rad/s, N or
N·m), x_ref the plan (its quintic reference and its efforts, linearly
interpolated), w_j = 1 up to the step's end, 0 past it and TERMINAL_WEIGHT at
its last node, and w_v = RATE_WEIGHT a regularisation.  Constraints,
as the OCP's: |u| ≤ the effort limits and |u̇| ≤ their rate limits; the
speed limits on every joint; the strokes and motor ranges, the held grippers'
reactions within their sites' limits (`reaction_function`), and, where the plan brings
the limbs near, the limb gap (`separation_function`), at every node j ≥ 1.
The strokes and ranges lie a third of the plan's margin inside the hardware's
stops (`STOP_INSET`), so the rest of the margin is room to recover from a
disturbance.  A bound that the coasting prediction (the previous rates kept)
violates is relaxed to it for that solve (`assembly_function`): after a push
that makes a violation unavoidable, the QP stays feasible and steers back.

Solvers (`MpcOptions.solver`):
  * "rti": a real-time iteration (multiple shooting).  The previous solution,
    shifted one stage, with the measured state at node 0, is the linearisation
    point: x_{j+1} = Φ_j x_j + Γ_j v_j + d_j, with Φ_j, Γ_j RK4's linear map of
    the Jacobian at the stage's Euler midpoint (its Taylor series to 4th order,
    exact for linear dynamics) and d_j the nonlinear RK4 step's gap.  One
    structure-exploiting QP (HPIPM, Riccati-based interior point) gives the
    step; `assembly_function` builds all its data in one compiled call.  The
    QP's states are the 10 + nu that the grasps leave free (z = the independent
    coordinates, their speeds and the efforts: `manifold_function`), not the
    18 + nu of x: the linearisation points are put on the grasps (at the mean of
    the step's readings of the held grippers), and a step δx_j = T_j δz_j keeps
    them to first order.  HPIPM's Riccati recursion costs about the cube of the
    states: 0.67 against 1.14 ms a solve at 200 Hz on the main job's cycle, for
    0.07 ms more of data.
  * "ipopt": IPOPT solves the same multiple-shooting NLP to convergence from the
    shifted solution (limited-memory Hessian): the reference.  Its bounds are hard
    (no relaxation), so after a push it can be infeasible where "rti" is not.

Everything is built once per step structure and horizon (lru_cache, and
compiled with gcc when asked).  Nothing here reads a clock except to record
each solve's wall time: the result of a solve does not depend on it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from climbot.model.closure import dependent_indices
from climbot.model.dynamics import independent_indices, symbolic_model
from climbot.model.kinematics import EFFORT_COORDINATE, EFFORTS, NQ
from climbot.model.params import LIMBS
from climbot.runtime.errors import InputError

MPC_SOLVERS = ("rti", "ipopt")
"""How each MPC period is solved: one QP (real-time iteration) or IPOPT to convergence."""
MPC_INNER = ("adaptive", "ctm")
"""The laws that can track the MPC's prediction in the 1 kHz loop, the default first."""
MAX_RATE = 1000.0
"""Hz: the MPC rate cannot exceed the 1 kHz inner loop's (it runs once per inner period
at most)."""
QP_RETRY = {"iter_max": 200, "mode": "robust"}
"""A QP that QP_OPTIONS does not solve is solved again from scratch with these (HPIPM's
most careful mode); only if that fails too is the solve a failure.  Retries are
counted."""
QP_TOLERANCE = 1e-4
"""HPIPM's exit tolerance on the duality measure (complementarity) of the scaled QP, its
"speed_abs" mode's only exit test (the mode's default is 1e-8).  A real-time iteration
takes one QP step of an NLP whose linearisation is itself approximate: at 1e-4 the QP
takes 3 iterations instead of 4 at 200 Hz, and the flown cycle is the same to 0.1 µm."""
QP_OPTIONS = {"iter_max": 50, "mode": "speed_abs", "res_m_max": QP_TOLERANCE}
"""HPIPM's options: 50 interior-point iterations at most, in its fastest mode (absolute
tolerances, fewer residual evaluations per iteration).  On the main job's first step the
QP took 1.52 ms a solve in "speed_abs", 1.92 in "speed" and 2.19 in "balance".  "speed"
stalled at its iteration limit on one QP of the fourth step that "balance" solves in 7
iterations and "speed_abs" in 6; a QP that fails is solved again with QP_RETRY."""


@dataclass(frozen=True)
class MpcOptions:
    """Options of the model-predictive controller (`climbot track --controller mpc`).

    Attributes:
        rate: MPC solves per second, Hz; the stage length is 1 / rate, s.
        horizon: stages N of the prediction (N / rate seconds ahead).
        solver: "rti" (one HPIPM QP per period) or "ipopt" (re-solved to convergence).
        sigma_q: position error that costs as much as one rating of effort, m or rad.
        sigma_v: velocity error of the same cost, m/s or rad/s.
        effort_weight: w_u, the weight of (u − u_ref) in ratings.
        rate_limits: hold |u̇| within the actuators' rate limits, as the plan does.  Off,
            the rates are bounded at RATE_FREE times them (the laws know no rate limit,
            and neither plant enforces one).
        inner: the law that tracks the prediction in the 1 kHz loop: "adaptive" (it learns
            the masses the model lacks, and corrects the feed-forward the MPC's model gets
            wrong) or "ctm" (computed torque of the model: exact when the plant is the
            model).
        estimate: each step's MPC plans with the adaptive inner law's mass estimates
            (chassis, cylinders, pistons) in θ, as learnt up to the step's start, and holds
            them over the step.  (Updated at every solve, the estimates and the plan
            drive each other: on docs/commands/track.md's robustness grid that climbed
            at 8 of 16 points, and at 10 with the estimates low-passed at 0.3 s; held per
            step it climbs at 10 too, with fewer solver failures.)
        grip_margin: the fraction of each held gripper's hold that the MPC keeps in
            reserve: it bounds the reactions it predicts at (1 − grip_margin) times the
            limits, because the flown reactions exceed the predicted ones by what the
            prediction misses (the inner law's corrections, the motion between nodes).
        compiled: compile the MPC's Functions with gcc (cached on disk).
    """

    rate: float = 100.0
    horizon: int = 20
    solver: str = "rti"
    sigma_q: float = 1e-4
    sigma_v: float = 1e-3
    effort_weight: float = 1.0
    rate_limits: bool = True
    inner: str = "adaptive"
    estimate: bool = False
    grip_margin: float = 0.02
    compiled: bool = True

    def __post_init__(self):
        if not (isinstance(self.rate, (int, float)) and math.isfinite(self.rate)
                and 0 < self.rate <= MAX_RATE):
            raise InputError(f"mpc_rate = {self.rate!r} Hz is invalid: use a rate in "
                             f"(0, {MAX_RATE:g}] Hz (the inner loop's period bounds it)",
                             "mpc_rate")
        if not (isinstance(self.horizon, int) and 2 <= self.horizon <= 200):
            raise InputError(f"mpc_horizon = {self.horizon!r} is invalid: use an integer "
                             f"number of stages in [2, 200]", "mpc_horizon")
        if self.solver not in MPC_SOLVERS:
            raise InputError(f"mpc_solver = {self.solver!r} is invalid: use one of "
                             f"{', '.join(MPC_SOLVERS)}", "mpc_solver")
        if self.inner not in MPC_INNER:
            raise InputError(f"mpc_inner = {self.inner!r} is invalid: use one of "
                             f"{', '.join(MPC_INNER)}", "mpc_inner")
        if self.estimate and self.inner != "adaptive":
            raise InputError(f"mpc_inner = {self.inner!r} cannot estimate the masses: "
                             f"--estimate needs mpc_inner = adaptive", "mpc_inner")
        if not (isinstance(self.grip_margin, (int, float)) and 0 <= self.grip_margin < 1):
            raise InputError(f"mpc_grip_margin = {self.grip_margin!r} is invalid: use a "
                             f"fraction of the grippers' hold in [0, 1)", "mpc_grip_margin")
        for name in ("sigma_q", "sigma_v", "effort_weight"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"MpcOptions.{name} = {value!r} is invalid: it must be > 0")


@dataclass(frozen=True)
class MpcStructure:
    """What the MPC's Functions of a step depend on: the grasping pair, the effort whose
    coordinate is dependent (the passive one, or a grasping motor when all are active)
    and the passive effort ("" for none)."""

    pair: str
    dependent: str
    passive: str

    @property
    def active(self) -> list[int]:
        """Indices in EFFORTS of the MPC's controls."""
        return [j for j, n in enumerate(EFFORTS) if n != self.passive]

    @property
    def independent(self) -> list[int]:
        """Indices in q of z's positions (the coordinates of the efforts but the
        dependent one)."""
        return independent_indices(self.dependent)


def _acceleration(st: MpcStructure):
    """SX q, qd, u_a, theta and q̈ (9) of the step's rigid-grasp dynamics, no wrench."""
    sym = symbolic_model()
    fd = sym.forward_dynamics_function(st.pair, st.dependent)
    q, qd = ca.SX.sym("q", NQ), ca.SX.sym("qd", NQ)
    ua, theta = ca.SX.sym("u", len(st.active)), ca.SX.sym("theta", 10)
    u6 = ca.SX.zeros(len(EFFORTS))
    for i, j in enumerate(st.active):
        u6[j] = ua[i]
    return q, qd, ua, theta, fd(q, qd, u6, ca.DM.zeros(3), theta)


def _maybe_compiled(f: ca.Function, compiled: bool) -> ca.Function:
    if not compiled:
        return f
    from climbot.runtime.compiled import compile_function
    return compile_function(f)


def _augmented(st: MpcStructure):
    """SX x = (q, q̇, u_a) (18 + nu), v = du_a/dt (nu), theta and ẋ = (q̇, q̈, v): the
    efforts are states and their rates the controls (a first-order hold of the efforts)."""
    q, qd, ua, theta, qdd = _acceleration(st)
    v = ca.SX.sym("v", len(st.active))
    return ca.vertcat(q, qd, ua), v, theta, ca.vertcat(qd, qdd, v), qdd


@lru_cache(maxsize=None)
def step_function(st: MpcStructure, compiled: bool) -> ca.Function:
    """rk4(x, v, theta, h) -> x_next (18 + nu), qdd (9, at x): one RK4 step of h seconds
    with the effort rates v held (the efforts ramp linearly)."""
    x, v, theta, xdot, qdd = _augmented(st)
    rhs = ca.Function("rhs", [x, v, theta], [xdot, qdd])
    h = ca.SX.sym("h")
    k1, a1 = rhs(x, v, theta)
    k2 = rhs(x + h / 2 * k1, v, theta)[0]
    k3 = rhs(x + h / 2 * k2, v, theta)[0]
    k4 = rhs(x + h * k3, v, theta)[0]
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    fn = ca.Function(f"mpc_rk4_{st.pair}_{st.dependent}_{st.passive or 'all'}",
                     [x, v, theta, h], [x_next, a1], ["x", "v", "theta", "h"],
                     ["x_next", "qdd"])
    return _maybe_compiled(fn, compiled)


@lru_cache(maxsize=None)
def rollout_function(st: MpcStructure, n: int, compiled: bool) -> ca.Function:
    """rollout(x0, V (nu x n), theta, h) -> X (18 + nu x n) at the ends of n RK4 steps,
    QDD (9 x n) at their starts."""
    step = step_function(st, False)
    fn = step.mapaccum(f"{step.name()}_roll{n}", n, [0], [0])
    return _maybe_compiled(fn, compiled)


@lru_cache(maxsize=None)
def sensitivity_function(st: MpcStructure, n: int, compiled: bool) -> ca.Function:
    """sens(X (nx x n), V (nu x n), theta, h) -> X_next (nx x n), A (nx x nx·n),
    B (nx x nu·n), nx = 18 + nu: per stage, the RK4 step from the stage's start and the
    linear map of (δx, δv) over it, Φ = Σ_{k≤4} (hF)^k / k!, Γ = h Σ_{k≤3} (hF)^k / (k+1)!
    ∂f/∂v, with F = ∂f/∂x at the Euler midpoint x + h/2 f(x): RK4's exact linear map when
    f is linear, and within O(h²) of it otherwise (at the stage's start, O(h): 15 % off
    on an entry of a fast stage where the midpoint is 1 % off)."""
    x, v, theta, xdot, _ = _augmented(st)
    h = ca.SX.sym("h")
    nx = x.shape[0]
    jac = ca.Function("linearised", [x, v, theta],
                      [ca.jacobian(xdot, x), ca.jacobian(xdot, v), xdot])
    k1 = jac(x, v, theta)[2]
    fx, fv, _ = jac(x + h / 2 * k1, v, theta)
    hf = h * fx
    p2 = hf @ hf
    p3 = p2 @ hf
    phi = ca.SX.eye(nx) + hf + p2 / 2 + p3 / 6 + p3 @ hf / 24
    gam = h * (ca.SX.eye(nx) + hf / 2 + p2 / 6 + p3 / 24) @ fv
    x_next = step_function(st, False)(x, v, theta, h)[0]
    stage = ca.Function("stage", [x, v, theta, h], [x_next, phi, gam])
    fn = stage.map(f"mpc_sens_{st.pair}_{st.dependent}_{st.passive or 'all'}_{n}", "serial", n,
                   [2, 3], [])
    return _maybe_compiled(fn, compiled)


@lru_cache(maxsize=None)
def reaction_function(st: MpcStructure) -> ca.Function:
    """reaction(x, theta) -> lam (4: the held grippers' R_x, R_y, N, in the pair's
    order), C (4 x nx, its Jacobian in x): the grasp reactions that the state and its
    efforts ask for, from the dependent rows of the equations of motion as the plant's
    (`climbot.control.tracking.plant_function`) finds them."""
    sym = symbolic_model()
    q, qd, ua, theta, qdd = _acceleration(st)
    u6 = ca.SX.zeros(len(EFFORTS))
    for i, j in enumerate(st.active):
        u6[j] = ua[i]
    dep = dependent_indices(st.dependent)
    rows = sym.generalised_force(q, qd, qdd, theta) - ca.DM(sym.B) @ u6
    lam = ca.solve(sym.grasp(st.pair).jacobian(q, theta)[:, dep].T, rows[dep])
    x = ca.vertcat(q, qd, ua)
    return ca.Function(f"mpc_reaction_{st.pair}_{st.dependent}_{st.passive or 'all'}",
                       [x, theta], [lam, ca.jacobian(lam, x)])


@lru_cache(maxsize=None)
def manifold_function(st: MpcStructure) -> ca.Function:
    """manifold(x, theta, anchors (4: the held grippers' sites, x and y each, m)) -> x on
    the grasps, T (nx x nz, nz = 10 + nu).

    x on the grasps: its dependent coordinates moved by one Newton step onto the sites
    (A[:, dependent] δq_D = −φ(q)) and their speeds set by A q̇ = 0, with A the pair's
    grasp Jacobian (4 x 9).  From a point within ε of the grasps this leaves O(ε²).
    A linearisation point of the reduced QP (`assembly_function`) must hold the grasps:
    its states cannot move off them, so a gap off them would never close.  The sites are
    where the step's readings put the grippers (`StepMpc._sites`), not the plan's:
    MuJoCo's grasps are soft, and anchored at the plan's sites the MPC missed grasps by
    1.2 mm at 3 grid points.

    T: a basis of the states that keep the grasps to first order, δx = T δz, in
    z = (q_I, q̇_I, u_a), the independent coordinates (`MpcStructure.independent`), their
    speeds and the efforts.  With G(q) the grasps' null basis of climbot's reduced model
    (`SymbolicModel.reduced_function`: q̇ = G q̇_I, identity rows at the independent
    coordinates, through A[:, dependent]⁻¹, whose determinant the OCP's singularity
    margin keeps from zero): δq = G δq_I and δq̇ = G δq̇_I + ∂(G q̇_I)/∂q G δq_I.  T's
    rows of z are the identity.  The speeds and T are taken at the projected positions."""
    sym = symbolic_model()
    nu = len(st.active)
    nx, nz = 2 * NQ + nu, NZ_MOTION + nu
    x, theta, anchors = ca.SX.sym("x", nx), ca.SX.sym("theta", 10), ca.SX.sym("anchors", 4)
    ind, dep = st.independent, dependent_indices(st.dependent)
    ni = len(ind)
    grasp = sym.grasp(st.pair)
    q0 = x[:NQ]
    q = ca.SX(q0)
    q[dep] = q0[dep] - ca.solve(grasp.jacobian(q0, theta)[:, dep],
                                grasp.constraint(q0, anchors, theta))
    qs, qdi = ca.SX.sym("q", NQ), ca.SX.sym("qd_ind", ni)
    basis = sym.reduced_function(st.pair, st.dependent)(qs, ca.SX.zeros(NQ), theta)[3]
    speeds = ca.Function("speeds", [qs, qdi, theta],
                         [basis, ca.jacobian(basis @ qdi, qs) @ basis])
    g, dg = speeds(q, x[NQ:2 * NQ][ind], theta)
    t = ca.SX.zeros(nx, nz)
    t[:NQ, :ni] = g
    t[NQ:2 * NQ, :ni] = dg
    t[NQ:2 * NQ, ni:NZ_MOTION] = g
    t[2 * NQ:, NZ_MOTION:] = ca.SX.eye(nu)
    x_on = ca.vertcat(q, g @ x[NQ:2 * NQ][ind], x[2 * NQ:])
    return ca.Function(f"mpc_manifold_{st.pair}_{st.dependent}_{st.passive or 'all'}",
                       [x, theta, anchors], [x_on, ca.densify(t)])


def reduced_indices(st: MpcStructure) -> list[int]:
    """Indices in x = (q, q̇, u_a) of z = (q_I, q̇_I, u_a) (`manifold_function`)."""
    ind = st.independent
    return ind + [NQ + i for i in ind] + list(range(2 * NQ, 2 * NQ + len(st.active)))


def dependent_states(st: MpcStructure) -> list[int]:
    """Indices in x of the states that z leaves out: the dependent coordinates and their
    speeds, which the grasps fix (`manifold_function`)."""
    free = reduced_indices(st)
    return [i for i in range(2 * NQ + len(st.active)) if i not in free]


def dependent_bounded(st: MpcStructure) -> list[int]:
    """Indices in x of the bounded dependent coordinates: the dependent effort's
    coordinate (a stroke or a motor range) and its speed.  (The chassis' x, y, psi are
    free.)"""
    c = EFFORT_COORDINATE[st.dependent]
    return [c, NQ + c]


@lru_cache(maxsize=None)
def separation_function(st: MpcStructure) -> ca.Function:
    """separation(x, theta) -> d (NSEP: the distances between the moving limb's axis and
    each held limb's, chassis vertex to gripper, in `climbot.model.collision.LIMB_PAIRS`'
    order, m), D (NSEP x nx, its Jacobian in x): what the OCP's separating lines keep at
    least the limb gap.  (The held limbs' axes end at fixed grippers: the flown run is
    checked for them, as for every pair.)"""
    from climbot.model.collision import LIMB_PAIRS, segment_distance_sx
    moving = next(k for k in LIMBS if k not in st.pair)
    sym = symbolic_model()
    nx = 2 * NQ + len(st.active)
    x, theta = ca.SX.sym("x", nx), ca.SX.sym("theta", 10)
    vert, grip = sym.vertices(x[:NQ], theta), sym.grippers(x[:NQ], theta)
    axis = {k: (vert[:, i], grip[:, i]) for i, k in enumerate(LIMBS)}
    d = ca.vertcat(*[segment_distance_sx(*axis[i], *axis[j]) for i, j in LIMB_PAIRS
                     if moving in (i, j)])
    return ca.Function(f"mpc_separation_{st.pair}_{st.dependent}_{st.passive or 'all'}",
                       [x, theta], [d, ca.jacobian(d, x)])


def limb_gap_of(collision) -> float | None:
    """The limb gap an MPC keeps (m), from the model's `CollisionModel`: None when the OCP
    does not keep limbs apart (collisions off, or limbs in different planes)."""
    return collision.limb_gap if collision.limbs_kept_apart else None


def keeps_limbs_apart(st: MpcStructure, seg, theta, limb_gap: float | None) -> bool:
    """Whether the step's MPC keeps its limbs apart: a limb gap is given and the plan's
    moving limb comes within SEP_WATCH of it at a sample (elsewhere no disturbance this
    MPC survives brings the limbs together, and the rows would cost every solve)."""
    if limb_gap is None:
        return False
    nx = 2 * NQ + len(st.active)
    q = np.asarray(seg.q, float)
    x = np.hstack([q, np.zeros((len(q), nx - NQ))])
    d = np.asarray(separation_function(st).map(len(q))(x.T, theta)[0])
    return bool(d.min() < limb_gap + SEP_WATCH)


@dataclass
class MpcSolve:
    """One MPC solve.

    Attributes:
        X: (N+1, 18 + nu) predicted states (q, q̇, u_a) at the nodes, from the measured one.
        V: (N, nu) effort rates of the stages, N/s and N·m/s.
        wall: s spent in the solve (builds excluded).
        iterations: HPIPM (rti) or IPOPT iterations.
        status: "ok", or the solver's status when it failed.
    """

    X: np.ndarray
    V: np.ndarray
    wall: float
    iterations: int
    status: str


class StepMpc:
    """The MPC of one step: its reference, limits and Functions, and the previous solution
    it warm-starts from (multiple shooting: the nodes' states and the stages' rates).

    Args:
        st: the step's structure.
        seg: the plan's step (`climbot.model.trajectory.Segment`): its quintic
            `Reference` (q, q̇, q̈ at any time) and its efforts at its samples.
        theta: the MPC's robot parameters (the model's), `RobotParams.vector()`.
        limits: the model's `Limits` (efforts and their rates, stops, speeds).
        opts: the MPC's options.
        period: the stage length, s (default 1 / opts.rate; a tracked run passes the whole
            number of control periods nearest it).
        grip_max: (4,) the held grippers' largest |R_x|, |R_y| (N, in the pair's order,
            `Grippers.limits_xy` at their sites); None: unlimited.
        limb_gap: the least distance between two limb axes at every node, m (the OCP's,
            `limb_gap_of`); None: the limbs are not kept apart.  Only a step whose plan
            comes near it keeps them apart (`keeps_limbs_apart`).
    """

    def __init__(self, st: MpcStructure, seg, theta, limits, opts: MpcOptions,
                 period: float | None = None, grip_max=None, limb_gap: float | None = None):
        from climbot.control.reference import Reference
        from climbot.model.kinematics import joint_bounds
        self.st, self.ref, self.opts = st, Reference.of(seg), opts
        self.theta = np.asarray(theta, float)
        self.theta0 = self.theta.copy()
        self.plan_t, self.plan_u = np.asarray(seg.t, float), np.asarray(seg.u, float)
        self._plan, self._ratings = seg, np.asarray(limits.ratings(), float)
        act = st.active
        self.n, self.nu = opts.horizon, len(act)
        self.nx = 2 * NQ + self.nu
        self.dt = 1.0 / opts.rate if period is None else float(period)
        lo, hi = joint_bounds(limits, margin=False)
        inset = limits.margin * STOP_INSET
        lo, hi = lo + inset, hi - inset
        vmax = limits.speed_limits()
        free = ~np.isfinite(hi)
        lo[free], hi[free] = -FREE_BOUND[0], FREE_BOUND[0]
        vmax = np.where(np.isfinite(vmax), vmax, FREE_BOUND[1])
        u_max = np.asarray(limits.effort_limits(), float)[act]
        self.x_lo, self.x_hi = np.r_[lo, -vmax, -u_max], np.r_[hi, vmax, u_max]
        self.grip_max = np.full(NG, UNLIMITED_GRIP) if grip_max is None else np.asarray(
            grip_max, float)
        self.rate_max = np.asarray(limits.rate_limits(), float)[act] * (
            1.0 if opts.rate_limits else RATE_FREE)
        rating = np.asarray(limits.ratings(), float)[act]
        self.sigma = np.r_[np.full(NQ, opts.sigma_q), np.full(NQ, opts.sigma_v),
                           rating / math.sqrt(opts.effort_weight)]
        self.X_prev: np.ndarray | None = None
        self.V_prev: np.ndarray | None = None
        self.t_prev = math.nan
        self.sep_min = -SEP_FAR if limb_gap is None else float(limb_gap)
        self.separated = keeps_limbs_apart(st, seg, self.theta, limb_gap)
        nsep = NSEP if self.separated else 0
        self.relaxed = self.relaxed_grip = self.relaxed_sep = 0.0
        self.retries = 0
        # the held grippers' sites the QP's nodes are put back on are the mean of where
        # the step's readings put them: the grasps are rigid, so the sites are constants
        # of the step (MuJoCo's soft grasps move them by about 1e-9 m), and the mean of n
        # noisy readings errs by 1/√n of one's
        self._sites, self._readings = np.zeros(2 * len(st.pair)), 0
        if opts.solver == "rti":
            nz = NZ_MOTION + self.nu
            self._qp, self._layout = _qp_solver(self.n, nz, self.nu, nsep=nsep)
            self._qp_robust = _qp_solver(self.n, nz, self.nu, True, nsep)[0]
            self._assemble = assembly_function(st, self.n, opts.compiled, self.separated)
            self._expand = expansion_function(st, self.n, opts.compiled)
        else:
            self._nlp = _nlp_solver(st, self.n, self.separated)

    def set_masses(self, masses) -> None:
        """Plan with these masses (kg: chassis, cylinder, piston; each at least
        MASS_FLOOR of the model's) in place of the model's.

        The plan's efforts, which the MPC starts its first solve from and weighs its
        efforts against, move with them: each sample's by what the inverse dynamics of
        the plan's motion there gains from the model's masses to these.  Started from the
        model's efforts, a heavier robot's first prediction sags under them, and the inner
        law tracks the sag."""
        from climbot.control.tracking import MASS_INDEX
        floor = MASS_FLOOR * self.theta0[MASS_INDEX]
        self.theta = self.theta0.copy()
        self.theta[MASS_INDEX] = np.maximum(np.asarray(masses, float), floor)
        seg, n = self._plan, len(self.plan_t)
        inverse = _inverse_dynamics_map(self.st.pair, self.st.passive, n)
        motion = (np.asarray(seg.q, float).T, np.asarray(seg.qd, float).T,
                  np.asarray(seg.qdd, float).T, np.zeros((3, n)))
        u_ref = np.tile(self._ratings[:, None], n)
        shift = (np.asarray(inverse(*motion, np.tile(self.theta[:, None], n), u_ref)[0])
                 - np.asarray(inverse(*motion, np.tile(self.theta0[:, None], n), u_ref)[0]))
        self.plan_u = np.asarray(seg.u, float) + shift.T

    def targets(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """x_ref (N+1, 18 + nu) at the nodes from t (s), the plan's q, q̇ and active efforts
        (linearly interpolated; past the end, the end's), and the nodes' weights (node 0,
        the measurement, has none): 1 up to the step's end and 0 past it (a shrinking
        horizon: the grasp switches there), TERMINAL_WEIGHT at the last node at or before
        the end, or at node 1 when the end comes within the first stage.  A horizon that
        ends before the step's has no terminal weight."""
        times = t + self.dt * np.arange(self.n + 1)
        q, qd, _ = self.ref.at(times)
        u = np.stack([np.interp(times, self.plan_t, self.plan_u[:, j])
                      for j in self.st.active], axis=1)
        t_end = self.plan_t[-1]
        tol = 1e-9 * max(1.0, t_end)
        weights = np.where(times <= t_end + tol, 1.0, 0.0)
        weights[0] = 0.0
        last = max(1, int(np.flatnonzero(times <= t_end + tol)[-1]))
        if last < self.n or times[-1] >= t_end - tol:
            weights[last] = TERMINAL_WEIGHT
        return np.hstack([q, qd, u]), weights

    def solve(self, t: float, x: np.ndarray) -> MpcSolve:
        """The MPC's efforts and prediction from the measured state x (18) at time t (s).
        The efforts start from the previous solve's at t (continuity: a first-order hold),
        or the plan's at the step's first solve."""
        x_ref, weights = self.targets(t)
        if self.X_prev is None:
            X_bar, V_bar = x_ref.copy(), np.diff(x_ref[:, 2 * NQ:], axis=0) / self.dt
        elif abs(t - self.t_prev - self.dt) <= 1e-9 * self.dt:
            X_bar = np.vstack([self.X_prev[1:], self.X_prev[-1:]])
            V_bar = np.vstack([self.V_prev[1:], np.zeros((1, self.nu))])
        else:
            X_bar, V_bar = self._resampled(t)
        X_bar[0, :2 * NQ] = x
        start = time.perf_counter()
        if self.opts.solver == "rti":
            X, V, iters, status = self._rti(X_bar, V_bar, x_ref, weights)
        else:
            X, V, iters, status = self._ipopt(X_bar, V_bar, x_ref, weights)
        wall = time.perf_counter() - start
        if status == "ok" and not (np.all(np.isfinite(X)) and np.all(np.isfinite(V))):
            status = "non-finite solution"
        if status == "ok":
            self.X_prev, self.V_prev, self.t_prev = X, V, t
        return MpcSolve(X, V, wall, iters, status)

    def _resampled(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The previous solution at this solve's nodes, when less than a stage has passed
        (a period cut short, at a push): the states interpolated between its nodes (the
        efforts exactly: they ramp), the rates of the stages that hold each new stage's
        start, zero past its horizon."""
        old = self.t_prev + self.dt * np.arange(self.n + 1)
        times = t + self.dt * np.arange(self.n + 1)
        X = np.column_stack([np.interp(times, old, col) for col in self.X_prev.T])
        idx = np.floor((times[:-1] - self.t_prev) / self.dt + 1e-9).astype(int)
        V = np.where((idx < self.n)[:, None], self.V_prev[np.minimum(idx, self.n - 1)], 0.0)
        return X, V

    def prediction(self, sol: MpcSolve, chunk: int, periods: int, h: float) -> np.ndarray:
        """The reference an inner loop of period h (s) tracks over the next `chunk` (at
        most `periods`, a stage's) periods: (chunk, 81), per period q, q̇, q̈ at its start,
        middle and end, from the solve's first stage (RK4 at h/2 with its effort rate
        held).  One rollout of a whole stage serves every chunk: no build in the loop."""
        fine = rollout_function(self.st, 2 * periods + 1, self.opts.compiled)
        X, QDD = fine(sol.X[0], np.tile(sol.V[0][:, None], 2 * periods + 1), self.theta, h / 2)
        X = np.vstack([sol.X[0], np.asarray(X).T[:-1]])
        half = np.hstack([X[:, :2 * NQ], np.asarray(QDD).T])[:2 * chunk + 1]
        return np.hstack([half[0:-1:2], half[1::2], half[2::2]])

    def _rti(self, X_bar, V_bar, x_ref, weights):
        lay = self._layout
        (h, g, a, lba, uba, lbx, ubx, relaxed, relaxed_grip, relaxed_sep, tangent,
         nodes, reading) = self._assemble(X_bar.T, V_bar.T, x_ref.T, weights, self.theta,
                                          self.dt, self.x_lo, self.x_hi, self.sigma,
                                          self.rate_max, self.grip_max, self.sep_min,
                                          self._sites, self._readings)
        self._sites = self._sites + np.asarray(reading).ravel()
        self._readings += 1
        self.relaxed, self.relaxed_grip = float(relaxed), float(relaxed_grip)
        self.relaxed_sep = float(relaxed_sep)
        iterations = 0
        for qp in (self._qp, self._qp_robust):
            w = qp(h=h, g=g, a=a, lba=lba, uba=uba, lbx=lbx, ubx=ubx)["x"]
            stats = qp.stats()
            iterations += int(stats.get("iter_count", 0))
            code = stats.get("return_status")
            if code == 0:
                break
            self.retries += qp is self._qp
        status = "ok" if code == 0 else f"HPIPM status {code} ({_HPIPM_STATUS.get(code, '?')})"
        X = np.vstack([X_bar[:1], np.asarray(self._expand(nodes, tangent, w, self.sigma)).T])
        return X, V_bar + np.asarray(w).ravel()[lay.v] * self.rate_max, iterations, status

    def _ipopt(self, X_bar, V_bar, x_ref, weights):
        n, nx, nu = self.n, self.nx, self.nu
        p = np.concatenate([X_bar[0], self.theta, x_ref.ravel(), weights, self.rate_max,
                            self.sigma, [self.dt]])
        nsep = NSEP if self.separated else 0
        lbg = np.tile(np.r_[np.zeros(nx), -self.grip_max / GRIP_SCALE,
                            np.full(nsep, self.sep_min / SEP_SCALE)], n)
        ubg = np.tile(np.r_[np.zeros(nx), self.grip_max / GRIP_SCALE,
                            np.full(nsep, SEP_FAR / SEP_SCALE)], n)
        w0 = np.concatenate([np.r_[V_bar[j] / self.rate_max, X_bar[j + 1] / self.sigma]
                             for j in range(n)])
        lbw = np.concatenate([np.r_[-np.ones(nu), self.x_lo / self.sigma]] * n)
        ubw = np.concatenate([np.r_[np.ones(nu), self.x_hi / self.sigma]] * n)
        sol = self._nlp(x0=w0, p=p, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
        stats = self._nlp.stats()
        w = np.asarray(sol["x"]).ravel().reshape(n, nu + nx)
        V = w[:, :nu] * self.rate_max
        X = np.vstack([X_bar[:1], w[:, nu:] * self.sigma])
        status = "ok" if stats["success"] else f"IPOPT {stats['return_status']}"
        return X, V, int(stats["iter_count"]), status


@lru_cache(maxsize=None)
def _inverse_dynamics_map(pair: str, passive: str, n: int) -> ca.Function:
    """The step's inverse dynamics (`SymbolicModel.inverse_dynamics_function`) at n
    samples at once, built once per structure and sample count."""
    return symbolic_model().inverse_dynamics_function(pair, passive or ()).map(n)


MASS_FLOOR = 0.1
"""The least mass an estimate may give the MPC's model, as a share of the model's."""
RATE_FREE = 100.0
"""With `rate_limits` off, the rates' bound in multiples of the rate limits: the QP's
scale stays the same, and no bound is reached (the push of docs/commands/track.md
needs up to 57 times the limits)."""
RELAX_SLACK = 1e-6
"""Scaled units a relaxed bound keeps beyond the coasting prediction (`_coast`)."""


TERMINAL_WEIGHT = 10.0
"""Weight of the node at the step's end (the grasp target) against the others' 1."""
STATE_FLOOR = 1e-8
"""The Hessian's weight of a node past the step's end: not 0, so that it stays positive
definite."""
RATE_WEIGHT = 1e-4
"""Weight of the effort rates, in units of their rate limits: small, a regularisation
that keeps the QP's Hessian positive definite."""
STOP_INSET = 1 / 3
"""The MPC's strokes and ranges lie this share of the plan's margin inside the stops
(1 mm or 1 mrad of the default 3): the rest of the margin is the MPC's room to recover
from a disturbance, and the inset its room for the inner loop's error."""
FREE_BOUND = (10.0, 100.0)
"""Bounds the MPC gives the chassis' free coordinates x, y, psi (m or rad, and m/s or
rad/s): never reached, and finite because HPIPM's interior point counts every bound in
its complementarity (at 1e8 it stops at its iteration limit)."""

_HPIPM_STATUS = {1: "maximum iterations", 2: "minimum step length", 3: "NaN in the solution",
                 4: "inconsistent equality constraints"}


@dataclass(frozen=True)
class QpLayout:
    """Where the horizon's QP keeps its parts.  Variables [v0, z1, v1, ..., v_{N-1}, z_N]
    (steps, scaled; z the reduced states of `manifold_function`), rows [gap0, gap1, node1,
    ..., gap_{N-1}, node_{N-1}, node_N] as HPIPM's interface expects: the gaps
    A_j z_j + B_j v_j − z_{j+1} (z0 is the measurement: no step) and at every node its rows
    C_j z_j: NG grasp reactions, NDEP dependent bounds, then nsep limb separations (NSEP in
    a separated step, else none).  The Hessian has a dense block per node's z.

    Attributes:
        v, x: (N, nu) and (N, nz) indices of the rates v_j and the states z_{j+1}.
        gap, grip: (N, nz) and (N, NG + NDEP + nsep) indices of the gap rows of stage j and
            the rows of node j + 1 (grasps, dependent bounds, then separations).
        gather: indices into [A_1..A_{N-1}, B_0..B_{N-1}, C_1..C_N (each row-major), −1]
            of the constraint matrix's nonzeros, in its column-major order.
    """

    nvar: int
    v: np.ndarray
    x: np.ndarray
    gap: np.ndarray
    grip: np.ndarray
    gather: np.ndarray
    a_sparsity: ca.Sparsity
    h_sparsity: ca.Sparsity


UNLIMITED_GRIP = 1e6
"""N: the grasp rows' bound when no gripper limits are given."""
NG = 4
"""Grasp rows per node: R_x and R_y of each held gripper."""
GRIP_SCALE = 100.0
"""N: the grasp rows' unit in the QP (their bounds are hundreds of newtons)."""
NZ_MOTION = 10
"""The QP's motion states per node: the five independent coordinates and their speeds
(the grasps fix the other four and theirs: `manifold_function`)."""
NDEP = 2
"""Rows per node that bound the dependent coordinates (`dependent_bounded`)."""
NSEP = 2
"""Separation rows per node of a separated step (`separated`): the moving limb's axis
against each held limb's."""
SEP_WATCH = 0.1
"""m: a step's MPC keeps the limbs apart when its plan brings the moving limb within this
of the limb gap.  On the main job's cycle: steps 2-4 (0.050-0.087 m against the 0.05 m
gap), not 1 and 5 (0.19 and 0.20 m).  The rows cost 8 % of a solve at 200 Hz."""
SEP_SCALE = 0.01
"""m: the separation rows' unit in the QP."""
SEP_FAR = 10.0
"""m: the separation rows' upper bound (never reached: finite for HPIPM, as FREE_BOUND),
and minus the lower one when the limbs need not be kept apart."""


@lru_cache(maxsize=None)
def _qp_solver(n: int, nx: int, nu: int, robust: bool = False, nsep: int = 0
               ) -> tuple[ca.Function, QpLayout]:
    """The HPIPM conic of the horizon's QP and its layout (nx: the QP's states per node, the
    reduced z of `manifold_function`).  (It is called with DM
    arguments: through a `BufferCall`, CasADi 3.8.2's HPIPM interface returns its
    solution on the first call only, and zeros after.)"""
    blk, nr = nu + nx, NG + NDEP + nsep
    v = np.arange(n)[:, None] * blk + np.arange(nu)[None, :]
    x = np.arange(n)[:, None] * blk + nu + np.arange(nx)[None, :]
    nvar = n * blk
    start = np.r_[0, nx + np.arange(n - 1) * (nx + nr)]
    gap = start[:, None] + np.arange(nx)[None, :]
    grip = np.vstack([start[1:, None] + nx + np.arange(nr)[None, :],
                      (nx + (n - 1) * (nx + nr) + np.arange(nr))[None, :]])
    nrows = nx + (n - 1) * (nx + nr) + nr
    j, i, k = np.meshgrid(np.arange(1, n), np.arange(nx), np.arange(nx), indexing="ij")
    rows, cols = [gap[j, i].ravel()], [x[j - 1, k].ravel()]
    src = [np.arange((n - 1) * nx * nx)]
    off = (n - 1) * nx * nx
    j, i, k = np.meshgrid(np.arange(n), np.arange(nx), np.arange(nu), indexing="ij")
    rows.append(gap[j, i].ravel())
    cols.append(v[j, k].ravel())
    src.append(off + np.arange(n * nx * nu))
    off += n * nx * nu
    j, i, k = np.meshgrid(np.arange(n), np.arange(nr), np.arange(nx), indexing="ij")
    rows.append(grip[j, i].ravel())
    cols.append(x[j, k].ravel())
    src.append(off + np.arange(n * nr * nx))
    off += n * nr * nx
    j, i = np.meshgrid(np.arange(n), np.arange(nx), indexing="ij")
    rows.append(gap[j, i].ravel())
    cols.append(x[j, i].ravel())
    src.append(np.full(n * nx, off))
    rows, cols, src = (np.concatenate(a) for a in (rows, cols, src))
    order = ca.DM.triplet(rows.tolist(), cols.tolist(), ca.DM(np.arange(1, len(rows) + 1)),
                          nrows, nvar)
    gather = src[np.asarray(order.nonzeros(), int) - 1]
    h_sparsity = ca.diagcat(*[ca.Sparsity.diag(nu), ca.Sparsity.dense(nx, nx)] * n)
    qp = ca.conic("mpc_qp", "hpipm", {"h": h_sparsity, "a": order.sparsity()},
                  {"N": n, "nx": [0] + [nx] * n, "nu": [nu] * n + [0],
                   "ng": [0] + [nr] * n, "hpipm": dict(QP_RETRY if robust else QP_OPTIONS),
                   "error_on_fail": False})
    return qp, QpLayout(nvar, v, x, gap, grip, gather, order.sparsity(), h_sparsity)


@lru_cache(maxsize=None)
def assembly_function(st: MpcStructure, n: int, compiled: bool, separated: bool = False
                      ) -> ca.Function:
    """assemble(X (nx, N+1), V (nu, N), x_ref (nx, N+1), weights (N+1), theta, h, x_lo,
    x_hi, σ (nx), rate limits (nu), grip_max (NG), sep_min (m), the sum of the step's
    earlier readings of the held grippers' sites (4: x and y of each, m) and their
    number) -> the QP's H, g, A, gaps, lbx, ubx (in `_qp_solver`'s layout and sparsity,
    scaled: states in σ, rates in their limits), the largest relaxation of a state bound
    (m, rad, m/s, N ...), of a grasp row (N) and of a separation row (m), the dependent
    rows of the nodes' tangents T̂_1..T̂_N (nx − nz, N·nz; δx_j / σ = T̂_j z_j, whose other
    rows are the identity) and nodes 1..N put on the grasps (nx, N): what
    `expansion_function` turns the QP's solution into states with, and this reading's
    sites (4, m).  The nodes are put on the grasps at the mean of the sites of every
    reading of the step, this one's included (`StepMpc._sites`).  A `separated` step
    adds the limb separations, linearised at the nodes: `_separation_rows`.

    The QP's states are the reduced z of `manifold_function` (15 with five active efforts,
    not the 23 of x): the grasps fix the rest to first order, so a node's deviation is
    T̂_j z_j, its stage map the z rows of Φ_j T̂_j, its cost on every coordinate of x
    T̂_jᵀ T̂_j, and the dependent coordinate's stroke (or range) and speed general rows
    (`dependent_bounded`).  One call does the stages' sensitivities and the whole QP, so
    that only the small inputs cross from numpy.  The bounds are relaxed to the coasting
    prediction, the QP's states with the rates unchanged (z_1 = d_0, z_{j+1} = A_j z_j +
    d_j): a bound that prediction violates is relaxed to it, so the QP stays feasible
    after a disturbance (a push that carries a joint past a bound whatever the efforts
    do), and the cost brings it back.

    Long because: the whole QP, stage by stage, in one graph."""
    nu = len(st.active)
    nx, nz = 2 * NQ + nu, NZ_MOTION + nu
    nsep = NSEP if separated else 0
    _, lay = _qp_solver(n, nz, nu, nsep=nsep)
    sel, dep, bound = reduced_indices(st), dependent_states(st), dependent_bounded(st)
    bound_rows = [dep.index(i) for i in bound]
    X_in, V = ca.MX.sym("X", nx, n + 1), ca.MX.sym("V", nu, n)
    x_ref, weight = ca.MX.sym("x_ref", nx, n + 1), ca.MX.sym("weight", n + 1)
    theta, h = ca.MX.sym("theta", 10), ca.MX.sym("h")
    x_lo, x_hi, sig, rate = (ca.MX.sym(k, m) for k, m in (("x_lo", nx), ("x_hi", nx),
                                                           ("sigma", nx), ("rate", nu)))
    grip_max, sep_min = ca.MX.sym("grip_max", NG), ca.MX.sym("sep_min")
    sites_sum, readings = ca.MX.sym("sites_sum", 2 * len(st.pair)), ca.MX.sym("readings")
    held = symbolic_model().grippers(X_in[:NQ, 0], theta)
    reading = ca.vertcat(*[held[:, LIMBS.index(k)] for k in st.pair])
    anchors = (sites_sum + reading) / (readings + 1)
    nodes, T = manifold_function(st).map(n)(X_in[:, 1:], theta, anchors)
    X = ca.horzcat(X_in[:, 0], nodes)
    F, A, B = sensitivity_function(st, n, False)(X[:, :n], V, theta, h)
    lam, C = reaction_function(st).map(n)(X[:, 1:], theta)
    inv = 1 / sig
    # T̂_j's rows of z are the identity: only its dependent rows are kept and multiplied
    T = [T[dep, j * nz:(j + 1) * nz] * (inv[dep] @ sig[sel].T) for j in range(n)]

    def through(m, j):
        """m T̂_j, for m with a column per coordinate of x."""
        return m[:, sel] + m[:, dep] @ T[j]

    A = [A[sel, j * nx:(j + 1) * nx] * (inv[sel] @ sig.T) for j in range(n)]
    A = [None] + [through(A[j], j - 1) for j in range(1, n)]
    B = [B[sel, j * nu:(j + 1) * nu] * (inv[sel] @ rate.T) for j in range(n)]
    g, hess, lbx, ubx, gaps, over, over_grip, lg, ug, rows, coasts = (
        [] for _ in range(11))
    coast = None
    for j in range(n):
        defect = ((F[:, j] - X[:, j + 1]) * inv)[sel]
        coast = defect if j == 0 else A[j] @ coast + defect
        dv = V[:, j] / rate
        lo, hi = (x_lo - X[:, j + 1]) * inv, (x_hi - X[:, j + 1]) * inv
        r = weight[j + 1] * (x_ref[:, j + 1] - X[:, j + 1]) * inv
        g += [RATE_WEIGHT * dv, -(r[sel] + T[j].T @ r[dep])]
        hess += [ca.diag(RATE_WEIGHT * ca.DM.ones(nu)),
                 ca.densify(ca.fmax(weight[j + 1], STATE_FLOOR)
                            * (ca.DM.eye(nz) + T[j].T @ T[j]))]
        lbx += [-1 - dv, ca.fmin(lo[sel], coast - RELAX_SLACK)]
        ubx += [1 - dv, ca.fmax(hi[sel], coast + RELAX_SLACK)]
        gaps.append(-defect)
        over.append(ca.fmax(lo[sel] - coast, coast - hi[sel]) * sig[sel])
        Dj = T[j][bound_rows, :]
        reach = Dj @ coast
        over.append(ca.fmax(lo[bound] - reach, reach - hi[bound]) * sig[bound])
        Cj = through(C[:, j * nx:(j + 1) * nx] * (ca.DM.ones(NG) @ sig.T) / GRIP_SCALE, j)
        glo, ghi = (-grip_max - lam[:, j]) / GRIP_SCALE, (grip_max - lam[:, j]) / GRIP_SCALE
        grip = Cj @ coast
        lg.append(ca.vertcat(ca.fmin(glo, grip - RELAX_SLACK),
                             ca.fmin(lo[bound], reach - RELAX_SLACK)))
        ug.append(ca.vertcat(ca.fmax(ghi, grip + RELAX_SLACK),
                             ca.fmax(hi[bound], reach + RELAX_SLACK)))
        over_grip.append(ca.fmax(glo - grip, grip - ghi) * GRIP_SCALE)
        rows.append(ca.vertcat(Cj, Dj))
        coasts.append(coast)
    relaxed_sep = ca.MX(0)
    if separated:
        sep, s_lo, s_hi, relaxed_sep = _separation_rows(st, X, theta, sep_min, sig, coasts,
                                                         through)
        rows = [ca.vertcat(c, r) for c, r in zip(rows, sep)]
        lg = [ca.vertcat(a, b) for a, b in zip(lg, s_lo)]
        ug = [ca.vertcat(a, b) for a, b in zip(ug, s_hi)]
    source = ca.vertcat(*[ca.vec(A[j].T) for j in range(1, n)],
                        *[ca.vec(B[j].T) for j in range(n)],
                        *[ca.vec(c.T) for c in rows], ca.MX(-1.0))
    a = ca.MX(lay.a_sparsity, source[lay.gather.tolist()])
    relaxed = ca.fmax(ca.mmax(ca.vertcat(*over)), 0)
    relaxed_grip = ca.fmax(ca.mmax(ca.vertcat(*over_grip)), 0)
    nr = NG + NDEP + nsep
    lba, uba = ca.MX.zeros(n * (nz + nr)), ca.MX.zeros(n * (nz + nr))
    gap_at, grip_at = lay.gap.ravel().tolist(), lay.grip.ravel().tolist()
    lba[gap_at] = ca.vertcat(*gaps)
    uba[gap_at] = ca.vertcat(*gaps)
    lba[grip_at] = ca.vertcat(*lg)
    uba[grip_at] = ca.vertcat(*ug)
    fn = ca.Function(f"mpc_qp_data_{st.pair}_{st.dependent}_{st.passive or 'all'}_{n}"
                     f"{'_sep' if separated else ''}",
                     [X_in, V, x_ref, weight, theta, h, x_lo, x_hi, sig, rate, grip_max,
                      sep_min, sites_sum, readings],
                     [ca.diagcat(*hess), ca.vertcat(*g), a, lba, uba,
                      ca.vertcat(*lbx), ca.vertcat(*ubx), relaxed, relaxed_grip,
                      relaxed_sep, ca.horzcat(*T), X[:, 1:], reading])
    return _maybe_compiled(fn, compiled)


@lru_cache(maxsize=None)
def expansion_function(st: MpcStructure, n: int, compiled: bool) -> ca.Function:
    """expand(nodes (nx, N), T̂_D (the tangents' dependent rows, nx − nz, N·nz), w (the
    QP's solution), σ (nx)) -> X (nx, N): the states at nodes 1..N of a QP step,
    nodes_j + σ T̂_j z_j (`assembly_function`)."""
    sel, dep = reduced_indices(st), dependent_states(st)
    nu, nz = len(st.active), len(sel)
    nx = 2 * NQ + nu
    nodes, tangent = ca.SX.sym("nodes", nx, n), ca.SX.sym("tangent", len(dep), n * nz)
    w, sig = ca.SX.sym("w", n * (nu + nz)), ca.SX.sym("sigma", nx)
    cols = []
    for j in range(n):
        z = w[j * (nu + nz) + nu:(j + 1) * (nu + nz)]
        col = ca.SX(nodes[:, j])
        col[sel] += sig[sel] * z
        col[dep] += sig[dep] * (tangent[:, j * nz:(j + 1) * nz] @ z)
        cols.append(col)
    return _maybe_compiled(ca.Function(f"mpc_expand_{st.pair}_{st.dependent}_"
                                       f"{st.passive or 'all'}_{n}",
                                       [nodes, tangent, w, sig], [ca.horzcat(*cols)]),
                           compiled)


def _separation_rows(st: MpcStructure, X, theta, sep_min, sig, coasts, through) -> tuple:
    """The separation rows of nodes 1..N (`assembly_function`; `through(m, j)` is m T̂_j):
    per node S_j T̂_j
    (NSEP x nz, in σ and SEP_SCALE), its lower bounds (sep_min − d_j, relaxed to the
    coasting prediction), its upper bounds, and the largest relaxation (m)."""
    n, nx = len(coasts), X.shape[0]
    dist, DS = separation_function(st).map(n)(X[:, 1:], theta)
    rows, lo, hi, over = [], [], [], []
    for j, coast in enumerate(coasts):
        Sj = through(DS[:, j * nx:(j + 1) * nx] * (ca.DM.ones(NSEP) @ sig.T) / SEP_SCALE, j)
        low = (sep_min - dist[:, j]) / SEP_SCALE
        reach = Sj @ coast
        rows.append(Sj)
        lo.append(ca.fmin(low, reach - RELAX_SLACK))
        hi.append((SEP_FAR - dist[:, j]) / SEP_SCALE)
        over.append(ca.fmax(low - reach, 0) * SEP_SCALE)
    return rows, lo, hi, ca.mmax(ca.vertcat(*over))


@lru_cache(maxsize=None)
def _nlp_solver(st: MpcStructure, n: int, separated: bool = False):
    """IPOPT on the multiple-shooting NLP of `StepMpc` (limited-memory Hessian).  Its
    parameters are x0 (nx), theta (10), x_ref ((N+1) nx, row-major), the nodes' weights
    (N+1), the rate limits, σ
    (nx) and the stage length h (s); its variables, per stage, the rates in their limits
    and the next node's state in σ; its constraints, per stage, the gaps and the next
    node's grasp reactions (in GRIP_SCALE) and, if `separated`, limb separations (in
    SEP_SCALE)."""
    step = step_function(st, False)
    nu = len(st.active)
    nx = 2 * NQ + nu
    w = ca.MX.sym("w", n * (nu + nx))
    x0, theta = ca.MX.sym("x0", nx), ca.MX.sym("theta", 10)
    x_ref, weight = ca.MX.sym("x_ref", (n + 1) * nx), ca.MX.sym("weight", n + 1)
    rate, sig, h = ca.MX.sym("rate", nu), ca.MX.sym("sigma", nx), ca.MX.sym("h")
    x, f, gaps = x0, 0, []
    for j in range(n):
        blk = w[j * (nu + nx):(j + 1) * (nu + nx)]
        v, x_next = blk[:nu] * rate, blk[nu:] * sig
        f += RATE_WEIGHT * ca.sumsqr(blk[:nu]) / 2
        f += weight[j + 1] * ca.sumsqr((x_next - x_ref[(j + 1) * nx:(j + 2) * nx]) / sig) / 2
        gaps.append((step(x, v, theta, h)[0] - x_next) / sig)
        gaps.append(reaction_function(st)(x_next, theta)[0] / GRIP_SCALE)
        if separated:
            gaps.append(separation_function(st)(x_next, theta)[0] / SEP_SCALE)
        x = x_next
    p = ca.vertcat(x0, theta, x_ref, weight, rate, sig, h)
    return ca.nlpsol(f"mpc_nlp_{st.pair}_{st.dependent}_{n}", "ipopt",
                     {"x": w, "p": p, "f": f, "g": ca.vertcat(*gaps)},
                     {"ipopt": {"print_level": 0, "hessian_approximation": "limited-memory",
                                "tol": 1e-8, "max_iter": 500, "sb": "yes"},
                      "print_time": False})


def prepare_step(st, opts: MpcOptions, dt: float, seg, theta, limb_gap: float | None
                 ) -> None:
    """Build (and compile) the MPC's Functions of a tracking step structure (a
    `climbot.control.tracking.StepStructure`) for the plan's step `seg`, the model's
    parameters theta and limb gap (m), at control period dt (s), before a run."""
    mst = MpcStructure(st.pair, st.dependent, st.passive)
    rollout_function(mst, 2 * max(1, int(round(1.0 / (opts.rate * dt)))) + 1, opts.compiled)
    if opts.solver == "rti":
        assembly_function(mst, opts.horizon, opts.compiled,
                          keeps_limbs_apart(mst, seg, theta, limb_gap))
        expansion_function(mst, opts.horizon, opts.compiled)
