"""`climbot optimise`: optimal control of the cycle (or one step), the passive joints chosen."""

from __future__ import annotations

import sys
from pathlib import Path

from climbot.cli.common import (check_boundaries, check_fly, check_workers,
                                collisions_arg, command, design_space_arg, fly_arg,
                                fly_written, info, n_arg,
                                objective_args, objective_of, ocp_options, out_arg, policy_arg,
                                print_measures, print_steps, scenario_of, schedule_of,
                                truss_args, truss_text, workers_arg)
from climbot.gait.schedules import PAPER_PASSIVE
from climbot.io.clearance import clearance_lines
from climbot.io.files import writable_folder
from climbot.runtime.errors import InputError


def add_parser(sub) -> None:
    p = command(sub, "optimise", "optimal control of the cycle (or one step): least effort, "
                                 "with the passive joints chosen")
    truss_args(p)
    out_arg(p, "results/optimised")
    objective_args(p)
    n_arg(p)
    design_space_arg(p, "paper (a grasping motor passive; default) or extended (any grasping "
                        "actuator passive, or all six active)")
    p.add_argument("--cycles", type=int, default=None,
                   help="optimise this many repeats of the cycle as one climb (default 1)")
    collisions_arg(p)
    policy_arg(p, "schedule search: neighbourhood (the default: relaxation, rounding, "
                  "one-step flips), enumerate (every schedule) or rounding (the "
                  "relaxation and its rounding only)")
    workers_arg(p, "processes for the candidate solves", scheduler=True)
    p.add_argument("--step", type=int, default=None, help="solve this step alone (1-based)")
    p.add_argument("--passive", default=None,
                   help="with --step: fix its passive effort (e.g. tau_e, or none)")
    p.add_argument("--schedule", default=None,
                   help=f"fix every step's passive effort, e.g. {','.join(PAPER_PASSIVE)}")
    fly_arg(p, default=True)
    p.add_argument("--pictures", default="auto", choices=("auto", "all", "none"),
                   help="efforts.png and cycle.gif: auto draws them for a whole gait and "
                        "not for one --step (default auto)")
    p.add_argument("--no-animation", action="store_true", help="skip cycle.gif")
    p.set_defaults(run=run)


def _schedule(args, gait, design_space: str):
    """The fixed schedule of --passive (one step) or --schedule (every step), or None."""
    span = (args.step - 1, args.step - 1) if args.step else (0, len(gait.steps) - 1)
    if args.passive is not None and args.schedule is not None:
        raise InputError("give --passive (with --step) or --schedule, not both")
    if args.passive is not None:
        if args.step is None:
            raise InputError("--passive fixes one step's passive joint: give --step too, or "
                             "--schedule for every step")
        return schedule_of(gait, span, args.passive, design_space)
    if args.schedule is not None:
        return schedule_of(gait, span, args.schedule, design_space)
    return None


def run(args) -> int:
    from ocp.optimisation import NoValidSolution, optimise, pictures_for
    scenario = scenario_of(args)
    params, o = scenario.params, scenario.options
    opts = ocp_options(scenario, objective_of(args))
    gait = scenario.climb()
    n = len(gait.steps)
    if args.step is not None and not 1 <= args.step <= n:
        raise InputError(f"--step {args.step} is invalid: this gait has steps 1..{n}")
    check_workers(args.workers)
    check_fly(args)
    if opts.objective is not None:
        opts.objective.check_steps(1 if args.step else n)
    schedule = _schedule(args, gait, o.design_space)
    check_boundaries(params, gait)
    writable_folder(args.out)
    pictures = pictures_for(args.pictures, args.step, not args.no_animation)
    what = (f"step {args.step}" if args.step else
            f"{o.cycles} cycle(s) of {n // o.cycles} steps")
    info(f"climbot optimise: {what} on {truss_text(params)}, N = {o.N}, {o.design_space} "
         f"design space, collisions {'on' if params.collision.enabled else 'off'}, "
         f"{args.workers} worker(s)")
    try:
        result = optimise(params, gait, opts, Path(args.out), step=args.step,
                          schedule=schedule, workers=args.workers, policy=args.policy,
                          pictures=pictures)
    except NoValidSolution as exc:
        print(f"climbot optimise: {exc}", file=sys.stderr)
        return 1
    _report(result.summary, opts.objective, args.out, params.collision.enabled)
    return fly_written(args, scenario, args.out)


def _report(summary: dict, objective, out: str, collisions: bool = True) -> None:
    print_steps(summary)
    print_measures(summary, objective)
    best = summary["best"]
    paper = summary["paper_schedule"]
    print(f"passive joints chosen: {', '.join(p or 'none' for p in best['schedule'])}"
          + (f" (paper: {', '.join(paper)})" if paper else ""))
    srch = summary["search"]
    print(f"search: {srch['policy']}, {srch['solves']} solves, {srch['loaded']} loaded, of "
          f"{srch['schedules_in_space']} schedules; gap to the relaxation "
          + ("n/a" if summary["relaxation_gap"] is None else f"{summary['relaxation_gap']:.5f}"))
    for line in clearance_lines(summary["clearance"], collisions):
        print(line)
    comparison = Path(out) / "comparison.md"
    if comparison.is_file():
        for line in comparison.read_text().splitlines()[2:4]:
            print(line)
    print(f"wrote trajectory.csv, summary.json, "
          f"{'comparison.md, comparison.csv, ' if comparison.is_file() else ''}"
          + "".join(f"{p}, " for p in summary["pictures"]) + f"and candidates/ to {out}")
