"""`climbot optimise` as a library call: search, compare with the baselines, write files."""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from pathlib import Path

from climbot.gait.schedules import PAPER_PASSIVE, schedule_label, schedules_for
from climbot.gait.steps import Gait, is_paper_cycle
from climbot.io.reports import (comparison_csv, comparison_markdown, comparison_rows, run_summary,
                                write_run)
from climbot.model.params import Params
from climbot.model.trajectory import Trajectory
from climbot.runtime.errors import InputError, SolveFailed
from climbot.runtime.progress import Progress
from climbot.runtime.store import RecordStore, atomic_write_json, atomic_write_text, record_key
from climbot.sim.baseline import BaselineOptions, plan_baseline
from ocp.problem import OCPOptions
from ocp.refine import trusted_refined
from ocp.search import SearchResult, gait_to_dict, run_search

PICTURES = ("efforts.png", "cycle.gif")


def cached_baseline(params: Params, opts: BaselineOptions, gait: Gait) -> Trajectory:
    """`plan_baseline(params, opts, gait)`, kept on disk under the compiled libraries'
    cache (climbot.runtime.compiled.cache_dir()/baselines), keyed by its arguments and the
    code (its arrays and its info, the same as planned): a deterministic function of
    both, which the comparison with the paper's plan needs on every run (about 1 s of a
    step-1 run's 2.4 s, in 6,600 casadi calls)."""
    from climbot.model.params import params_to_dict
    from climbot.runtime.compiled import cache_dir
    from ocp.search import pack, unpack
    store = RecordStore(cache_dir() / "baselines", "baseline")
    key = record_key("baseline", params=params_to_dict(params), opts=asdict(opts),
                     gait=gait_to_dict(gait), poses=gait.poses, truss=str(gait.truss),
                     ends_cycle=[st.ends_cycle for st in gait.steps])
    hit = store.load(key)
    if hit is not None and hit[1] is not None:
        try:
            record, arrays = hit
            loaded = unpack(arrays, record["segments"])
            return Trajectory(tuple(replace(seg, info=info) for seg, info in
                                    zip(loaded.segments, record["segment_info"], strict=True)),
                              record["info"])
        except (KeyError, TypeError, ValueError):
            store.discard(key, "does not hold a whole trajectory")
    traj = plan_baseline(params, opts, gait)
    arrays, meta = pack(traj)
    try:
        store.save(key, {"segments": meta, "info": traj.info,
                         "segment_info": [seg.info for seg in traj.segments]}, arrays)
    except (OSError, TypeError, ValueError):  # a cache that cannot be written costs time only
        pass
    return traj


def pictures_for(choice: str, step: int | None, animate: bool = True) -> tuple[str, ...]:
    """The pictures a run draws: "all" (efforts.png, cycle.gif), "none", or "auto": all for
    a whole gait, none for one step (a short run spends its time solving; draw them with
    "all").  `animate` False drops cycle.gif."""
    if choice not in ("auto", "all", "none"):
        raise InputError(f"pictures = {choice!r} is invalid: use auto, all or none", "pictures")
    chosen = PICTURES if choice == "all" or (choice == "auto" and step is None) else ()
    return tuple(p for p in chosen if animate or p != "cycle.gif")


class NoValidSolution(SolveFailed):
    """Every candidate failed, or the best one breaks a check; the records say how."""


@dataclass(frozen=True)
class OptimiseResult:
    """An optimised step or gait: the search's best motion, checked, with what it came from.

    Attributes:
        status: the chosen candidate's IPOPT status.
        J: its effort measure J (dimensionless·s; docs/model.md): the NLP's Simpson sum, which
            the summary reports too (climbot.model.trajectory.integral).
        schedule: the passive effort of each step ("" where all six are active).
        measures: effort, energy (J), peak (of the rating) and time (s) of the motion.
        solver: the chosen solve's statistics (status, iterations, solve and build s).
        trajectory: the motion (canonical coordinates, world frame).
        options: the OCP options it was solved with.
        search: the schedule search (every candidate's record).
        summary: what summary.json holds (docs/model.md), with the search and comparisons.
        params, gait, steps: the robot, the gait and the 1-based steps optimised.
        pictures: the figures `write` draws.
    """

    status: str
    J: float
    schedule: tuple
    measures: dict
    solver: dict
    trajectory: Trajectory
    options: OCPOptions
    search: SearchResult
    summary: dict
    params: Params
    gait: Gait
    steps: tuple
    pictures: tuple = PICTURES

    def write(self, out: Path) -> None:
        """trajectory.csv, summary.json and actuators.md; for the paper's cycle
        comparison.md and .csv; the pictures asked for."""
        out = Path(out)
        write_run(out, self.trajectory, self.summary)
        base_gait = self.gait.base()
        paper = is_paper_cycle(self.gait)
        variants = ("literal", "consistent") if paper else ("consistent",)
        baselines = {v: cached_baseline(self.params, BaselineOptions(variant=v), base_gait)
                     for v in variants}
        if paper:
            rows = comparison_rows(self.params, baselines, self.trajectory, list(self.steps),
                                   self.schedule)
            atomic_write_text(out / "comparison.md",
                              comparison_markdown(rows, self.summary, list(self.steps)))
            atomic_write_text(out / "comparison.csv", comparison_csv(rows))
        # the baselines are the paper's plan on this truss: drawn only beside a gait with
        # the paper's steps (a planned climb has no baseline)
        shown = variants if is_paper_cycle(self.gait, passive=False) else ()
        picked = {f"{v} baseline": _only(baselines[v], [((k - 1) % len(base_gait.steps)) + 1
                                                       for k in self.steps])
                  for v in shown}
        picked[f"optimised ({schedule_label(self.schedule)})"] = self.trajectory
        if "efforts.png" in self.pictures:
            from climbot.io.plots import plot_efforts
            what = (f"step {self.steps[0]}" if len(self.steps) == 1 else
                    f"{len(self.steps)} steps")
            plot_efforts(picked, out / "efforts.png",
                         f"Efforts over {what}: " + ("the paper's baselines against the "
                                                     "optimised motion" if shown else
                                                     "the optimised motion")
                         + f", J = {self.J:.4f} (zero where passive)")
        if "cycle.gif" in self.pictures:
            from climbot.io.plots import animate_cycle
            animate_cycle(self.trajectory, self.params, out / "cycle.gif")
        from climbot.io.report_page import write_report_page
        write_report_page(out)


def optimise(params: Params, gait: Gait, opts: OCPOptions, out: Path, step: int | None = None,
             schedule: tuple | None = None, workers: int = 1, policy: str | None = None,
             progress=True, pictures: tuple[str, ...] = PICTURES, extra: dict | None = None,
             seed=None, start: str | None = None) -> OptimiseResult:
    """Optimise one step or the whole gait, check it, and write its files to out.

    Args:
        gait: the gait on params.truss (possibly several cycles: `Gait.repeat`).
        step: None for the whole gait, else a 1-based step number for that step alone.
        schedule: fix the passive effort of every step ("" for all six active) instead
            of searching.
        workers: processes for the candidate solves.
        policy: "enumerate", "neighbourhood", or None for ocp.search.run_search's default.
        pictures: which of PICTURES to draw (`pictures_for`); matplotlib is imported
            only when one is.
        extra: more entries for summary.json (a planner's search statistics).
        seed, start: the relaxation's initial decision vector instead of the baseline's,
            and its name in the candidates' keys (`ocp.search.run_search`).

    Raises:
        NoValidSolution: no candidate gave a valid solution (the candidates'
            records are still written, with their statuses), or every valid one's
            limbs come closer than the collision model allows between samples.  (A
            schedule whose limbs do is skipped for the next best; summary.json's
            "rejected_crossing" lists them.)

    Long because: the study's entry point: the problem, then one keyword per setting
    of its command; `climbot.api` offers it from a scenario.
    """
    out = Path(out)
    n = len(gait.steps)
    if step is not None and not 1 <= step <= n:
        raise InputError(f"step = {step!r} is invalid: this gait has steps 1..{n}")
    span = (step - 1, step - 1) if step is not None else (0, n - 1)
    say = Progress(progress)
    found = run_search(params, gait, opts, span, out / "candidates", workers, policy,
                       fixed=schedule, progress=say, seed=seed, start=start)
    steps = tuple(st.index for st in gait.steps[span[0]:span[1] + 1])
    summary_extra = {
        "steps_optimised": list(steps), "cycles": gait.cycles, "gait": gait_to_dict(gait),
        "options": {"N": opts.N, "design_space": opts.design_space,
                    "singularity_margin": opts.singularity_margin},
        "search": {"policy": found.policy, "solves": found.solves,
                   "loaded": found.loaded, "schedules_in_space":
                       len(schedules_for(gait, span, opts.design_space))},
        "candidates": found.candidates, "relaxation": found.relaxation,
    }
    best, traj, clear, res = _best_clear(found, params, gait, opts, span, out, summary_extra,
                                         say)
    chosen = tuple(best["schedule"])
    relax = found.relaxation
    summary = run_summary(traj, params, "optimise", {
        **summary_extra, "best": best, "schedule": list(chosen),
        "paper_schedule": ([PAPER_PASSIVE[(k - 1) % 5] for k in steps]
                           if is_paper_cycle(gait) else None),
        "relaxation_gap": (best["J"] - relax["J"] if relax and relax["valid"] else None),
        "clearance": clear.as_dict(), "resolution": res, "pictures": list(pictures),
        **(extra or {})})
    per_cycle = {}
    solver = {k: best[k] for k in ("status", "iterations", "solve_time_s", "build_time_s",
                                   "valid")}
    for s_rec in summary["steps"]:
        s_rec["solver"] = dict(solver)
        per_cycle[s_rec["cycle"]] = per_cycle.get(s_rec["cycle"], 0.0) + s_rec["J"]
    summary["cycle_J"] = {str(k): v for k, v in per_cycle.items()}
    result = OptimiseResult(
        status=best["status"], J=summary["cycle"]["J"], schedule=chosen,
        measures=dict(summary.get("measures") or {}), solver=solver, trajectory=traj,
        options=opts, search=found, summary=summary, params=params, gait=gait, steps=steps,
        pictures=tuple(pictures))
    result.write(out)
    return result


def _best_clear(found: SearchResult, params: Params, gait: Gait, opts: OCPOptions,
                span: tuple, out: Path, summary_extra: dict, say):
    """(record, trajectory, clearances, resolution) of the candidate `ocp.search.trusted`
    chooses: the valid one of least J whose limbs keep apart between the samples and whose
    motion its efforts produce between them; the least-J one whose limbs keep apart refined
    where it is not resolved (`ocp.refine.trusted_refined`; summary.json's "refinement").

    Long because: the search, the problem and the folder are what the choice and its
    failure need.

    Raises:
        NoValidSolution: none is valid, or every valid one's limbs overlap or is not
            resolved between its samples (the records are written to
            out/candidates.json first).
    """
    cands = found.candidates
    if found.best is None:
        atomic_write_json(out / "candidates.json", summary_extra)
        statuses = ", ".join(f"{c['label']}: {c['status']}" for c in cands)
        raise NoValidSolution(f"no candidate gave a valid solution ({statuses}); "
                              f"records in {out / 'candidates.json'}")
    pick, refined = trusted_refined(found, params, gait, opts, span, say,
                                    RecordStore(out / "candidates", "refined solve", say))
    if refined is not None:
        summary_extra["refinement"] = refined.as_dict()
    summary_extra["rejected_crossing"] = pick.crossing
    summary_extra["rejected_unresolved"] = pick.unresolved
    if pick.record is not None:
        return pick.record, pick.trajectory, pick.clearance, pick.resolution
    atomic_write_json(out / "candidates.json", summary_extra)
    where = f"nothing written but {out / 'candidates.json'}"
    if pick.unresolved:
        worst = pick.unresolved[0]
        raise NoValidSolution(
            f"no valid schedule's efforts produce its motion between the samples (the best "
            f"that keeps its limbs apart, {worst['label']}: {worst['line']}; refined: "
            f"{refined.reason}); try a larger N; {where}")
    raise NoValidSolution(f"every valid schedule has overlapping capsules between "
                          f"collocation points (the best, {pick.crossing[0]['label']}: "
                          f"smallest limb-limb distance "
                          f"{pick.crossing[0]['min_limb_limb_m']:.4f} m); try a larger N; "
                          f"{where}")


def _only(traj, steps):
    return Trajectory(tuple(s for s in traj.segments if s.step in steps), traj.info)
