"""The climb planner: which gripper moves next, to which site, to reach a height at least J.

1. **The stance graph** (`climbot.gait.stance`).  Nodes are stances, with the chassis
   pose free.  Edges are transitions that `PlanRules` allow onto usable sites,
   where both stances have a pose within the limits and, under a planar collision
   model, one whose limbs do not cross (`Reach`).  Before any OCP
   is solved, a breadth-first pass over this graph checks that some stance
   reaches the height.  If none does, `UnreachableHeight` names the highest stance
   that can be reached and the unusable site above it.
2. **Transition costs.**  An edge costs the J of its own step OCP: both ends
   free and at rest, the grasps, limits, singularity margin and collision model
   of the scenario, and all six efforts active.  Every schedule and every pair
   of switch poses of a sequence is feasible for the sum of its edges' problems,
   so (up to local optimality) the path's cost is a lower bound on the
   sequence's J.  The truss is periodic, so costs are keyed by the transition
   relative to its lowest held site, together with the robot, options, duration
   and code (`transition_key`).  They are kept on disk (`TransitionCache`, one
   atomic JSON per transition), so they are reused across rungs and across runs.
   An interrupted or timed-out solve is never kept.  Each record says whether the
   edge's motion is resolved between its samples (`climbot.model.resolution`).
3. **The search** is Dijkstra's algorithm from the home stance to the first
   stance popped whose held sites are all at the height or above.  Ties are
   broken by the stance's text, so plans are deterministic.  The edges of an
   expanded stance that are not cached are solved together, on `workers`
   processes.  A* would need a lower bound on the cost still to go.  The
   cheapest cycle's cost per metre is no such bound for a partial climb, so none
   is claimed.
   A coarse N's edges chatter, and chattering buys J: at N = 20 the cheapest path to 0.3
   m took b from 1:0 to 1:0.2 in one step, an edge of J 0.507 at N = 20 (missing its
   next sample by 3.9e-2) and 25.6 resolved at N = 80. So the search is lazy about
   resolution: when the cheapest path has an edge whose motion is not resolved, that
   edge alone is solved again on 2N, 4N, ... intervals (`EDGE_REFINEMENTS`) until it is,
   its cost replaced by that J (or the edge dropped), and Dijkstra runs again on the
   cached costs, until the cheapest path's edges are all resolved. Where chattering only
   lowers an edge's J, as it does here, the path is the cheapest of resolved edges.
4. **The sequence.**  The chosen transitions become an open gait
   (`build_gait(closed=False)`).  It is optimised as one OCP, with free switch
   poses, started from the baseline or from the path's edge motions (`stitched_start`;
   `PlanOptions.start`), and its passive joints are searched as `climbot optimise` does
   (`ocp.optimisation.optimise`, which writes the docs/model.md files).  `plan.md`,
   `truss.png` and `climb.gif` are written beside them.
"""

from __future__ import annotations

import heapq
import math
import time
from collections import Counter, deque
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from climbot.gait.schedules import actuators_of
from climbot.gait.stance import (HOME, PlanRules, Reach, Stance, Transition, blocking_site,
                                 check_unusable, highest, transitions)
from climbot.gait.steps import Gait, Site, Step, build_gait
from climbot.io.markdown import markdown_table
from climbot.model.closure import UnreachableError
from climbot.model.collision import inside_polygon
from climbot.model.params import Params, params_to_dict
from climbot.model.resolution import resolution
from climbot.runtime.caps import MAX_N, check_count
from climbot.runtime.errors import InputError, SolveFailed
from climbot.runtime.pool import concurrency, dask_client, run_parallel
from climbot.runtime.progress import Progress
from climbot.runtime.store import RecordStore, atomic_write_text, record_key
from climbot.sim.baseline import PlanningError
from ocp.problem import OCPOptions, gait_problem
from ocp.refine import interpolate, refine_backend


EDGE_REFINEMENTS = 3
"""Doublings of N at most for a path edge whose motion is not resolved (N to 8N)."""

LONG_CLIMB = 6
"""Steps above which a sequence's passive joints are searched by "rounding" (the
relaxation and its rounding, two solves) unless a policy is given: each round of the
default's one-step flips costs a solve per step.  On the 9-step climb to 0.5 m both
policies chose one schedule, J 11.864084, in 110 s and 223 s warm."""

SEQUENCE_STARTS = ("baseline", "edges")
"""Initial guesses of the sequence OCP (`PlanOptions.start`), the default first."""

STARTS_TEXT = {"edges": "the path's edge motions", "baseline": "the baseline"}

EDGE_MOTION = ("q", "v", "a", "u", "lam")
"""The arrays of an edge's motion kept with its record: at its 2N+1 collocation points,
canonical q (m, rad), its rates v and a, efforts u (N, N·m) and grasp reactions lam (N),
with the transition lowered to its lowest held site (`Transition.relative`)."""


class UnreachableHeight(UnreachableError):
    """No stance that the rules and the unusable sites allow reaches the height."""


class NoPlan(SolveFailed):
    """The stance graph reaches the height, but the transitions' OCPs fail on every path."""


@dataclass(frozen=True)
class PlanOptions:
    """What to plan.

    Attributes:
        to_height: m; the goal is any stance whose held sites are all this high.
        unusable: Sites that no gripper may hold.
        rules: the transitions considered (climbot.gait.stance.PlanRules).
        duration: seconds per step.
        large: allow a climb of more rungs than `climbot.runtime.caps.CAPS` does.
        start: where the sequence OCP starts (its relaxation's initial guess):
            "baseline", the consistent baseline through the stances' poses; or "edges",
            the path's edge motions from the catalogue, stitched (`SEQUENCE_STARTS`).
            Both reached the same optimum on the 0.5 and 1.0 m climbs, the baseline
            in 85 and 84 iterations against 97 and 108 (docs/commands/plan.md).
    """

    to_height: float
    unusable: frozenset = frozenset()
    rules: PlanRules = PlanRules()
    duration: float = 1.0
    large: bool = False
    start: str = "baseline"

    def __post_init__(self):
        h = self.to_height
        if not (isinstance(h, (int, float)) and not isinstance(h, bool) and math.isfinite(h)
                and h > 0):
            raise InputError(f"to_height = {h!r} m is invalid: give a height in metres > 0 (the "
                             f"robot starts with its grippers at 0)", "to_height")
        object.__setattr__(self, "unusable", check_unusable(self.unusable))
        if not isinstance(self.rules, PlanRules):
            raise InputError(f"rules = {self.rules!r} is invalid: give a PlanRules")
        if not (isinstance(self.duration, (int, float)) and math.isfinite(self.duration)
                and self.duration > 0):
            raise InputError(f"duration = {self.duration!r} s is invalid: it must be > 0")
        if not isinstance(self.large, bool):
            raise InputError(f"large = {self.large!r} is invalid: give True or False")
        if self.start not in SEQUENCE_STARTS:
            raise InputError(f"start = {self.start!r} is invalid: use one of "
                             f"{', '.join(SEQUENCE_STARTS)}", "start")


@dataclass
class GraphPlan:
    """The cheapest path of the stance graph, and what finding it cost.

    Attributes:
        transitions: the chosen transitions, in order.
        costs: each one's edge cost (J of its own OCP, ends free, all active).
        cost: their sum: a lower bound on the sequence's J (module doc).
        goal: the stance reached.
        expanded: stances expanded by Dijkstra.
        stances: stances in the reachable graph (breadth-first pass).
        solved: transition OCPs solved in this run.
        cache_hits: transition costs loaded from the cache.
        failed: transitions whose OCP gave no valid solution (edges dropped).
        search_time_s: wall seconds of the graph search.
        refined: the path edges solved again on finer meshes because their motion was not
            resolved between the samples: each one's meshes, coarse and final J.
        pruned: relative transitions dropped before any OCP because one of their stances
            is crossed (`climbot.gait.stance.Reach.crossed`).
    """

    transitions: list
    costs: list
    cost: float
    goal: Stance
    expanded: int
    stances: int
    solved: int
    cache_hits: int
    failed: list = field(default_factory=list)
    search_time_s: float = 0.0
    refined: list = field(default_factory=list)
    pruned: int = 0

    def as_dict(self) -> dict:
        return {"cost_lower_bound": self.cost, "goal": str(self.goal),
                "states_expanded": self.expanded, "stances_in_graph": self.stances,
                "transitions_solved": self.solved, "cache_hits": self.cache_hits,
                "transitions_failed": self.failed, "search_time_s": self.search_time_s,
                "edges_refined": self.refined, "transitions_pruned": self.pruned,
                "transitions": [{"limb": t.limb, "from": str(t.release) if t.release else None,
                                 "to": str(t.target), "grasping": t.grasping,
                                 "edge_J": c} for t, c in zip(self.transitions, self.costs)]}


def check_goal(popts: PlanOptions, truss) -> None:
    """The height of a plan on `truss` (climbot.model.params.Truss), checked before any
    work: a whole number of rungs, no higher than the truss's top, and no more rungs than
    the cap of `climbot.runtime.caps` unless `popts.large`.

    Raises:
        InputError: naming the height and the valid ones nearest to it.
    """
    h, y = truss.h, popts.to_height
    rungs = y / h
    if abs(rungs - round(rungs)) > 1e-9 * max(1.0, rungs):
        below, above = math.floor(rungs) * h, math.ceil(rungs) * h
        valid = (f"{below:.10g} or {above:.10g}" if below > 0 else f"{above:.10g}")
        raise InputError(f"to_height = {y:.10g} m is not a whole number of rungs (h = {h:g} m, "
                         f"the grasp sites are at 0, {h:g}, {2 * h:g}, ... m): give "
                         f"{valid}", "to_height")
    if y > truss.top * (1 + 1e-12):
        raise InputError(f"to_height = {y:g} m is above the truss's top at {truss.top:g} m "
                         f"(truss.top in the scenario): give at most {truss.top:g}, or a "
                         f"scenario with a taller truss", "to_height")
    check_count("plan rungs", int(round(rungs)), "to_height", f"{y:g} m", popts.large)


# ------------------------------------------------------------------ the graph
def usable_sites(params: Params, popts: PlanOptions):
    """Whether a site may be held: on the truss (not above its top), not listed unusable,
    and not inside an obstacle of the collision model (a gripper cannot close on a member
    that a bracket covers)."""
    polygons = [np.asarray(ob.vertices) for ob in params.collision.obstacles]
    top = params.truss.top * (1 + 1e-12)

    def usable(site) -> bool:
        if site in popts.unusable or site.height > top:
            return False
        point = np.array(site.position(params.truss))
        return not any(inside_polygon(point, poly) for poly in polygons)
    return usable


def reachable_graph(params: Params, popts: PlanOptions, reach: Reach) -> dict:
    """{stance: [feasible transitions]} of every stance reachable from home, expanding only
    stances below the height.

    Raises:
        UnreachableHeight: no reachable stance reaches the height; names the highest one and the
            unusable site that blocks it.
    """
    h = params.truss.h
    usable = usable_sites(params, popts)
    graph, queue = {}, deque([HOME])
    while queue:
        stance = queue.popleft()
        if stance in graph:
            continue
        if stance.reaches(popts.to_height):
            graph[stance] = []
            continue
        graph[stance] = [t for t in transitions(stance, popts.rules, h, usable)
                         if reach.feasible(t)]
        queue.extend(t.end for t in graph[stance] if t.end not in graph)
    if not any(s.reaches(popts.to_height) for s in graph):
        top = highest(graph)
        rungs = int(round(popts.to_height / h)) + popts.rules.c_window + 1
        blocked = [Site(pole, round(k * h, 9)) for k in range(rungs) for pole in (0, 1)]
        block = blocking_site(top, [site for site in blocked if not usable(site)])
        why = (f"the unusable site {block} blocks it" if block is not None else
               "no unusable site lies above it: the plan rules or the robot's reach stop it")
        raise UnreachableHeight(
            f"height {popts.to_height:g} m cannot be reached: the highest stance the robot can "
            f"reach is ({top}), lowest held site at {top.base:g} m, and {why} "
            f"({len(graph)} stances reachable; unusable: "
            f"{', '.join(str(s) for s in sorted(popts.unusable)) or 'none'})")
    return graph


# ------------------------------------------------------------ edge costs
def transition_gait(params: Params, reach: Reach, t: Transition, duration: float,
                    reference: int = 1) -> Gait:
    """A one-step gait for a transition, between its stances' poses (`Reach`).  Its
    reference passive joint (which picks the guess's coordinates) is the motor of the
    pair's first (`reference` 0) or second limb."""
    pair = t.grasping
    step = Step(1, pair, actuators_of(pair)[reference], duration, t.target,
                tuple((k, t.start.site(k)) for k in pair), release=t.release,
                description=str(t))
    return Gait((step,), params.truss, 0.0, poses=(tuple(reach.pose(t.start).tolist()),
                                                   tuple(reach.pose(t.end).tolist())))


def transition_key(params: Params, opts: OCPOptions, rel: Transition, duration: float) -> str:
    """Key of a relative transition with everything that determines its cost: the robot,
    the options, the duration (and the code, as every record key)."""
    return record_key("transition", params=params_to_dict(params), opts=asdict(opts),
                      transition=[str(rel.start), rel.limb, str(rel.target)],
                      duration=duration)


def _check_transition(record: dict, arrays) -> None:
    if not (isinstance(record.get("J"), (int, float)) and isinstance(record.get("valid"), bool)
            and isinstance(record.get("resolved"), bool)):
        raise ValueError("no J, valid or resolved flag")
    if record["valid"]:
        missing = [name for name in EDGE_MOTION if arrays is None or name not in arrays]
        if missing:
            raise ValueError(f"a valid edge without its motion ({', '.join(missing)})")
        rows = {len(arrays[name]) for name in EDGE_MOTION}
        if len(rows) != 1 or rows.pop() != 2 * record["N"] + 1:
            raise ValueError(f"the edge's motion is not at its 2N+1 = {2 * record['N'] + 1} "
                             f"points")


class TransitionCache:
    """Transition costs, in memory and in a RecordStore (folder None: memory only), each
    with its edge's motion (`EDGE_MOTION`) when it is valid."""

    def __init__(self, folder: Path | None, warn=None):
        self.folder = None if folder is None else Path(folder)
        self.store = RecordStore(self.folder, "transition", warn)
        self.memory: dict = {}
        self.motions: dict = {}

    def get(self, key: str) -> dict | None:
        if key not in self.memory:
            hit = self.store.load(key, _check_transition)
            if hit is None:
                return None
            self.memory[key] = hit[0]
        return self.memory[key]

    def put(self, key: str, record: dict, motion: dict | None = None) -> None:
        self.memory[key] = record
        if motion is not None:
            self.motions[key] = motion
        self.store.save(key, record, motion)

    def motion(self, key: str) -> dict | None:
        """The edge's motion (`EDGE_MOTION` arrays), or None where none is kept."""
        if key not in self.motions:
            hit = self.store.load(key, _check_transition)
            if hit is None or not hit[0]["valid"]:
                return None
            self.motions[key] = {name: hit[1][name] for name in EDGE_MOTION}
        return self.motions[key]


def _solve_transition(task: dict) -> tuple[dict, dict | None]:
    """Worker: the record of one relative transition on `task["opts"]`' N (plain data):
    its J, and whether its motion is resolved between the samples
    (`climbot.model.resolution`: "resolved", its largest miss "q_miss", m or rad); and,
    when it is valid, its motion (`EDGE_MOTION`), else None.  The guess is planned in
    the coordinates of the second grasping motor's partition, else of the first's; where
    neither closes the chain all along, the edge has no guess and is dropped."""
    params, opts = task["params"], task["opts"]
    for gait in task["gaits"]:
        try:
            problem = gait_problem(gait, 0, 0, opts, params.collision, free_start=True)
            res = problem.solve(("",), params, gait)
            break
        except PlanningError as exc:
            why = str(exc)
    else:
        return {"transition": task["label"], "J": float("nan"), "valid": False,
                "status": "no_initial_guess", "iterations": 0, "solve_time_s": 0.0,
                "solver": None, "message": why, "N": opts.N, "resolved": False,
                "q_miss": None}, None
    check = resolution(res.trajectory, params) if res.valid else None
    motion = None
    if res.valid:
        values = problem.values(res.x, params, gait)
        motion = {name: np.asarray(getattr(values, name)[0]) for name in EDGE_MOTION}
    return {"transition": task["label"], "J": res.cost, "valid": res.valid,
            "status": res.status, "iterations": res.iterations,
            "solve_time_s": res.solve_time, "solver": res.solver.as_dict() if res.solver else None,
            "N": opts.N, "resolved": bool(check and check["resolved"]),
            "q_miss": None if check is None else check["q_miss"]}, motion


class _EdgeCosts:
    """The J of each relative transition: from the cache, else solved (in parallel) and
    cached; with the counts the plan reports."""

    def __init__(self, params: Params, opts: OCPOptions, popts: PlanOptions,
                 cache: TransitionCache, reach: Reach, workers: int):
        self.params, self.opts, self.popts, self.cache = params, opts, popts, cache
        self.reach, self.workers = reach, workers
        self.costs: dict = {}
        self.solved = self.hits = 0
        self.failed: list = []
        self.refined: list = []  # the path edges solved again on finer meshes
        self.catalogue = None  # the progress Task of the transitions solved

    def of(self, t) -> dict:
        """The record of transition t's relative form (cost_edges first)."""
        return self.costs[t.relative()[0]]

    def cost_edges(self, edges) -> bool:
        """Give every edge a record; whether any had to be solved."""
        todo = {}
        for t in edges:
            rel, _ = t.relative()
            if rel in self.costs:
                continue
            key = transition_key(self.params, self.opts, rel, self.popts.duration)
            record = self.cache.get(key)
            if record is not None:
                self.costs[rel] = record
                self.hits += 1
                if not record["valid"]:  # failed in an earlier run: dropped all the same
                    self.failed.append({"transition": record["transition"],
                                        "status": record["status"]})
            elif rel not in todo:
                todo[rel] = {"params": self.params, "opts": self.opts, "label": str(rel),
                             "key": key, "gaits": [transition_gait(self.params, self.reach,
                                                                   rel, self.popts.duration, r)
                                                   for r in (1, 0)]}
        if not todo:
            return False
        tasks = list(todo.values())
        by_key = {task["key"]: rel for rel, task in todo.items()}
        if self.workers > 1 and len(tasks) > 1 and dask_client() is None:
            # Each stance's batch runs on a new pool of forked workers: built here, each
            # structure's NLP is built once for the whole search instead of once per
            # worker and batch (at N = 40, 2.6 s interpreted or 20 s compiled, against
            # about 1 s for a solve).
            for task in tasks:
                gait_problem(task["gaits"][0], 0, 0, self.opts, self.params.collision,
                             free_start=True)
        for task, (record, motion) in run_parallel(_solve_transition, tasks, self.workers):
            self.cache.put(task["key"], record, motion)
            self.costs[by_key[task["key"]]] = record
            self.solved += 1
            if not record["valid"]:
                self.failed.append({"transition": record["transition"],
                                    "status": record["status"]})
            if self.catalogue is not None:
                self.catalogue.advance(line=False)
        return True

    def resolve(self, path, say) -> None:
        """Solve each edge of `path` whose motion is not resolved between its samples again
        on 2N, 4N, ... intervals (at most EDGE_REFINEMENTS doublings and MAX_N), in this
        process: its cost becomes the first resolved solve's J, and the edge is dropped
        when none is.  The record replaces the coarse one in the cache."""
        for t in path:
            rel, _ = t.relative()
            coarse = self.costs[rel]
            if coarse["resolved"] or not coarse["valid"]:
                continue
            gaits = [transition_gait(self.params, self.reach, rel, self.popts.duration, r)
                     for r in (1, 0)]
            n, record, tried = self.opts.N, coarse, []
            for _ in range(EDGE_REFINEMENTS):
                n = min(2 * n, MAX_N)
                say(f"graph search: {rel} from ({rel.start}) is not resolved between its "
                    f"samples at N = {record['N']} (miss {record['q_miss']:.1e}): solving it "
                    f"at N = {n} ...")
                record, motion = _solve_transition({"params": self.params, "label": str(rel),
                                                    "opts": replace(
                                                        self.opts, N=n, backend=refine_backend(
                                                            self.opts.backend, (n,))),
                                                    "gaits": gaits})
                tried.append(n)
                if not record["valid"] or record["resolved"] or n == MAX_N:
                    break
            if record["valid"] and not record["resolved"]:
                record = {**record, "valid": False,
                          "status": f"not resolved at N = {record['N']} "
                                    f"(miss {record['q_miss']:.1e})"}
            record = {**record, "coarse": {k: coarse[k] for k in ("N", "J", "q_miss")}}
            self.cache.put(transition_key(self.params, self.opts, rel, self.popts.duration),
                           record, motion if record["valid"] else None)
            self.costs[rel] = record
            self.refined.append({"transition": str(rel), "from": str(rel.start), "N": tried,
                                 "coarse_J": coarse["J"],
                                 "coarse_q_miss": coarse["q_miss"], "J": record["J"],
                                 "valid": record["valid"], "status": record["status"]})
            if not record["valid"]:
                self.failed.append({"transition": record["transition"],
                                    "status": record["status"]})

    def uncached(self, graph: dict) -> int:
        """How many of the graph's relative transitions have no cost in the cache: the
        most the search can have to solve (it stops at the first stance at the height)."""
        rels = {t.relative()[0] for edges in graph.values() for t in edges}
        return sum(self.cache.get(transition_key(self.params, self.opts, rel,
                                                 self.popts.duration)) is None
                   for rel in rels)


def search_graph(params: Params, opts: OCPOptions, popts: PlanOptions,
                 cache: TransitionCache, workers: int = 1, progress=True) -> GraphPlan:
    """Dijkstra over the stance graph from home to the height (module doc).

    Raises:
        UnreachableHeight: before any OCP, when the graph does not reach the height.
        NoPlan: when every path to the height has a transition whose OCP failed.
    """
    say = Progress(progress)
    cache.store.warn = cache.store.warn or say
    t0 = time.perf_counter()
    reach = Reach(params)
    graph = reachable_graph(params, popts, reach)
    say(f"plan to {popts.to_height:g} m (N = {opts.N}, collisions "
        f"{'on' if params.collision.enabled else 'off'}, unusable "
        f"{', '.join(map(str, sorted(popts.unusable))) or 'none'}, {workers} worker(s)): "
        f"{len(graph)} stances reachable, {sum(map(len, graph.values()))} transitions; "
        f"{len(reach.pruned)} relative transitions dropped before any OCP, their limbs "
        f"crossing at a stance")
    edges = _EdgeCosts(params, opts, popts, cache, reach, workers)
    to_solve = edges.uncached(graph)
    say(f"graph search: at most {len(graph)} stances to expand (the reachable graph) and "
        f"{to_solve} transition OCPs to solve (the graph's transitions not in the cache; "
        f"the search stops at the first stance at the height, so usually fewer)")
    stances = say.task("graph search", len(graph), 1, "stance", bound=True)
    # its rate is the mean since the search began: the transitions come in batches, one
    # per expanded stance and each on a new pool, and a window of recent completions
    # inside a batch would miss the gaps between them
    edges.catalogue = say.task("transition catalogue", to_solve, concurrency(workers),
                               "transition",
                               window=1 << 20, bound=True)
    seen: set = set()
    try:
        while True:  # until the cheapest path's edges are all resolved between the samples
            stance, done = _dijkstra(graph, edges, popts, stances, say, seen)
            path, costs_on = _path_to(done["back"], stance)
            if all(edges.of(t)["resolved"] for t in path):
                break
            edges.resolve(path, say)
    finally:
        stances.close()
        edges.catalogue.close()
    if edges.failed:
        first = ", ".join(f"{f['transition']} ({f['status']})" for f in edges.failed[:3])
        say(f"graph search: {len(edges.failed)} transition(s) failed, their edges dropped "
            f"(all listed in plan.md): {first}{', ...' if len(edges.failed) > 3 else ''}")
    return GraphPlan(path, costs_on, done["dist"][stance], stance, len(done["stances"]),
                     len(graph), edges.solved, edges.hits, edges.failed,
                     time.perf_counter() - t0, edges.refined, len(reach.pruned))


def _dijkstra(graph: dict, edges: "_EdgeCosts", popts: PlanOptions, stances, say,
              seen: set):
    """(the goal stance, {"dist", "back", "stances"}): Dijkstra from home to the first
    stance popped at the height (module doc); `stances` counts the expansions not in
    `seen` (an earlier search's), which it adds to.

    Raises:
        NoPlan: every path to the height has a transition whose OCP failed.
    """
    dist = {HOME: 0.0}
    back: dict = {}
    heap = [(0.0, str(HOME), HOME)]
    done = set()
    while heap:
        g, _, stance = heapq.heappop(heap)
        if stance in done:
            continue
        done.add(stance)
        if stance.reaches(popts.to_height):
            break
        if stance not in seen:
            seen.add(stance)
            stances.advance(line=False)
        if edges.cost_edges(graph[stance]):
            cat = edges.catalogue
            say(f"graph search: expanded {len(done)} of at most {len(graph)} stances "
                f"(frontier {len(heap)}; at J {g:.4f}: {stance}); transitions "
                f"{cat.done} of at most {cat.total} solved, {cat.counts()} (if all were "
                f"needed), {edges.hits} from the cache, "
                f"{len(edges.failed)} failed")
        for t in graph[stance]:
            rec = edges.of(t)
            if not rec["valid"]:
                continue
            cand = g + rec["J"]
            end = t.end
            if cand < dist.get(end, float("inf")) - 1e-12:
                dist[end] = cand
                back[end] = (stance, t, rec["J"])
                heapq.heappush(heap, (cand, str(end), end))
    else:
        top = highest(done)
        statuses = Counter(f["status"] for f in edges.failed)
        why = ", ".join(f"{n} {status}" for status, n in sorted(statuses.items()))
        raise NoPlan(f"no path of transitions with valid OCPs reaches {popts.to_height:g} m: "
                     f"the highest stance reached is ({top}); "
                     f"{len(edges.failed)} transitions failed ({why or 'none'}; see the "
                     f"transition cache)")
    return stance, {"dist": dist, "back": back, "stances": done}


def _path_to(back: dict, stance) -> tuple[list, list]:
    """The transitions from home to stance, and their costs, from Dijkstra's links."""
    path, costs_on = [], []
    node = stance
    while node in back:
        prev, t, c = back[node]
        path.append(t)
        costs_on.append(c)
        node = prev
    return path[::-1], costs_on[::-1]


def plan_gait(params: Params, plan: GraphPlan, duration: float) -> Gait:
    """The open gait of a plan's transitions, from home, with its stances' poses."""
    gait = build_gait(params.truss, [t.spec(duration) for t in plan.transitions],
                      closed=False)
    reach = Reach(params)
    stances = [HOME] + [t.end for t in plan.transitions]
    return replace(gait, poses=tuple(tuple(reach.pose(s).tolist()) for s in stances))


def stitched_start(params: Params, opts: OCPOptions, popts: PlanOptions, plan: GraphPlan,
                   cache: TransitionCache, gait: Gait) -> np.ndarray | None:
    """The sequence OCP's decision vector from its path's edge motions: each edge's, raised
    by its lowest held site's height (chassis y, m), resampled onto the sequence's 2N+1
    points of its step where the edge was resolved on another N, end to end (a switch
    point takes the later step's value).  None when an edge's motion is not kept.

    The edges' ends are free and their efforts all active, so the stitched motion is not
    continuous at the switches; IPOPT starts from it as from any infeasible guess."""
    from ocp.solution import Guess, collocation_times
    problem = gait_problem(gait, 0, len(gait.steps) - 1, opts, params.collision)
    guess = Guess([], [], [], [], [])
    for t, n in zip(plan.transitions, problem.transcription.Ns):
        rel, base = t.relative()
        motion = cache.motion(transition_key(params, opts, rel, popts.duration))
        if motion is None:
            return None
        edge_n = (len(motion["q"]) - 1) // 2
        at, edge_at = (collocation_times(k, [popts.duration])[0] for k in (n, edge_n))
        for name in EDGE_MOTION:
            values = interpolate(at, edge_at, np.asarray(motion[name], float))
            if name == "q":
                values[:, 1] += base
            getattr(guess, name).append(values)
    return problem.pack(guess, params)


PLAN_PICTURES = ("efforts.png", "truss.png", "climb.gif")


@dataclass(frozen=True)
class PlanResult:
    """A planned and optimised climb.

    Attributes:
        graph: the graph search's plan: transitions, edge costs, counts.
        optimised: the sequence's optimisation (trajectory, schedule, solver statistics).
        options: what was planned (`PlanOptions`).
        summary: what summary.json holds; its "plan" has the graph search's counts.
        params, gait: the robot and the planned open gait.
        pictures: the figures `write` draws.
    """

    graph: GraphPlan
    optimised: object
    options: PlanOptions
    params: Params
    gait: Gait
    pictures: tuple = PLAN_PICTURES

    @property
    def summary(self) -> dict:
        return self.optimised.summary

    @property
    def status(self) -> str:
        return self.optimised.status

    @property
    def J(self) -> float:
        return self.optimised.J

    def write(self, out: Path) -> None:
        """plan.md and the plan's own pictures (truss.png, climb.gif) beside the files the
        optimisation wrote."""
        out = Path(out)
        atomic_write_text(out / "plan.md", plan_markdown(self.summary, self.graph,
                                                         self.options))
        traj = self.optimised.trajectory
        if "truss.png" in self.pictures:
            from climbot.io.plots import plot_truss
            held: dict = {}
            for st in self.gait.steps:
                held.setdefault(st.moving, []).append((st.index, st.target))
            plot_truss(traj, self.params, out / "truss.png", self.options.unusable, held,
                       f"Climb to {self.options.to_height:g} m: {len(self.gait.steps)} "
                       f"steps, J = {self.J:.4f}")
        if "climb.gif" in self.pictures:
            from climbot.io.plots import animate_cycle
            animate_cycle(traj, self.params, out / "climb.gif")
        from climbot.io.report_page import write_report_page
        write_report_page(out)


def plan_climb(params: Params, opts: OCPOptions, popts: PlanOptions, out: Path,
               cache_folder: Path | None, workers: int = 1, policy: str | None = None,
               progress=True, pictures: tuple[str, ...] = PLAN_PICTURES) -> PlanResult:
    """Plan a climb to `popts.to_height`, optimise it as one OCP, write its files.

    `policy` None searches the sequence's passive joints by `optimise`'s default, or by
    "rounding" for a climb of more than LONG_CLIMB steps.

    Writes into `out`: trajectory.csv and summary.json (docs/model.md; the summary's "plan"
    holds the graph search's counts), candidates/ (the sequence's schedule search),
    plan.md, and the chosen `pictures`.

    Raises:
        InputError: the height is not a whole number of rungs, is above the truss's
            top, or asks for more rungs than the cap (`check_goal`).
        UnreachableHeight: the height cannot be reached (before any OCP is solved).
        NoPlan: the transitions' OCPs fail on every path.
        ocp.optimisation.NoValidSolution: the sequence OCP gives no valid schedule.

    Long because: the study's entry point: the problem, then one keyword per setting
    of its command; `climbot.api` offers it from a scenario.
    """
    from ocp.optimisation import optimise
    check_goal(popts, params.truss)
    out = Path(out)
    say = Progress(progress)
    cache = TransitionCache(cache_folder, say)
    graph_plan = search_graph(params, opts, popts, cache, workers, progress)
    say(f"plan: {len(graph_plan.transitions)} steps to ({graph_plan.goal}), edge costs sum to "
        f"{graph_plan.cost:.4f}; {graph_plan.expanded} stances expanded, "
        f"{graph_plan.solved} transitions solved, {graph_plan.cache_hits} cache hits")
    gait = plan_gait(params, graph_plan, popts.duration)
    start, seed = popts.start, None
    if start == "edges":
        seed = stitched_start(params, opts, popts, graph_plan, cache, gait)
        if seed is None:  # every valid record holds its motion (_check_transition)
            say("plan: a path edge's motion is not in the transition cache: the sequence "
                "starts from the baseline")
            start = "baseline"
    extra = {"plan": {**graph_plan.as_dict(), "to_height": popts.to_height,
                      "unusable": sorted(str(s) for s in popts.unusable),
                      "rules": asdict(popts.rules), "sequence_start": start}}
    if policy is None and len(gait.steps) > LONG_CLIMB:
        policy = "rounding"
        say(f"plan: {len(gait.steps)} steps, more than {LONG_CLIMB}: the passive joints are "
            f"searched by rounding (give --policy neighbourhood for the one-step flips)")
    optimised = optimise(params, gait, opts, out, workers=workers, policy=policy,
                         progress=say.child("sequence: "),
                         pictures=tuple(p for p in pictures if p == "efforts.png"),
                         extra=extra, seed=seed, start=None if seed is None else start)
    result = PlanResult(graph_plan, optimised, popts, params, gait, tuple(pictures))
    result.write(out)
    return result


def plan_markdown(summary: dict, graph_plan: GraphPlan, popts: PlanOptions) -> str:
    """plan.md: the chosen sequence as a table, with the search's figures."""
    steps = {s["step"]: s for s in summary["steps"]}
    rows = []
    for st, t, edge in zip(summary["gait"]["steps"], graph_plan.transitions, graph_plan.costs):
        s = steps[st["step"]]
        rows.append([st["step"], t.limb, st["release"] or "free", st["target"], st["grasping"],
                     s["passive"] or "none", f"{s['J']:.4f}", f"{edge:.4f}",
                     f"{st['duration']:g}"])
    table = markdown_table(["step", "moving limb", "from", "to", "grasping", "passive", "J",
                            "edge J (ends free, all active)", "duration (s)"], rows)
    p = summary["plan"]
    best = summary["best"]
    lines = [
        f"# Climb to {popts.to_height:g} m", "",
        f"Goal stance: {p['goal']}. Unusable sites: "
        f"{', '.join(p['unusable']) or 'none'}.", "",
        table, "",
        f"Sequence J = {summary['cycle']['J']:.6f} (one OCP, free switch poses, started from "
        f"{STARTS_TEXT[p['sequence_start']]}, passive joints searched: "
        f"{summary['search']['policy']}, {summary['search']['solves']} solves; IPOPT "
        f"{best['status']}).",
        f"The edge costs sum to {p['cost_lower_bound']:.6f}: each transition alone with both "
        f"ends free and all six efforts active, a lower bound on the sequence's J up to "
        f"local optimality.",
        f"Graph search: {p['stances_in_graph']} stances reachable, {p['states_expanded']} "
        f"expanded, {p['transitions_solved']} transitions solved, {p['cache_hits']} from the "
        f"cache, {len(p['transitions_failed'])} failed; {p['search_time_s']:.1f} s. "
        f"{p['transitions_pruned']} transitions were dropped before any OCP: at one of "
        f"their stances two limbs cross in every pose found.", ""]
    if p["edges_refined"]:
        lines += ["Path edges solved again because their motion was not resolved between "
                  "the samples (on twice the intervals, and again, until it was; an edge "
                  "that never was is dropped):", "",
                  *(f"- {r['transition']} from ({r['from']}): J {r['coarse_J']:.4f} (miss "
                    f"{r['coarse_q_miss']:.1e}), then at N = "
                    f"{', '.join(map(str, r['N']))}: "
                    + (f"J {r['J']:.4f}" if r["valid"] else f"dropped, {r['status']}")
                    for r in p["edges_refined"]), ""]
    if p["transitions_failed"]:
        lines += ["Failed transitions (their OCPs gave no valid solution, so their edges were "
                  "dropped):", "",
                  *(f"- {f['transition']}: {f['status']}" for f in p["transitions_failed"]),
                  ""]
    return "\n".join(lines)


__all__ = ["plan_climb", "plan_markdown", "PLAN_PICTURES", "PlanOptions", "GraphPlan",
           "UnreachableHeight", "NoPlan", "reachable_graph", "search_graph", "transition_key",
           "TransitionCache", "transition_gait", "plan_gait"]
