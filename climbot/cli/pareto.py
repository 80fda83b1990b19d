"""`climbot pareto`: the trade-off between two measures, by the epsilon-constraint method."""

from __future__ import annotations

import sys
from pathlib import Path

from climbot.cli.common import (check_boundaries, check_workers, collisions_arg, command, info,
                                large_arg, n_arg, objective_of, ocp_options, out_arg, scenario_of,
                                schedule_of, step_time_arg, truss_args, workers_arg)
from climbot.io.files import writable_folder
from climbot.model.measures import MEASURES
from climbot.runtime.errors import SolveFailed


def add_parser(sub) -> None:
    p = command(sub, "pareto", "the trade-off between two measures (time, effort, energy, "
                               "peak) by the epsilon-constraint method")
    truss_args(p)
    p.add_argument("--x", default="time", choices=MEASURES,
                   help="the bounded measure (default time)")
    p.add_argument("--y", default="effort", choices=MEASURES,
                   help="the minimised measure (default effort)")
    p.add_argument("--points", type=int, default=8, help="points on the front (default 8)")
    large_arg(p, "pareto points")
    p.add_argument("--schedule", default=None, metavar="a,b,c,d,e",
                   help="fix the passive joints (default: searched once, for min y)")
    step_time_arg(p, "bounds of each step's duration, s (default 0.1,4)")
    p.add_argument("--optimum", default=None, metavar="TRAJECTORY",
                   help="a fixed-time optimised trajectory.csv to mark (e.g. the main job's)")
    n_arg(p)
    collisions_arg(p, "keep the limbs apart (default on)")
    workers_arg(p, "processes for the search", scheduler=True)
    out_arg(p, "results/pareto")
    p.set_defaults(run=run)


def run(args) -> int:
    from climbot.api import baseline_measures
    from ocp.pareto import check_front, pareto_front
    check_front(args.x, args.y, args.points, args.large)
    scenario = scenario_of(args)
    params, o = scenario.params, scenario.options
    opts = ocp_options(scenario)
    gait = scenario.climb()
    check_workers(args.workers)
    schedule = None if args.schedule is None else schedule_of(
        gait, (0, len(gait.steps) - 1), args.schedule, o.design_space)
    step_time = objective_of(args).step_time if args.step_time else (0.1, 4.0)
    check_boundaries(params, gait)
    writable_folder(args.out)
    refs = baseline_measures(params, args.optimum)
    info(f"climbot pareto: min {args.y} subject to {args.x} <= eps, {args.points} points, "
         f"N = {o.N}")
    try:
        front = pareto_front(params, gait, opts, args.x, args.y, args.points,
                             Path(args.out), schedule, args.workers, references=refs,
                             step_time=step_time, large=args.large)
    except SolveFailed as exc:
        print(f"climbot pareto: {exc}", file=sys.stderr)
        return 1
    _report(front)
    print(f"wrote pareto.csv, pareto.json, pareto.png and points/ to {args.out}")
    return 0 if front.valid_points == len(front.points) else 1


def _report(front) -> None:
    x, y = front.x, front.y
    for r in front.points:
        print(f"  {x} <= {r['eps']:.5g}: {r['status']}"
              + (f", {x} {r[x]:.5g}, {y} {r[y]:.5g}" if r["valid"] else ""))
    print(f"front: {front.valid_points} of {len(front.points)} points valid, "
          f"{'monotone' if front.monotone else 'NOT monotone'}")
    for name, m in front.references.items():
        print(f"{name}: {x} {m[x]:.5g}, {y} {m[y]:.5g}: "
              f"{'dominated by the front' if m['dominated'] else 'not dominated'}")
