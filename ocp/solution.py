"""Solving a built Transcription: bounds per candidate, warm starts, result objects.

A solve never raises away its last iterate, except when it was interrupted
(Ctrl-C: `climbot.runtime.interrupts`), which raises KeyboardInterrupt and leaves no
result to cache.  The result carries IPOPT's
return_status, our own measure of the constraint violation and of the
dynamics residual (recomputed from climbot's Functions, not from the NLP),
and `valid`, which is True only when IPOPT reports success *and* both
measures are small.  Invalid results are reported, never written as
trajectories.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from climbot.model.collision import (LIMB_PAIRS, limb_axes_along, segment_distance,
                                     segment_polygon_distance, separating_line)
from climbot.model.dynamics import RobotModel
from climbot.model.kinematics import EFFORTS, MOTOR_OF, joint_bounds
from climbot.model.measures import MEASURES
from climbot.model.params import LIMBS, CollisionModel, Limits
from climbot.model.trajectory import Segment, Trajectory
from climbot.runtime import interrupts
from ocp.solver import SolverStats, ipopt_stats
from ocp.transcription import Transcription, chain_dets

VALID_VIOLATION = 1e-7
"""Largest constraint violation (scaled units: m, m/s, 100 N) of a valid solution."""
VALID_DYNAMICS = 1e-5
"""Largest dynamics residual (N or N·m) of a valid solution."""


@dataclass
class Guess:
    """Initial values per phase: arrays of shape (2N+1, 9|6|4) for q, v, a, u, lam."""

    q: list
    v: list
    a: list
    u: list
    lam: list


@dataclass
class OCPResult:
    """Outcome of one solve.

    Attributes:
        success: IPOPT's own success flag.
        status: IPOPT's return_status string.
        valid: success and our own checks passed (see module doc).
        cost: the objective J (Simpson's rule on the collocation points).
        iterations: IPOPT iterations.
        solve_time, build_time: wall seconds (build_time is the problem's, shared).
        constraint_violation: max bound or constraint violation at the solution.
        dynamics_residual: max |M a + h − B u − Aᵀλ| over all points, N or N·m.
        passive: passive effort per phase ("" where all six are active).
        trajectory: the sampled solution (nodes and midpoints), also when invalid.
        x: the raw decision vector (for warm starts).
        lam_g, lam_x, lam_p: IPOPT's multipliers of g, of x's bounds and of p, in
            CasADi's sign (the optimal cost's sensitivity to an active bound or to p is
            minus the multiplier).
        config: plain data describing the problem and options.
        solver: the solver's normalised statistics (ocp.solver.SolverStats).
        measures: effort, energy, peak and time at the collocation points, in a problem
            built with the measures (None otherwise; reports measure every run's samples).
    """

    success: bool
    status: str
    valid: bool
    cost: float
    iterations: int
    solve_time: float
    build_time: float
    constraint_violation: float
    dynamics_residual: float
    passive: tuple
    trajectory: Trajectory
    x: np.ndarray = field(repr=False, default=None)
    lam_g: np.ndarray = field(repr=False, default=None)
    config: dict = field(default_factory=dict)
    solver: SolverStats | None = None
    measures: dict | None = None
    lam_x: np.ndarray = field(repr=False, default=None)
    lam_p: np.ndarray = field(repr=False, default=None)

    def stats(self) -> dict:
        """JSON-ready solver statistics."""
        return {"success": self.success, "status": self.status, "valid": self.valid,
                "J": self.cost, "iterations": self.iterations,
                "solve_time_s": self.solve_time, "build_time_s": self.build_time,
                "constraint_violation": self.constraint_violation,
                "dynamics_residual": self.dynamics_residual,
                "passive": list(self.passive),
                "solver": self.solver.as_dict() if self.solver else None,
                **({"measures": self.measures} if self.measures else {})}


def bounds_for(tr: Transcription, limits: Limits, passive: tuple, fixed_q: dict,
               end_angle: dict, margin: dict, signs: dict, grasps: dict | None = None
               ) -> tuple[np.ndarray, ...]:
    """Bounds of one candidate.

    Args:
        limits: strokes, motor ranges, effort limits and ratings.
        passive: per phase, the passive effort name or "" (all active).
        fixed_q: state index -> configuration (9,) to fix there.
        end_angle: phase index -> required absolute angle of the moving limb (rad).
        margin: phase index -> {motor: minimum |det|}.
        signs: phase index -> {motor: +1 or -1}, the det's sign along the guess.
        grasps: phase index -> the largest |reaction| (4: the pair's grippers' x and y,
            N, world frame; `climbot.model.params.Grippers.limits_xy`).
    """
    lbx, ubx, lbg, ubg = tr.lbx.copy(), tr.ubx.copy(), tr.lbg.copy(), tr.ubg.copy()
    tr.bound_joints((lbx, ubx, lbg, ubg), *joint_bounds(limits))
    tr.bound_speeds((lbx, ubx, lbg, ubg), limits.speed_limits())
    w_max = np.array(limits.effort_limits()) / np.array(limits.ratings())
    rate = np.array(limits.rate_limits()) / np.array(limits.ratings())
    for pv, n in zip(tr.vars, tr.Ns):  # the efforts' rates between the samples (ratings/s)
        rows = slice(pv.rate_rows, pv.rate_rows + 12 * n)
        lbg[rows], ubg[rows] = -np.tile(np.r_[rate, rate], n), np.tile(np.r_[rate, rate], n)
    for pv in tr.vars:
        for sl in pv.w_sl:
            lbx[sl], ubx[sl] = -w_max, w_max
    for k, name in enumerate(passive):
        if name:
            j = EFFORTS.index(name)
            for sl in tr.vars[k].w_sl:
                lbx[sl.start + j] = ubx[sl.start + j] = 0.0
    for k, r_max in (grasps or {}).items():
        tr.bound_reactions((lbx, ubx, lbg, ubg), k, np.asarray(r_max, float))
    for s, q in fixed_q.items():
        lbx[tr.node_q[s]] = ubx[tr.node_q[s]] = q
    for k, angle in end_angle.items():
        row = tr.vars[k].angle_row
        lbg[row] = ubg[row] = angle
    for k, pv in enumerate(tr.vars):
        for rows in pv.margin_rows:
            for motor, sl in rows:
                m = margin.get(k, {}).get(motor, 0.0)
                if signs[k][motor] > 0:
                    lbg[sl], ubg[sl] = m, np.inf
                else:
                    lbg[sl], ubg[sl] = -np.inf, -m
    return lbx, ubx, lbg, ubg


def pack_guess(tr: Transcription, guess: Guess, model: RobotModel, limits: Limits,
               collision: CollisionModel) -> np.ndarray:
    """The decision vector of a guess (shared switch points take the later phase's value).

    Each separating line starts halfway between its two bodies' closest points."""
    ratings = np.array(limits.ratings())
    x0 = tr.pack(guess.q, guess.v, guess.a, [u / ratings for u in guess.u], guess.lam)
    if tr.collision.n_lines:
        for k in range(len(tr.phases)):
            axes = limb_axes_along(model, guess.q[k])
            for j, s in enumerate(tr.state_points(k)):
                x0[tr.lines[s]] = initial_lines(tr, collision, axes[j])
    return np.clip(x0, tr.lbx, tr.ubx)


def initial_lines(tr: Transcription, collision: CollisionModel, axes: dict) -> np.ndarray:
    """Separating lines (angle, offset per line) of one configuration's limb axes
    (`climbot.model.collision.limb_axes`), in the NLP's order."""
    out = []
    if tr.collision.limb_pairs:
        for i, j in LIMB_PAIRS:
            _, pi, pj = segment_distance(*axes[i], *axes[j])
            out += separating_line(pi, pj)
    for ob in collision.obstacles:
        for k in LIMBS:
            _, pk, po = segment_polygon_distance(*axes[k], ob.vertices)
            out += separating_line(po, pk)
    return np.array(out)


def det_signs(tr: Transcription, model: RobotModel, guess: Guess) -> dict:
    """Sign of each margin determinant along the guess (it must not change along it)."""
    signs = {}
    for k, ph in enumerate(tr.phases):
        dets = np.asarray(chain_dets(model, ph.pair).map(len(guess.q[k]))(guess.q[k].T))
        signs[k] = {MOTOR_OF[limb]: 1.0 if np.median(dets[i]) > 0 else -1.0
                    for i, limb in enumerate(ph.pair)}
    return signs


def solve(tr: Transcription, model: RobotModel, limits: Limits, p: np.ndarray, bounds,
          x0: np.ndarray, times: list, passive: tuple, steps: tuple, cycles: tuple,
          config: dict, solver=None, multipliers: tuple | None = None) -> OCPResult:
    """Run IPOPT and wrap the outcome in an OCPResult (never raises on failure).

    `model` and `limits` are the robot p describes: the result's efforts and
    residuals are recomputed with them.  `solver` (default the transcription's) and
    `multipliers` (lam_x0, lam_g0) serve a warm start (`ocp.design`).

    Long because: the one IPOPT call of every gait problem; the problem's pieces
    stay separate so that a design re-solves one case with its own solver and
    multipliers.
    """
    lbx, ubx, lbg, ubg = bounds
    solver = solver or tr.solver
    warm = {} if multipliers is None else {"lam_x0": multipliers[0], "lam_g0": multipliers[1]}
    t0 = time.perf_counter()
    with interrupts.solving():  # an interrupt stops IPOPT, then raises here: no result
        sol = solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, **warm)
    solve_time = time.perf_counter() - t0
    stats = solver.stats()
    normalised = ipopt_stats(stats, solve_time, tr.options, tr.backend)
    x = np.asarray(sol["x"]).ravel()
    g = np.asarray(sol["g"]).ravel()
    viol = float(max(np.max(np.maximum(lbg - g, 0.0), initial=0.0),
                     np.max(np.maximum(g - ubg, 0.0), initial=0.0),
                     np.max(np.maximum(lbx - x, 0.0), initial=0.0),
                     np.max(np.maximum(x - ubx, 0.0), initial=0.0)))
    measures = None
    if tr.measures:  # the durations are decided: the samples' times follow them
        times = collocation_times(tr.Ns, tr.durations(x), float(times[0][0]))
        measures = dict(zip(MEASURES, np.asarray(tr.measures_function(x, p)).ravel()
                            .tolist()))
    traj, dyn_res = extract(tr, model, limits, x, p, times, passive, steps, cycles)
    valid = bool(stats["success"]) and viol < VALID_VIOLATION and dyn_res < VALID_DYNAMICS
    return OCPResult(
        success=bool(stats["success"]), status=stats["return_status"], valid=valid,
        cost=float(sol["f"]), iterations=int(stats["iter_count"]), solve_time=solve_time,
        build_time=tr.build_time, constraint_violation=viol, dynamics_residual=dyn_res,
        passive=tuple(passive), trajectory=traj, x=x, lam_g=np.asarray(sol["lam_g"]).ravel(),
        config=config, solver=normalised, measures=measures,
        lam_x=np.asarray(sol["lam_x"]).ravel(), lam_p=np.asarray(sol["lam_p"]).ravel())


def extract(tr: Transcription, model: RobotModel, limits: Limits, x: np.ndarray,
            p: np.ndarray, times: list, passive: tuple, steps: tuple, cycles: tuple
            ) -> tuple[Trajectory, float]:
    """Segments of the solution and the largest dynamics residual, recomputed with
    climbot's Lagrangian M and h (the NLP uses the virtual-work force instead).

    Long because: a solution's samples need the same pieces of the problem that
    `solve` is given.
    """
    segments = []
    worst = 0.0
    B = model.B
    ratings = np.array(limits.ratings())
    for k, (ph, (q, v, a, w, lam)) in enumerate(zip(tr.phases, tr.unpack(x, p))):
        u = w * ratings
        if passive[k]:
            u[:, EFFORTS.index(passive[k])] = 0.0  # exactly, as the bound says
        n = len(q)
        res = (np.asarray(model.mass_matrix.map(n)(q.T)).reshape(9, 9, n, order="F")
               .transpose(2, 0, 1) @ a[:, :, None])[:, :, 0]
        res += np.asarray(model.bias.map(n)(q.T, v.T)).T - u @ B.T
        jac = np.asarray(model.grasp(ph.pair).jacobian.map(n)(q.T)).reshape(4, 9, n, order="F")
        res -= np.einsum("rin,nr->ni", jac, lam)
        worst = max(worst, float(np.abs(res).max()))
        segments.append(Segment(steps[k], ph.pair, ph.moving, passive[k], np.asarray(times[k]),
                                q, v, a, u, cycle=cycles[k]))
    return Trajectory(tuple(segments)), worst


def collocation_times(N, durations: list[float], t0: float = 0.0) -> list[np.ndarray]:
    """Sample times (2N+1 per phase: nodes and midpoints) of consecutive phases; N one
    number for every phase or one per phase."""
    out, start = [], t0
    Ns = (N,) * len(durations) if isinstance(N, int) else tuple(N)
    for T, n in zip(durations, Ns):
        out.append(start + np.linspace(0.0, T, 2 * n + 1))
        start += T
    return out

