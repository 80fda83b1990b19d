"""Hermite-Simpson direct collocation of the grasped robot, in implicit form.

A problem is a chain of phases (one per gait step).  Each phase has a
constant grasping pair and N intervals.  Its 2N+1 points are the nodes
(even indices) and the interval midpoints (odd).  Consecutive phases share
their switch point's configuration, and the velocity there is zero.

Decision variables (canonical order, MODEL.md):
    per state point   q (9), v (9)   configuration and velocity (shared at switches)
    per phase point   a (9)          acceleration
                      w (6)          efforts over their ratings, u = w · u_ref
                      r (4)          grasp reactions over 100 N, lam = 100 r

Constraints at every point (a fixed point skips the position-level ones):
    dynamics            (M a + h − B u − Aᵀ lam) / scale = 0      (9, implicit form)
    acceleration        A a + Ȧ v = 0                             (4)
    velocity            A v = 0                                   (4, interior points only)
    grasps              gripper_i(q) − site_i = 0 for every gripper pinned there
    singularity margin  ±det A[:, (x, y, psi, phi_c)] ≥ margin_c, both grasping motors c
and per interval the separated Hermite-Simpson defects, on the phase's five
*independent* coordinates only (d_a, d_b, d_c, the moving limb's phi and one
grasping motor's phi).  The dependent coordinates follow from the grasps at
every point, so the grasps hold exactly and no equation is redundant.

The passive effort is not part of the structure: it is set at solve time by
the bounds w = 0.  One built NLP therefore serves every candidate of both
design spaces.  Truss geometry and step durations enter through the NLP
parameter vector p = (W, h, H, T_1, ..., T_P), so nothing is rebuilt when
they change.

Objective: J = Σ_phases ∫ Σ_j (u_j / u_ref_j)² dt, by Simpson's rule.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from climbot.dynamics import RobotModel, moving_limb, normalise_pair
from climbot.kinematics import EFFORT_COORDINATE, MOTOR_OF, NQ, jack_index, motor_index
from climbot.params import LIMBS, Limits

DYNAMICS_SCALE = np.array([100, 100, 10, 100, 100, 100, 10, 10, 10], float)
"""Row scaling of the dynamics residual: 100 N for force rows, 10 N·m for torque rows."""
REACTION_SCALE = 100.0
"""Grasp reactions are decided in units of 100 N."""


def site_expr(name: str, p) -> ca.SX:
    """World position of a named grasp site from p = (W, h, H, ...).

    a0 = (0, 0), b0 = (W, 0), c1 = (W, H), a1 = (0, h), b1 = (W, h).
    """
    W, h, H = p[0], p[1], p[2]
    table = {"a0": (0, 0), "b0": (W, 0), "c1": (W, H), "a1": (0, h), "b1": (W, h)}
    if name not in table:
        raise ValueError(f"unknown grasp site {name!r}: use one of {', '.join(table)}")
    return ca.vertcat(*table[name])


@dataclass(frozen=True)
class PhaseDef:
    """One phase (gait step) of a collocation problem.

    Attributes:
        pair: grasping pair ("ab", "bc", "ac").
        sites: site name of each grasping gripper, e.g. (("a", "a0"), ("b", "b0")).
        end_sites: grippers pinned at the phase's last point besides the pair
            (the moving gripper's grasp target), e.g. (("c", "c1"),).
        end_angle: constrain the moving limb's absolute angle at the end to a value
            given at solve time.
        partition: the grasping motor whose angle is a *dependent* coordinate of
            the transcription (the other grasping motor's is independent).
    """

    pair: str
    sites: tuple
    end_sites: tuple = ()
    end_angle: bool = False
    partition: str = ""

    def __post_init__(self):
        pair = normalise_pair(self.pair)
        object.__setattr__(self, "pair", pair)
        if not self.partition:
            object.__setattr__(self, "partition", MOTOR_OF[pair[1]])
        if self.partition not in (MOTOR_OF[pair[0]], MOTOR_OF[pair[1]]):
            raise ValueError(f"partition = {self.partition!r} must be a motor of the grasping "
                             f"limbs {pair}")

    @property
    def moving(self) -> str:
        return moving_limb(self.pair)

    def independent(self) -> list[int]:
        """Indices in q of the transcription's independent coordinates (five)."""
        dep = EFFORT_COORDINATE[self.partition]
        return [i for i in range(3, NQ) if i != dep]


@dataclass
class PhaseVars:
    """Symbols and x-slices of one phase's per-point variables."""

    a: list = field(default_factory=list)
    w: list = field(default_factory=list)
    r: list = field(default_factory=list)
    a_sl: list = field(default_factory=list)
    w_sl: list = field(default_factory=list)
    r_sl: list = field(default_factory=list)
    margin_rows: list = field(default_factory=list)  # per point: [(motor, slice), ...]
    angle_row: slice | None = None


class _Builder:
    """Collects variables and constraints with their bounds, in order."""

    def __init__(self):
        self.x, self.lbx, self.ubx = [], [], []
        self.g, self.lbg, self.ubg = [], [], []
        self.nx = self.ng = 0

    def var(self, name: str, n: int, lb, ub) -> tuple[ca.SX, slice]:
        sym = ca.SX.sym(name, n)
        self.x.append(sym)
        self.lbx.append(np.broadcast_to(np.asarray(lb, float), (n,)))
        self.ubx.append(np.broadcast_to(np.asarray(ub, float), (n,)))
        self.nx += n
        return sym, slice(self.nx - n, self.nx)

    def con(self, expr, lb=0.0, ub=0.0) -> slice:
        expr = ca.vec(expr)
        n = expr.numel()
        self.g.append(expr)
        self.lbg.append(np.broadcast_to(np.asarray(lb, float), (n,)))
        self.ubg.append(np.broadcast_to(np.asarray(ub, float), (n,)))
        self.ng += n
        return slice(self.ng - n, self.ng)


def joint_bounds(limits: Limits) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of q: jack strokes and motor ranges; x, y, psi free."""
    lo, hi = np.full(NQ, -np.inf), np.full(NQ, np.inf)
    for k in LIMBS:
        lo[jack_index(k)], hi[jack_index(k)] = limits.d_min, limits.d_max
        lo[motor_index(k)], hi[motor_index(k)] = limits.motor_range(k)
    return lo, hi


class Transcription:
    """The NLP of a chain of phases: built once, solved with new bounds and parameters.

    Args:
        model: the robot model; all physics comes from its Functions.
        limits: joint ranges, actuator limits and ratings.
        phases: the phases in order.
        N: intervals per phase (>= 2).
        fixed: state-point indices whose configuration is fixed at solve time
            (their position-level constraints are skipped: they hold by the data).
        ipopt_options: extra options for IPOPT.

    Attributes:
        solver: the casadi nlpsol (IPOPT, exact Hessian of the SX Lagrangian).
        q, v: per state point, slices of q and v in the decision vector.
        vars: per phase, a PhaseVars.
        lbx, ubx, lbg, ubg: the default bounds; callers copy and specialise them.
        build_time: seconds spent building the NLP and the solver.
    """

    def __init__(self, model: RobotModel, limits: Limits, phases, N: int,
                 fixed: tuple[int, ...] = (), ipopt_options: dict | None = None):
        if not (isinstance(N, int) and N >= 2):
            raise ValueError(f"N = {N!r} is invalid: use an integer >= 2 intervals per step")
        t0 = time.perf_counter()
        self.model, self.limits, self.phases, self.N = model, limits, tuple(phases), N
        self.n_state = len(self.phases) * 2 * N + 1
        self.fixed = tuple(sorted(set(i % self.n_state for i in fixed)))
        b = _Builder()
        p = ca.SX.sym("p", 3 + len(self.phases))
        self.ratings = np.array(limits.ratings())
        w_max = np.array(limits.effort_limits()) / self.ratings
        lo, hi = joint_bounds(limits)
        qs, vs, self.q, self.v = [], [], [], []
        for s in range(self.n_state):
            q, qsl = b.var(f"q{s}", NQ, lo, hi)
            v, vsl = b.var(f"v{s}", NQ, -np.inf, np.inf)
            qs.append(q)
            vs.append(v)
            self.q.append(qsl)
            self.v.append(vsl)
        B = ca.DM(model.B)
        objective = 0
        self.vars: list[PhaseVars] = []
        for k, ph in enumerate(self.phases):
            grasp = model.grasp(ph.pair)
            hstep = p[3 + k] / N
            pv = PhaseVars()
            running = []
            for j in range(2 * N + 1):
                s = k * 2 * N + j
                q, v = qs[s], vs[s]
                a, asl = b.var(f"a{k}_{j}", NQ, -np.inf, np.inf)
                w, wsl = b.var(f"w{k}_{j}", 6, -w_max, w_max)
                r, rsl = b.var(f"r{k}_{j}", 4, -np.inf, np.inf)
                for lst, item in ((pv.a, a), (pv.w, w), (pv.r, r), (pv.a_sl, asl),
                                  (pv.w_sl, wsl), (pv.r_sl, rsl)):
                    lst.append(item)
                amat = grasp.jacobian(q)
                resid = model.mass_matrix(q) @ a + model.bias(q, v) \
                    - B @ (w * self.ratings) - amat.T @ (REACTION_SCALE * r)
                b.con(resid / DYNAMICS_SCALE)
                b.con(amat @ a + grasp.drift(q, v))
                if 0 < j < 2 * N:
                    b.con(amat @ v)
                rows = []
                if s not in self.fixed:
                    for limb in ph.pair:
                        dep = [0, 1, 2, motor_index(limb)]
                        rows.append((MOTOR_OF[limb], b.con(ca.det(amat[:, dep]), -np.inf,
                                                           np.inf)))
                pv.margin_rows.append(rows)
                running.append(ca.sumsqr(w))
            ind = ph.independent()
            for i in range(N):
                s0, sm, s1 = (k * 2 * N + 2 * i + o for o in range(3))
                j0, jm, j1 = 2 * i, 2 * i + 1, 2 * i + 2
                q0, qm, q1 = qs[s0][ind], qs[sm][ind], qs[s1][ind]
                v0, vm, v1 = vs[s0][ind], vs[sm][ind], vs[s1][ind]
                a0, am, a1 = pv.a[j0][ind], pv.a[jm][ind], pv.a[j1][ind]
                b.con(qm - (q0 + q1) / 2 - hstep / 8 * (v0 - v1))
                b.con(vm - (v0 + v1) / 2 - hstep / 8 * (a0 - a1))
                b.con(q1 - q0 - hstep / 6 * (v0 + 4 * vm + v1))
                b.con(v1 - v0 - hstep / 6 * (a0 + 4 * am + a1))
                objective += hstep / 6 * (running[j0] + 4 * running[jm] + running[j1])
            if ph.end_angle:
                q_end = qs[(k + 1) * 2 * N]
                pv.angle_row = b.con(q_end[2] + q_end[motor_index(ph.moving)],
                                     -np.inf, np.inf)
            self.vars.append(pv)
        self.pins = self._pins()
        for s, pins in enumerate(self.pins):
            if s in self.fixed:
                continue
            grip = model.grippers(qs[s])
            for limb, site in pins:
                b.con(grip[:, LIMBS.index(limb)] - site_expr(site, p))
        self.lbx, self.ubx = np.concatenate(b.lbx), np.concatenate(b.ubx)
        self.lbg, self.ubg = np.concatenate(b.lbg), np.concatenate(b.ubg)
        for s in range(self.n_state):  # zero velocity at every phase boundary
            if s % (2 * N) == 0:
                self.lbx[self.v[s]] = self.ubx[self.v[s]] = 0.0
        x, g = ca.vertcat(*b.x), ca.vertcat(*b.g)
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.tol": 1e-9, "ipopt.constr_viol_tol": 1e-10, "ipopt.max_iter": 3000,
                "ipopt.linear_solver": "mumps", **(ipopt_options or {})}
        self.nlp_size = (x.numel(), g.numel())
        self.solver = ca.nlpsol("climbot_ocp", "ipopt", {"x": x, "p": p, "f": objective,
                                                         "g": g}, opts)
        self.constraints = ca.Function("constraints", [x, p], [g, objective], ["x", "p"],
                                       ["g", "f"])
        self.build_time = time.perf_counter() - t0

    def _pins(self) -> list[list[tuple[str, str]]]:
        """Grippers pinned at each state point, with their sites (union over phases)."""
        n = 2 * self.N
        pins: list[dict] = [dict() for _ in range(self.n_state)]
        for k, ph in enumerate(self.phases):
            for j in range(n + 1):
                pins[k * n + j].update(dict(ph.sites))
            pins[k * n + n].update(dict(ph.end_sites))
        return [sorted(d.items()) for d in pins]

    def state_points(self, k: int) -> range:
        """State-point indices of phase k (2N+1 of them; ends shared with neighbours)."""
        return range(k * 2 * self.N, (k + 1) * 2 * self.N + 1)


__all__ = ["Transcription", "PhaseDef", "joint_bounds", "site_expr"]
