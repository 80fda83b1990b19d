"""`climbot sweep`: cycle optimisation (or closed-loop tracking) over a grid of values."""

from __future__ import annotations

from pathlib import Path

from climbot.cli.common import (TRUSS_KEYS, check_workers, collisions_arg, command, config_arg,
                                controller_arg, design_space_arg, first, info, interpreted_arg,
                                large_arg, n_arg, out_arg, plant_engine_arg, scenario_of,
                                workers_arg)
from climbot.io.files import writable_folder
from climbot.runtime.errors import InputError
from ocp.design import MASSES

TRACK_ONLY = {"controller": "adaptive", "plant_engine": "climbot", "interpreted": False}
"""The flags of a tracking sweep (--track) only, with their defaults."""
OPTIMISE_ONLY = {"schedules": "search", "point_time_limit": 1800.0, "continuation": False,
                 "masses": "fixed", "N": None, "design_space": None}
"""The flags of an optimisation sweep (no --track) only, with their defaults."""


def add_parser(sub) -> None:
    p = command(sub, "sweep", "cycle optimisation over a grid of scenario values")
    config_arg(p)
    p.add_argument("--W", dest="W_axis", help="pole spacings: START:STOP:NUM or a,b,c (m)")
    p.add_argument("--h", dest="h_axis", help="rung spacings: START:STOP:NUM or a,b,c (m)")
    p.add_argument("--H", dest="H_axis", help="grasp heights: START:STOP:NUM or a,b,c (m)")
    p.add_argument("--vary", action="append", metavar="SECTION.KEY=AXIS",
                   help="an axis over any scenario value, e.g. robot.m_piston=1:3:5 or "
                        "limits.d_max=0.08,0.1,0.12 (repeatable)")
    out_arg(p, "results/sweep")
    workers_arg(p, "processes, one point each")
    p.add_argument("--scheduler", default=None,
                   help="address of a Dask distributed scheduler (tcp://host:port)")
    p.add_argument("--overwrite", action="store_true", help="redo points already recorded")
    large_arg(p, "sweep points")
    n_arg(p)
    design_space_arg(p, "paper or extended")
    collisions_arg(p)
    p.add_argument("--schedules", default="search",
                   help="search (per point, the neighbourhood search of optimise: the "
                        "all-active relaxation, its rounding, then one-step flips while they "
                        "gain: 7 to 15 solves per point on the paper's cycle, not all 32 "
                        "schedules) or "
                        "paper (the paper's schedule: one solve)")
    p.add_argument("--point-time-limit", type=float, default=1800.0,
                   help="wall seconds per point (default 1800)")
    p.add_argument("--track", default=None, metavar="TRAJECTORY",
                   help="fly this trajectory.csv in closed loop at every point instead of "
                        "optimising: the axes are the plant's values (and track.payload, "
                        "kg); maps where the climb fails")
    controller_arg(p, "with --track: the controller (default adaptive)")
    from climbot.cli.track import mpc_args
    mpc_args(p)
    plant_engine_arg(p, "with --track: the plant (default climbot)")
    interpreted_arg(p, "with --track: do not compile the loop (no C compiler needed)")
    p.add_argument("--masses", default="fixed", choices=first("fixed", MASSES),
                   help="follow: each point's masses and inertias follow its lengths by "
                        "the density rule (climbot.model.density), as climbot design's do")
    p.add_argument("--continuation", action="store_true",
                   help="warm-start each point from its nearest solved neighbour (in waves "
                        "from the grid's centre); off by default, see scripts/bench_sweep.py")
    p.set_defaults(run=run, **{k: None for k in (*TRACK_ONLY, *OPTIMISE_ONLY)})


def _kind_flags(args, parser_flags) -> None:
    """Refuse a flag of the other kind of sweep; then fill in the defaults."""
    tracking = bool(args.track)
    wrong = OPTIMISE_ONLY if tracking else TRACK_ONLY
    given = [k for k in wrong if getattr(args, k) not in (None, False)]
    if given:
        flags = ", ".join(parser_flags(k) for k in given)
        raise InputError(f"{flags} {'is' if len(given) == 1 else 'are'} for "
                         + ("an optimisation sweep, not a tracking one (--track)" if tracking
                            else "a tracking sweep only: add --track TRAJECTORY, or drop it"))
    for name, default in {**TRACK_ONLY, **OPTIMISE_ONLY}.items():
        if getattr(args, name) is None:
            setattr(args, name, default)


def _controller_axis_alone(args) -> None:
    """--vary track.controller names each controller in full: refuse the flags it
    replaces."""
    from climbot.control.mpc import MpcOptions
    if not any((text or "").split("=")[0].strip() == "track.controller"
               for text in args.vary or ()):
        return
    given = [flag for flag, on in (("--controller", args.controller is not None),
                                   ("--estimate", args.estimate),
                                   ("--mpc-free-rates", args.mpc_free_rates),
                                   ("--mpc-inner", args.mpc_inner != MpcOptions().inner))
             if on]
    if given:
        raise InputError(f"{', '.join(given)} and --vary track.controller both choose the "
                         f"controller: name each in the axis instead (e.g. "
                         f"track.controller=adaptive,mpc,mpc+estimate+free-rates)")


def _tracking(args, scenario):
    """The TrackSweep of --track (None without it), and the scenario the plant starts as."""
    if not args.track:
        return None, scenario
    from climbot.scenario import Scenario
    from climbot.sim.track import TrackOptions
    from ocp.sweep import TrackSweep
    from climbot.cli.track import mpc_options
    track = TrackSweep.of(args.track, TrackOptions(controller=args.controller,
                                                   engine=args.plant_engine,
                                                   compiled=not args.interpreted,
                                                   mpc=mpc_options(args)))
    if not args.config:  # the plant starts as the file's own model
        scenario = Scenario(params=track.model)
    return track, scenario


def _axes(args, scenario, track) -> dict:
    """The grid's axes, {key: values}, each key and first value checked at once."""
    from ocp.sweep import TRACK_AXES, parse_axis, parse_vary
    axes = {}
    for name in TRUSS_KEYS:
        text = getattr(args, f"{name}_axis")
        if text is not None:
            axes[f"truss.{name}"] = parse_axis(name, text)
    for text in args.vary or ():
        key, values = parse_vary(text)
        if key in axes:
            raise InputError(f"--vary {text!r}: {key} is already an axis")
        axes[key] = values
    if not axes:
        axes["truss.W"] = [scenario.params.truss.W]
    for key, values in axes.items():  # an unknown key or a bad value fails here, at once
        if key in TRACK_AXES:
            if track is None:
                raise InputError(f"--vary {key} is an axis of a tracking sweep only: "
                                 f"add --track TRAJECTORY")
            continue
        scenario.with_values({key: values[0]}, reach=False)
    return axes


def _announce(args, scenario, axes: dict, size: int, track) -> None:
    shown = lambda v: (f"{v}" if len(v) <= 8 else  # noqa: E731
                       f"[{v[0]} .. {v[-1]}, {len(v)} values]")
    with_ = ("each controller of the axis" if "track.controller" in axes else args.controller)
    what = (f"tracking {args.track} with {with_} on the {args.plant_engine} plant"
            if track else f"schedules: {args.schedules}, N = {scenario.options.N}")
    info(f"climbot sweep: {size} points ("
         + ", ".join(f"{k} {shown(v)}" for k, v in axes.items())
         + f"), {what}, "
         f"{'Dask at ' + args.scheduler if args.scheduler else f'{args.workers} worker(s)'}")


def run(args) -> int:
    from ocp.problem import OCPOptions
    from climbot.runtime.pool import connect
    from ocp.sweep import SweepOptions, grid_points, run_sweep
    from ocp.transcription import resolve_backend
    check_workers(args.workers)
    _controller_axis_alone(args)
    _kind_flags(args, lambda name: "--" + name.replace("_", "-"))
    track, scenario = _tracking(args, scenario_of(args))
    axes = _axes(args, scenario, track)
    opts = SweepOptions(OCPOptions(), args.schedules, args.point_time_limit, track,
                        args.masses)
    resolve_backend(opts.ocp.backend)
    size = len(grid_points(scenario, axes, opts, args.large)[0])
    client = connect(args.scheduler) if args.scheduler else None
    writable_folder(args.out)
    _announce(args, scenario, axes, size, track)
    result = run_sweep(scenario, axes, opts, Path(args.out), args.workers,
                       client, args.overwrite, continuation=args.continuation, pictures=True,
                       large=args.large)
    return _report(result, args.out)


def _report(result, out: str) -> int:
    """Print the sweep's outcome; 0 unless an optimisation solved no point."""
    records, good = result.records, result.good
    verb = "climbed" if result.tracking else "solved"
    print(f"{len(result.succeeded)} of {len(records)} points {verb}; wrote sweep.csv, "
          f"maps.png, records/ and points/ to {out}")
    for r in records:
        if r["status"] != good:
            where = " ".join(f"{k}={r[k]}" for k in result.axes)
            print(f"  {where}: {r['status']}: {r['reason'][:160]}")
    return 0 if result.status == "ok" else 1
