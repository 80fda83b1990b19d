"""Hermite-Simpson direct collocation of the grasped robot, in implicit form.

A problem is a chain of phases (one per gait step).  Each phase has a
constant grasping pair and N intervals.  Its 2N+1 points are the nodes
(even indices) and the interval midpoints (odd).  Consecutive phases share
their switch point's configuration, and the velocity there is zero.

Three forms of the same discrete problem (`Transcription(form=...)`); they
have the same solutions, and tests check that one's optimum is the other's:

"separated" (the default).  Decision variables, in column blocks:
    Q, V  (9 x S)       configuration and velocity at the S state points
                        (S = P·2N + 1; switch points shared)
    A_k, W_k, R_k       per phase, at each of its 2N+1 points: accelerations (9),
                        efforts over their ratings (6, u = w · u_ref) and grasp
                        reactions over 100 N (4, lam = 100 r)
    L     (2 n_lines x S) separating lines (angle, offset) of each limb pair and
                        each (obstacle, limb) pair, when collisions are on
  Constraints (a fixed point skips the position-level ones):
    dynamics            (M a + h − B u − Aᵀ lam) / scale = 0      (9 per point, implicit)
    acceleration        A a + Ȧ v = 0                             (4 per point)
    velocity            A v = 0                                   (4 per interior point)
  and per interval the separated Hermite-Simpson defects on the phase's five
  *independent* coordinates only: the jacks, the moving limb's phi and one
  grasping motor's phi (the "partition").  The dependent coordinates follow
  from the grasps at every point, so the grasps hold exactly and no equation
  is redundant.  M a + h is computed by virtual work over the seven bodies
  (SymbolicModel.generalised_force), never as a 9 x 9 matrix times a vector.

"lagrangian".  The same, with M a + h formed from M and h: the transcription
before issue 10, kept to measure against (its Hessian is four times heavier).

"reduced".  About half the variables: Q at the nodes only, and per phase
the four dependent coordinates at the midpoints, the five independent
velocities at the nodes, the five independent accelerations and the six
efforts at every point.  The midpoints' independent q and v are the Hermite
interpolant's (compressed Hermite-Simpson); the dependent velocities and
accelerations and the reactions are eliminated through the grasps with
A[:, dependent]⁻¹ (its det is the one the singularity margin keeps away from
zero).  The dynamics' five independent rows remain.  It is exact, but the
elimination makes its Hessian seven times heavier, so it is slower per
iteration on this problem (measured in scripts/bench_ocp.py).

Every form also has:
    singularity margin  ±det A[:, (x, y, psi, phi_c)] ≥ margin_c for both grasping motors c
    grasps              gripper_i(q) − site_i = 0 for every gripper pinned at a state point
    separation          each line keeps its two bodies the model's gap apart (>= 0 rows)

Every per-point quantity comes from one SX Function per grasping pair, built
from climbot's model Functions and `map`ped over the points.  The NLP itself
is an MX graph of those maps and of linear slicing (or, on the "sx" backend,
the same graph expanded).  Its generated code holds each point Function
once, so compiling it takes seconds to a minute, once per structure: the
library is cached on disk by a hash of the expression.

The passive effort is not part of the structure: it is set at solve time by
the bounds w = 0.  One built NLP therefore serves every candidate of both
design spaces.  Nothing of the robot is structural either: its parameters
(lengths, masses, inertias, gravity), the ratings, the step durations, the
grasp sites and the collision gaps and obstacle vertices enter through the
NLP parameter vector p (`ParameterLayout`), and the strokes, motor ranges
and effort limits are bounds.  One built NLP serves any robot of this
topology on any truss.

Objective: J = Σ_phases ∫ Σ_j (u_j / u_ref_j)² dt, by Simpson's rule.
"""

from __future__ import annotations

import fcntl
import os
import platform
import shutil
import subprocess
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from climbot.model.collision import LIMB_PAIRS
from climbot.model.dynamics import RobotModel, moving_limb, normalise_pair, symbolic_model
from climbot.model.kinematics import EFFORT_COORDINATE, EFFORTS, MOTOR_OF, NQ, motor_index
from climbot.model.measures import MEASURES, power_function
from climbot.model.params import LIMBS, ROBOT_FIELDS
from climbot.model.trajectory import end_slopes
from climbot.runtime.errors import InputError
from climbot.runtime.interrupts import StopCallback
from climbot.runtime.store import content_key, sweep_stale, temp_folder
from ocp.solver import ipopt_solver

DYNAMICS_SCALE = np.array([100, 100, 10, 100, 100, 100, 10, 10, 10], float)
"""Row scaling of the dynamics residual: 100 N for force rows, 10 N·m for torque rows."""
REACTION_SCALE = 100.0
"""Grasp reactions are decided in units of 100 N."""
"""The measures of a problem built with them, in the order of its weights and rows."""


@dataclass(frozen=True)
class PhaseDef:
    """One phase (gait step) of a collocation problem: its structure only.

    Attributes:
        pair: grasping pair ("ab", "bc", "ac").
        sites: (limb, slot) of each grasping gripper: slot k is the k-th site
            position in the NLP's parameters (ParameterLayout.sites).
        end_sites: (limb, slot) of grippers pinned at the phase's last point
            besides the pair (the moving gripper's grasp target).
        start_sites: (limb, slot) of grippers pinned at the phase's first point
            besides the pair (the site the moving gripper lets go of, where that
            point is not fixed: a planner's transition with a free start).
        end_angle: constrain the moving limb's absolute angle at the end to a
            value given at solve time.
        partition: the grasping motor whose angle is a *dependent* coordinate
            of the transcription (the other grasping motor's is independent).
    """

    pair: str
    sites: tuple
    end_sites: tuple = ()
    end_angle: bool = False
    start_sites: tuple = ()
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

    def dependent(self) -> list[int]:
        """Indices in q of the dependent coordinates (four): x, y, psi and the partition
        motor's angle.  A[:, dependent] is the matrix whose det the margin bounds."""
        return [0, 1, 2, EFFORT_COORDINATE[self.partition]]


@dataclass(frozen=True)
class CollisionStructure:
    """What of the collision model shapes the NLP (its numbers go into p).

    Attributes:
        limb_pairs: keep the three limb pairs apart (the limbs share one plane).
        obstacles: the number of vertices of each obstacle polygon.
    """

    limb_pairs: bool = False
    obstacles: tuple = ()

    @classmethod
    def of(cls, collision) -> "CollisionStructure":
        if not collision.enabled:
            return cls()
        return cls(collision.limbs_kept_apart,
                   tuple(len(o.vertices) for o in collision.obstacles))

    @property
    def n_lines(self) -> int:
        """Separating lines per state point."""
        return (len(LIMB_PAIRS) if self.limb_pairs else 0) + len(LIMBS) * len(self.obstacles)


class ParameterLayout:
    """Where each number sits in the NLP's parameter vector p.

    p = (theta (robot, ROBOT_FIELDS order), u_ref (6 ratings), T_1..T_P (s),
         site positions (x, y per slot, m), limb gap (m), obstacle gap (m),
         obstacle vertices (x, y each, m)
         [, objective weights of (effort, energy, peak, time), drives (Drives.vector())])
    (the last two in a problem with the measures, `Transcription(measures=True)`)
    """

    def __init__(self, n_phases: int, n_slots: int, collision: CollisionStructure,
                 measures: bool = False):
        sizes = [("theta", len(ROBOT_FIELDS)), ("u_ref", 6), ("durations", n_phases),
                 ("sites", 2 * n_slots), ("limb_gap", 1), ("obstacle_gap", 1),
                 ("obstacles", 2 * sum(collision.obstacles))]
        if measures:
            sizes += [("weights", len(MEASURES)), ("drives", 13)]
        self.slices, n = {}, 0
        for name, size in sizes:
            self.slices[name] = slice(n, n + size)
            n += size
        self.size = n

    def pack(self, **values) -> np.ndarray:
        p = np.zeros(self.size)
        for name, value in values.items():
            sl = self.slices[name]
            value = np.asarray(value, float).ravel()
            if value.size != sl.stop - sl.start:
                raise ValueError(f"p.{name}: {value.size} values, expected {sl.stop - sl.start}")
            p[sl] = value
        return p


@dataclass
class PhaseVars:
    """x-slices of one phase's efforts (per point) and g-rows of its candidate bounds."""

    w_sl: list = field(default_factory=list)
    margin_rows: list = field(default_factory=list)  # per point: [(motor, g index), ...]
    angle_row: int | None = None
    rate_rows: int = 0   # first row of the efforts' rates at the intervals' ends (12 N rows)
    speed_rows: int = 0  # first row of the joints' speed control points (12 N rows)
    sample_speed_rows: int | None = None  # the reduced form's joint speeds (6 (2N+1) rows)
    reaction_rows: int | None = None  # the reduced form's grasp reactions, N (4 (2N+1) rows)

    def limit_rows(self, n: int) -> list[slice]:
        """The g-rows of the speed, rate and grasp limits of a phase of n intervals."""
        out = [slice(self.rate_rows, self.rate_rows + 12 * n),
               slice(self.speed_rows, self.speed_rows + 12 * n)]
        if self.sample_speed_rows is not None:
            out.append(slice(self.sample_speed_rows, self.sample_speed_rows + 6 * (2 * n + 1)))
        if self.reaction_rows is not None:
            out.append(slice(self.reaction_rows, self.reaction_rows + 4 * (2 * n + 1)))
        return out


JOINTS = [3, 4, 5, 6, 7, 8]
"""The actuated coordinates' indices in q (the jacks', then the motors')."""


def effort_rates(w):
    """Per interval, the slope (per unit of the interval's length) of the quadratic through
    the efforts at its node, midpoint and node, at both ends: (12, N) from w (6, 2N+1).
    Bounding these bounds the rate everywhere between the samples
    (`climbot.model.trajectory.end_slopes`)."""
    return ca.vertcat(*end_slopes(w))


def speed_control_points(v):
    """Per interval, the inner Bézier control points of the velocity's quadratic (through
    its node, midpoint and node: the derivative of Hermite-Simpson's cubic) on the
    interval's two halves: (2 rows, N) from v (rows, 2N+1).  A quadratic lies in the
    convex hull of its control points, so bounding these and the samples bounds the
    speed everywhere between the samples; the bound is conservative by at most |p''|/32
    (p'' the quadratic's second derivative per unit interval squared)."""
    v0, vm, v1 = v[:, 0:-1:2], v[:, 1::2], v[:, 2::2]
    return ca.vertcat(0.25 * v0 + vm - 0.25 * v1, -0.25 * v0 + vm + 0.25 * v1)


@lru_cache(maxsize=None)
def chain_dets_symbolic(pair: str) -> ca.Function:
    """chain_dets_<pair>(q, theta) -> det (2x1): det A[:, (x, y, psi, phi_c)] for the pair's
    two motors c, in the pair's order.  Zero where the active set with motor c passive is
    singular; the singularity margin bounds them away from zero."""
    sym = symbolic_model()
    q, theta = ca.SX.sym("q", NQ), ca.SX.sym("theta", len(ROBOT_FIELDS))
    amat = sym.grasp(pair).jacobian(q, theta)
    dets = ca.vertcat(*[ca.det(amat[:, [0, 1, 2, motor_index(k)]]) for k in pair])
    return ca.Function(f"chain_dets_{pair}", [q, theta], [dets], ["q", "theta"], ["det"])


def chain_dets(model: RobotModel, pair: str) -> ca.Function:
    """chain_dets_<pair>(q) -> det (2x1) of one robot (see chain_dets_symbolic)."""
    return model.bound(chain_dets_symbolic(pair))


@lru_cache(maxsize=None)
def point_function(pair: str, lagrangian: bool = False) -> ca.Function:
    """SX Function of everything evaluated at one point of a phase grasping with `pair`.

    point_<pair>(q, v, a, w, r, theta, u_ref) -> dyn (9, scaled), acc (4), vel (4),
    det (2), L (1): the dynamics residual, the acceleration- and velocity-level
    grasp constraints, det A[:, (x, y, psi, phi_c)] for the pair's two motors in
    the pair's order, and the running cost Σ w².  theta and u_ref are the robot's
    parameters and the six ratings (u = w · u_ref).  M a + h is the virtual-work
    force (SymbolicModel.generalised_force); `lagrangian` forms M and h instead,
    as the transcription did before (the same values, a four times heavier Hessian).
    """
    sym = symbolic_model()
    q, v, a = (ca.SX.sym(n, NQ) for n in ("q", "v", "a"))
    w, r = ca.SX.sym("w", 6), ca.SX.sym("r", 4)
    theta, u_ref = ca.SX.sym("theta", len(ROBOT_FIELDS)), ca.SX.sym("u_ref", 6)
    grasp = sym.grasp(pair)
    amat = grasp.jacobian(q, theta)
    force = (sym.mass_matrix(q, theta) @ a + sym.bias(q, v, theta) if lagrangian
             else sym.generalised_force(q, v, a, theta))
    resid = force - ca.DM(sym.B) @ (w * u_ref) - amat.T @ (REACTION_SCALE * r)
    dets = chain_dets_symbolic(pair)(q, theta)
    return ca.Function(f"point_{pair}", [q, v, a, w, r, theta, u_ref],
                       [resid / DYNAMICS_SCALE, amat @ a + grasp.drift(q, v, theta), amat @ v,
                        dets, ca.sumsqr(w)], ["q", "v", "a", "w", "r", "theta", "u_ref"],
                       ["dyn", "acc", "vel", "det", "L"])


def _reduced_expressions(pair: str, partition: str):
    """SX of one point of the reduced form: the inputs and (dyn, det, L, v, a, lam)."""
    sym = symbolic_model()
    ind = PhaseDef(pair, (), partition=partition).independent()
    dep = PhaseDef(pair, (), partition=partition).dependent()
    q = ca.SX.sym("q", NQ)
    vi, ai = ca.SX.sym("v_ind", 5), ca.SX.sym("a_ind", 5)
    w = ca.SX.sym("w", 6)
    theta, u_ref = ca.SX.sym("theta", len(ROBOT_FIELDS)), ca.SX.sym("u_ref", 6)
    grasp = sym.grasp(pair)
    amat = grasp.jacobian(q, theta)
    a_dep, a_ind = amat[:, dep], amat[:, ind]
    place_i, place_d = ca.DM(_selector(ind)), ca.DM(_selector(dep))
    inv = ca.inv_minor(a_dep)  # by cofactors: small exact expressions, cheap derivatives
    v = place_i @ vi - place_d @ (inv @ (a_ind @ vi))
    a = place_i @ ai - place_d @ (inv @ (a_ind @ ai + grasp.drift(q, v, theta)))
    resid = sym.generalised_force(q, v, a, theta) - ca.DM(sym.B) @ (w * u_ref)
    lam = inv.T @ resid[dep]
    dyn = (resid[ind] - a_ind.T @ lam) / DYNAMICS_SCALE[ind]
    dets = chain_dets_symbolic(pair)(q, theta)
    return [q, vi, ai, w, theta, u_ref], (dyn, dets, ca.sumsqr(w), v, a, lam)


_REDUCED_IN = ["q", "v_ind", "a_ind", "w", "theta", "u_ref"]


@lru_cache(maxsize=None)
def reduced_point_function(pair: str, partition: str) -> ca.Function:
    """SX Function of one point of the reduced form of a phase grasping with `pair`.

    reduced_<pair>_<partition>(q, v_ind, a_ind, w, theta, u_ref) -> dyn (5, scaled),
    det (2), L (1).  v_ind and a_ind are the velocities and accelerations of the
    five independent coordinates (PhaseDef.independent).  The dependent ones
    follow from the grasps, A v = 0 and A a + Ȧ v = 0, solved with
    A[:, dependent]; the reactions follow from the dynamics' dependent rows,
    A[:, dependent]ᵀ lam = (M a + h − B u)[dependent].  dyn is the rest: the
    dynamics' independent rows (M a + h − B u − Aᵀ lam)[independent], so that
    dyn = 0 is the whole equation of motion with the grasps holding.
    """
    ins, (dyn, dets, run, *_) = _reduced_expressions(pair, partition)
    return ca.Function(f"reduced_{pair}_{partition}", ins, [dyn, dets, run], _REDUCED_IN,
                       ["dyn", "det", "L"])


@lru_cache(maxsize=None)
def recover_function(pair: str, partition: str) -> ca.Function:
    """recover_<pair>_<partition>(q, v_ind, a_ind, w, theta, u_ref) -> v (9), a (9),
    lam (4, N): every velocity, acceleration and grasp reaction of a reduced point."""
    ins, (*_, v, a, lam) = _reduced_expressions(pair, partition)
    return ca.Function(f"recover_{pair}_{partition}", ins, [v, a, lam], _REDUCED_IN,
                       ["v", "a", "lam"])


@lru_cache(maxsize=None)
def separation_function(structure: CollisionStructure) -> ca.Function:
    """separation(q, lines, theta, limb_gap, obstacle_gap, obstacles) -> rows (>= 0).

    One separating line per limb pair (if planar) and per (obstacle, limb):
    line i is n_i·x = c_i with n_i = (cos α_i, sin α_i), lines[2i:2i+2] = (α_i, c_i).
    For a limb pair (i, j): limb i's two axis end points lie at least half the
    gap on the positive side, limb j's on the negative side.  For an obstacle:
    its vertices lie on the positive side, the limb's end points the whole gap
    on the negative side.  Every row is >= 0 exactly when the line separates
    with that margin, so the axis distance is at least the gap.
    """
    sym = symbolic_model()
    q, theta = ca.SX.sym("q", NQ), ca.SX.sym("theta", len(ROBOT_FIELDS))
    lines = ca.SX.sym("lines", 2 * structure.n_lines)
    limb_gap, ob_gap = ca.SX.sym("limb_gap"), ca.SX.sym("obstacle_gap")
    verts = ca.SX.sym("obstacles", 2 * sum(structure.obstacles))
    ends = {k: (sym.vertices(q, theta)[:, i], sym.grippers(q, theta)[:, i])
            for i, k in enumerate(LIMBS)}
    rows, line = [], 0

    def normal(i):
        return ca.vertcat(ca.cos(lines[2 * i]), ca.sin(lines[2 * i])), lines[2 * i + 1]

    if structure.limb_pairs:
        for i, j in LIMB_PAIRS:
            n, c = normal(line)
            rows += [ca.dot(n, p) - c - limb_gap / 2 for p in ends[i]]
            rows += [c - ca.dot(n, p) - limb_gap / 2 for p in ends[j]]
            line += 1
    start = 0
    for count in structure.obstacles:
        poly = [verts[start + 2 * m:start + 2 * m + 2] for m in range(count)]
        start += 2 * count
        for k in LIMBS:
            n, c = normal(line)
            rows += [ca.dot(n, p) - c for p in poly]
            rows += [c - ca.dot(n, p) - ob_gap for p in ends[k]]
            line += 1
    return ca.Function("separation", [q, lines, theta, limb_gap, ob_gap, verts],
                       [ca.vertcat(*rows)], ["q", "lines", "theta", "limb_gap",
                                             "obstacle_gap", "obstacles"], ["rows"])


class _Blocks:
    """The decision vector x as consecutive named column blocks (each column contiguous)."""

    def __init__(self):
        self.shapes: dict[str, tuple[int, int]] = {}
        self.offsets: dict[str, int] = {}
        self.size = 0

    def add(self, name: str, rows: int, cols: int) -> None:
        self.shapes[name], self.offsets[name] = (rows, cols), self.size
        self.size += rows * cols

    def matrices(self, x) -> dict:
        return {name: ca.reshape(x[self.offsets[name]:self.offsets[name] + r * c], r, c)
                for name, (r, c) in self.shapes.items()}

    def col(self, name: str, j: int) -> slice:
        rows = self.shapes[name][0]
        start = self.offsets[name] + rows * j
        return slice(start, start + rows)


FORMS = ("separated", "reduced", "lagrangian")


class Transcription:
    """The NLP of a chain of phases: built once, solved with new bounds and parameters.

    Args:
        phases: the phases in order.
        N: intervals per phase (>= 2): one number for every phase, or one per phase (a
            refined mesh: `ocp.refine`).
        n_slots: how many grasp-site positions p holds.
        fixed: state-point indices (nodes) whose configuration is fixed at solve
            time (their position-level constraints are skipped: they hold by the data).
        collision: which separating lines the NLP has.
        ipopt_options: extra options for IPOPT.
        backend: how the NLP is evaluated (measured in scripts/bench_ocp.py):
            "auto"     the default: $CLIMBOT_BACKEND if set, else "compiled" where a
                       C compiler ($CC or gcc) is on PATH, else "sx",
            "sx"       one flat SX graph, interpreted (no compiler; built in every
                       process: 2 s for one step, 14 s for the cycle at N = 40),
            "mx"       an MX graph of mapped point Functions, interpreted,
            "compiled" the "mx" graph's generated C, compiled once with gcc -O1 and
                       cached on disk under climbot.runtime.compiled.cache_dir(), keyed by a
                       hash of the NLP's expression: a later build of the same
                       structure, in any process, loads it in well under a second.
        form: "separated" (the default), "reduced" or "lagrangian"; see the module
            doc.  All three have the same solution.

    Attributes:
        solver: the casadi nlpsol (IPOPT, exact Hessian).
        layout: the ParameterLayout of p.
        node_q: per state point that is a node, the slice of its configuration in x
            (None at midpoints).
        lines: per state point, the slice of its separating lines in x.
        vars: per phase, a PhaseVars (effort slices, margin and angle rows).
        values: Function(x, p) -> per phase q, v, a, w, r (each rows x (2N+1), the
            points in time order): every quantity at every point, recovered from x.
        nlp_function: Function(x, p) -> (f, g), the NLP itself (an "sx" one can be
            called on SX symbols: `ocp.design` composes several with shared parameters).
        lbx, ubx, lbg, ubg: the default bounds; callers copy and specialise them.
        build_time: seconds spent building the NLP and the solver.
    """

    def __init__(self, phases, N: int, n_slots: int, fixed: tuple[int, ...] = (),
                 collision: CollisionStructure = CollisionStructure(),
                 ipopt_options: dict | None = None, backend: str = "auto",
                 form: str = "separated", measures: bool = False):
        """Long because: each argument is one independent choice of the NLP's shape (the
        class doc lists them); the options objects upstream (`ocp.problem.OCPOptions`)
        bundle them for callers."""
        Ns = (N,) * len(tuple(phases)) if isinstance(N, int) else tuple(N)
        if len(Ns) != len(tuple(phases)) or not all(isinstance(n, int) and n >= 2 for n in Ns):
            raise ValueError(f"N = {N!r} is invalid: use an integer >= 2 intervals per step, "
                             f"or one per phase")
        backend = resolve_backend(backend)
        if form not in FORMS:
            raise ValueError(f"form = {form!r} is invalid: use one of {', '.join(FORMS)}")
        self.backend, self.form = backend, form
        sym = ca.SX if backend == "sx" else ca.MX
        t0 = time.perf_counter()
        self.phases, self.Ns, self.collision = tuple(phases), Ns, collision
        self.node0 = tuple(int(sum(Ns[:k])) for k in range(len(Ns) + 1))  # first node per phase
        self.model = symbolic_model()
        P = len(self.phases)
        S = 2 * self.node0[-1] + 1
        self.n_state = S
        self.fixed = tuple(sorted(set(i % S for i in fixed)))
        if any(s % 2 for s in self.fixed):
            raise ValueError(f"fixed = {fixed!r}: only nodes (even state points) can be fixed")
        if measures and form == "reduced":
            raise ValueError("the measures (energy, peak, free time) need the separated or "
                             "lagrangian form: the reduced one has no velocities at the "
                             "midpoints")
        self.measures = measures
        self.layout = layout = ParameterLayout(P, n_slots, collision, measures)
        blocks = self._blocks(P, S)
        self.blocks, self.nx = blocks, blocks.size
        x = sym.sym("x", blocks.size)
        blk = blocks.matrices(x)
        node_col = (lambda s: s) if form != "reduced" else (lambda s: s // 2)
        self.node_q = [blocks.col("Q", node_col(s)) if (form != "reduced" or s % 2 == 0)
                       else None for s in range(S)]
        self.lines = [blocks.col("L", s) for s in range(S)]
        self.lbx, self.ubx = np.full(blocks.size, -np.inf), np.full(blocks.size, np.inf)
        p = sym.sym("p", layout.size)
        part = {name: p[sl] for name, sl in layout.slices.items()}
        self._g, self._lbg, self._ubg, self._ng = [], [], [], 0
        self.joint_rows = []  # (first g row, coordinate indices, columns): bounded like q
        self.power_rows = []  # per phase: first row of P - S <= 0 (6 x (2N+1) rows)
        self.vars = []
        objective, energy_exact, q_state, values = self._phases(blk, part)
        # every state point's configuration, in time order (switch points once)
        Q = ca.horzcat(*[qk[:, :2 * n] for qk, n in zip(q_state, Ns)], q_state[-1][:, -1])
        self._pin_rows(Q, part, n_slots)
        if collision.n_lines:  # separating lines at every state point
            sep = separation_function(collision).map(S)(
                Q, blk["L"], part["theta"], part["limb_gap"], part["obstacle_gap"],
                part["obstacles"])
            self._add(sep, 0.0, np.inf)
        if measures:
            objective = self._measure_rows(x, p, blk, part, objective, energy_exact)
        self.lbg, self.ubg = np.concatenate(self._lbg), np.concatenate(self._ubg)
        g = ca.vertcat(*self._g)
        del self._g, self._lbg, self._ubg
        self.nlp_size = (blocks.size, g.numel())
        self.values = ca.Function("values", [x, p], [m for vals in values for m in vals])
        self._stop = StopCallback(blocks.size, g.numel(), layout.size)  # IPOPT holds a pointer
        nlp = {"x": x, "p": p, "f": objective, "g": g}
        self.nlp_function = ca.Function("nlp", [x, p], [objective, g], ["x", "p"], ["f", "g"])
        if backend == "compiled":
            self.library = _compiled_library(nlp)
        self.solver, self.options = ipopt_solver(
            "climbot_ocp", self.library if backend == "compiled" else nlp, ipopt_options,
            self._stop)
        self.build_time = time.perf_counter() - t0

    def _blocks(self, P: int, S: int) -> "_Blocks":
        """The decision vector's blocks: per form the states, accelerations, efforts and
        reactions, the separating lines, and with the measures T, Z, C and S."""
        Ns = self.Ns
        blocks = _Blocks()
        if self.form != "reduced":
            blocks.add("Q", NQ, S)
            blocks.add("V", NQ, S)
            for k in range(P):
                blocks.add(f"A{k}", NQ, 2 * Ns[k] + 1)
                blocks.add(f"W{k}", 6, 2 * Ns[k] + 1)
                blocks.add(f"R{k}", 4, 2 * Ns[k] + 1)
        else:
            blocks.add("Q", NQ, self.node0[-1] + 1)  # configurations at the nodes
            for k in range(P):
                blocks.add(f"D{k}", 4, Ns[k])      # dependent coordinates at the midpoints
                blocks.add(f"V{k}", 5, Ns[k] + 1)  # independent velocities at the nodes
                blocks.add(f"A{k}", 5, 2 * Ns[k] + 1)  # independent accelerations, every point
                blocks.add(f"W{k}", 6, 2 * Ns[k] + 1)
        blocks.add("L", 2 * self.collision.n_lines, S)
        if self.measures:
            # Every measure is laid out so that no constraint row or column is dense (a
            # dense one makes CasADi's Jacobian coloring, and so the build and every
            # evaluation, many times dearer): the peak's epigraph z has a copy per point,
            # chained equal; effort and energy are running sums over the nodes, whose
            # last entries the bounds and the objective take.
            blocks.add("T", 1, P)  # step durations, s (fixed by their bounds unless free)
            blocks.add("Z", 1, 2 * self.node0[-1] + P)  # |w| <= z at every point of every phase
            blocks.add("C", 2, self.node0[-1] + 1)  # running effort and energy at the nodes
            for k in range(P):     # drawn power >= 0 and >= P per actuator and point, W
                blocks.add(f"S{k}", 6, 2 * Ns[k] + 1)
        return blocks

    def _phases(self, blk: dict, part: dict):
        """Every phase's rows, in order: (the effort objective, the exact energy, per phase
        its configurations (9 x (2N+1)), per phase its values)."""
        theta, u_ref = part["theta"], part["u_ref"]
        objective, energy_exact = 0, 0  # energy: ∫ Σ max(P, 0) (or ∫ Σ P), for the reports
        q_state, values = [], []
        for k, ph in enumerate(self.phases):
            N, npp = self.Ns[k], 2 * self.Ns[k] + 1
            simpson = np.ones(npp)
            simpson[1::2] = 4.0
            simpson[2:npp - 1:2] = 2.0
            pv = PhaseVars()
            hstep = (blk["T"][0, k] if self.measures else part["durations"][k]) / N
            if self.form != "reduced":
                qk, vk, ak, wk, rk, dets, run = self._separated_phase(k, ph, blk, hstep, theta,
                                                                      u_ref)
                values.append((qk, vk, ak, wk, rk))
            else:
                qk, dets, run, recovered = self._reduced_phase(k, ph, blk, hstep, theta, u_ref)
                values.append(recovered)
            q_state.append(qk)
            pv.w_sl = [self.blocks.col(f"W{k}", j) for j in range(npp)]
            pv.rate_rows = self._add(effort_rates(blk[f"W{k}"]) / hstep, -np.inf, np.inf)
            pv.speed_rows = self._add(speed_control_points(values[-1][1][JOINTS, :]), -np.inf,
                                       np.inf)
            if self.form == "reduced":  # its velocities and reactions are expressions
                pv.sample_speed_rows = self._add(values[-1][1][JOINTS, :], -np.inf, np.inf)
                pv.reaction_rows = self._add(values[-1][4], -np.inf, np.inf)
            free = [j for j in range(npp) if 2 * self.node0[k] + j not in self.fixed]
            start = self._add(dets[:, free], -np.inf, np.inf)
            motors = [MOTOR_OF[limb] for limb in ph.pair]
            pv.margin_rows = [[] for _ in range(npp)]
            for i, j in enumerate(free):
                pv.margin_rows[j] = [(motors[0], start + 2 * i), (motors[1], start + 2 * i + 1)]
            objective += hstep / 3 * ca.dot(ca.DM(simpson / 2), run.T)
            if self.measures:
                energy_exact += self._phase_measures(k, values[-1], blk, part, run, hstep,
                                                     simpson)
            if ph.end_angle:
                q_end = qk[:, npp - 1]
                pv.angle_row = self._add(q_end[2] + q_end[motor_index(ph.moving)],
                                         -np.inf, np.inf)
            self.vars.append(pv)
        return objective, energy_exact, q_state, values

    def _phase_measures(self, k: int, phase_values, blk: dict, part: dict, run, hstep,
                        simpson):
        """Phase k's power, peak and running-sum rows; its exact energy (J) back."""
        N, npp = self.Ns[k], 2 * self.Ns[k] + 1
        qk_, vk_, ak_, wk_, _ = phase_values
        u = wk_ * ca.repmat(part["u_ref"], 1, npp)
        rates = vk_[[EFFORT_COORDINATE[n] for n in EFFORTS], :]
        power = power_function().map(npp)(u, rates, part["drives"])
        drawn = blk[f"S{k}"] + part["drives"][12] * power  # regeneration: S = 0
        self.power_rows.append(self._add(power - blk[f"S{k}"], -np.inf, 0.0))
        regen = part["drives"][12]
        exact = regen * power + (1 - regen) * ca.fmax(power, 0)
        z = blk["Z"][:, 2 * self.node0[k] + k:2 * self.node0[k] + k + npp]
        self._add(wk_ - ca.repmat(z, 6, 1), -np.inf, 0.0)
        self._add(-wk_ - ca.repmat(z, 6, 1), -np.inf, 0.0)
        rates_ = ca.vertcat(run, ca.sum1(drawn))  # per point: Σ w², Σ drawn power
        c = blk["C"][:, self.node0[k]:self.node0[k] + N + 1]
        inc = hstep / 6 * (rates_[:, 0:npp - 1:2] + 4 * rates_[:, 1:npp:2]
                           + rates_[:, 2:npp:2])
        self._add(c[:, 1:] - c[:, :N] - inc)
        return hstep / 6 * ca.dot(ca.DM(simpson), ca.sum1(exact).T)

    def _pin_rows(self, Q, part: dict, n_slots: int) -> None:
        """The grasp pins: each held gripper at its site, at every state point not fixed."""
        S = self.n_state
        self.pins = self._pins()
        grip = self.model.grippers.map(S)(Q, part["theta"])  # 2 x 3S: (a, b, c) per point
        sites = ca.reshape(part["sites"], 2, n_slots) if n_slots else None
        for limb in LIMBS:
            idx = [s for s in range(S) if s not in self.fixed and limb in dict(self.pins[s])]
            if not idx:
                continue
            onehot = np.zeros((n_slots, len(idx)))
            for i, s in enumerate(idx):
                onehot[dict(self.pins[s])[limb], i] = 1.0
            cols = [3 * s + LIMBS.index(limb) for s in idx]
            self._add(grip[:, cols] - sites @ ca.DM(onehot))

    def _measure_rows(self, x, p, blk: dict, part: dict, effort, energy_exact):
        """The one-peak chain and the time's row, and `measures_function`; the objective
        (the weighted measures) back."""
        P = len(self.phases)
        total_time = ca.sum2(blk["T"])
        zs = blk["Z"]
        self._add(zs[:, 1:] - zs[:, :-1])  # one peak: every copy equal
        values_m = ca.vertcat(blk["C"][0, -1], blk["C"][1, -1], zs[0, 0], total_time)
        # the time's row (bounded at solve time; effort, energy and peak are bounded
        # through C's last column and Z)
        self.measure_rows = {"time": self._add(total_time, -np.inf, np.inf)}
        peak = ca.mmax(ca.fabs(ca.horzcat(*[blk[f"W{k}"] for k in range(P)])))
        self.measures_function = ca.Function(
            "measures", [x, p], [ca.vertcat(effort, energy_exact, peak, total_time)])
        return ca.dot(part["weights"], values_m)

    # ------------------------------------------------------------ building
    def _add(self, expr, lb=0.0, ub=0.0) -> int:
        """Append constraint rows lb <= vec(expr) <= ub; return the first row's index."""
        expr = ca.vec(expr)
        m = expr.numel()
        self._g.append(expr)
        self._lbg.append(np.full(m, lb, float))
        self._ubg.append(np.full(m, ub, float))
        self._ng += m
        return self._ng - m

    def _rest_at_ends(self, name: str, last: int) -> None:
        for j in (0, last):
            sl = self.blocks.col(name, j)
            self.lbx[sl] = self.ubx[sl] = 0.0

    def _separated_phase(self, k, ph, blk, hstep, theta, u_ref):
        """Today's separated Hermite-Simpson phase: every quantity at every point."""
        npp, s0 = 2 * self.Ns[k] + 1, 2 * self.node0[k]
        cols = slice(s0, s0 + npp)
        Qk, Vk = blk["Q"][:, cols], blk["V"][:, cols]
        Ak, Wk, Rk = blk[f"A{k}"], blk[f"W{k}"], blk[f"R{k}"]
        for s in (s0, s0 + npp - 1):  # at rest at every phase boundary
            sl = self.blocks.col("V", s)
            self.lbx[sl] = self.ubx[sl] = 0.0
        fn = point_function(ph.pair, self.form == "lagrangian")
        dyn, acc, vel, det, run = fn.map(npp)(Qk, Vk, Ak, Wk, Rk, theta, u_ref)
        self._add(dyn)
        self._add(acc)
        self._add(vel[:, 1:npp - 1])
        ind = ph.independent()
        q0, qm, q1 = Qk[ind, 0:npp - 1:2], Qk[ind, 1:npp:2], Qk[ind, 2:npp:2]
        v0, vm, v1 = Vk[ind, 0:npp - 1:2], Vk[ind, 1:npp:2], Vk[ind, 2:npp:2]
        a0, am, a1 = Ak[ind, 0:npp - 1:2], Ak[ind, 1:npp:2], Ak[ind, 2:npp:2]
        self._add(qm - (q0 + q1) / 2 - hstep / 8 * (v0 - v1))
        self._add(vm - (v0 + v1) / 2 - hstep / 8 * (a0 - a1))
        self._add(q1 - q0 - hstep / 6 * (v0 + 4 * vm + v1))
        self._add(v1 - v0 - hstep / 6 * (a0 + 4 * am + a1))
        return Qk, Vk, Ak, Wk, Rk * REACTION_SCALE, det, run

    def _reduced_phase(self, k, ph, blk, hstep, theta, u_ref):
        """The reduced phase: independent velocities at the nodes only (the midpoint's from
        the Hermite interpolant), dependent velocities, accelerations and the reactions
        eliminated through the grasps (see the module doc)."""
        N, npp = self.Ns[k], 2 * self.Ns[k] + 1
        ind, dep = ph.independent(), ph.dependent()
        Qn = blk["Q"][:, self.node0[k]:self.node0[k] + N + 1]
        Vi, Ai, Wk, Dm = blk[f"V{k}"], blk[f"A{k}"], blk[f"W{k}"], blk[f"D{k}"]
        self._rest_at_ends(f"V{k}", N)
        an, am = Ai[:, 0::2], Ai[:, 1::2]
        q0, q1 = Qn[ind, :N], Qn[ind, 1:]
        v0, v1 = Vi[:, :N], Vi[:, 1:]
        qm_ind = (q0 + q1) / 2 + hstep / 8 * (v0 - v1)
        vm = (v0 + v1) / 2 + hstep / 8 * (an[:, :N] - an[:, 1:])
        self._add(q1 - q0 - hstep / 6 * (v0 + 4 * vm + v1))
        self._add(v1 - v0 - hstep / 6 * (an[:, :N] + 4 * am + an[:, 1:]))
        lo_rows = self._add(qm_ind, -np.inf, np.inf)
        self.joint_rows.append((lo_rows, ind, N))
        qm = ca.DM(_selector(ind)) @ qm_ind + ca.DM(_selector(dep)) @ Dm
        fn = reduced_point_function(ph.pair, ph.partition)
        dyn_n, det_n, run_n = fn.map(N + 1)(Qn, Vi, an, Wk[:, 0::2], theta, u_ref)
        dyn_m, det_m, run_m = fn.map(N)(qm, vm, am, Wk[:, 1::2], theta, u_ref)
        self._add(dyn_n)
        self._add(dyn_m)
        rec = recover_function(ph.pair, ph.partition)
        v_n, a_n, r_n = rec.map(N + 1)(Qn, Vi, an, Wk[:, 0::2], theta, u_ref)
        v_m, a_m, r_m = rec.map(N)(qm, vm, am, Wk[:, 1::2], theta, u_ref)
        order = np.argsort(np.r_[np.arange(0, npp, 2), np.arange(1, npp, 2)], kind="stable")

        def merge(nodes, mids):
            return ca.horzcat(nodes, mids)[:, order.tolist()]

        qk = merge(Qn, qm)
        dets = merge(det_n, det_m)
        run = merge(run_n, run_m)
        return qk, dets, run, (qk, merge(v_n, v_m), merge(a_n, a_m), Wk, merge(r_n, r_m))

    def _pins(self) -> list[list[tuple[str, int]]]:
        """Grippers pinned at each state point, with their site slots.  At a switch point
        a gripper pinned by both phases keeps the earlier phase's slot (same site)."""
        pins: list[dict] = [dict() for _ in range(self.n_state)]
        for k, ph in enumerate(self.phases):
            s0, n = 2 * self.node0[k], 2 * self.Ns[k]
            for j in range(n + 1):
                for limb, slot in ph.sites:
                    pins[s0 + j].setdefault(limb, slot)
            for limb, slot in ph.end_sites:
                pins[s0 + n].setdefault(limb, slot)
            for limb, slot in ph.start_sites:
                pins[s0].setdefault(limb, slot)
        return [sorted(d.items()) for d in pins]

    # ------------------------------------------------------------- solving
    def durations(self, x: np.ndarray) -> list[float]:
        """The step durations in x (a problem with the measures), s."""
        return [float(x[self.blocks.col("T", k)][0]) for k in range(len(self.phases))]

    def state_points(self, k: int) -> range:
        """State-point indices of phase k (2N+1 of them; ends shared with neighbours)."""
        return range(2 * self.node0[k], 2 * self.node0[k + 1] + 1)

    def bound_joints(self, bounds, lo: np.ndarray, hi: np.ndarray) -> None:
        """Apply joint bounds lo <= q <= hi (9,) at every state point, in place."""
        lbx, ubx, lbg, ubg = bounds
        for sl in self.node_q:
            if sl is not None:
                lbx[sl], ubx[sl] = lo, hi
        if self.form == "reduced":
            for k, ph in enumerate(self.phases):
                dep = ph.dependent()
                for j in range(self.Ns[k]):
                    sl = self.blocks.col(f"D{k}", j)
                    lbx[sl], ubx[sl] = lo[dep], hi[dep]
            for start, ind, cols in self.joint_rows:
                lbg[start:start + 5 * cols] = np.tile(lo[ind], cols)
                ubg[start:start + 5 * cols] = np.tile(hi[ind], cols)

    def bound_speeds(self, bounds, v_max: np.ndarray) -> None:
        """Apply |q̇| <= v_max (9,) at every state point and to the control points of every
        interval's velocity (`speed_control_points`), in place: everywhere between the
        samples.  (The reduced form bounds its independent velocities at the nodes as
        variables, and every joint's at every point as rows.)"""
        lbx, ubx, lbg, ubg = bounds
        if self.form != "reduced":
            for s in range(self.n_state):
                sl = self.blocks.col("V", s)
                lbx[sl], ubx[sl] = np.maximum(lbx[sl], -v_max), np.minimum(ubx[sl], v_max)
        else:
            for k, ph in enumerate(self.phases):
                ind = ph.independent()
                for j in range(self.Ns[k] + 1):
                    sl = self.blocks.col(f"V{k}", j)
                    lbx[sl] = np.maximum(lbx[sl], -v_max[ind])
                    ubx[sl] = np.minimum(ubx[sl], v_max[ind])
        for pv, n in zip(self.vars, self.Ns):
            rows = slice(pv.speed_rows, pv.speed_rows + 12 * n)
            lbg[rows], ubg[rows] = -np.tile(v_max[JOINTS], 2 * n), np.tile(v_max[JOINTS], 2 * n)
            if pv.sample_speed_rows is not None:
                rows = slice(pv.sample_speed_rows, pv.sample_speed_rows + 6 * (2 * n + 1))
                lbg[rows] = -np.tile(v_max[JOINTS], 2 * n + 1)
                ubg[rows] = np.tile(v_max[JOINTS], 2 * n + 1)

    def bound_reactions(self, bounds, k: int, r_max: np.ndarray) -> None:
        """Apply |reaction| <= r_max (4: the pair's first gripper's x and y, the second's;
        N, world frame) at every point of phase k, in place."""
        lbx, ubx, lbg, ubg = bounds
        n = 2 * self.Ns[k] + 1
        pv = self.vars[k]
        if pv.reaction_rows is not None:
            rows = slice(pv.reaction_rows, pv.reaction_rows + 4 * n)
            lbg[rows], ubg[rows] = -np.tile(r_max, n), np.tile(r_max, n)
            return
        for j in range(n):
            sl = self.blocks.col(f"R{k}", j)
            lbx[sl], ubx[sl] = -r_max / REACTION_SCALE, r_max / REACTION_SCALE

    def pack(self, q: list, v: list, a: list, w: list, r: list) -> np.ndarray:
        """The decision vector of per-phase values at the 2N+1 points ((2N+1, rows) arrays:
        q, v, a (9), w (6, over the ratings), r (4, N)).  Shared switch points take the
        later phase's configuration; lines are left at zero."""
        x = np.zeros(self.nx)
        b = self.blocks
        for k, ph in enumerate(self.phases):
            for j, s in enumerate(self.state_points(k)):
                x[b.col(f"W{k}", j)] = w[k][j]
                if self.form != "reduced":
                    x[b.col("Q", s)] = q[k][j]
                    x[b.col("V", s)] = v[k][j]
                    x[b.col(f"A{k}", j)] = a[k][j]
                    x[b.col(f"R{k}", j)] = r[k][j] / REACTION_SCALE
                    continue
                ind = ph.independent()
                x[b.col(f"A{k}", j)] = a[k][j][ind]
                if j % 2:
                    x[b.col(f"D{k}", j // 2)] = q[k][j][ph.dependent()]
                else:
                    x[b.col("Q", s // 2)] = q[k][j]
                    x[b.col(f"V{k}", j // 2)] = v[k][j][ind]
        return x

    def unpack(self, x: np.ndarray, p: np.ndarray) -> list[tuple[np.ndarray, ...]]:
        """Per phase (q, v, a, w, r) at its 2N+1 points, each (2N+1, rows): r in N."""
        out = [np.asarray(m).T for m in self.values(x, p)]
        return [tuple(out[5 * k:5 * k + 5]) for k in range(len(self.phases))]


def _selector(indices) -> np.ndarray:
    """(9, n) matrix placing n coordinates at `indices` of q."""
    m = np.zeros((NQ, len(indices)))
    m[list(indices), range(len(indices))] = 1.0
    return m


def _compiled_library(nlp: dict) -> Path:
    """The NLP's solver Functions (f, g, their derivatives and the Hessian of the
    Lagrangian) as generated C, compiled into a shared library and cached on disk.

    The key is a hash of the NLP's own expression (its MX graph serialised, with the
    compiler, flags, CasADi version and machine), so a cache hit costs the graph's
    serialisation only: no nlpsol is built from the expression and nothing is
    generated or compiled.  Concurrent builders of one library wait on a lock while
    the first compiles; the library is renamed into place whole.
    """
    from climbot.runtime.compiled import cache_dir
    folder = cache_dir() / "nlp"
    folder.mkdir(parents=True, exist_ok=True)
    compiler = os.environ.get("CC", "gcc")
    if shutil.which(compiler) is None:
        raise RuntimeError(f"backend 'compiled' needs a C compiler: {compiler!r} is not on "
                           f"PATH (set CC, or use backend 'sx')")
    oracle = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]])
    key = content_key(oracle.serialize(), f"{compiler} {' '.join(NLP_FLAGS)} {ca.__version__} "
                      f"{platform.machine()}", length=20)
    library = folder / f"nlp_{key}.so"
    if library.exists():
        return library
    with open(folder / f"{library.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # one process compiles; the others wait, then load
        if not library.exists():
            _compile_nlp(nlp, compiler, folder, library)
    return library


def _compile_nlp(nlp: dict, compiler: str, folder: Path, library: Path) -> None:
    solver, _ = ipopt_solver("climbot_nlp", nlp, defaults=False)
    sweep_stale(folder)
    with temp_folder(folder, library.stem) as tmp:
        here = os.getcwd()
        os.chdir(tmp)
        try:
            solver.generate_dependencies("climbot_nlp.c")
        finally:
            os.chdir(here)
        source = Path(tmp) / "climbot_nlp.c"
        target = Path(tmp) / library.name
        memory = GCC_MEMORY_FLAGS if "gcc" in Path(compiler).name else ()
        proc = subprocess.run([compiler, *NLP_FLAGS, *memory, str(source), "-o", str(target),
                               "-lm"], capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"compiling the NLP failed:\n{proc.stderr[-2000:]}")
        os.replace(target, library)


NLP_FLAGS = ("-O1", "-fPIC", "-shared")
"""Compiler flags of a compiled NLP (part of its cache key)."""

GCC_MEMORY_FLAGS = ("--param", "ggc-min-expand=10", "--param", "ggc-min-heapsize=32768")
"""gcc's garbage collector run earlier and more often: they change when cc1 frees memory,
not the code it generates (GCC's manual), so they are not part of the key.  The 16-step
climb's NLP compiled in 115 s with cc1 at 1.02 GB at most, against 119 s and 1.60 GB
without them, and solved to the same J in the same 84 iterations."""

BACKENDS = ("auto", "sx", "mx", "compiled")


def resolve_backend(backend: str) -> str:
    """The backend that `backend` names ("auto": see Transcription)."""
    if backend == "auto":
        backend = os.environ.get("CLIMBOT_BACKEND") or (
            "compiled" if shutil.which(os.environ.get("CC", "gcc")) else "sx")
    if backend not in BACKENDS[1:]:
        raise InputError(f"backend {backend!r} is invalid (CLIMBOT_BACKEND or "
                         f"OCPOptions.backend): use one of {', '.join(BACKENDS[1:])}, or auto")
    return backend

__all__ = ["Transcription", "PhaseDef", "CollisionStructure", "ParameterLayout",
           "point_function", "separation_function", "chain_dets"]
