"""`climbot manipulate`: feedback linearisation against adaptive force control."""

from __future__ import annotations

from pathlib import Path

from climbot.cli.common import (command, info, interpreted_arg, large_arg, out_arg, params_of,
                                truss_args)
from climbot.io.files import writable_folder


def add_parser(sub) -> None:
    p = command(sub, "manipulate", "feedback linearisation against adaptive force control "
                                   "under the paper's unknown load")
    truss_args(p)
    out_arg(p, "results/manipulation")
    p.add_argument("--T", type=float, default=3.0, help="horizon, s (default 3)")
    p.add_argument("--dt", type=float, default=1e-3, help="RK4 step and control period, s")
    large_arg(p, "manipulation control steps")
    p.add_argument("--mismatch", type=float, default=0.0,
                   help="plant masses off the model by this fraction (e.g. 0.1)")
    interpreted_arg(p, "do not compile the horizon (no C compiler needed)")
    p.set_defaults(run=run)


def run(args) -> int:
    from climbot.control.laws import Gains
    from climbot.sim.manipulation import ManipulationSetup
    from climbot.sim.manipulation_study import run_study
    params = params_of(args)
    scenario = ManipulationSetup(T=args.T, dt=args.dt, mismatch=args.mismatch, gains=Gains(),
                                 large=args.large)
    writable_folder(args.out)
    info(f"climbot manipulate: FBL and adaptive control for {args.T} s, plant masses "
         f"{100 * args.mismatch:+.0f} % off the model ...")
    summary = run_study(params, scenario, Path(args.out), compiled=not args.interpreted)
    for name, t in summary["tracking"].items():
        print(f"{name:9s} end-point error: RMS {t['rms_m']:.3e} m, max {t['max_m']:.3e} m")
    print("estimate within 10 % of the load's peak after (s): "
          + ", ".join(f"{k} {v}" for k, v in summary["estimate_settling_s"].items()))
    lim = summary["reference_limits"]
    if lim["first_violation_s"] is not None:
        print(f"note: the joint reference leaves the range of {lim['joint']} at "
              f"t = {lim['first_violation_s']:.2f} s (the horizon's limit)")
    for c in summary["paper_claims"]:
        print(f"paper: {c['claim']}\n  ours: {c['measured']}")
    print(f"wrote fbl/ and adaptive/ trajectory.csv and summary.json, summary.json, path.png, "
          f"estimates.png, inputs.png to {args.out}")
    return 0
