"""The one search policy over passive schedules, for optimise, sweep and (later) plan.

Every schedule of a gait span is solved on the *same* built NLP (the passive
effort is a bound), so a search costs solves, not builds.  Two policies:

  * "neighbourhood" (the default): scales to spans where enumeration cannot
    (a K-cycle climb has 2^(5K) schedules).  Round the relaxation: per step, the
    candidate motor that carries less of the relaxation's effort
    (∫ (u/u_ref)² dt) becomes passive.  Then improve by one-step flips: solve
    every schedule that differs from the incumbent in one step, and the
    schedule that makes every improving flip at once (the first per step),
    move to the best if it is better, and repeat until no flip improves.  The rounding
    and its flips go out as one batch (round 1 solves them whatever the rounding
    gives), which keeps every worker busy.  Every solve is warm-started from the
    relaxation, so the result does not depend on order, worker count or timing.
    Should the relaxation fail, it starts from the gait's reference schedule instead,
    from the baseline guesses.
  * "enumerate": every combination of each step's candidates.  Exact over the
    design space; 2^5 = 32 schedules for the paper's cycle.  On the paper's
    cycle the neighbourhood finds the schedule that enumeration finds
    (a slow test checks it).
  * "rounding": the relaxation and its rounding, two solves, whatever the
    length.  For long climbs (a planned climb of 20 steps), where each round of
    flips costs one solve per step; the gap to the relaxation says what it may
    have left.

Both first solve the "relaxation": all six efforts active in every step.  Its
feasible set contains that of every schedule, so its J is a lower bound for
all of them (up to local optimality), and the gap of the best schedule to it
is reported.  It is solved from the consistent baseline.  No decomposition by
steps is claimed to be exact: the switch configurations couple the steps.

Every candidate's outcome is written as it finishes, to
`DIR/candidates/<key>.json` plus an `.npz` of its trajectory, with atomic
writes.  The key hashes the parameters, the gait, the options, the schedule
and the code (`climbot.runtime.store.code_digest`).  A
rerun loads what exists and solves only the rest.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from climbot.gait.schedules import schedule_label, step_candidates
from climbot.gait.steps import Gait
from climbot.model.kinematics import EFFORTS
from climbot.model.params import Params, params_to_dict
from climbot.model.trajectory import Segment, Trajectory, integral
from climbot.runtime.errors import InputError
from climbot.runtime.pool import concurrency, run_parallel
from climbot.runtime.progress import Progress
from climbot.runtime.store import RecordStore, record_key
from ocp.problem import OCPOptions, gait_problem

POLICIES = ("neighbourhood", "enumerate", "rounding")
"""The search policies, the default first."""
def gait_to_dict(gait: Gait) -> dict:
    """Plain data of a gait (for keys and summaries): sites as POLE:HEIGHT."""
    return {"rise": gait.rise, "cycles": gait.cycles, "steps": [
        {"step": st.index, "cycle": st.cycle, "grasping": st.grasping,
         "holds": {k: str(site) for k, site in st.holds},
         "target": None if st.target is None else str(st.target),
         "release": None if st.release is None else str(st.release), "duration": st.duration,
         "passive": st.passive, "candidates": list(st.candidates)} for st in gait.steps]}


def candidate_key(params: Params, gait: Gait, opts: OCPOptions, span: tuple,
                  schedule: tuple, start: str | None = None) -> str:
    """The record key of a schedule's solve; `start` names a search's own initial guess
    (a planner's stitched edges), where it is not the baseline's."""
    return record_key("candidate", params=params_to_dict(params), gait=gait_to_dict(gait),
                      poses=gait.poses, opts=asdict(opts), span=list(span),
                      schedule=list(schedule), **({"start": start} if start else {}))


def _record(result, schedule) -> dict:
    return {"schedule": list(schedule), "label": schedule_label(schedule), **result.stats()}


ARRAYS = ("t", "q", "qd", "qdd", "u")


def pack(traj: Trajectory) -> tuple[dict, list]:
    """Plain data of a trajectory: named arrays and per-segment metadata."""
    arrays = {f"{i}_{n}": getattr(seg, n) for i, seg in enumerate(traj.segments) for n in ARRAYS}
    meta = [{"step": s.step, "cycle": s.cycle, "grasping": s.grasping, "moving": s.moving,
             "passive": s.passive} for s in traj.segments]
    return arrays, meta


def unpack(arrays, meta: list) -> Trajectory:
    """Inverse of pack (arrays may be a dict or an opened .npz)."""
    return Trajectory(tuple(Segment(m["step"], m["grasping"], m["moving"], m["passive"],
                                    *(arrays[f"{i}_{n}"] for n in ARRAYS),
                                    cycle=m.get("cycle", 1))
                            for i, m in enumerate(meta)))


def _check_candidate(record: dict, arrays) -> None:
    if arrays is None:
        raise ValueError("no trajectory arrays")
    if not isinstance(record.get("status"), str) or not isinstance(record.get("J"),
                                                                   (int, float)):
        raise ValueError("no status or J")
    unpack(arrays, record["segments"])


def _save(store: RecordStore, key: str, record: dict, traj: Trajectory, x=None) -> None:
    """A candidate's record and trajectory, with its decision vector x when given (the
    relaxation's seeds the other solves of a resumed search; a candidate's starts a
    caller's next solve of it, `SearchResult.xs`)."""
    arrays, meta = pack(traj)
    if x is not None:
        arrays["x"] = np.asarray(x)
    store.save(key, {**record, "segments": meta}, arrays)


def _load(store: RecordStore, key: str) -> tuple[dict, Trajectory, object] | None:
    """(record, trajectory, x or None) of a stored final candidate, or None (see
    climbot.runtime.store.RecordStore.load)."""
    hit = store.load(key, _check_candidate)
    if hit is None:
        return None
    record, arrays = hit
    meta = record.pop("segments")
    return record, unpack(arrays, meta), arrays.get("x")


def _solve_one(task: dict) -> tuple[dict, dict]:
    """Worker: build (or reuse) the problem, solve one schedule; plain data back."""
    params, gait, opts = task["params"], task["gait"], task["opts"]
    first, last = task["span"]
    problem = gait_problem(gait, first, last, opts, params.collision)
    x0 = None if task["x0"] is None else np.asarray(task["x0"])
    res = problem.solve(tuple(task["schedule"]), params, gait, x0, objective=opts.objective)
    arrays, meta = pack(res.trajectory)
    return _record(res, task["schedule"]), {"arrays": arrays, "meta": meta, "x": res.x}


def _traj_from(payload: dict) -> Trajectory:
    return unpack(payload["arrays"], payload["meta"])


class Search:
    """One search over the schedules of a gait span: records, cache, pool, progress.

    Args:
        params, gait, opts: the scenario and the OCP options.
        span: (first, last) 0-based step indices.
        folder: where candidate records go (None: nothing on disk).
        workers: processes for batches of solves.
        progress: True for sys.stderr, False or None for silence, or a stream.
    """

    def __init__(self, params: Params, gait: Gait, opts: OCPOptions, span: tuple,
                 folder: Path | None, workers: int = 1, progress=True):
        self.params, self.gait, self.opts, self.span = params, gait, opts, tuple(span)
        self.folder = Path(folder) if folder is not None else None
        self.workers = workers
        self.results: dict[tuple, tuple[dict, Trajectory]] = {}
        self.xs: dict[tuple, np.ndarray] = {}  # the decision vectors known, by schedule
        self.solved, self.loaded = 0, 0
        self.say = Progress(progress)
        self.steps = gait.steps[span[0]:span[1] + 1]
        self.store = RecordStore(self.folder, "candidate", self.say)
        self.x_relax = None
        self.relaxation = None
        self.seed = None
        self.start = None  # names the seed in the records' keys (run_search's `start`)
        self.last_x = None

    def _key(self, schedule) -> str:
        return candidate_key(self.params, self.gait, self.opts, self.span, schedule,
                             self.start)

    def _cached(self, schedule):
        return _load(self.store, self._key(schedule))

    def _store(self, schedule, record, traj, x=None) -> None:
        self.results[schedule] = (record, traj)
        if x is not None:
            self.xs[schedule] = np.asarray(x)
        _save(self.store, self._key(schedule), record, traj, x)

    def _loaded(self, schedule, hit) -> None:
        self.results[schedule] = hit[:2]
        if hit[2] is not None:
            self.xs[schedule] = np.asarray(hit[2])
        self.loaded += 1

    def _task(self, schedule, x0) -> dict:
        return {"params": self.params, "gait": self.gait, "opts": self.opts,
                "span": self.span, "schedule": schedule, "x0": x0}

    def solve_relaxation(self, need_x: bool) -> dict:
        """All six active in every step, from the baseline or the seed; its x seeds every
        other solve."""
        all_active = tuple("" for _ in self.steps)
        hit = self._cached(all_active)
        if hit is not None and (not need_x or hit[2] is not None or not hit[0]["valid"]):
            self._loaded(all_active, hit)
            self.relaxation = hit[0]
            if hit[0]["valid"]:
                self.x_relax = hit[2]
            self.say(f"relaxation (all active): loaded, J = {hit[0]['J']:.5f}")
            return hit[0]
        seed = None if self.seed is None else self.seed.tolist()
        origin = "the baseline" if seed is None else f"the {self.start or 'given'} start"
        self.say(f"relaxation (all six efforts active in every step): building and solving "
                 f"from {origin} ...")
        record, payload = _solve_one(self._task(all_active, seed))
        self.solved += 1
        self._store(all_active, record, _traj_from(payload), payload["x"])
        self.relaxation = record
        if record["valid"]:
            self.x_relax = payload["x"]
        self.say(f"relaxation: {record['status']}, J = {record['J']:.5f}, "
                 f"{record['iterations']} iterations, {record['solve_time_s']:.2f} s")
        return record

    def solve_batch(self, schedules: list[tuple],
                    phase: str = "candidates") -> list[dict]:
        """Records of `schedules` (loaded, or solved warm from the relaxation); `phase`
        names the batch in the progress."""
        todo, loaded = [], 0
        for s in schedules:
            if s in self.results:
                continue
            hit = self._cached(s)
            if hit is not None:
                self._loaded(s, hit)
                loaded += 1
            else:
                todo.append(s)
        if loaded:
            self.say(f"{loaded} of {len(schedules)} candidates loaded from {self.folder}")
        x0 = None if self.x_relax is None else self.x_relax.tolist()
        tasks = [self._task(s, x0) for s in todo]
        if not tasks:
            return [self.results[s][0] for s in schedules]
        with self.say.task(phase, len(tasks), concurrency(self.workers), "candidate") as bar:
            for task, (record, payload) in run_parallel(_solve_one, tasks, self.workers):
                self._store(tuple(task["schedule"]), record, _traj_from(payload),
                            payload["x"])
                self.last_x = payload["x"]
                self.solved += 1
                flag = "  (not valid)" if not record["valid"] else ""
                bar.advance(f"{record['label']}: {record['status']}, J = {record['J']:.5f}, "
                            f"{record['iterations']} it, {record['solve_time_s']:.2f} s{flag}")
        return [self.results[s][0] for s in schedules]

    def best(self, schedules=None):
        """(record, trajectory) of the valid schedule of least J among those solved."""
        pool = [(r["J"], s) for s, (r, _) in self.results.items()
                if r["valid"] and any(s) and (schedules is None or s in schedules)]
        if not pool:
            return None, None
        _, s = min(pool)
        return self.results[s]

    def rounding(self) -> tuple:
        """Per step, the candidate motor that carries less of the relaxation's effort."""
        _, traj = self.results[tuple("" for _ in self.steps)]
        out = []
        for st, seg in zip(self.steps, traj.segments):
            cands = [c for c in step_candidates(st, self.opts.design_space) if c]
            ratings = np.array(self.params.limits.ratings())
            load = {c: integral((seg.u[:, EFFORTS.index(c)] / ratings[EFFORTS.index(c)]) ** 2,
                                seg.t) for c in cands}
            out.append(min(cands, key=lambda c: (load[c], cands.index(c))))
        return tuple(out)


@dataclass(frozen=True)
class SearchResult:
    """What a search over passive schedules found.

    Attributes:
        candidates: the record of every schedule solved or loaded, in the order taken
            (each: schedule, label, status, valid, J, iterations, times; see `Search`).
        relaxation: the all-active relaxation's record, or None (a fixed schedule).
        best: the valid record of least J, or None when no candidate is valid.
        best_trajectory: its trajectory, or None.
        trajectories: schedule -> trajectory of every valid candidate.
        policy: "neighbourhood", "enumerate", "rounding", or "fixed".
        solves, loaded: candidates solved in this run, and loaded from the records.
        seed_x: the decision vector that seeds a neighbour's search (the relaxation's,
            or the fixed schedule's), or None.
        xs: schedule -> decision vector of each valid candidate whose x is known (every
            one solved; a loaded one whose record holds it): a caller continues from a
            candidate's own optimum instead of solving it again.
    """

    candidates: list
    relaxation: dict | None
    best: dict | None
    best_trajectory: Trajectory | None
    trajectories: dict
    policy: str
    solves: int
    loaded: int
    seed_x: object = None
    xs: dict = field(default_factory=dict)

    @property
    def status(self) -> str:
        """The best candidate's solver status, or "no valid candidate"."""
        return self.best["status"] if self.best is not None else "no valid candidate"


@dataclass(frozen=True)
class Trusted:
    """The search's result that a command may write: the valid candidate of least J whose
    limbs keep apart between the samples and whose efforts produce its motion between
    them (`climbot.model.resolution`).

    Attributes:
        record, trajectory: that candidate's (None when none qualifies).
        clearance: its `climbot.model.collision.Clearances` (None when none qualifies).
        resolution: its resolution record (summary.json's "resolution").
        crossing, unresolved: the valid candidates of lower J set aside, each a dict of
            its label, J and what failed.
    """

    record: dict | None
    trajectory: Trajectory | None
    clearance: object
    resolution: dict | None
    crossing: list
    unresolved: list


def trusted(found: SearchResult, params: Params) -> Trusted:
    """The one policy for which candidate a search's caller writes (see `Trusted`)."""
    from climbot.model.collision import clearances
    from climbot.model.dynamics import model_for
    from climbot.model.resolution import resolution, resolution_line
    model = model_for(params)
    crossing, unresolved = [], []
    for rec in sorted((c for c in found.candidates if c["valid"]), key=lambda c: c["J"]):
        traj = found.trajectories[tuple(rec["schedule"])]
        clear = clearances(model, traj, params.collision)
        if params.collision.enabled and clear.crossing():
            crossing.append({"label": rec["label"], "J": rec["J"], **clear.as_dict()})
            continue
        res = resolution(traj, params)
        if res["steps"] and not res["resolved"]:
            unresolved.append({"label": rec["label"], "schedule": rec["schedule"],
                               "J": rec["J"], "q_miss": res["q_miss"],
                               "line": resolution_line(res)})
            continue
        return Trusted(rec, traj, clear, res, crossing, unresolved)
    return Trusted(None, None, None, None, crossing, unresolved)


def run_search(params: Params, gait: Gait, opts: OCPOptions, span: tuple,
               folder: Path | None, workers: int = 1, policy: str | None = None,
               fixed: tuple | None = None, progress=True, seed=None,
               start: str | None = None) -> SearchResult:
    """The search policy: every command that chooses passive schedules calls this.

    Args:
        span: (first, last) 0-based indices of the steps optimised together.
        folder: where the candidates' records go (None: nothing on disk).
        policy: "neighbourhood", "enumerate" or "rounding" (see the module doc); None
            is "neighbourhood".
        fixed: a schedule to solve alone (no relaxation, no search).
        progress: see `climbot.runtime.progress.Progress`.
        seed: a decision vector to start the relaxation (or the fixed schedule) from,
            instead of the consistent baseline (a sweep's continuation).
        start: a name for the seed, keyed with every candidate's record, where the seed
            is not determined by what the key holds already (a plan's stitched edges);
            None where it is (a sweep keys its own points).

    Long because: the one search every study calls: the problem and the span, then
    one keyword per choice a caller makes.
    """
    if policy is None:
        policy = POLICIES[0]
    if policy not in POLICIES:
        raise InputError(f"policy = {policy!r} is invalid: use one of {', '.join(POLICIES)}")
    search = Search(params, gait, opts, span, folder, workers, progress)
    search.seed = None if seed is None else np.asarray(seed)
    search.start = start
    if fixed is not None:
        order = [tuple(fixed)]
        search.x_relax = search.seed
        search.solve_batch(order)
    elif policy == "enumerate":
        order = _enumerate(search, opts.design_space)
    else:
        order = _local_search(search, opts.design_space, policy)
    records = [search.results[s][0] for s in order]
    valid = [(r["J"], i) for i, r in enumerate(records) if r["valid"]]
    best, best_traj = None, None
    if valid:
        _, i = min(valid)
        best = records[i]
        best_traj = search.results[order[i]][1]
    return SearchResult(
        candidates=records, relaxation=search.relaxation, best=best,
        best_trajectory=best_traj,
        trajectories={tuple(r["schedule"]): search.results[s][1]
                      for s, r in zip(order, records) if r["valid"]},
        policy="fixed" if fixed is not None else policy, solves=search.solved,
        loaded=search.loaded, seed_x=search.x_relax if fixed is None else search.last_x,
        xs={tuple(r["schedule"]): search.xs[s] for s, r in zip(order, records)
            if r["valid"] and s in search.xs})


def _enumerate(search: Search, design_space: str) -> list[tuple]:
    """Every schedule of the span, beside the relaxation; the order taken."""
    steps = search.steps
    per_step = [step_candidates(st, design_space) for st in steps]
    if design_space == "extended" and len(steps) > 1:
        # 5^K schedules, but each one's feasible set lies inside the all-active one: the
        # relaxation is the extended optimum.  The paper-space schedules go beside it.
        per_step = [step_candidates(st, "paper") for st in steps]
    order = [s for s in itertools.product(*per_step) if any(s)]
    need_x = any(search._cached(s) is None for s in order)
    search.solve_relaxation(need_x)
    search.solve_batch(order, phase=f"candidates (all {len(order)} schedules)")
    if design_space == "extended":
        order.append(tuple("" for _ in steps))
    return order


def _local_search(search: Search, design_space: str, policy: str) -> list[tuple]:
    """The relaxation rounded, then (neighbourhood) one-step flips while they gain; the
    order taken."""
    steps = search.steps
    per_step = [step_candidates(st, design_space) for st in steps]
    search.solve_relaxation(True)
    if search.relaxation["valid"]:
        incumbent = search.rounding()
        search.say(f"rounded relaxation: {schedule_label(incumbent)}")
    else:
        search.x_relax = None  # its iterate is no start for the others
        incumbent = tuple(st.passive if st.passive in cands else cands[0]
                          for st, cands in zip(steps, per_step))
        search.say(f"the relaxation failed ({search.relaxation['status']}): starting "
                   f"from the reference schedule {schedule_label(incumbent)}")
    order = [incumbent]
    if policy == "neighbourhood":  # round 1 solves its flips whatever the start gives
        search.solve_batch([incumbent] + _flips(per_step, incumbent, order),
                           phase="candidates (the starting schedule and its one-step flips)")
    else:
        search.solve_batch([incumbent], phase="candidates (the starting schedule)")
    rounds = 0
    while policy == "neighbourhood":
        rounds += 1
        moved = _flip_round(search, per_step, incumbent, order, rounds)
        if moved is None:
            break
        incumbent = moved
    relaxed = tuple("" for _ in steps)
    if all("" in cands for cands in per_step) and relaxed not in order:
        order.append(relaxed)  # all six active is a schedule of this space: solved above
    return order


def _flips(per_step: list, incumbent: tuple, order: list) -> list[tuple]:
    """The incumbent's one-step flips not yet in order (all active in every step is the
    relaxation, never a flip)."""
    flips = [incumbent[:k] + (c,) + incumbent[k + 1:]
             for k, cands in enumerate(per_step) for c in cands
             if c != incumbent[k] and (c or any(incumbent[:k] + incumbent[k + 1:]))]
    return [f for f in flips if f not in order]


def _flip_round(search: Search, per_step: list, incumbent: tuple, order: list,
                number: int = 1) -> tuple | None:
    """Solve every one-step flip of the incumbent not yet taken (appending to order), and
    their merge when several steps gain; the new incumbent, or None where none gains."""
    flips = _flips(per_step, incumbent, order)
    if not flips:
        return None
    order += flips
    here = search.results[incumbent][0]
    better = [f for f, r in zip(flips, search.solve_batch(
        flips, phase=f"candidates (search round {number}: one-step flips)"))
              if r["valid"] and (not here["valid"] or r["J"] < here["J"])]
    if len(better) > 1:  # the improving flips are in different steps: try them all
        merged = tuple(next((f[k] for f in better if f[k] != incumbent[k]), c)
                       for k, c in enumerate(incumbent))
        if merged not in order:
            order.append(merged)
            search.solve_batch([merged], phase=f"candidates (search round {number}: "
                                               f"the improving flips merged)")
    rec, _ = search.best(order)
    if rec is None or tuple(rec["schedule"]) == incumbent:
        return None
    incumbent = tuple(rec["schedule"])
    search.say(f"search round {number}: moved to {schedule_label(incumbent)}, the least J "
               f"solved so far, {rec['J']:.5f} (a candidate's NLP optimum; the result is the "
               f"least whose limbs also keep apart between the samples)")
    return incumbent


__all__ = ["run_search", "Search", "SearchResult", "candidate_key", "gait_to_dict", "POLICIES"]
