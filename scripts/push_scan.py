"""Study: which pushes each controller survives, on the same cycle and plant.

    python scripts/push_scan.py [--trajectory results/optimised/trajectory.csv]
        [--controllers adaptive,mpc,mpc+free-rates] [--plant-engine climbot]
        [--json results/push_scan/push_scan.json]

`climbot track --push JX,JY,AT` over 24 pushes (6 and 10 N·s; ±x and ±y; at 0.5, 1.5 and
3.5 s), each flown with every controller of --controllers (the specs of `climbot sweep
--vary track.controller`), on a plant equal to the model, every step flown
(--continue-on-miss).  Each cell gives the outcome, the targets reached and the largest
excursion past a joint's range.  The JSON is written after every flight, atomically, and
a rerun resumes from it (the same trajectory and plant only: another is refused).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from climbot.io.files import read_trajectory  # noqa: E402
from climbot.io.reports import versions  # noqa: E402
from climbot.runtime.store import atomic_write_json  # noqa: E402
from climbot.sim.track import TrackOptions, prepare, track, with_controller  # noqa: E402
from climbot.sim.verify import summary_beside  # noqa: E402

PUSHES = [(sx * j if axis == 0 else 0.0, sy * j if axis == 1 else 0.0, at)
          for j in (6.0, 10.0) for axis, (sx, sy) in ((0, (1, 0)), (0, (-1, 0)),
                                                      (1, (0, 1)), (1, (0, -1)))
          for at in (0.5, 1.5, 3.5)]
"""(Jx, Jy, at): N·s at the chassis centroid, world frame, at s."""


def _key(push) -> str:
    return ",".join(f"{v:g}" for v in push)


def _cell(rec: dict) -> str:
    if rec["climbed"]:
        return f"**climbs** ({rec['reached']}/{rec['steps']})"
    words = rec["status"].replace("_", " ")
    mm = rec["past_stop_mm"]
    past = (", over 1 m past a stop" if mm > 1e3 else
            f", {mm:.2f} mm past a stop" if mm > 0 else "")
    return f"{words} ({rec['reached']}/{rec['steps']}{past})"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trajectory", default="results/optimised/trajectory.csv")
    ap.add_argument("--controllers", default="adaptive,mpc,mpc+free-rates")
    ap.add_argument("--plant-engine", default="climbot", choices=("climbot", "mujoco"))
    ap.add_argument("--json", type=Path, default=Path("results/push_scan/push_scan.json"))
    args = ap.parse_args(argv)
    plan = read_trajectory(Path(args.trajectory))
    model, _ = summary_beside(Path(args.trajectory))
    base = TrackOptions(engine=args.plant_engine, continue_on_miss=True)
    specs = [s.strip() for s in args.controllers.split(",")]
    variants = {s: with_controller(base, s) for s in specs}
    out = {"trajectory": args.trajectory, "engine": args.plant_engine,
           "versions": versions(), "flights": {}}
    if args.json.exists():
        earlier = json.loads(args.json.read_text())
        if (earlier.get("trajectory"), earlier.get("engine")) != (args.trajectory,
                                                                  args.plant_engine):
            print(f"{args.json} holds flights of {earlier.get('trajectory')} on the "
                  f"{earlier.get('engine')} plant: give another --json", file=sys.stderr)
            return 2
        out["flights"] = earlier.get("flights", {})
    args.json.parent.mkdir(parents=True, exist_ok=True)
    for spec, opts in variants.items():
        prepare(args.trajectory, model, opts)
        for push in PUSHES:
            key = f"{spec} {_key(push)}"
            if key in out["flights"]:
                continue
            res = track(plan, model, model, replace(opts, push=push))
            summary = res.summary()
            out["flights"][key] = {
                "status": summary["status"], "reason": summary["reason"],
                "steps": len(plan.segments),
                "climbed": summary["climbed"],
                "reached": summary["tracking"]["targets_reached"],
                "past_stop_mm": 1e3 * max([s.get("joint_limit_excess", math.nan)
                                            for s in res.steps
                                            if s.get("joint_limit_excess", math.nan) >= 0]
                                           or [0.0])}
            atomic_write_json(args.json, out)
            print(f"{key}: {_cell(out['flights'][key])}", flush=True)
    print(f"\n| push (Jx, Jy, at) | {' | '.join(specs)} |")
    print(f"|---|{'---|' * len(specs)}")
    for push in PUSHES:
        cells = [_cell(out["flights"][f"{s} {_key(push)}"]) for s in specs]
        print(f"| {_key(push)} | {' | '.join(cells)} |")
    climbed = {s: sum(out["flights"][f"{s} {_key(p)}"]["climbed"] for p in PUSHES)
               for s in specs}
    print("\nclimbed of 24: " + ", ".join(f"{s} {n}" for s, n in climbed.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
