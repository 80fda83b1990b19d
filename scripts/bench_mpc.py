"""Benchmark: the MPC's solve times, real-time iteration against full IPOPT re-solves.

    python scripts/bench_mpc.py [--trajectory results/optimised/trajectory.csv]
                                [--steps 1] [--json results/bench/mpc.json]

The same closed loop (`climbot track --controller mpc`, the file's first --steps steps,
the plant equal to the model, compiled, lockstep with the plant) with each solver path
side by side in one process:
  1. "ipopt" (the reference): IPOPT re-solves the multiple-shooting NLP to convergence
     at every MPC period, warm-started from the shifted solution;
  2. "rti": one HPIPM QP per period (the default), at the default 20 stages and 100 Hz;
  3. "rti" at 10 stages, and at 200 Hz (20 stages of 5 ms).
Per path: the median, p95 and max wall time of a solve (ms), its iterations, the
solves that overran the MPC period, the tracking result, and the loop's real-time
factor (seconds flown / wall seconds, solves included).  Builds are done before.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from climbot.control.mpc import MpcOptions  # noqa: E402
from climbot.io.files import read_trajectory  # noqa: E402
from climbot.io.reports import versions  # noqa: E402
from climbot.model.trajectory import Trajectory  # noqa: E402
from climbot.runtime.store import atomic_write_json  # noqa: E402
from climbot.sim.track import TrackOptions, prepare, track  # noqa: E402
from climbot.sim.verify import summary_beside  # noqa: E402

PATHS = {"ipopt (reference)": MpcOptions(solver="ipopt"),
         "rti, 20 stages, 100 Hz": MpcOptions(),
         "rti, 10 stages, 100 Hz": MpcOptions(horizon=10),
         "rti, 20 stages, 200 Hz": MpcOptions(rate=200.0)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trajectory", default="results/optimised/trajectory.csv")
    ap.add_argument("--steps", type=int, default=1, help="steps of the file flown")
    ap.add_argument("--json", type=Path, default=Path("results/bench/mpc.json"))
    args = ap.parse_args(argv)
    full = read_trajectory(Path(args.trajectory))
    plan = Trajectory(full.segments[:args.steps], info=full.info)
    model, _ = summary_beside(Path(args.trajectory))
    out = {"trajectory": args.trajectory, "steps": args.steps, "versions": versions(),
           "paths": {}}
    for name, mpc in PATHS.items():
        opts = TrackOptions(controller="mpc", mpc=mpc)
        prepare(args.trajectory, model, opts)
        res = track(plan, model, model, opts)
        walls = np.concatenate(res.series["mpc_ms"])
        its = [s["mpc"]["iterations_median"] for s in res.steps]
        row = {"status": res.status, "reason": res.reason, "solves": int(len(walls)),
               "median_ms": float(np.median(walls)), "p95_ms": float(np.percentile(walls, 95)),
               "max_ms": float(walls.max()), "iterations_median": float(np.median(its)),
               "overruns": int(sum(s["mpc"]["overruns"] for s in res.steps)),
               "period_ms": 1e3 * res.steps[0]["mpc"]["period_s"],
               "gripper_max_m": max(s["gripper_max_m"] for s in res.steps),
               "real_time_factor": res.real_time_factor}
        out["paths"][name] = row
        print(f"{name:24s} {row['status']:8s} {row['solves']:5d} solves: median "
              f"{row['median_ms']:8.2f} ms, p95 {row['p95_ms']:8.2f}, max {row['max_ms']:8.2f}"
              f" (period {row['period_ms']:.1f} ms, {row['overruns']} overran); "
              f"{row['iterations_median']:.0f} iterations; gripper max "
              f"{row['gripper_max_m'] * 1e3:.3f} mm; real-time factor "
              f"{row['real_time_factor']:.2f}", flush=True)
    ref = out["paths"]["ipopt (reference)"]["median_ms"]
    for row in out["paths"].values():
        row["median_ratio_to_ipopt"] = row["median_ms"] / ref
    atomic_write_json(args.json, out)
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
