"""`climbot design` as a library call: start, design, check, write (see `ocp.design.problem`).

`run_design` fixes each case's schedule to its best at the starting robot, solves the
design (`DesignProblem`), checks it (a fixed-design re-solve, the gradients, a fresh
schedule search and an IPOPT restart at the design, at most MAX_ROUNDS rounds) and
returns a `CoDesignResult` that writes design.json, design.md and design.png.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from climbot.gait.schedules import schedule_label
from climbot.gait.steps import Gait
from climbot.model.collision import clearances
from climbot.model.resolution import resolution
from ocp.refine import refine
from climbot.model.dynamics import model_for
from climbot.model.params import Params, params_to_dict
from climbot.runtime.errors import SolveFailed
from climbot.runtime.progress import Progress
from climbot.runtime.store import (RecordStore, atomic_write_json, atomic_write_text, content_key,
                                   record_key)
from ocp.design.problem import REPRODUCE_TOL, Case, DesignProblem, DesignResult, sensitivities
from ocp.design.report import design_markdown
from ocp.design.space import DesignSpace, value_of
from ocp.problem import OCPOptions, gait_problem
from ocp.search import gait_to_dict, run_search

MAX_ROUNDS = 5
"""Design solves at most.  Another follows while the design's robot has a better motion
than the design's own, both compared resolved between the samples (from the schedule
search at the design, or from IPOPT restarted at the design's motion), or while the
fixed-design solve differs (its singularity margins are the design's robot's, the
solve's were the previous robot's)."""
BETTER_TOL = 1e-4
"""A motion of the design's robot counts as better when it lowers the objective by more
than this fraction (a min-max objective's restarts differ by less, in flat optima)."""
GRADIENT_TOL = 1e-3
"""A gradient is "near zero" when |dJ/dθ|·θ is below this fraction of J."""


def design_key(cases: list[Case], space: DesignSpace, opts: OCPOptions, over: str) -> str:
    """Key of everything a design solve depends on (with the code, as every record key)."""
    return record_key("design", cases=[{"name": c.name, "params": params_to_dict(c.params),
                                        "gait": gait_to_dict(c.gait),
                                        "schedule": list(c.schedule)} for c in cases],
                      space=asdict(space), opts=asdict(opts), over=over)

class DesignFailed(SolveFailed):
    """The design solve (or a starting case) did not converge; the records say how."""


@dataclass(frozen=True)
class CoDesignResult:
    """A co-design: the design, each case's J at the start and at the design, the checks.

    Attributes:
        status: "ok", or the first check that failed ("crossing", "gradient",
            "reproduce", ...; see `assess`).
        design: free parameter -> value at the design, m.
        objective: the design solve's objective (the mean or worst J).
        summary: what design.json holds (every round's solve, checks and verdict).
        solve: the last design solve (`DesignResult`: x, multipliers, statistics).
        start_params: the starting robot of each case.
        pictures: whether `write` draws design.png.
    """

    status: str
    design: dict
    objective: float
    summary: dict
    solve: DesignResult
    start_params: tuple
    pictures: bool = True

    def write(self, out: Path) -> None:
        """design.json, design.md and (pictures) design.png."""
        out = Path(out)
        atomic_write_json(out / "design.json", self.summary)
        atomic_write_text(out / "design.md", design_markdown(self.summary))
        if self.pictures:
            from climbot.io.plots import plot_design
            plot_design(self.summary, list(self.start_params), self.solve.params,
                        out / "design.png")
        from climbot.io.report_page import write_report_page
        write_report_page(out)


def run_design(cases: list[tuple[str, Params, Gait]], space: DesignSpace, opts: OCPOptions,
               out: Path, over: str = "mean", schedule: tuple | None = None,
               workers: int = 1, progress=True, pictures: bool = True) -> CoDesignResult:
    """`climbot design`: start, design, check, write (see the module doc).

    Args:
        cases: (name, starting params on the case's truss, gait) per case.
        over: "mean" or "worst" of the cases' J.
        schedule: fix every case's passive schedule instead of searching it.
        workers: processes for the schedule searches.

    Files in `out`: design.json (everything), design.md, design.png; start/<case>/ and
    design/<case>/ as `climbot optimise` writes them (trajectory.csv, summary.json,
    actuators.md): the starting robot's optimum and the design's fixed-design solve;
    solves/ the design solves' records, for a rerun to resume.

    Raises:
        DesignFailed: a starting case or the design solve did not converge.

    Long because: the study's entry point: the problem, then one keyword per setting
    of its command; `climbot.api` offers it from a scenario.
    """
    out = Path(out)
    say = Progress(progress)
    for _, params, _ in cases:
        space.check_inside(params)
    start_cases, starts, start_J = _starts(cases, opts, out, schedule, workers, say)
    task = say.task(f"design rounds (at most {MAX_ROUNDS})", None, 1, "round")
    with task:
        result, rounds, checks, current = _rounds(space, opts, out, over, schedule, workers,
                                                  task, starts, start_cases)
    summary = _summary(result, rounds, current, start_J, checks, space, opts, over,
                       say.seconds())
    co = CoDesignResult(status=summary["status"], design=dict(result.design),
                        objective=result.objective, summary=summary, solve=result,
                        start_params=tuple(c.params for c in start_cases), pictures=pictures)
    co.write(out)
    return co


def _rounds(space: DesignSpace, opts: OCPOptions, out: Path, over: str, schedule,
            workers: int, task, starts, start_cases):
    """The design solves and their checks, at most MAX_ROUNDS rounds (module doc): (the
    last design solve, the rounds' records, the last checks, the cases last used); the
    lines go to `task`'s Progress.

    Raises:
        DesignFailed: a design solve did not converge.

    Long because: the rounds of `run_design`, split out of it, take its settings one by
    one.
    """
    say = task.say
    rounds, problem, current = [], None, start_cases
    design0 = space.values(start_cases[0].params)
    for round_no in range(1, MAX_ROUNDS + 1):
        task.note(f"round {round_no}")
        if problem is None or [c.schedule for c in current] != [c.schedule for c in
                                                                problem.cases]:
            say(f"building the design NLP ({len(current)} case(s), {len(space.free)} free: "
                f"{', '.join(space.free)}) ...")
            problem = DesignProblem(current, space, opts, over)
            say(f"built in {problem.build_time:.1f} s: {problem.nx} variables, "
                f"{problem.ng} constraints")
        result = _solve_or_load(problem, starts, design0, out / "solves",
                                say.child(f"round {round_no}: "), task)
        rec = {"round": round_no, "schedules": [list(c.schedule) for c in current],
               **result.stats()}
        rounds.append(rec)
        atomic_write_json(out / "design.json", {"status": "running", "rounds": rounds})
        if not result.valid:
            raise DesignFailed(f"the design solve failed: {result.status} (constraint "
                               f"violation {result.constraint_violation:.1e}, dynamics "
                               f"residual {result.dynamics_residual:.1e}); records in "
                               f"{out / 'design.json'}")
        say("design: " + ", ".join(f"{k} = {v:.5f} m" for k, v in result.design.items())
            + f"; {over} J = {result.objective:.6f} ({result.iterations} iterations, "
              f"{result.solve_time:.1f} s)")
        checks = _check(problem, result, out, workers, say.child(f"round {round_no}: "),
                        schedule, task)
        rec["checks"] = [{k: v for k, v in ch.items() if not k.endswith("_x")}
                         for ch in checks]
        atomic_write_json(out / "design.json", {"status": "running", "rounds": rounds})
        rec["assessment"] = assess(result, checks, space, over)
        task.advance(f"design round {round_no}: {rec['assessment']['status']}")
        if rec["assessment"]["status"] in ("ok", "crossing", "gradient") or \
                round_no == MAX_ROUNDS:
            break
        design0 = np.array([result.design[n] for n in space.free])
        starts, current = _next_starts(result, checks, current, say)
    for ch in checks:
        ch.pop("other_x", None)
        ch.pop("resolve_x", None)
    return result, rounds, checks, current


def _starts(cases, opts: OCPOptions, out: Path, schedule, workers: int, say):
    """Per case the starting robot's optimum (the optimise search, written to
    start/<case>/): (cases with their schedules, decision vectors, J)."""
    from ocp.optimisation import NoValidSolution, optimise
    start_cases, starts, start_J = [], [], []
    for name, params, gait in cases:
        say(f"{name}: the starting robot's optimum (the optimise search) ...")
        span = (0, len(gait.steps) - 1)
        try:
            start = optimise(params, gait, opts, out / "start" / name, schedule=schedule,
                             workers=workers, progress=say, pictures=())
        except NoValidSolution as exc:
            raise DesignFailed(f"{name}: the starting robot has no optimum to design "
                               f"from: {exc}") from exc
        sched = start.schedule
        found = run_search(params, gait, opts, span, out / "start" / name / "candidates",
                           workers, fixed=schedule, progress=None)
        x = found.xs[tuple(sched)]  # the chosen schedule is valid: its record holds x
        chosen = start.summary["best"]  # the search's best whose limbs keep apart
        start_cases.append(Case(name, params, gait, sched))
        starts.append(x)
        start_J.append(chosen["J"])
        say(f"{name}: the starting robot's optimum: J = {chosen['J']:.6f} with "
            f"{schedule_label(sched)}, the schedule the design keeps"
            + _set_aside(start.summary) + "; the design starts from its solution")
    return start_cases, starts, start_J


def _set_aside(summary: dict) -> str:
    """Why the starting optimum is not the search's least J, when it is not: the
    candidates of less J whose limbs cross, or whose motion is not resolved, between the
    samples (`optimise`)."""
    parts = []
    for key, why in (("rejected_crossing", "its limbs cross between the samples"),
                     ("rejected_unresolved", "its efforts do not produce its motion "
                                             "between the samples")):
        rejected = summary.get(key) or []
        if rejected:
            parts.append(", ".join(f"{r['J']:.6f} of {r['label']}" for r in rejected[:2])
                         + f" ({why})")
    if not parts:
        return ""
    return " (set aside: the search's less J " + "; ".join(parts) + ")"


def _next_starts(result: DesignResult, checks: list, current: list, say):
    """The next round's starts and cases: a better motion that a check found for a case
    (with its schedule), else the fixed-design solves' motions."""
    better = [i for i, ch in enumerate(checks) if ch["better_motion"]]  # any case helps
    if better:
        say("better motions of the design's robot for "
            + ", ".join(f"{current[i].name} (from the {checks[i]['other_from']}, J = "
                        f"{checks[i]['other_J']:.6f})" for i in better)
            + ": one more design solve from them")
        starts = [checks[i]["other_x"] if i in better else x
                  for i, x in enumerate(result.x)]
        current = [replace(c, schedule=tuple(checks[i]["other_schedule"]))
                   if i in better else c for i, c in enumerate(current)]
        return starts, current
    # the singularity margins follow the robot: solve again with the design's
    say("the fixed-design solve differs (the singularity margins are the design's "
        "now): one more design solve from its motions")
    return [ch["resolve_x"] if ch["resolve_x"] is not None else x
            for ch, x in zip(checks, result.x)], current


def _check_solve(record: dict, arrays) -> None:
    if arrays is None or not all(k in arrays for k in ("X", "lam_x", "lam_g")):
        raise ValueError("no X, lam_x or lam_g")
    if not isinstance(record.get("stats"), dict):
        raise ValueError("no solver statistics")


HEARTBEAT_S = 15.0
"""Seconds between the progress lines of a design solve that is still iterating."""


def _heartbeat(say, task, every: float = HEARTBEAT_S):
    """An IPOPT iteration callback's progress: the iteration and objective on the bar at
    each iteration, and a line every `every` seconds."""
    last = [say.clock()]

    def beat(iteration: int, objective: float) -> None:
        task.note(f"design solve: iteration {iteration}, objective {objective:.6g}")
        now = say.clock()
        if now - last[0] >= every:
            last[0] = now
            say(f"design solve: iteration {iteration}, objective {objective:.6g} (the "
                f"NLP's, scaled as solved)")
    return beat


def _solve_or_load(problem: DesignProblem, starts, design0, folder: Path, say, task=None
                   ) -> DesignResult:
    """A finished design solve from `folder` if one of these inputs is there, else solve
    and store it (one that an interrupt or a time limit cut short is never loaded)."""
    key = content_key(design_key(problem.cases, problem.space, problem.opts, problem.over),
                      *(np.asarray(x, float).tobytes() for x in starts),
                      np.asarray(design0, float).tobytes())
    store = RecordStore(folder, "design solve", say)
    hit = store.load(key, _check_solve)
    if hit is not None:
        record, arrays = hit
        try:
            result = problem.solve(starts, design0, {**arrays, **record})
            say(f"design solve loaded from {store.paths(key)[0]}")
            return result
        except ValueError as exc:
            store.discard(key, f"does not fit this problem ({exc})")
    say(f"solving the design ({problem.nx} variables; a line every {HEARTBEAT_S:g} s while "
        f"IPOPT iterates) ...")
    result = problem.solve(starts, design0,
                           heartbeat=None if task is None else _heartbeat(say, task))
    store.save(key, {"status": result.status, "stats": result.raw_stats,
                     "solve_time": result.solve_time},
               {"X": result.X, "lam_x": result.lam_x, "lam_g": result.lam_g})
    return result


def _check(problem: DesignProblem, result: DesignResult, out: Path, workers: int, say,
           fixed: tuple | None = None, task=None) -> list[dict]:
    """Per case: the fixed-design solve (written to design/<case>/), its home poses
    against `climbot.model.closure.home_pose`, its gradients, and the schedule search at the
    design (with a `fixed` schedule: that schedule solved afresh for the design)."""
    space, opts = problem.space, problem.opts
    checks = []
    for i, c in enumerate(problem.cases):
        here = result.params[i]
        span = (0, len(c.gait.steps) - 1)
        prob = problem.problems[i]
        say(f"{c.name}: checking the design: the fixed-design solve, the schedule search "
            f"at the design, IPOPT restarted ...")
        if task is not None:
            task.note(f"checking {c.name}")
        res = problem.solve_fixed(i, result)
        grads = sensitivities(res, prob, space, c.params, here) if res.valid else {}
        home = _home_difference(prob, res.x, here, c.gait)
        clear = clearances(model_for(here), res.trajectory, here.collision)
        crossing = bool(here.collision.enabled and clear.crossing())
        motion, between, clear, refined = _resolved_motion(
            res, here, c, c.schedule, opts, out, say.child(f"{c.name}, the design's motion: "),
            clear)
        _clear_case(out / "design" / c.name)
        # limbs through each other, or efforts that do not make the motion, never are
        written = bool(res.valid and not crossing and between["resolved"])
        if written:
            _write_case(out / "design" / c.name, motion, here, c, clear, between)
        found = run_search(here, c.gait, opts, span, out / "design" / c.name / "research",
                           workers, fixed=fixed,
                           progress=say.child(f"{c.name}, search at the design: "))
        best = found.best
        std = gait_problem(c.gait, *span, opts, here.collision)
        others = []  # (J, schedule, x, where from): motions of this robot that may be better
        if best is not None and not _cheaper_coarse(best["J"], res.cost):
            # no better motion (`_better_motion` reads its J alone): nothing to solve
            others.append((best["J"], tuple(best["schedule"]), None, "search"))
        elif best is not None:  # a motion to refine: its result, from its own optimum
            alt = std.solve(tuple(best["schedule"]), here, c.gait,
                            found.xs.get(tuple(best["schedule"]), found.seed_x))
            if alt.valid:
                others.append((alt.cost, tuple(best["schedule"]), alt, "search"))
        restart = std.solve(c.schedule, here, c.gait, result.x[i])  # IPOPT re-centred
        if restart.valid:
            others.append((restart.cost, c.schedule, restart, "restart"))
        other = min(others, key=lambda o: o[0]) if others else (math.inf, None, None, "")
        other_resolved, better_motion = _better_motion(
            other, res.cost, motion.cost if written else res.cost, here, c, opts, out,
            say.child(f"{c.name}, the better motion: "))
        at_bound = space.at_bound(here)
        held = space.binds(here)
        diff = abs(res.cost - result.J[i])
        checks.append({
            "case": c.name, "resolve_status": res.status, "resolve_valid": res.valid,
            "resolve_iterations": res.iterations, "resolve_J": res.cost,
            "design_J": result.J[i], "difference": diff,
            "reproduced": bool(res.valid and diff <= REPRODUCE_TOL),
            "home_difference_m": home,
            "clearance": clear.as_dict(), "crossing": crossing, "written": written,
            "resolution": between, "resolved": bool(between["resolved"]),
            "resolved_J": motion.cost if written else None,
            "refinement": refined.as_dict() if refined is not None else None,
            "gradient": grads, "at_bound": at_bound,
            "research_schedule": list(best["schedule"]) if best else None,
            "research_J": best["J"] if best else math.inf,
            "restart_J": restart.cost if restart.valid else math.inf,
            "other_J": other[0], "other_schedule": list(other[1] or ()),
            "other_from": other[3], "other_x": None if other[2] is None else other[2].x,
            "other_resolved_J": other_resolved, "better_motion": better_motion,
            "resolve_x": res.x if res.valid else None})
        say(f"{c.name}: fixed-design J = {res.cost:.8f} (design {result.J[i]:.8f}, "
            f"|diff| {diff:.1e}, {res.iterations} it; home poses within {home:.1e} m); "
            "dJ/dθ " + ", ".join(
                f"{n} {g:+.3e}/m{' (held by ' + held[n] + ')' if held[n] else ''}"
                for n, g in grads.items())
            + f"; search at the design: {schedule_label(best['schedule']) if best else '-'} "
              f"J = {best['J'] if best else math.nan:.6f}")
    return checks


def _resolved_motion(res, here: Params, case: Case, schedule: tuple, opts: OCPOptions,
                     out: Path, say, clear=None):
    """A solved motion of the robot `here`, refined (`ocp.refine`, kept in out/refined/)
    when its efforts do not make it between the samples: (the motion to use, its
    resolution record, its clearances, the `Refined` or None).  The motion is `res`
    unless a refinement resolved it without crossing limbs; `res`'s resolution then
    says whether it may be written.  `clear`: `res`'s clearances, when known."""
    if clear is None:
        clear = clearances(model_for(here), res.trajectory, here.collision)
    between = resolution(res.trajectory, here)
    crossing = bool(here.collision.enabled and clear.crossing())
    if not res.valid or crossing or between["resolved"]:
        return res, between, clear, None
    span = (0, len(case.gait.steps) - 1)
    refined = refine(here, case.gait, opts, span, schedule, res.trajectory, say=say,
                     store=RecordStore(out / "refined", "refined solve", say))
    if refined.resolved:
        again = clearances(model_for(here), refined.trajectory, here.collision)
        if not (here.collision.enabled and again.crossing()):
            return refined.result, refined.resolution, again, refined
    return res, between, clear, refined


def _cheaper_coarse(J: float, design_J: float) -> bool:
    """Whether a motion's coarse-mesh J is below the design's by BETTER_TOL: the motions
    that `_better_motion` goes on to resolve."""
    return bool(J < design_J * (1 - BETTER_TOL))


def _better_motion(other: tuple, design_J: float, design_resolved_J: float, here: Params,
                   case: Case, opts: OCPOptions, out: Path, say) -> tuple[float, bool]:
    """Whether a check's best other motion (J, schedule, result, from) is better than the
    design's: (its resolved J, whether that is below `design_resolved_J` by more than
    BETTER_TOL).  Only a motion below the design's coarse `design_J` by BETTER_TOL is
    resolved (`_resolved_motion`); any other keeps its coarse J and does not count.  One
    that crosses limbs or does not resolve has J inf.  The comparison is made resolved
    because a coarse mesh can make a motion look cheaper by chattering, and a round
    started from it would be taken back by its resolution."""
    J, schedule, res, _ = other
    if res is None or not _cheaper_coarse(J, design_J):
        return J, False
    motion, between, clear, _ = _resolved_motion(res, here, case, schedule, opts, out, say)
    if (here.collision.enabled and clear.crossing()) or not between["resolved"]:
        say(f"J = {J:.6f} on the coarse mesh does not resolve: not counted as better")
        return math.inf, False
    better = bool(motion.cost < design_resolved_J * (1 - BETTER_TOL))
    say(f"J = {J:.6f} on the coarse mesh, {motion.cost:.6f} resolved, against the "
        f"design's {design_resolved_J:.6f}: " + ("better" if better else "not better"))
    return float(motion.cost), better


def _home_difference(prob, x: np.ndarray, params: Params, gait: Gait) -> float:
    """Largest |q - home_pose| at the free-ends problem's home points (m or rad): its
    definition of home against climbot.model.closure's Newton solution."""
    from climbot.model.closure import home_pose
    tr = prob.transcription
    last = gait.steps[-1]
    lifts = (0.0, last.cycle * gait.rise)
    return float(max(np.max(np.abs(x[tr.node_q[s]] - home_pose(params, lift=lift)))
                     for s, lift in zip(prob.home_points, lifts)))


CASE_FILES = ("trajectory.csv", "summary.json", "actuators.md", "efforts.png")
"""What `_write_case` writes into design/<case>/: one round's motion, cleared before the
next round checks its case, so the folder never holds a motion its report does not."""


def _clear_case(folder: Path) -> None:
    for name in CASE_FILES:
        (Path(folder) / name).unlink(missing_ok=True)


def _write_case(folder: Path, res, params: Params, case: Case, clear, between: dict
                ) -> None:
    """A fixed-design solve's files, as `climbot optimise` writes a run's (trajectory.csv,
    summary.json with the design's parameters, actuators.md, efforts.png)."""
    from climbot.io.plots import plot_efforts
    from climbot.io.reports import run_summary, write_run
    record = {"schedule": list(case.schedule), "label": schedule_label(case.schedule),
              **res.stats()}
    summary = run_summary(res.trajectory, params, "design", {
        "case": case.name, "gait": gait_to_dict(case.gait), "best": record,
        "schedule": list(case.schedule), "clearance": clear.as_dict(),
        "resolution": between})
    write_run(folder, res.trajectory, summary)
    plot_efforts({f"design ({schedule_label(case.schedule)})": res.trajectory},
                 folder / "efforts.png", f"Efforts of the design's motion, {case.name}")


def assess(result: DesignResult, checks: list[dict], space: DesignSpace, over: str) -> dict:
    """The design's verdict from its cases' checks.

    The objective's re-solved value is the mean, or the worst, of the fixed-design
    solves' J (in a worst-case design the others are at their own optima only to the
    accuracy of their WORST_REGULARIZATION weight).
    Its gradient is the cases' weighted by `result.weights`.  The status is "ok", or the
    first check that fails: "not_reproduced" (the re-solved objective differs from the
    design's by more than REPRODUCE_TOL), "crossing" (limbs overlap between samples),
    "unresolved" (a case's efforts do not produce its motion between the samples:
    `climbot.model.resolution`), "gradient" (a gradient neither near zero nor pointing out
    of a bound, or the stroke
    rule), "better_motion" (the design's robot has a motion whose resolved J is below the
    design's resolved J by more than BETTER_TOL, and the rounds ran out).  Its
    "better_objective" is the mean, or the worst, of the cases' least resolved J: the
    design's own, or a better motion's that counts (`_better_motion`).
    """
    pick = (lambda v: float(np.mean(v))) if over == "mean" else (lambda v: float(np.max(v)))
    resolved = pick([ch["resolve_J"] for ch in checks])
    other = pick([min(ch["resolved_J"] or ch["resolve_J"],
                      ch["other_resolved_J"] if ch["better_motion"] else math.inf)
                  for ch in checks])
    valid = all(ch["resolve_valid"] for ch in checks)
    grads = {n: float(sum(w * ch["gradient"].get(n, math.nan)
                          for w, ch in zip(result.weights, checks))) for n in space.free}
    here = result.params[0]
    at_bound = space.at_bound(here)
    ok = {n: bool(abs(g) * value_of(here, n) <= GRADIENT_TOL * abs(resolved)
                  or (at_bound[n] == "lower" and g >= 0) or (at_bound[n] == "upper" and g <= 0))
          for n, g in grads.items()}
    diff = abs(resolved - result.objective)
    out = {"objective_resolved": resolved, "difference": diff,
           "reproduced": bool(valid and diff <= REPRODUCE_TOL), "gradient": grads,
           "at_bound": at_bound, "gradient_ok": ok,
           "crossing": any(ch["crossing"] for ch in checks),
           "unresolved": [ch["case"] for ch in checks if not ch.get("resolved", True)],
           "better_objective": other, "weights": result.weights}
    out["status"] = ("not_reproduced" if not out["reproduced"] else
                     "crossing" if out["crossing"] else
                     "unresolved" if out["unresolved"] else
                     "gradient" if not all(ok.values()) else
                     "better_motion" if any(ch["better_motion"] for ch in checks) else "ok")
    return out


def _summary(result: DesignResult, rounds, cases_used, start_J, checks, space, opts, over,
             wall) -> dict:
    """Long because: it gathers the whole run into design.json, one argument per part
    of it."""
    verdict = rounds[-1]["assessment"]
    cases = []
    for c, J0, ch in zip(cases_used, start_J, checks):
        cases.append({**ch, "truss": asdict(c.params.truss), "schedule": list(c.schedule),
                      "start_J": J0, "ratio": ch["resolve_J"] / J0,
                      "resolved_ratio": (ch["resolved_J"] / J0 if ch.get("resolved_J")
                                         else None)})
    return {"command": "design", "status": verdict["status"], "over": over,
            "free": list(space.free), "bounds": [list(b) for b in zip(space.lower,
                                                                        space.upper)],
            "masses": space.masses, "stroke_rule": space.stroke_rule,
            "design": result.design,
            "start_design": dict(zip(space.free, space.values(cases_used[0].params)
                                     .tolist())),
            "start_robot": asdict(cases_used[0].params.robot),
            "design_robot": asdict(result.params[0].robot),
            "design_limits": asdict(result.params[0].limits),
            "objective": result.objective, "start_objective": (
                float(np.mean(start_J)) if over == "mean" else float(np.max(start_J))),
            **{k: verdict[k] for k in ("objective_resolved", "difference", "reproduced",
                                       "gradient", "at_bound", "gradient_ok", "weights")},
            "cases": cases, "rounds": rounds,
            "options": {"N": opts.N, "design_space": opts.design_space,
                        "singularity_margin": opts.singularity_margin,
                        "objective": (opts.objective.__dict__ if opts.objective else
                                      "effort")},
            "wall_time_s": wall}
