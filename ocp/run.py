"""`climbot optimise` as a library call: search, compare with the baselines, write files."""

from __future__ import annotations

from pathlib import Path

from climbot.baseline import BaselineOptions, plan_baseline
from climbot.files import atomic_write_json, atomic_write_text
from climbot.gait import PAPER_PASSIVE, paper_gait
from climbot.params import Params
from climbot.plots import animate_cycle, plot_efforts
from climbot.reports import (comparison_csv, comparison_markdown, comparison_rows, run_summary,
                             write_run)
from climbot.trajectory import Trajectory

from .search import schedule_label, schedules_for, search
from .step import OCPOptions


class NoValidSolution(RuntimeError):
    """Every candidate failed; the records say how."""


def optimise(params: Params, opts: OCPOptions, out: Path, step: int | None = None,
             passive: str | None = None, workers: int = 1, progress=True,
             animate: bool = True) -> dict:
    """Optimise one step or the whole cycle and write MODEL.md files and comparisons.

    Args:
        step: None for the whole cycle, else 1..5 for that step alone.
        passive: fix the passive effort ("" or "none" for all six active) instead of searching.
        workers: processes for the candidate solves.

    Returns the summary dict written to summary.json.

    Raises:
        NoValidSolution: no candidate gave a valid solution (the candidates'
            records are still written, with their statuses).
    """
    out = Path(out)
    steps = (step,) if step is not None else (1, 2, 3, 4, 5)
    if step is not None and not 1 <= step <= 5:
        raise ValueError(f"step = {step!r} is invalid: use 1..5")
    if passive in ("none", "all"):
        passive = ""
    gait = paper_gait(params)
    if opts.design_space == "extended" and passive is None and len(steps) > 1:
        # 5^5 schedules, but each one's feasible set lies inside the all-active one: the
        # relaxation is the extended optimum.  The paper's 32 are solved for comparison.
        schedules = schedules_for(steps, "paper", gait) + [tuple("" for _ in steps)]
        how = ("extended: the all-active relaxation contains every one of the 5^5 schedules, "
               "so it is their optimum (up to local optimality); the 32 paper-space "
               "schedules are solved beside it")
    else:
        schedules = schedules_for(steps, opts.design_space, gait, passive)
        how = ("enumeration on one built NLP" if passive is None else
               f"fixed passive {passive or 'none'}")
    found = search(params, opts, steps, schedules, out / "candidates", workers,
                   relaxation=(passive is None), progress=progress)
    best = found["best"]
    cands = found["candidates"]
    summary_extra = {
        "steps_optimised": list(steps), "options": {"N": opts.N,
                                                    "design_space": opts.design_space,
                                                    "singularity_margin":
                                                        opts.singularity_margin},
        "search": how,
        "candidates": cands, "relaxation": found["relaxation"],
    }
    if best is None:
        atomic_write_json(out / "candidates.json", summary_extra)
        statuses = ", ".join(f"{c['label']}: {c['status']}" for c in cands)
        raise NoValidSolution(f"no candidate gave a valid solution ({statuses}); "
                              f"records in {out / 'candidates.json'}")
    traj = found["best_trajectory"]
    chosen = tuple(best["schedule"])
    summary = run_summary(traj, params, "optimise", {
        **summary_extra, "best": best, "schedule": list(chosen),
        "paper_schedule": [PAPER_PASSIVE[k - 1] for k in steps],
        "relaxation_gap": (best["J"] - found["relaxation"]["J"]
                           if found["relaxation"] and found["relaxation"]["valid"] else None)})
    for s_rec in summary["steps"]:
        s_rec["solver"] = {k: best[k] for k in ("status", "iterations", "solve_time_s",
                                                 "build_time_s", "valid")}
    write_run(out, traj, summary)
    baselines = {v: plan_baseline(params, BaselineOptions(variant=v)) for v in
                 ("literal", "consistent")}
    rows = comparison_rows(params, baselines, traj, steps, chosen)
    atomic_write_text(out / "comparison.md", comparison_markdown(rows, summary, steps))
    atomic_write_text(out / "comparison.csv", comparison_csv(rows))
    picked = {"literal baseline": _only(baselines["literal"], steps),
              "consistent baseline": _only(baselines["consistent"], steps),
              f"optimised ({schedule_label(chosen)})": traj}
    plot_efforts(picked, out / "efforts.png", "Efforts: baselines against the optimised "
                                              "motion (zero where passive)")
    if animate:
        animate_cycle(traj, params, out / "cycle.gif")
    return summary


def _only(traj, steps):
    return Trajectory(tuple(s for s in traj.segments if s.step in steps), traj.info)
