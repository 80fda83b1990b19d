"""Hermite-Simpson direct collocation of the grasped robot, in implicit form.

A problem is a chain of phases (one per gait step).  Each phase has a
constant grasping pair and N intervals.  Its 2N+1 points are the nodes
(even indices) and the interval midpoints (odd).  Consecutive phases share
their switch point's configuration, and the velocity there is zero.

Decision variables, stored by kind in column blocks (canonical order, MODEL.md):
    Q, V  (9 x S)       configuration and velocity at the S state points
                        (S = P·2N + 1; switch points shared)
    A     (9 x P(2N+1)) acceleration at each phase point
    W     (6 x P(2N+1)) efforts over their ratings, u = w · u_ref
    R     (4 x P(2N+1)) grasp reactions over 100 N, lam = 100 r
    L     (2 n_lines x S) separating lines (angle, offset) of each limb pair and
                        each (obstacle, limb) pair, when collisions are on

Constraints (a fixed point skips the position-level ones):
    dynamics            (M a + h − B u − Aᵀ lam) / scale = 0      (9 per point, implicit)
    acceleration        A a + Ȧ v = 0                             (4 per point)
    velocity            A v = 0                                   (4 per interior point)
    singularity margin  ±det A[:, (x, y, psi, phi_c)] ≥ margin_c for both grasping motors c
    grasps              gripper_i(q) − site_i = 0 for every gripper pinned at a state point
    separation          each line keeps its two bodies the model's gap apart (>= 0 rows)
and per interval the separated Hermite-Simpson defects on the phase's five
*independent* coordinates only: the jacks, the moving limb's phi and one
grasping motor's phi (the "partition").  The dependent coordinates follow
from the grasps at every point, so the grasps hold exactly and no equation
is redundant.

Every per-point quantity comes from one SX Function per grasping pair, built
from climbot's model Functions and `map`ped over the points.  The NLP itself
is an MX graph of those maps and of linear slicing.  Its generated code
holds each point Function once, so compiling it (`jit=True`) takes seconds,
not the minutes a fully expanded NLP would.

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

import hashlib
import os
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from climbot.collision import LIMB_PAIRS
from climbot.interrupts import StopCallback
from climbot.dynamics import RobotModel, moving_limb, normalise_pair, symbolic_model
from climbot.kinematics import EFFORT_COORDINATE, MOTOR_OF, NQ, motor_index
from climbot.params import LIMBS, ROBOT_FIELDS

DYNAMICS_SCALE = np.array([100, 100, 10, 100, 100, 100, 10, 10, 10], float)
"""Row scaling of the dynamics residual: 100 N for force rows, 10 N·m for torque rows."""
REACTION_SCALE = 100.0
"""Grasp reactions are decided in units of 100 N."""


@dataclass(frozen=True)
class PhaseDef:
    """One phase (gait step) of a collocation problem: its structure only.

    Attributes:
        pair: grasping pair ("ab", "bc", "ac").
        sites: (limb, slot) of each grasping gripper: slot k is the k-th site
            position in the NLP's parameters (ParameterLayout.sites).
        end_sites: (limb, slot) of grippers pinned at the phase's last point
            besides the pair (the moving gripper's grasp target).
        end_angle: constrain the moving limb's absolute angle at the end to a
            value given at solve time.
        partition: the grasping motor whose angle is a *dependent* coordinate
            of the transcription (the other grasping motor's is independent).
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
        return cls(collision.planar, tuple(len(o.vertices) for o in collision.obstacles))

    @property
    def n_lines(self) -> int:
        """Separating lines per state point."""
        return (len(LIMB_PAIRS) if self.limb_pairs else 0) + len(LIMBS) * len(self.obstacles)


class ParameterLayout:
    """Where each number sits in the NLP's parameter vector p.

    p = (theta (robot, ROBOT_FIELDS order), u_ref (6 ratings), T_1..T_P (s),
         site positions (x, y per slot, m), limb gap (m), obstacle gap (m),
         obstacle vertices (x, y each, m))
    """

    def __init__(self, n_phases: int, n_slots: int, collision: CollisionStructure):
        sizes = [("theta", len(ROBOT_FIELDS)), ("u_ref", 6), ("durations", n_phases),
                 ("sites", 2 * n_slots), ("limb_gap", 1), ("obstacle_gap", 1),
                 ("obstacles", 2 * sum(collision.obstacles))]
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
    """x-slices of one phase's per-point variables and g-slices of its candidate rows."""

    a_sl: list = field(default_factory=list)
    w_sl: list = field(default_factory=list)
    r_sl: list = field(default_factory=list)
    margin_rows: list = field(default_factory=list)  # per point: [(motor, g index), ...]
    angle_row: int | None = None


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
def point_function(pair: str) -> ca.Function:
    """SX Function of everything evaluated at one point of a phase grasping with `pair`.

    point_<pair>(q, v, a, w, r, theta, u_ref) -> dyn (9, scaled), acc (4), vel (4),
    det (2), L (1): the dynamics residual, the acceleration- and velocity-level
    grasp constraints, det A[:, (x, y, psi, phi_c)] for the pair's two motors in
    the pair's order, and the running cost Σ w².  theta and u_ref are the robot's
    parameters and the six ratings (u = w · u_ref).
    """
    sym = symbolic_model()
    q, v, a = (ca.SX.sym(n, NQ) for n in ("q", "v", "a"))
    w, r = ca.SX.sym("w", 6), ca.SX.sym("r", 4)
    theta, u_ref = ca.SX.sym("theta", len(ROBOT_FIELDS)), ca.SX.sym("u_ref", 6)
    grasp = sym.grasp(pair)
    amat = grasp.jacobian(q, theta)
    resid = (sym.mass_matrix(q, theta) @ a + sym.bias(q, v, theta)
             - ca.DM(sym.B) @ (w * u_ref) - amat.T @ (REACTION_SCALE * r))
    dets = chain_dets_symbolic(pair)(q, theta)
    return ca.Function(f"point_{pair}", [q, v, a, w, r, theta, u_ref],
                       [resid / DYNAMICS_SCALE, amat @ a + grasp.drift(q, v, theta), amat @ v,
                        dets, ca.sumsqr(w)], ["q", "v", "a", "w", "r", "theta", "u_ref"],
                       ["dyn", "acc", "vel", "det", "L"])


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


class Transcription:
    """The NLP of a chain of phases: built once, solved with new bounds and parameters.

    Args:
        limits: only the *structure* is taken from here (none: every limit is a
            bound or a parameter given at solve time).
        phases: the phases in order.
        N: intervals per phase (>= 2).
        n_slots: how many grasp-site positions p holds.
        fixed: state-point indices whose configuration is fixed at solve time
            (their position-level constraints are skipped: they hold by the data).
        collision: which separating lines the NLP has.
        ipopt_options: extra options for IPOPT.
        backend: how the NLP is evaluated (measured in scripts/bench_ocp.py):
            "sx"       one flat SX graph, interpreted (no compiler; the default),
            "mx"       an MX graph of mapped point Functions, interpreted (fastest build),
            "compiled" the "mx" graph's generated C, compiled once with gcc -O1 and
                       cached on disk under climbot.compiled.cache_dir(), keyed by a
                       hash of the source (fastest solve once compiled).

    Attributes:
        solver: the casadi nlpsol (IPOPT, exact Hessian).
        layout: the ParameterLayout of p.
        q, v, lines: per state point, slices of q, v and the separating lines in x.
        vars: per phase, a PhaseVars.
        lbx, ubx, lbg, ubg: the default bounds; callers copy and specialise them.
        build_time: seconds spent building the NLP and the solver.
    """

    def __init__(self, phases, N: int, n_slots: int, fixed: tuple[int, ...] = (),
                 collision: CollisionStructure = CollisionStructure(),
                 ipopt_options: dict | None = None, backend: str = "sx"):
        if not (isinstance(N, int) and N >= 2):
            raise ValueError(f"N = {N!r} is invalid: use an integer >= 2 intervals per step")
        if backend not in BACKENDS:
            raise ValueError(f"backend = {backend!r} is invalid: use one of {', '.join(BACKENDS)}")
        self.backend = backend
        sym = ca.SX if backend == "sx" else ca.MX
        t0 = time.perf_counter()
        self.phases, self.N, self.collision = tuple(phases), N, collision
        self.model = symbolic_model()
        P = len(self.phases)
        npp = 2 * N + 1
        S = P * 2 * N + 1
        self.n_state = S
        self.fixed = tuple(sorted(set(i % S for i in fixed)))
        self.layout = layout = ParameterLayout(P, n_slots, collision)
        nl = 2 * collision.n_lines
        # ---- decision vector layout: vec(Q), vec(V), vec(A), vec(W), vec(R), vec(L)
        sizes = {"Q": (NQ, S), "V": (NQ, S), "A": (NQ, P * npp), "W": (6, P * npp),
                 "R": (4, P * npp), "L": (nl, S)}
        offsets, n = {}, 0
        for key, (rows, cols) in sizes.items():
            offsets[key] = n
            n += rows * cols
        self.nx = n
        x = sym.sym("x", n)
        blk = {key: ca.reshape(x[offsets[key]:offsets[key] + r * c], r, c)
               for key, (r, c) in sizes.items()}
        col = lambda key, j: slice(offsets[key] + sizes[key][0] * j,  # noqa: E731
                                   offsets[key] + sizes[key][0] * (j + 1))
        self.q = [col("Q", s) for s in range(S)]
        self.v = [col("V", s) for s in range(S)]
        self.lines = [col("L", s) for s in range(S)]
        self.lbx, self.ubx = np.full(n, -np.inf), np.full(n, np.inf)
        for s in range(S):
            if s % (2 * N) == 0:  # at rest at every phase boundary
                self.lbx[self.v[s]] = self.ubx[self.v[s]] = 0.0
        p = sym.sym("p", layout.size)
        part = {name: p[sl] for name, sl in layout.slices.items()}
        theta, u_ref = part["theta"], part["u_ref"]
        g_parts, lbg, ubg = [], [], []
        ng = 0

        def add(expr, lb=0.0, ub=0.0):
            nonlocal ng
            expr = ca.vec(expr)
            m = expr.numel()
            g_parts.append(expr)
            lbg.append(np.full(m, lb, float))
            ubg.append(np.full(m, ub, float))
            ng += m
            return ng - m

        objective = 0
        self.vars = []
        for k, ph in enumerate(self.phases):
            pv = PhaseVars()
            cols_state = slice(k * 2 * N, k * 2 * N + npp)
            cols_phase = slice(k * npp, (k + 1) * npp)
            for j in range(npp):
                c = k * npp + j
                pv.a_sl.append(col("A", c))
                pv.w_sl.append(col("W", c))
                pv.r_sl.append(col("R", c))
            fn = point_function(ph.pair)
            Qk, Vk = blk["Q"][:, cols_state], blk["V"][:, cols_state]
            Ak, Wk, Rk = blk["A"][:, cols_phase], blk["W"][:, cols_phase], blk["R"][:, cols_phase]
            dyn, acc, vel, det, run = fn.map(npp)(Qk, Vk, Ak, Wk, Rk, theta, u_ref)
            add(dyn)
            add(acc)
            add(vel[:, 1:npp - 1])
            free = [j for j in range(npp) if k * 2 * N + j not in self.fixed]
            start = add(det[:, free], -np.inf, np.inf)
            motors = [MOTOR_OF[limb] for limb in ph.pair]
            pv.margin_rows = [[] for _ in range(npp)]
            for i, j in enumerate(free):
                pv.margin_rows[j] = [(motors[0], start + 2 * i), (motors[1], start + 2 * i + 1)]
            ind = ph.independent()
            hstep = part["durations"][k] / N
            q0, qm, q1 = Qk[ind, 0:npp - 1:2], Qk[ind, 1:npp:2], Qk[ind, 2:npp:2]
            v0, vm, v1 = Vk[ind, 0:npp - 1:2], Vk[ind, 1:npp:2], Vk[ind, 2:npp:2]
            a0, am, a1 = Ak[ind, 0:npp - 1:2], Ak[ind, 1:npp:2], Ak[ind, 2:npp:2]
            add(qm - (q0 + q1) / 2 - hstep / 8 * (v0 - v1))
            add(vm - (v0 + v1) / 2 - hstep / 8 * (a0 - a1))
            add(q1 - q0 - hstep / 6 * (v0 + 4 * vm + v1))
            add(v1 - v0 - hstep / 6 * (a0 + 4 * am + a1))
            simpson = np.ones(npp)
            simpson[1::2] = 4.0
            simpson[2:npp - 1:2] = 2.0
            objective += hstep / 3 * ca.dot(ca.DM(simpson / 2), run.T)
            if ph.end_angle:
                q_end = blk["Q"][:, (k + 1) * 2 * N]
                pv.angle_row = add(q_end[2] + q_end[motor_index(ph.moving)], -np.inf, np.inf)
            self.vars.append(pv)
        # ---- grasp pins: gripper positions of all state points, minus their sites
        self.pins = self._pins()
        grip = self.model.grippers.map(S)(blk["Q"], theta)  # 2 x 3S: (a, b, c) per point
        sites = ca.reshape(part["sites"], 2, n_slots) if n_slots else None
        for limb in LIMBS:
            idx = [s for s in range(S) if s not in self.fixed and limb in dict(self.pins[s])]
            if not idx:
                continue
            onehot = np.zeros((n_slots, len(idx)))
            for i, s in enumerate(idx):
                onehot[dict(self.pins[s])[limb], i] = 1.0
            cols = [3 * s + LIMBS.index(limb) for s in idx]
            add(grip[:, cols] - sites @ ca.DM(onehot))
        # ---- collisions: separating lines at every state point
        if collision.n_lines:
            sep = separation_function(collision).map(S)(
                blk["Q"], blk["L"], theta, part["limb_gap"], part["obstacle_gap"],
                part["obstacles"])
            add(sep, 0.0, np.inf)
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        g = ca.vertcat(*g_parts)
        self.nlp_size = (n, g.numel())
        self._stop = StopCallback(n, g.numel(), layout.size)  # kept: IPOPT holds a pointer
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.tol": 1e-8, "ipopt.constr_viol_tol": 1e-10, "ipopt.max_iter": 3000,
                "ipopt.linear_solver": "mumps", "iteration_callback": self._stop,
                **(ipopt_options or {})}
        self.solver = ca.nlpsol("climbot_ocp", "ipopt", {"x": x, "p": p, "f": objective,
                                                         "g": g}, opts)
        if backend == "compiled":
            self.library = _compiled_library(self.solver)
            self.solver = ca.nlpsol("climbot_ocp", "ipopt", str(self.library), opts)
        self.build_time = time.perf_counter() - t0

    def _pins(self) -> list[list[tuple[str, int]]]:
        """Grippers pinned at each state point, with their site slots.  At a switch point
        a gripper pinned by both phases keeps the earlier phase's slot (same site)."""
        n = 2 * self.N
        pins: list[dict] = [dict() for _ in range(self.n_state)]
        for k, ph in enumerate(self.phases):
            for j in range(n + 1):
                for limb, slot in ph.sites:
                    pins[k * n + j].setdefault(limb, slot)
            for limb, slot in ph.end_sites:
                pins[k * n + n].setdefault(limb, slot)
        return [sorted(d.items()) for d in pins]

    def state_points(self, k: int) -> range:
        """State-point indices of phase k (2N+1 of them; ends shared with neighbours)."""
        return range(k * 2 * self.N, (k + 1) * 2 * self.N + 1)


def _compiled_library(solver: ca.Function) -> Path:
    """The solver's generated C compiled into a shared library, cached by source hash."""
    from climbot.compiled import cache_dir
    folder = cache_dir() / "nlp"
    folder.mkdir(parents=True, exist_ok=True)
    compiler = os.environ.get("CC", "gcc")
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        here = os.getcwd()
        os.chdir(tmp)
        try:
            solver.generate_dependencies("climbot_nlp.c")
        finally:
            os.chdir(here)
        source = Path(tmp) / "climbot_nlp.c"
        digest = hashlib.sha256(source.read_bytes())
        digest.update(f"{compiler} -O1 {ca.__version__}".encode())
        library = folder / f"nlp_{digest.hexdigest()[:20]}.so"
        if not library.exists():
            target = Path(tmp) / library.name
            proc = subprocess.run([compiler, "-O1", "-fPIC", "-shared", str(source), "-o",
                                   str(target), "-lm"], capture_output=True, text=True)
            if proc.returncode != 0:
                raise RuntimeError(f"compiling the NLP failed:\n{proc.stderr[-2000:]}")
            os.replace(target, library)
    return library


BACKENDS = ("sx", "mx", "compiled")

__all__ = ["Transcription", "PhaseDef", "CollisionStructure", "ParameterLayout",
           "point_function", "separation_function", "chain_dets"]
