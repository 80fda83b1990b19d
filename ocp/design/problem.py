"""Co-design: the robot's dimensions and its motions in one NLP.

`DesignProblem` composes one collocation problem per case (a truss, or a gait, with its
passive schedule) into one NLP that shares the design vector Θ: the free robot
parameters of `DESIGN_PARAMETERS`.  Each case's problem is its `GaitProblem` built with
`free_ends` (home and home raised are held by their definition, so they follow the
robot's lengths), and its NLP Function is called on the case's slice of x and on a p
whose theta is the design's:
  * lengths (robot.b, robot.L1, robot.L2) enter theta, with the masses following them
    by `climbot.model.density` (`DesignSpace.masses` "follow"), or not ("fixed");
  * the stroke limits.d_max is a row d_k(t) <= d_max - margin at every state point of every
    case (the jacks' own bounds open to the stroke's upper bound).
The objective is the mean of the cases' objectives (effort J by default) or the worst
(an epigraph t >= J_i, plus WORST_REGULARIZATION times the mean).  Θ is scaled by its
starting values, so IPOPT sees numbers of order one.

The driver `run_design` (`climbot design`) fixes each case's schedule to its best at the
starting robot (the `climbot optimise` search), solves the design, then checks it:
  * every case is solved again alone with the design fixed, warm from the design's
    motion and multipliers (IPOPT's warm start: a plain restart re-centres and may
    leave the optimum for a neighbour); its J must equal the design's to 1e-6, and its
    home poses must be `climbot.model.closure.home_pose`'s;
  * the gradient of each case's optimal J with respect to each free parameter at the
    design, from that solve's multipliers: minus lam_p on theta (through the density
    rule) for a length, minus the jacks' upper-bound multipliers for d_max (a test
    checks both against central differences).  At an optimum each is near zero, or
    its parameter sits at a bound (or at the stroke rule) and the gradient points out;
  * the schedules are searched again at the design, and IPOPT is restarted from the
    design's motion: either finding a better motion of the design's robot starts one
    more design solve from it (at most MAX_ROUNDS in all).  The motion problem has many
    local optima; this is how the design escapes the one it started in.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from climbot.gait.steps import Gait
from climbot.model.dynamics import model_for
from climbot.model.kinematics import jack_index
from climbot.model.params import LIMBS, ROBOT_FIELDS, Params
from climbot.runtime import interrupts
from climbot.runtime.errors import InputError
from ocp.design.space import OVER, DesignSpace
from ocp.problem import OCPOptions, gait_problem
from ocp.solution import VALID_DYNAMICS, VALID_VIOLATION, OCPResult, extract, solve
from ocp.solver import SolverStats, ipopt_solver, ipopt_stats

REPRODUCE_TOL = 1e-6
"""Largest |J(design) - J(re-solve with the design fixed)| of a reproduced design."""
WARM_OPTIONS = {"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-9,
                "ipopt.warm_start_bound_push": 1e-12, "ipopt.warm_start_slack_bound_push": 1e-12,
                "ipopt.warm_start_mult_bound_push": 1e-12}
"""IPOPT's warm start from a solution and its multipliers (the fixed-design solve)."""
WORST_REGULARIZATION = 1e-3
"""ε of the worst case's objective t + ε·mean(J_i), with t >= J_i.  Without it a case that
is not the worst has no objective: its motion is any that keeps J_i <= t, its block of
the Hessian has no curvature of its own, and IPOPT leaves it just under the worst, not
at its own optimum at the design (0.26 above it at N = 8 over W = 0.38 and 0.42).  With
it, at a fixed design each case's motion is its own optimum (t and the mean fall
together), and the worst J reached is within ε of the least worst J, relatively:
max J(θε) - max J(θ*) <= ε (mean J(θ*) - mean J(θε))."""
@dataclass(frozen=True)
class Case:
    """One scenario of a design: a name, the starting robot on its truss, the gait, and
    the passive schedule its motion keeps during the design solve."""

    name: str
    params: Params
    gait: Gait
    schedule: tuple


@dataclass
class DesignResult:
    """Outcome of one design solve.

    Attributes:
        status, success: IPOPT's.
        valid: success, the constraints hold to VALID_VIOLATION and every case's
            dynamics residual (climbot's Lagrangian) is below VALID_DYNAMICS.
        objective: the mean or worst of the cases' J.
        design: free parameter -> value, m.
        params: per case, the robot at the design on that case's truss.
        J: per case, its objective at the design.
        trajectories: per case, the sampled motion.
        x: per case, its decision vector (a warm start for the fixed-design solve).
        multipliers: per case, (lam_x, lam_g) of its own problem with the design fixed
            (a stroke row's multiplier moved onto its jack's bound).
        bound_multipliers: free parameter -> IPOPT's multiplier of its bounds, per m
            (nonzero only at a bound).
        weights: per case, its share of the objective's gradient: 1/n for the mean;
            for the worst, (λ_i + ε/n) / (1 + ε), with λ_i the epigraph rows' multipliers
            (summing to one, nonzero for the cases that are the worst) and ε
            WORST_REGULARIZATION.
        solver: the normalised statistics.
    """

    status: str
    success: bool
    valid: bool
    objective: float
    design: dict
    params: list
    J: list
    trajectories: list = field(repr=False)
    x: list = field(repr=False)
    multipliers: list = field(repr=False)
    bound_multipliers: dict = field(default_factory=dict)
    constraint_violation: float = 0.0
    dynamics_residual: float = 0.0
    iterations: int = 0
    solve_time: float = 0.0
    build_time: float = 0.0
    solver: SolverStats | None = None
    X: np.ndarray = field(repr=False, default=None)
    lam_x: np.ndarray = field(repr=False, default=None)
    lam_g: np.ndarray = field(repr=False, default=None)
    raw_stats: dict = field(repr=False, default_factory=dict)
    weights: list = field(default_factory=list)

    def stats(self) -> dict:
        """JSON-ready record of the solve."""
        return {"status": self.status, "success": self.success, "valid": self.valid,
                "objective": self.objective, "design": self.design, "J": self.J,
                "weights": self.weights,
                "bound_multipliers": self.bound_multipliers,
                "constraint_violation": self.constraint_violation,
                "dynamics_residual": self.dynamics_residual,
                "iterations": self.iterations, "solve_time_s": self.solve_time,
                "build_time_s": self.build_time,
                "solver": self.solver.as_dict() if self.solver else None}


class DesignProblem:
    """The co-design NLP of some cases, built once (see the module doc).

    Args:
        cases: the Cases (their params are the reference of the density rule).
        space: the DesignSpace.
        opts: OCP options (the "sx" backend is used whatever they say: the cases' NLP
            Functions are called on new symbols).
        over: "mean" or "worst".
    """

    def __init__(self, cases: list[Case], space: DesignSpace, opts: OCPOptions,
                 over: str = "mean"):
        if over not in OVER:
            raise InputError(f"over = {over!r} is invalid: use mean or worst", "over")
        if opts.form == "reduced":
            raise ValueError("the design needs the separated or lagrangian form (the "
                             "reduced one has no jack strokes at the midpoints)")
        t0 = time.perf_counter()
        self.cases, self.space, self.over = list(cases), space, over
        self.opts = replace(opts, backend="sx")
        self.problems = [gait_problem(c.gait, 0, len(c.gait.steps) - 1, self.opts,
                                      c.params.collision, free_ends=True) for c in cases]
        self.scale = space.values(cases[0].params)
        y = ca.SX.sym("y", len(space.free))  # the design over its starting values
        design = y * ca.DM(self.scale)
        xs, ps, fs, gs, strokes = [], [], [], [], []
        n_theta = len(ROBOT_FIELDS)
        d_index = space.free.index("limits.d_max") if "limits.d_max" in space.free else None
        for c, prob in zip(cases, self.problems):
            tr = prob.transcription
            assert tr.layout.slices["theta"] == slice(0, n_theta)
            x = ca.SX.sym("x", tr.nx)
            rest = ca.SX.sym("p", tr.layout.size - n_theta)
            f, g = tr.nlp_function(x, ca.vertcat(space.theta(c.params, design), rest))
            xs.append(x)
            ps.append(rest)
            fs.append(f)
            gs.append(g)
            if d_index is not None:
                strokes.append(x[_jack_columns(tr).tolist()] - design[d_index]
                               + c.params.limits.margin)
        self.n_cases = len(cases)
        rule = []
        if space.stroke_rule and ({"limits.d_max", "robot.L1"} & set(space.free)):
            d_max = design[d_index] if d_index is not None else cases[0].params.limits.d_max
            L1 = (design[space.free.index("robot.L1")] if "robot.L1" in space.free
                  else cases[0].params.robot.L1)
            rule = [d_max - L1]
        extra, worst = [], []
        mean = sum(fs) / len(fs)
        objective = solved = mean
        if over == "worst":
            t = ca.SX.sym("t")
            extra = [t]
            objective, solved = t, t + WORST_REGULARIZATION * mean
            worst = [ca.vertcat(*fs) - t]
        X = ca.vertcat(*xs, y, *extra)
        G = ca.vertcat(*gs, *strokes, *rule, *worst)
        self.sizes = [x.numel() for x in xs]
        self.n_rows = [g.numel() for g in gs]
        self.n_strokes = [r.numel() for r in strokes]
        self.n_rule = len(rule)
        self.nx, self.ng = X.numel(), G.numel()
        self.y_slice = slice(sum(self.sizes), sum(self.sizes) + len(space.free))
        P = ca.vertcat(*ps)
        self.costs = ca.Function("costs", [X, P], [ca.vertcat(*fs)])
        self.objective = ca.Function("objective", [X, P], [objective])
        self.constraints = ca.Function("constraints", [X, P], [G])
        self._stop = interrupts.StopCallback(self.nx, self.ng, P.numel())
        self.solver, self.options = ipopt_solver(
            "climbot_design", {"x": X, "p": P, "f": solved, "g": G}, dict(self.opts.ipopt),
            self._stop)
        self._fixed = {}
        self.build_time = time.perf_counter() - t0

    def solve(self, starts: list, design0, stored: dict | None = None, heartbeat=None
              ) -> DesignResult:
        """Solve from each case's decision vector `starts[i]` and the design `design0`
        (m).  The singularity margins are the robot's at `design0`; each margin
        determinant keeps the sign it has along its start.

        `stored` (a finished solve's "X", "lam_x", "lam_g" and raw IPOPT "stats") skips
        IPOPT: the result is evaluated at its X (a restarted IPOPT would re-centre and
        might leave that optimum for a neighbour).  `heartbeat(iteration, objective)` is
        called at each IPOPT iteration (the design's progress)."""
        space = self.space
        (lbx, ubx, lbg, ubg, X0), P, preps = self._bounds(starts, np.asarray(design0, float))
        X, lam_x, lam_g, stats, solve_time = self._run(X0, P, (lbx, ubx, lbg, ubg), stored,
                                                       heartbeat)
        G = np.asarray(self.constraints(X, P)).ravel()
        objective = float(np.asarray(self.objective(X, P)).ravel()[0])
        viol = float(max(np.max(np.maximum(lbg - G, 0.0), initial=0.0),
                         np.max(np.maximum(G - ubg, 0.0), initial=0.0),
                         np.max(np.maximum(lbx - X, 0.0), initial=0.0),
                         np.max(np.maximum(X - ubx, 0.0), initial=0.0)))
        design = self.space.stated(X[self.y_slice] * self.scale)
        lam_y = lam_x[self.y_slice] / self.scale
        J = np.asarray(self.costs(X, P)).ravel().tolist()
        shares = self._shares(lam_g)
        params, trajs, xs, lams, worst_dyn = self._cases_at(X, lam_x, lam_g, design, preps,
                                                            shares)
        valid = bool(stats["success"]) and viol < VALID_VIOLATION and worst_dyn < VALID_DYNAMICS
        weights = (shares / shares.sum()).tolist()
        return DesignResult(
            status=str(stats["return_status"]), success=bool(stats["success"]), valid=valid,
            objective=objective, design=dict(zip(space.free, design.tolist())),
            params=params, J=J, trajectories=trajs, x=xs, multipliers=lams,
            bound_multipliers=dict(zip(space.free, lam_y.tolist())),
            constraint_violation=viol, dynamics_residual=worst_dyn,
            iterations=int(stats["iter_count"]), solve_time=solve_time,
            build_time=self.build_time,
            solver=ipopt_stats(stats, solve_time, self.options, "sx"), X=X, lam_x=lam_x,
            lam_g=lam_g, raw_stats={k: (bool(v) if k == "success" else v)
                                    for k, v in stats.items()}, weights=weights)

    def _bounds(self, starts: list, design0: np.ndarray):
        """((lbx, ubx, lbg, ubg, x0), p, per case its prepared solve) of the whole NLP at
        the design design0 (m): the cases' slices, then the design's, then the rows."""
        space, n_theta = self.space, len(ROBOT_FIELDS)
        lbx, ubx, lbg, ubg, x0, p = [], [], [], [], [], []
        preps = []
        d_upper = (space.upper[space.free.index("limits.d_max")]
                   if "limits.d_max" in space.free else None)
        for c, prob, start in zip(self.cases, self.problems, starts):
            here = space.apply(c.params, design0)
            prep = prob.prepare(c.schedule, here, c.gait, start, self.opts.objective,
                                signs_from_start=True)
            lo, hi, glo, ghi = (b.copy() for b in prep.bounds)
            if d_upper is not None:  # the stroke's row bounds the jacks, not their box
                jacks = _jack_columns(prob.transcription)
                stroke = jacks[hi[jacks] == here.limits.stroke(margin=True)[1]]  # not home's
                hi[stroke] = d_upper
            lbx.append(lo)
            ubx.append(hi)
            lbg.append(glo)
            ubg.append(ghi)
            x0.append(np.clip(prep.start, lo, hi))
            p.append(prep.p[n_theta:])
            preps.append(prep)
        lbx.append(np.array(space.lower) / self.scale)
        ubx.append(np.array(space.upper) / self.scale)
        x0.append(design0 / self.scale)
        for n in self.n_strokes + [self.n_rule]:
            lbg.append(np.full(n, -np.inf))
            ubg.append(np.zeros(n))
        P = np.concatenate(p)
        if self.over == "worst":
            start = np.concatenate(x0)
            worst = float(np.max(np.asarray(self.costs(np.concatenate([start, [0.0]]), P))))
            lbx.append([-np.inf])
            ubx.append([np.inf])
            x0.append([worst])
            lbg.append(np.full(self.n_cases, -np.inf))
            ubg.append(np.zeros(self.n_cases))
        return tuple(np.concatenate(v) for v in (lbx, ubx, lbg, ubg, x0)), P, preps

    def _run(self, X0, P, bounds: tuple, stored: dict | None, heartbeat=None):
        """(X, lam_x, lam_g, raw statistics, solve seconds): IPOPT's, or a stored solve's."""
        lbx, ubx, lbg, ubg = bounds
        if stored is not None:
            X, lam_x, lam_g = (np.asarray(stored[k], float) for k in ("X", "lam_x", "lam_g"))
            if X.shape != X0.shape or lam_g.shape != lbg.shape:
                raise ValueError("the stored solve is of another problem")
            return X, lam_x, lam_g, stored["stats"], float(stored["solve_time"])
        t0 = time.perf_counter()
        count = iter(range(1 << 62))
        beat = None if heartbeat is None else (lambda f: heartbeat(next(count), f))
        with interrupts.solving(beat):
            sol = self.solver(x0=X0, p=P, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        solve_time = time.perf_counter() - t0
        raw = self.solver.stats()
        stats = {k: raw[k] for k in ("return_status", "success", "iter_count")}
        stats.update({k: v for k, v in raw.items() if k.startswith("t_wall_nlp_")})
        X = np.asarray(sol["x"]).ravel()
        lam_x, lam_g = np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_g"]).ravel()
        return X, lam_x, lam_g, stats, solve_time

    def _shares(self, lam_g) -> np.ndarray:
        """Per case, the factor of its J in the NLP's Lagrangian: 1/n for the mean; for
        the worst, its epigraph row's multiplier plus ε/n (module doc)."""
        share = np.full(self.n_cases, 1.0 / self.n_cases)
        if self.over == "worst":
            share = share * WORST_REGULARIZATION + np.maximum(lam_g[-self.n_cases:], 0.0)
        return share

    def _cases_at(self, X, lam_x, lam_g, design, preps, shares):
        """Per case at the solution: (its robot at the design, trajectory, x, (lam_x,
        lam_g) of its own problem, and the worst dynamics residual of all cases).  Its
        own problem's multipliers are the NLP's over the case's `shares` (its factor in
        the NLP's Lagrangian): its problem alone has its J with factor one."""
        params, trajs, xs, lams, worst_dyn = [], [], [], [], 0.0
        x_at, g_at, s_at = 0, 0, sum(self.n_rows)
        for i, (c, prob, prep) in enumerate(zip(self.cases, self.problems, preps)):
            here = self.space.apply(c.params, design)
            n, m = self.sizes[i], self.n_rows[i]
            x, lx, lg = X[x_at:x_at + n], lam_x[x_at:x_at + n].copy(), lam_g[g_at:g_at + m]
            if self.n_strokes:  # a stroke row's multiplier is its jack's bound's, design fixed
                k = self.n_strokes[i]
                lx[_jack_columns(prob.transcription)] += lam_g[s_at:s_at + k]
                s_at += k
            lx, lg = lx / shares[i], lg / shares[i]
            x_at, g_at = x_at + n, g_at + m
            traj, dyn = extract(prob.transcription, model_for(here), here.limits, x,
                                prob.p(here, c.gait, self.opts.objective), prep.times,
                                c.schedule, prep.steps, prep.cycles)
            params.append(here)
            trajs.append(traj)
            xs.append(x)
            lams.append((lx, lg))
            worst_dyn = max(worst_dyn, dyn)
        return params, trajs, xs, lams, worst_dyn

    def solve_fixed(self, i: int, result: DesignResult) -> OCPResult:
        """Case i alone with the design fixed at `result`'s: its free-ends problem, warm
        from the design's motion and multipliers, with IPOPT's warm start (so it stays
        at that optimum if it is one, instead of re-centring and wandering to a
        neighbour)."""
        c, prob = self.cases[i], self.problems[i]
        tr = prob.transcription
        if i not in self._fixed:
            self._fixed[i] = warm_solver(tr, self.opts.ipopt)
        here = result.params[i]
        prep = prob.prepare(c.schedule, here, c.gait, result.x[i], self.opts.objective,
                            signs_from_start=True)
        return solve(tr, model_for(here), here.limits, prep.p, prep.bounds,
                     np.clip(prep.start, prep.bounds[0], prep.bounds[1]), prep.times,
                     c.schedule, prep.steps, prep.cycles, prep.config,
                     solver=self._fixed[i][0], multipliers=result.multipliers[i])


def warm_solver(tr, ipopt=()) -> tuple:
    """(IPOPT solver, its stop callback) of a transcription's NLP with WARM_OPTIONS: a
    solve from a solution and its multipliers stays there if it is an optimum."""
    x = ca.SX.sym("x", tr.nx)
    p = ca.SX.sym("p", tr.layout.size)
    f, g = tr.nlp_function(x, p)
    stop = interrupts.StopCallback(tr.nx, g.numel(), tr.layout.size)  # IPOPT holds it
    solver, _ = ipopt_solver("climbot_fixed_design", {"x": x, "p": p, "f": f, "g": g},
                             {**WARM_OPTIONS, **dict(ipopt)}, stop)
    return solver, stop


def sensitivities(result, problem, space: DesignSpace, reference: Params, here: Params
                  ) -> dict:
    """d J*/d θ per free parameter (per m) of one fixed-design solve `result` (an
    OCPResult of `problem`, a standard GaitProblem, for the robot `here`), from its
    multipliers: minus lam_p on theta, through the density rule from `reference`, for a
    length; minus the jacks' upper-bound multipliers for d_max."""
    tr = problem.transcription
    n_theta = len(ROBOT_FIELDS)
    design = ca.SX.sym("d", len(space.free))
    jac = ca.Function("dtheta", [design], [ca.jacobian(space.theta(reference, design),
                                                       design)])
    grads = -result.lam_p[:n_theta] @ np.asarray(jac(space.values(here)))
    out = dict(zip(space.free, grads.tolist()))
    if "limits.d_max" in space.free:
        # home's jacks are fixed at d_home: their multipliers belong to home, not the stroke
        strokes = _jack_columns(tr, skip=set(tr.fixed) | set(problem.home_points))
        out["limits.d_max"] = float(-np.sum(np.maximum(result.lam_x[strokes], 0.0)))
    return out


def _jack_columns(tr, skip=()) -> np.ndarray:
    """x-indices of the three jack strokes at every state point (but `skip`'s)."""
    return np.array([sl.start + jack_index(k) for s, sl in enumerate(tr.node_q)
                     if s not in skip for k in LIMBS])


