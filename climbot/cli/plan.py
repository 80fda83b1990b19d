"""`climbot plan`: a climb to a height, which gripper moves where, at least effort."""

from __future__ import annotations

import sys
from pathlib import Path

from climbot.cli.common import (check_fly, check_workers, collisions_arg, command, fly_arg,
                                fly_written, large_arg, n_arg, ocp_options, out_arg, policy_arg,
                                print_steps, scenario_of, truss_args, workers_arg)
from climbot.io.clearance import clearance_lines
from climbot.io.files import writable_folder


def add_parser(sub) -> None:
    p = command(sub, "plan", "plan a climb to a height: which gripper moves where, past "
                             "unusable sites, at least effort")
    truss_args(p)
    p.add_argument("--to-height", type=float, required=True, metavar="Y",
                   help="reach a stance whose held sites are all at Y m or above (a whole "
                        "number of rungs, at most the truss's top)")
    large_arg(p, "plan rungs")
    p.add_argument("--unusable", default=None, metavar="SITE,...",
                   help="sites no gripper may hold, POLE:HEIGHT (e.g. 1:0.1,0:0.3), besides "
                        "the scenario's [plan] unusable")
    out_arg(p, "results/plan")
    p.add_argument("--cache", default=None,
                   help="transition cost cache folder (default: the climbot cache's "
                        "transitions/; 'none' keeps costs in memory only)")
    workers_arg(p, "processes for the solves", scheduler=True)
    n_arg(p)
    collisions_arg(p)
    policy_arg(p, "the sequence's passive-joint search: neighbourhood (the default up to "
                  "6 steps), enumerate, or rounding (two solves; the default for longer "
                  "climbs)")
    p.add_argument("--start", default="baseline", choices=("baseline", "edges"),
                   help="the sequence OCP's initial guess: the baseline through the stances' "
                        "poses (default), or the path's edge motions from the catalogue, "
                        "stitched")
    p.add_argument("--max-rise", type=int, default=None,
                   help="rungs gripper a or b may rise in one step (default 2, or [plan])")
    p.add_argument("--c-window", type=int, default=None,
                   help="rungs above the lowest held site that c may grasp (default 4)")
    p.add_argument("--max-offset", type=int, default=None,
                   help="largest difference in rungs between a's and b's sites (default 1)")
    p.add_argument("--pictures", default="all", choices=("all", "none"),
                   help="efforts.png, truss.png and climb.gif (default all)")
    p.add_argument("--no-animation", action="store_true", help="skip climb.gif")
    fly_arg(p)
    p.set_defaults(run=run)


def run(args) -> int:
    from climbot.api import plan_options
    from climbot.runtime.compiled import cache_dir
    from ocp.optimisation import NoValidSolution
    from ocp.plan import PLAN_PICTURES, NoPlan, plan_climb
    scenario = scenario_of(args)
    params = scenario.params
    opts = ocp_options(scenario)
    popts = plan_options(scenario, args.to_height, args.unusable, args.large,
                         max_rise=args.max_rise, c_window=args.c_window,
                         max_offset=args.max_offset, start=args.start)
    check_workers(args.workers)
    check_fly(args)
    writable_folder(args.out)
    cache = None if args.cache == "none" else writable_folder(
        args.cache or cache_dir() / "transitions", "--cache")
    pictures = () if args.pictures == "none" else tuple(
        p for p in PLAN_PICTURES if not (args.no_animation and p == "climb.gif"))
    try:
        result = plan_climb(params, opts, popts, Path(args.out), cache, args.workers,
                            args.policy, pictures=pictures)
    except (NoPlan, NoValidSolution) as exc:
        print(f"climbot plan: {exc}", file=sys.stderr)
        return 1
    summary = result.summary
    print_steps(summary)
    plan = summary["plan"]
    print(f"plan: {len(summary['steps'])} steps to ({plan['goal']}); sequence J = "
          f"{summary['cycle']['J']:.6f}, edge costs (lower bound) {plan['cost_lower_bound']:.6f}")
    print(f"search: {plan['states_expanded']} stances expanded of {plan['stances_in_graph']}, "
          f"{plan['transitions_solved']} transitions solved, {plan['cache_hits']} cache hits")
    failed = plan["transitions_failed"]
    if failed:
        print(f"{len(failed)} transition(s) failed, their edges dropped (plan.md lists "
              f"them all): " + ", ".join(f"{f['transition']} ({f['status']})" for f in failed[:3])
              + (", ..." if len(failed) > 3 else ""))
    for line in clearance_lines(summary["clearance"], params.collision.enabled):
        print(line)
    print(f"wrote trajectory.csv, summary.json, plan.md"
          f"{''.join(', ' + p for p in pictures)} to {args.out}")
    return fly_written(args, scenario, args.out)
