"""Benchmark: sweep throughput with 1 and 2 workers, and continuation against cold starts.

    python scripts/bench_sweep.py [--N 40] [--W 0.38,0.39,0.4,0.41] [--h 0.09,0.1,0.11]

Runs the same sweep (the paper's schedule per point, so each point is one
cycle solve) four times into fresh folders: 1 and 2 workers, warm
(continuation) and cold.  Reports points per minute of wall time, excluding
the one NLP build (done before the timed part; forked workers inherit it),
and the IPOPT iterations summed over the points.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from climbot.files import atomic_write_json
from climbot.params import Params
from ocp.step import OCPOptions
from ocp.sweep import SweepOptions, _problem, parse_axis, run_sweep


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, default=40)
    ap.add_argument("--W", default="0.38,0.39,0.4,0.41")
    ap.add_argument("--h", default="0.09,0.1,0.11")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    Ws, hs = parse_axis("W", args.W), parse_axis("h", args.h)
    opts = SweepOptions(OCPOptions(N=args.N), schedules="paper")
    t0 = time.perf_counter()
    _problem(Params(), opts)
    build = time.perf_counter() - t0
    print(f"{len(Ws) * len(hs)} points, N = {args.N}; NLP build {build:.1f} s (once)")
    out = {"build_s": build, "points": len(Ws) * len(hs)}
    for workers in (1, 2):
        for warm in (False, True):
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                recs = run_sweep(Params(), Ws, hs, [0.4], opts, Path(tmp), workers,
                                 progress=False, continuation=warm)
                wall = time.perf_counter() - t0
            its = sum(r.get("iterations") or 0 for r in recs)
            ok = sum(r["status"] == "ok" for r in recs)
            key = f"workers{workers}_{'warm' if warm else 'cold'}"
            out[key] = {"wall_s": wall, "points_per_min": 60 * len(recs) / wall,
                        "iterations": its, "ok": ok}
            print(f"  {workers} worker(s), {'continuation' if warm else 'cold starts '}: "
                  f"{wall:6.1f} s, {60 * len(recs) / wall:5.1f} points/min, "
                  f"{its} IPOPT iterations, {ok}/{len(recs)} ok", flush=True)
    for warm in ("cold", "warm"):
        ratio = out[f"workers1_{warm}"]["wall_s"] / out[f"workers2_{warm}"]["wall_s"]
        print(f"  two workers against one ({warm}): {ratio:.2f}x")
    for w in (1, 2):
        ratio = out[f"workers{w}_cold"]["wall_s"] / out[f"workers{w}_warm"]["wall_s"]
        print(f"  continuation against cold, {w} worker(s): {ratio:.2f}x")
    if args.json:
        atomic_write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
