"""`climbot design`: robot dimensions optimised together with the climb (co-design)."""

from __future__ import annotations

import sys
from pathlib import Path

from climbot.cli.common import (check_fly, check_workers, collisions_arg, command, fly_arg, info,
                                large_arg, n_arg, objective_args, objective_of, ocp_options,
                                out_arg, scenario_of, schedule_of, truss_args, workers_arg)
from climbot.io.files import writable_folder
from climbot.runtime.errors import InputError
from ocp.design import MASSES, OVER


def add_parser(sub) -> None:
    p = command(sub, "design", "optimise robot dimensions together with the climb "
                               "(co-design), over one or several trusses")
    truss_args(p)
    p.add_argument("--free", required=True, metavar="NAME,NAME",
                   help="the free parameters: robot.b, robot.L1, robot.L2, limits.d_max")
    p.add_argument("--bounds", default=None, metavar="NAME=LO:HI,...",
                   help="their bounds, m (default b 0.1:0.4, L1 and L2 0.05:0.2, d_max "
                        "0.05:0.2)")
    p.add_argument("--masses", default="follow", choices=MASSES,
                   help="follow (default): masses and inertias follow the lengths by the "
                        "density rule (climbot.model.density); fixed: they stay the scenario's")
    p.add_argument("--stroke-rule", default="on", choices=("on", "off"),
                   help="on (default): the stroke fits in the cylinder, d_max <= L1")
    p.add_argument("--trusses", default=None, metavar="KEY=AXIS",
                   help="design over several trusses, e.g. W=0.36:0.44:5 (default: the "
                        "scenario's truss only)")
    large_arg(p, "design cases")
    p.add_argument("--over", default="mean", choices=OVER,
                   help="minimise the mean (default) or the worst case's objective")
    p.add_argument("--schedule", default=None, metavar="a,b,c,d,e",
                   help="fix every case's passive schedule instead of searching it")
    objective_args(p)
    n_arg(p)
    collisions_arg(p, "the collision model (default: the scenario's, on)")
    workers_arg(p, "processes for the searches", scheduler=True)
    p.add_argument("--no-pictures", action="store_true", help="do not draw design.png")
    fly_arg(p)
    out_arg(p, "results/design")
    p.set_defaults(run=run)


def run(args) -> int:
    from climbot.api import design_cases
    from ocp.design import DesignFailed, DesignSpace, run_design
    scenario = scenario_of(args)
    space = DesignSpace.parse(args.free, args.bounds, args.masses, args.stroke_rule == "on")
    opts = ocp_options(scenario, objective_of(args))
    check_workers(args.workers)
    check_fly(args)
    if opts.objective is not None and opts.objective.free_time:
        raise InputError("--objective time (or --max-time) frees the durations: the design "
                         "keeps each step's duration; use effort, energy or peak")
    built = design_cases(scenario, space, args.trusses, args.large)
    gait = built[0][2]
    schedule = None if args.schedule is None else schedule_of(
        gait, (0, len(gait.steps) - 1), args.schedule, scenario.options.design_space)
    writable_folder(args.out)
    info(f"climbot design: {', '.join(space.free)} free ("
         + ", ".join(f"{n} in [{lo:g}, {hi:g}] m" for n, lo, hi in
                     zip(space.free, space.lower, space.upper))
         + f"), masses {space.masses}, stroke rule {args.stroke_rule}; {args.over} of "
         f"{len(built)} case(s); N = {opts.N}, collisions "
         f"{'on' if scenario.params.collision.enabled else 'off'}")
    try:
        result = run_design(built, space, opts, Path(args.out), args.over, schedule,
                            args.workers, pictures=not args.no_pictures)
    except DesignFailed as exc:
        print(f"climbot design: {exc}", file=sys.stderr)
        return 1
    from ocp.design.report import written_cases
    print(Path(args.out, "design.md").read_text())
    cases = written_cases(result.summary)
    motions = (f"design/ ({', '.join(cases)}: trajectory.csv, summary.json, actuators.md)"
               if cases else "no design motion (see design.md)")
    print(f"wrote design.json, design.md{'' if args.no_pictures else ', design.png'}, "
          f"start/ and {motions} to {args.out}")
    if result.status != "ok":
        print(f"climbot design: the design failed its check {result.status!r}: it is not a "
              f"result (design.md says which files hold what)", file=sys.stderr)
        return 1
    return _fly_cases(args, scenario, Path(args.out), cases)


def _fly_cases(args, scenario, out: Path, cases: list[str]) -> int:
    """With --fly, fly each case's design motion (design/<case>/, its flight in
    design/<case>/flight/ and its summary.json) and record the verdicts in design.json's
    "flight", and rebuild the design's page: 0, or 3 when one does not fly."""
    if not args.fly:
        return 0
    import json

    from climbot.runtime.store import atomic_write_json
    from climbot.io.reports import flight_line
    from climbot.sim.flight import fly_run
    records = {}
    for case in cases:
        records[case] = fly_run(out / "design" / case, scenario.fly)
        print(f"design/{case}: {flight_line(records[case])}")
    path = out / "design.json"
    atomic_write_json(path, {**json.loads(path.read_text()), "flight": records})
    if (out / "report.html").is_file():  # its index shows each case's verdict, flown now
        from climbot.io.report_page import write_report_page
        write_report_page(out)
    return 0 if all(r["flies"] for r in records.values()) else 3
