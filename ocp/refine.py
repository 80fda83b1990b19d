"""Mesh refinement: a schedule's motion solved again until its efforts produce it between
the samples, to a stated tolerance.

A search at N is a search device.  Its chosen schedule's motion is checked between the
samples (`climbot.model.resolution`: each interval flown from its node, the miss at the
next).  Each step with an interval that misses by more than the tolerance gets more
intervals, the others keep theirs:

    N_k' = N_k · 2^ceil(log2(clip((miss_k / (SAFETY · tolerance))^(1/4), 1.5, 4)))

that is twice or four times as many (Hermite-Simpson's error per interval in q falls as
h⁴ or faster on a smooth motion; the clip keeps a chattering coarse motion, which does
not follow that law, from asking for too little or too much).  The factor is a power of
two so that neighbouring problems (a sweep's points, a design's rounds) land on the
same meshes, and a built NLP serves them all (`ocp.problem.gait_problem`'s cache).
The schedule is solved again on that mesh, warm-started from the last motion resampled
onto it, and checked again: at most MAX_ROUNDS times, and no step beyond
`climbot.runtime.caps.MAX_N`.  What comes back says whether it is resolved; a motion
that is not is never written as a result by the commands that call this.

A refined solve starts from the last motion resampled; should it fail (a coarse motion
that chatters is a poor start), it is solved again from the consistent baseline.

The refined solves are interpreted where the options say "auto" (`refine_backend`):
each mesh is a new NLP, and gcc's build of one (about a minute for a cycle) costs more
than interpreting its few solves.  Up to SX_INTERVALS intervals in all they use one
flat "sx" graph; above, the "mx" graph of mapped point functions, whose memory does
not grow with the mesh: the 16-step climb to 1.0 m refined on 800 intervals held
2.71 GB on "sx" (51 s build, 64 s solve) and 0.50 GB on "mx" (4 s, 176 s), at the same
J to 1e-12.

Each refined solve is kept in the caller's record store, keyed by the problem, the mesh,
the schedule and its start, so that a rerun loads it (`refined_key`); an interrupted or
timed-out one is kept too but never loaded as final.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from climbot.gait.steps import Gait
from climbot.model.dynamics import model_for
from climbot.model.params import Params
from climbot.model.reactions import grasp_reactions
from climbot.model.resolution import TOLERANCE, resolution
from climbot.model.trajectory import Trajectory
from climbot.runtime.caps import MAX_N
from climbot.runtime.store import RecordStore, content_key, record_key
from ocp.problem import OCPOptions, gait_problem
from ocp.solution import Guess, OCPResult, collocation_times, pack_guess
from ocp.solver import SolverStats

SAFETY = 0.5
"""The refined mesh aims at this fraction of the tolerance."""
MAX_ROUNDS = 4
"""Refinement rounds at most (each one solve on a new mesh)."""
REFINED_SCHEDULES = 3
"""Schedules refined at most, in order of J, before a command says none could be."""
SX_INTERVALS = 300
"""Intervals in all up to which a refined solve is one flat SX graph (`refine_backend`):
about 3.4 MB each (1.60 GB at 440, 2.71 GB at 800), so 300 stays near 1 GB."""


@dataclass(frozen=True)
class Refined:
    """The outcome of refining one schedule's motion.

    Attributes:
        resolved: whether the last motion is resolved to the tolerance (and valid).
        result: the last refined solve (None when the first motion needed none).
        trajectory: the last motion (the input's when no round ran).
        resolution: its resolution record.
        mesh: its intervals per step.
        rounds: per round: the mesh, status, valid, J, iterations, the largest miss,
            the intervals over the tolerance, and the build and solve seconds.
        reason: why refinement stopped short, "" when resolved.
    """

    resolved: bool
    result: OCPResult | None
    trajectory: Trajectory
    resolution: dict
    mesh: tuple
    rounds: list
    reason: str = ""

    def as_dict(self) -> dict:
        """summary.json's "refinement" record."""
        return {"resolved": self.resolved, "mesh": list(self.mesh), "rounds": self.rounds,
                "reason": self.reason, "tolerance": self.resolution["tolerance"],
                "rule": "N_k' = N_k 2^ceil(log2(clip((miss_k / (0.5 tol))^(1/4), 1.5, 4)))"
                        " for each step over the tolerance"}


def next_mesh(mesh: tuple, res: dict, tolerance: float = TOLERANCE) -> tuple:
    """The mesh after one round (see the module doc): more intervals in the steps with an
    interval over the tolerance, capped at MAX_N."""
    out = list(mesh)
    for k, step in enumerate(res["steps"]):
        if step["intervals_over_tolerance"]:
            grow = min(max((step["q_miss"] / (SAFETY * tolerance)) ** 0.25, 1.5), 4.0)
            out[k] = min(MAX_N, mesh[k] * 2 ** math.ceil(math.log2(grow)))
    return tuple(out)


def interpolate(t: np.ndarray, t_from: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Each column of `y` (sampled at `t_from`, s) linearly interpolated at `t` (s)."""
    return np.column_stack([np.interp(t, t_from, y[:, i]) for i in range(y.shape[1])])


def resample(traj: Trajectory, params: Params, mesh: tuple) -> Guess:
    """A warm start on `mesh` from a sampled motion: q, q̇, q̈ and u interpolated linearly
    onto the new collocation points of each step, the grasp reactions those of the
    interpolated samples (`climbot.model.reactions.grasp_reactions`)."""
    g = Guess([], [], [], [], [])
    for seg, n in zip(traj.segments, mesh):
        t = collocation_times(n, [float(seg.t[-1] - seg.t[0])], float(seg.t[0]))[0]
        q, qd, qdd, u = (interpolate(t, seg.t, y) for y in (seg.q, seg.qd, seg.qdd, seg.u))
        lam = grasp_reactions(replace(seg, t=t, q=q, qd=qd, qdd=qdd, u=u, extra={}), params)
        for name, value in zip(("q", "v", "a", "u", "lam"), (q, qd, qdd, u, lam)):
            getattr(g, name).append(value)
    return g


_ARRAYS = ("x", "lam_g", "lam_x", "lam_p")
_STORED = {"solve_time": "solve_time_s", "build_time": "build_time_s"}
"""OCPResult's fields stored under the records' names for wall seconds."""
_LOADED = {v: k for k, v in _STORED.items()}


def refined_key(params: Params, gait: Gait, opts: OCPOptions, span: tuple, schedule: tuple,
                x0) -> str:
    """The record key of one refined solve: a candidate's key on its mesh (`opts.mesh`),
    with its start x0 (None: the baseline's) by digest."""
    from ocp.search import candidate_key
    start = None if x0 is None else content_key(np.asarray(x0, float).tobytes())
    return record_key("refined solve", candidate=candidate_key(params, gait, opts, span,
                                                               schedule), start=start)


def _save_result(store: RecordStore, key: str, result: OCPResult) -> None:
    from ocp.search import pack
    arrays, meta = pack(result.trajectory)
    arrays.update({n: getattr(result, n) for n in _ARRAYS if getattr(result, n) is not None})
    plain = {_STORED.get(f.name, f.name): getattr(result, f.name) for f in fields(OCPResult)
             if f.name not in (*_ARRAYS, "trajectory", "solver")}
    store.save(key, {**plain, "passive": list(result.passive), "segments": meta,
                     "solver": None if result.solver is None else asdict(result.solver)},
               arrays)


def _check_result(record: dict, arrays) -> None:
    from ocp.search import unpack
    if arrays is None or "x" not in arrays:
        raise ValueError("no decision vector")
    unpack(arrays, record["segments"])


def _load_result(store: RecordStore | None, key: str) -> OCPResult | None:
    """A stored final refined solve, or None."""
    from ocp.search import unpack
    hit = None if store is None else store.load(key, _check_result)
    if hit is None:
        return None
    record, arrays = hit
    traj = unpack(arrays, record.pop("segments"))
    solver = record.pop("solver")
    record["passive"] = tuple(record["passive"])
    record = {_LOADED.get(k, k): v for k, v in record.items()}
    return OCPResult(**record, trajectory=traj,
                     solver=None if solver is None else SolverStats(**solver),
                     **{n: arrays[n] for n in _ARRAYS if n in arrays})


def _solve_kept(problem, store, key_of, schedule, params, gait, x0, objective) -> OCPResult:
    """problem.solve, or the solve that `store` keeps under `key_of(x0)`; a new one is
    kept there."""
    key = key_of(x0)
    result = _load_result(store, key)
    if result is None:
        result = problem.solve(tuple(schedule), params, gait, x0, objective=objective)
        if store is not None:
            _save_result(store, key, result)
    return result


def refine_backend(backend: str, mesh) -> str:
    """The backend of a refined solve on `mesh` (intervals per step) where the options
    name `backend`: "auto" is "sx" up to SX_INTERVALS intervals in all, else "mx"
    (module doc); any other is kept."""
    if backend != "auto":
        return backend
    return "sx" if sum(mesh) <= SX_INTERVALS else "mx"


def refine(params: Params, gait: Gait, opts: OCPOptions, span: tuple, schedule: tuple,
           traj: Trajectory, tolerance: float = TOLERANCE, say=None,
           store: RecordStore | None = None) -> Refined:
    """Refine one schedule's motion `traj` (solved on `opts`' mesh) until it is resolved
    between its samples (see the module doc).

    Args:
        span: (first, last) 0-based steps of the motion.
        say: a callable for one line per round (or None).
        store: where each refined solve is kept and loaded from (None: nowhere).

    Long because: each round builds, starts, solves (again from the baseline when the
    motion is a poor start) and checks one mesh, and records it; the problem's four
    coordinates and the motion come first, the tolerance, progress and store after.
    """
    n_steps = span[1] - span[0] + 1
    mesh = tuple(opts.mesh) or (opts.N,) * n_steps
    res = resolution(traj, params, tolerance)
    rounds: list = []
    result = None
    for _ in range(MAX_ROUNDS):
        if res["resolved"]:
            return Refined(True, result, traj, res, mesh, rounds)
        new = next_mesh(mesh, res, tolerance)
        if new == mesh:
            return Refined(False, result, traj, res, mesh, rounds,
                           f"a step still misses by {res['q_miss']:.1e} at the cap of "
                           f"{MAX_N} intervals")
        if say is not None:  # a solve on a fine mesh can take minutes
            say(f"refinement: solving on the mesh {list(new)} from the last motion ...")
        t0 = time.perf_counter()
        on_mesh = replace(opts, backend=refine_backend(opts.backend, new), mesh=new)
        problem = gait_problem(gait, *span, on_mesh, params.collision)
        built = time.perf_counter() - t0
        x0 = pack_guess(problem.transcription, resample(traj, params, new), model_for(params),
                        params.limits, params.collision)

        def key_of(start, on_mesh=on_mesh):
            return refined_key(params, gait, on_mesh, span, schedule, start)

        result = _solve_kept(problem, store, key_of, schedule, params, gait, x0,
                             opts.objective)
        record = {"mesh": list(new), "start": "the last motion", "status": result.status,
                  "valid": result.valid, "J": result.cost, "iterations": result.iterations,
                  "build_time_s": built, "solve_time_s": result.solve_time}
        if not result.valid:  # a chattering motion is a poor start: the baseline's instead
            rounds.append(record)
            if say is not None:
                say(f"refinement: {result.status} on the mesh {list(new)} from the last "
                    f"motion; solving again from the consistent baseline ...")
            result = _solve_kept(problem, store, key_of, schedule, params, gait, None,
                                 opts.objective)
            record = {**record, "start": "the consistent baseline", "status": result.status,
                      "valid": result.valid, "J": result.cost, "iterations": result.iterations,
                      "solve_time_s": result.solve_time}
        if not result.valid:
            rounds.append(record)
            return Refined(False, result, traj, res, mesh, rounds,
                           f"the solve on the mesh {list(new)} ended {result.status}")
        mesh, traj = new, result.trajectory
        res = resolution(traj, params, tolerance)
        record.update(q_miss=res["q_miss"], intervals_over=sum(
            s["intervals_over_tolerance"] for s in res["steps"]))
        rounds.append(record)
        if say is not None:
            say(f"refinement: mesh {list(new)} (intervals per step): {result.status}, "
                f"J = {result.cost:.6f}, largest miss {res['q_miss']:.1e}, "
                f"{record['intervals_over']} intervals over {tolerance:g}")
    if res["resolved"]:
        return Refined(True, result, traj, res, mesh, rounds)
    return Refined(False, result, traj, res, mesh, rounds,
                   f"still {res['q_miss']:.1e} after {MAX_ROUNDS} rounds")


def trusted_refined(found, params: Params, gait: Gait, opts: OCPOptions, span: tuple,
                    say=None, store: RecordStore | None = None):
    """`ocp.search.trusted`'s choice, with the schedules whose limbs keep apart refined, in
    order of J, when their motion is not resolved: (Trusted, the last Refined or None).

    The refined motion is taken when it is resolved, valid, keeps its limbs apart between
    the samples and has no more J than the resolved candidate trusted found (if any).  A
    schedule whose refinement fails gives way to the next, at most REFINED_SCHEDULES of
    them (a coarse search's least J may be a motion that only chatters)."""
    from climbot.model.collision import clearances
    from ocp.search import Trusted, _record, trusted
    pick = trusted(found, params)
    ref = None
    for cand in pick.unresolved[:REFINED_SCHEDULES]:
        schedule = tuple(cand["schedule"])
        if say is not None:
            say(f"refinement: {cand['label']} (J = {cand['J']:.6f}) is not resolved between "
                f"its samples: {cand['line']}")
        ref = refine(params, gait, opts, span, schedule, found.trajectories[schedule],
                     say=say, store=store)
        if not ref.resolved:
            continue
        clear = clearances(model_for(params), ref.trajectory, params.collision)
        if params.collision.enabled and clear.crossing():
            ref = replace(ref, resolved=False,
                          reason="the refined motion's limbs overlap between the samples")
            continue
        if pick.record is not None and pick.record["J"] < ref.result.cost:
            return pick, ref
        record = {**_record(ref.result, schedule), "refined_from": cand["J"]}
        return Trusted(record, ref.trajectory, clear, ref.resolution, pick.crossing,
                       pick.unresolved), ref
    return pick, ref
