"""Gait problems: any run of consecutive gait steps as collocation phases.

`GaitProblem(gait, first, last, opts, collision)` builds one Transcription
from the *structure* of the steps first..last of a gait (their grasping
pairs, which have targets, the reference passive joints), N and the
collision model's shape.  Everything else is data given at solve time
(`GaitProblem.solve(passive, params, gait)`): the robot's parameters, the
ratings, limits, sites, durations and collision gaps.  A problem built once
therefore serves every robot of this topology, every truss and every
schedule; `gait_problem` caches them per structure.

Boundary conditions:
  * the first configuration is fixed: home for the gait's first step,
    otherwise the boundary pose before the first step
    (`climbot.gait.steps.boundary_configurations`);
  * a step with a target ends with the moving gripper on it, at rest.  The
    gait's first step solved alone (the benchmark problem) also fixes the
    moving limb at the approach angle from its home vertex to the target
    (15° on the default truss, as Eq. 10).  In longer problems that angle is
    free, like every intermediate configuration;
  * a run ending with a step without target ends at that step's boundary pose
    (for a gait's last step, home raised by the climb).  Inside a run, switch
    configurations are free;
  * every step switch is at rest.

Initial guesses are the consistent baseline sampled at the collocation
points, with efforts and reactions recomputed for each candidate's passive
set (`climbot` inverse dynamics).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from climbot.gait.boundary import boundary_configurations
from climbot.gait.schedules import DESIGN_SPACES, candidates
from climbot.gait.steps import Gait
from climbot.model.dynamics import model_for, normalise_pair
from climbot.model.kinematics import EFFORTS, MOTOR_OF, jack_index, motor_index
from climbot.model.params import LIMBS, CollisionModel, Params
from climbot.runtime.caps import MAX_N
from climbot.runtime.errors import InputError
from climbot.scenario import ScenarioOptions
from climbot.sim.baseline import joint_quintic_segment
from ocp.objectives import Objective
from ocp.solution import (Guess, OCPResult, bounds_for, collocation_times, det_signs, pack_guess,
                          solve)
from ocp.transcription import (BACKENDS, FORMS, CollisionStructure, PhaseDef, Transcription,
                               chain_dets)


@dataclass(frozen=True)
class OCPOptions:
    """Options of the optimal control problems.

    Attributes:
        N: collocation intervals per step (>= 2).
        design_space: "paper" (one of the grasping limbs' two motors passive) or
            "extended" (any one of the grasping limbs' four actuators passive,
            or all six active).
        singularity_margin: minimum |det A[:, (x, y, psi, phi_c)]| for both
            grasping motors c, as a fraction of its value at the step's start.
        backend: "auto", "sx", "mx" or "compiled" (see ocp.transcription.Transcription).
        form: "separated" (the default), "reduced" or "lagrangian" transcription
            (the same solution; see ocp.transcription).
        ipopt: extra IPOPT options, as (name, value) pairs.
        objective: an `ocp.objectives.Objective` (energy, peak or time, bounds on the
            measures), or None for the model page's effort J in a problem without the measures.
        mesh: intervals per step of the problem's span, where they differ from N (a mesh
            refined where the motion is not resolved: `ocp.refine`); () is N everywhere.
    """

    N: int = ScenarioOptions.N
    design_space: str = ScenarioOptions.design_space
    singularity_margin: float = ScenarioOptions.singularity_margin
    backend: str = "auto"
    ipopt: tuple = ()
    form: str = "separated"
    objective: Objective | None = None
    mesh: tuple = ()

    @classmethod
    def of(cls, options: ScenarioOptions, base: "OCPOptions | None" = None,
           **changes) -> "OCPOptions":
        """The OCP options of a scenario's [options] table (N, design space, margin) over
        `base` (default: the defaults), with `changes` applied: the one mapping from a
        scenario to its OCP."""
        return replace(base or cls(), N=options.N, design_space=options.design_space,
                       singularity_margin=options.singularity_margin, **changes)

    def __post_init__(self):
        if not (isinstance(self.N, int) and not isinstance(self.N, bool)
                and 2 <= self.N <= MAX_N):
            raise InputError(f"N = {self.N!r} is invalid: use an integer from 2 to {MAX_N}",
                             "N")
        if self.design_space not in DESIGN_SPACES:
            raise InputError(f"design_space = {self.design_space!r} is invalid: use one of "
                             f"{', '.join(DESIGN_SPACES)}")
        if not (isinstance(self.singularity_margin, (int, float))
                and 0.0 <= self.singularity_margin < 1.0):
            raise InputError(f"singularity_margin = {self.singularity_margin!r} is invalid: "
                             f"use a fraction in [0, 1)")
        if self.backend not in BACKENDS:
            raise InputError(f"backend = {self.backend!r} is invalid: use one of "
                             f"{', '.join(BACKENDS)}")
        if self.form not in FORMS:
            raise InputError(f"form = {self.form!r} is invalid: use one of {', '.join(FORMS)}")
        if not all(isinstance(n, int) and not isinstance(n, bool) and 2 <= n <= MAX_N
                   for n in self.mesh):
            raise InputError(f"mesh = {self.mesh!r} is invalid: give integers from 2 to "
                             f"{MAX_N} intervals per step")


def approach_angle(params: Params, gait: Gait, k: int = 0) -> float:
    """Absolute angle (rad) of the moving limb of step k at its grasp: from that limb's
    vertex in the step's start pose to its target."""
    st = gait.steps[k]
    q0 = boundary_configurations(params, gait)[k]
    vertex = np.asarray(model_for(params).vertices(q0))[:, LIMBS.index(st.moving)]
    x, y = st.target.position(params.truss)
    return math.atan2(y - vertex[1], x - vertex[0])


def phase_structure(gait: Gait, first: int, last: int, free_start: bool = False
                    ) -> tuple[tuple[PhaseDef, ...], int]:
    """The PhaseDefs of steps first..last (0-based, inclusive) and the number of site slots.

    Slots are numbered in order of appearance: per step its two holds, then its target;
    with a free start, the first step's released site comes last."""
    phases, slot = [], 0
    single_first = first == last == 0 and not free_start
    for st in gait.steps[first:last + 1]:
        sites = tuple((limb, slot + i) for i, (limb, _) in enumerate(st.holds))
        slot += 2
        end_sites = ()
        if st.target is not None:
            end_sites = ((st.moving, slot),)
            slot += 1
        partition = st.passive if st.passive in (MOTOR_OF[k] for k in st.grasping) else ""
        phases.append(PhaseDef(st.grasping, sites, end_sites,
                               end_angle=single_first and st.target is not None,
                               partition=partition))
    if free_start and gait.steps[first].release is not None:
        phases[0] = replace(phases[0], start_sites=((gait.steps[first].moving, slot),))
        slot += 1
    return tuple(phases), slot


class GaitProblem:
    """Collocation problem of the consecutive steps first..last of a gait, built once.

    Args:
        gait: any gait with this structure (its numbers are defaults only).
        first, last: 0-based indices of the first and last step (inclusive).
        opts: OCPOptions (N and the backend are structural; the design space is not).
        collision: the collision model; only its shape (planar, obstacle vertex
            counts, enabled) is structural.
        free_start: leave the first configuration free (its grippers on their sites, the
            moving one on the site it releases) instead of fixing it at the boundary
            pose; the last step must then have a target.  A planner's transition
            between stances whose chassis pose is free.
        free_ends: do not fix the home poses at the ends to numbers: hold their
            definition instead (grippers a and b on their sites by the pins, psi = 0, the
            jacks at d_home, limb c straight up; `home_coordinates`), so that they follow the
            robot's dimensions.  The whole of a gait that starts at home and ends its
            cycle at home raised.  Co-design's problem (`ocp.design`).
    """

    def __init__(self, gait: Gait, first: int, last: int, opts: OCPOptions,
                 collision: CollisionModel, free_start: bool = False,
                 free_ends: bool = False):
        n = len(gait.steps)
        if not (0 <= first <= last < n):
            raise ValueError(f"steps {first + 1}..{last + 1} are invalid: the gait has "
                             f"steps 1..{n}")
        self.first, self.last, self.opts = first, last, opts
        self.free_start, self.free_ends = free_start, free_ends
        if free_ends:
            check_home_ends(gait, first, last)
        self.structure = CollisionStructure.of(collision)
        phases, n_slots = phase_structure(gait, first, last, free_start)
        self.signature = _signature(gait, first, last, free_start, free_ends)
        n_state = 2 * (sum(opts.mesh) if opts.mesh else len(phases) * opts.N) + 1
        fixed = [] if free_start or free_ends else [0]
        if gait.steps[last].target is None:
            if free_start:
                raise ValueError("a problem with a free start must end with a grasp")
            if not free_ends:
                fixed.append(n_state - 1)
        self.home_points = (0, n_state - 1) if free_ends else ()
        measures = opts.objective is not None
        # gcc takes many minutes over the NLP with the measures (N = 10: over 5 min, where
        # the plain cycle's takes one at N = 40), so "auto" interprets it
        backend = "sx" if measures and opts.backend == "auto" else opts.backend
        if opts.mesh and len(opts.mesh) != len(phases):
            raise ValueError(f"mesh = {opts.mesh!r}: give one entry per step ({len(phases)})")
        self.transcription = Transcription(phases, opts.mesh or opts.N, n_slots, tuple(fixed),
                                           self.structure, dict(opts.ipopt), backend,
                                           opts.form, measures=measures)
        self.fixed = tuple(fixed)

    # -------------------------------------------------------------- pieces
    def _steps(self, gait: Gait):
        if _signature(gait, self.first, self.last, self.free_start,
                      self.free_ends) != self.signature:
            raise ValueError("this problem was built for another gait structure (grasping "
                             "pairs, targets, reference passive joints); build a new one")
        return gait.steps[self.first:self.last + 1]

    def p(self, params: Params, gait: Gait, objective: Objective | None = None
          ) -> np.ndarray:
        """The NLP's parameter vector for a robot, its collision model and a gait (and,
        in a problem with the measures, the objective's weights and the drives)."""
        truss, col = params.truss, params.collision
        sites = []
        for st in self._steps(gait):
            sites += [site.position(truss) for _, site in st.holds]
            if st.target is not None:
                sites.append(st.target.position(truss))
        if self.free_start and self._steps(gait)[0].release is not None:
            sites.append(self._steps(gait)[0].release.position(truss))
        # with collisions off the NLP holds no obstacle (CollisionStructure.of)
        obstacles = [v for ob in col.obstacles for v in ob.vertices] if col.enabled else []
        if self.structure != CollisionStructure.of(col):
            raise ValueError("this problem was built for another collision model shape "
                             "(planar, obstacles or on/off); build a new one")
        extra = {}
        if self.transcription.measures:
            extra = {"weights": (objective or Objective()).weights(),
                     "drives": params.drives.vector()}
        return self.transcription.layout.pack(
            theta=params.robot.vector(), u_ref=params.limits.ratings(),
            durations=[st.duration for st in self._steps(gait)],
            sites=np.array(sites).T.ravel(order="F") if sites else [],
            limb_gap=col.limb_gap, obstacle_gap=col.obstacle_gap,
            obstacles=np.array(obstacles).ravel() if obstacles else [], **extra)

    def _measure_bounds(self, bounds, start, objective: Objective, steps, params) -> None:
        """Durations (fixed, or free within step_time), the peak's epigraph and the rows
        bounding effort, energy and time, in place; the start's durations and z too."""
        tr = self.transcription
        lbx, ubx, lbg, ubg = bounds
        objective.check_steps(len(steps))
        lo, hi = objective.step_time
        for k, st in enumerate(steps):
            sl = tr.blocks.col("T", k)
            if objective.free_time:
                lbx[sl], ubx[sl] = lo, hi
            else:
                lbx[sl] = ubx[sl] = st.duration
            start[sl] = min(max(st.duration, lbx[sl][0]), ubx[sl][0])
        zs = slice(tr.blocks.offsets["Z"], tr.blocks.offsets["Z"] + tr.blocks.shapes["Z"][1])
        if objective.minimise == "peak" or objective.max_peak is not None:
            lbx[zs], ubx[zs] = 0.0, objective.bound("peak")
            w = np.concatenate([start[sl] for pv in tr.vars for sl in pv.w_sl])
            start[zs] = min(float(np.abs(w).max()), objective.bound("peak"))
        else:  # z at the effort limits' ratio: its rows repeat the effort bounds
            w_max = max(a / b for a, b in zip(params.limits.effort_limits(),
                                              params.limits.ratings()))
            lbx[zs] = ubx[zs] = start[zs] = w_max
        c0 = tr.blocks.offsets["C"]
        n_c = tr.blocks.shapes["C"][1]
        lbx[c0:c0 + 2] = ubx[c0:c0 + 2] = 0.0  # the running sums start at zero
        last = slice(c0 + 2 * (n_c - 1), c0 + 2 * n_c)
        ubx[last] = [objective.bound("effort"), objective.bound("energy")]
        start[c0:c0 + 2 * n_c] = 0.0
        for name, row in tr.measure_rows.items():
            lbg[row], ubg[row] = -np.inf, objective.bound(name)
        for k in range(len(steps)):  # the drawn power's slacks
            npp = 2 * tr.Ns[k] + 1
            rows = slice(tr.power_rows[k], tr.power_rows[k] + 6 * npp)
            cols = slice(tr.blocks.offsets[f"S{k}"], tr.blocks.offsets[f"S{k}"] + 6 * npp)
            if params.drives.regeneration or not objective.energy_active:
                lbx[cols] = ubx[cols] = start[cols] = 0.0  # the energy is not shaped by
                ubg[rows] = np.inf                            # S: its rows are lifted
            else:
                lbx[cols], ubx[cols] = 0.0, np.inf
                start[cols] = 1.0

    def _fixed_q(self, configs) -> dict:
        tr = self.transcription
        out = {0: configs[self.first]} if 0 in self.fixed else {}
        if tr.n_state - 1 in self.fixed:
            out[tr.n_state - 1] = configs[self.last + 1]
        return out

    def margins(self, params: Params, configs) -> dict:
        """Minimum |det| per phase and grasping motor: a fraction of its value at the
        phase's start pose (the boundary pose before the step)."""
        frac = self.opts.singularity_margin
        model = model_for(params)
        out = {}
        for k, ph in enumerate(self.transcription.phases):
            dets = np.asarray(chain_dets(model, ph.pair)(configs[self.first + k])).ravel()
            out[k] = {MOTOR_OF[limb]: frac * abs(float(dets[i])) for i, limb in enumerate(ph.pair)}
        return out

    def _motion(self, x: np.ndarray, params: Params, gait: Gait, objective) -> Guess:
        """The configurations of a decision vector, as a Guess (q only)."""
        return replace(self.values(x, params, gait, objective), v=[], a=[], u=[], lam=[])

    def values(self, x: np.ndarray, params: Params, gait: Gait,
               objective: Objective | None = None) -> Guess:
        """A decision vector's values at each phase's 2N+1 points, as a Guess: q, v, a
        (m, rad and their rates, canonical), u (N, N·m) and the grasp reactions (N)."""
        tr = self.transcription
        ratings = np.array(params.limits.ratings())
        per_phase = tr.unpack(np.asarray(x, float), self.p(params, gait, objective))
        return Guess([q for q, *_ in per_phase], [v for _, v, *_ in per_phase],
                     [a for _, _, a, *_ in per_phase], [w * ratings for *_, w, _ in per_phase],
                     [r for *_, r in per_phase])

    def pack(self, guess: Guess, params: Params) -> np.ndarray:
        """The decision vector of a guess of this problem's phases (each (2N+1, ·) array
        in the units of `values`), its separating lines set from its configurations."""
        return pack_guess(self.transcription, guess, model_for(params), params.limits,
                          params.collision)

    # --------------------------------------------------------------- solve
    def solve(self, passive: tuple, params: Params, gait: Gait,
              x0: np.ndarray | None = None, objective: Objective | None = None,
              signs_from_start: bool = False) -> OCPResult:
        """Solve for one passive schedule (one name or "" per step) on one robot and gait.

        Args:
            passive: per step, the passive effort or "" (all six active).
            params: the robot, its limits, the truss and the collision model.
            gait: the gait on params.truss (with this problem's structure).
            x0: a warm start (a previous result's x); default: the consistent baseline.
            objective: what to minimise, in a problem built with the measures (default:
                the options' objective).
            signs_from_start: take the sign each margin determinant keeps from x0's
                motion instead of the baseline's (a motion of another robot continued:
                the co-design's; the baseline of this one may pass a singularity on the
                other side).
        """
        prep = self.prepare(passive, params, gait, x0, objective, signs_from_start)
        return solve(self.transcription, model_for(params), params.limits, prep.p,
                     prep.bounds, prep.start, prep.times, tuple(passive), prep.steps,
                     prep.cycles, prep.config)

    def prepare(self, passive: tuple, params: Params, gait: Gait,
                x0: np.ndarray | None = None, objective: Objective | None = None,
                signs_from_start: bool = False) -> "Prepared":
        """Everything `solve` hands IPOPT, checked, without solving (the arguments as
        `solve`'s)."""
        steps = self._steps(gait)
        if len(passive) != len(steps):
            raise InputError(f"passive = {passive!r}: give one entry per step "
                             f"({len(steps)} steps)")
        for st, name in zip(steps, passive):
            allowed = candidates(st.grasping, "extended")
            if name not in allowed:
                raise InputError(f"step {st.index}: passive = {name!r} is not an actuator of "
                                 f"the grasping limbs {st.grasping} (choose from "
                                 f"{', '.join(c or 'none' for c in allowed)})")
        tr = self.transcription
        model = model_for(params)
        configs = boundary_configurations(params, gait)
        guess = baseline_guess(params, gait, self.first, self.last, passive, tr.Ns)
        end_angle = {0: approach_angle(params, gait)} if tr.phases[0].end_angle else {}
        bounds = bounds_for(tr, params.limits, tuple(passive), self._fixed_q(configs),
                            end_angle, self.margins(params, configs),
                            det_signs(tr, model, guess if not (signs_from_start and x0 is not None)
                                      else self._motion(x0, params, gait, objective)),
                            grasp_limits(params, steps))
        start = (pack_guess(tr, guess, model, params.limits, params.collision) if x0 is None
                 else np.array(x0, float))
        objective = objective or self.opts.objective
        if tr.measures:
            self._measure_bounds(bounds, start, objective or Objective(), steps, params)
        for s in self.home_points:
            sl = tr.node_q[s]
            for i, value in home_coordinates(params.limits).items():
                bounds[0][sl.start + i] = bounds[1][sl.start + i] = value
        start = np.clip(start, bounds[0], bounds[1])
        times = collocation_times(tr.Ns, [st.duration for st in steps],
                                  gait.start_times()[self.first])
        config = {"steps": [st.index for st in steps], "N": self.opts.N,
                  **({"mesh": list(tr.Ns)} if self.opts.mesh else {}),
                  "singularity_margin": self.opts.singularity_margin,
                  "collisions": params.collision.enabled, "nlp_size": list(tr.nlp_size)}
        if objective is not None:
            config["objective"] = objective.__dict__
        return Prepared(self.p(params, gait, objective), bounds, start, times,
                        tuple(st.index for st in steps), tuple(st.cycle for st in steps),
                        config)


@dataclass(frozen=True)
class Prepared:
    """One solve's data: p, (lbx, ubx, lbg, ubg), the start x, the sample times, and the
    steps' indices, cycles and plain-data config."""

    p: np.ndarray
    bounds: tuple
    start: np.ndarray
    times: list
    steps: tuple
    cycles: tuple
    config: dict


def home_coordinates(limits) -> dict:
    """Home's coordinates by index in q (docs/model.md): psi 0, the three jacks at
    `limits.d_home` (m) and phi_c π/2; grippers a and b on their sites close it
    (`climbot.model.closure.home_pose`)."""
    return {2: 0.0, **{jack_index(k): limits.d_home for k in LIMBS}, motor_index("c"): math.pi / 2}


def grasp_limits(params: Params, steps) -> dict:
    """Per phase (0-based in `steps`), the largest |reaction| of its two grippers: x and y
    of the pair's first, then its second's (N, world frame), by the member each one's
    site is on (`climbot.model.params.Grippers`)."""
    out = {}
    for k, st in enumerate(steps):
        held = dict(st.holds)
        out[k] = np.concatenate([params.grippers.limits_xy(held[limb].pole, held[limb].height)
                                 for limb in normalise_pair(st.grasping)])
    return out


def check_home_ends(gait: Gait, first: int, last: int) -> None:
    """Raise ValueError unless steps first..last start at home (the gait's first step, a
    and b grasping their home sites) and end their cycle at home raised (a and b
    grasping)."""
    st0, st1 = gait.steps[first], gait.steps[last]
    home = {"a": (0, 0.0), "b": (1, 0.0)}
    holds0 = {k: (s.pole, s.height) for k, s in st0.holds}
    if first != 0 or holds0 != home:
        raise ValueError(f"the design needs a gait whose first step starts at home (a at "
                         f"pole 0, b at pole 1, height 0); step {st0.index} holds "
                         f"{', '.join(f'{k} at {v[0]}:{v[1]:g}' for k, v in holds0.items())}")
    if not (st1.ends_cycle and st1.target is None and set(st1.grasping) == {"a", "b"}):
        raise ValueError(f"the design needs a gait whose last step ends its cycle at home "
                         f"raised, with a and b grasping; step {st1.index} does not")


def _signature(gait: Gait, first: int, last: int, free_start: bool = False,
               free_ends: bool = False) -> tuple:
    head = ("free", gait.steps[first].release is not None) if free_start else (first == 0,)
    if free_ends:
        head += ("free_ends",)
    return tuple((st.grasping, st.target is not None, st.passive)
                 for st in gait.steps[first:last + 1]) + head


def gait_problem(gait: Gait, first: int, last: int, opts: OCPOptions,
                 collision: CollisionModel, free_start: bool = False,
                 free_ends: bool = False) -> GaitProblem:
    """Cached GaitProblem, built once per gait structure, options and collision shape.

    Robot parameters, limits, truss, sites and durations are not part of the
    key: they enter the NLP through p and the bounds at solve time.
    """
    signature = _signature(gait, first, last, free_start, free_ends)
    # an objective's numbers are data: one problem with the measures serves them all
    key = (signature, first, last,
           replace(opts, objective=None if opts.objective is None else Objective()),
           CollisionStructure.of(collision))
    if key not in _PROBLEMS:
        if len(_PROBLEMS) >= 8:
            _PROBLEMS.pop(next(iter(_PROBLEMS)))
        _PROBLEMS[key] = GaitProblem(gait, first, last, opts, collision,
                                     free_start=free_start, free_ends=free_ends)
    return _PROBLEMS[key]


_PROBLEMS: dict = {}
"""Built problems by structure key, oldest first (at most 8 kept)."""


def baseline_guess(params: Params, gait: Gait, first: int, last: int, passive: tuple,
                   N) -> Guess:
    """The consistent baseline of steps first..last sampled at the 2N+1 collocation points
    per step (N one number, or one per step), with efforts and reactions from inverse
    dynamics for each step's passive choice (shared out over all six where that choice is
    singular along the baseline)."""
    model = model_for(params)
    configs = boundary_configurations(params, gait)
    Ns = (N,) * (last - first + 1) if isinstance(N, int) else tuple(N)
    g = Guess([], [], [], [], [])
    for k, name, n in zip(range(first, last + 1), passive, Ns):
        samples = 2 * n + 1
        zeros = np.zeros((3, samples))
        st = gait.steps[k]
        ind = model.independent_indices(st.passive)
        seg = joint_quintic_segment(params, st, st.anchors(params.truss), configs[k],
                                    configs[k + 1][ind], 0.0, samples)
        states = (seg.q.T, seg.qd.T, seg.qdd.T, zeros)
        u, lam, cond = model.inverse_dynamics_function(st.grasping, name or ()).map(samples)(
            *states)
        if np.min(np.asarray(cond)) < 1e-9:
            u, lam, _ = model.inverse_dynamics_function(st.grasping, ()).map(samples)(*states)
            u = np.asarray(u)
            if name:
                u[EFFORTS.index(name)] = 0.0
        g.q.append(seg.q)
        g.v.append(seg.qd)
        g.a.append(seg.qdd)
        g.u.append(np.asarray(u).T)
        g.lam.append(np.asarray(lam).T)
    return g
