"""Benchmark: climbot against rockit, whole process, side by side; and climbot's transcriptions.

    python scripts/bench_ocp.py [--repeat 3] [--json FILE] [--skip-rockit] [--skip-forms]
                                [--skip-cycle] [--collisions off|on]
                                [--rockit-mumps automatic|climbot]

Part 1, the peer (issue 10).  In alternating subprocesses, `--repeat` times each:
  * step 1: `climbot optimise --step 1 --passive tau_e --collisions off` against
    `scripts/rockit_peer.py step` (the same constraints; see that file);
  * the cycle: `climbot optimise --collisions off --workers 2` (the whole
    search: relaxation, rounding, neighbourhood) and `climbot optimise
    --schedule <BEST_SCHEDULE>` (one schedule) against `scripts/rockit_peer.py cycle`
    (one schedule).
climbot runs once first so that its compiled NLPs are cached (a warm cache:
`CLIMBOT_CACHE` points to a folder of this benchmark's own); that cold first
run is reported too.  Each tool's J, iterations, solve time and whole-process
time are reported, with the ratios of the medians.

Part 2, climbot's transcriptions on step 1 and the best cycle schedule (BEST_SCHEDULE), at
N = 20, 40 and 80, in this process: "lagrangian" (the transcription before
issue 10: separated Hermite-Simpson, dynamics as M a + h), "separated" (the
same with the virtual-work force, the default) and "reduced" (half the
variables; see ocp.transcription), each on the "sx" backend, and "separated" on
the "compiled" backend.  Variables, iterations, time per iteration and in
total, J.

Times on a shared machine are noisy: compare ratios within one run, never
figures across runs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
BEST_SCHEDULE = "tau_d,tau_e,tau_d,tau_d,tau_d"
"""The best schedule of the default truss (collisions off), by enumeration."""


COLLISIONS = "off"
"""climbot's --collisions in part 1 (--collisions)."""
ROCKIT_MUMPS = "automatic"
"""rockit's MUMPS settings (--rockit-mumps)."""


def run(cmd: list[str], env: dict) -> tuple[float, str]:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return wall, proc.stdout


def climbot(args: list[str], env: dict) -> dict:
    with tempfile.TemporaryDirectory() as out:
        wall, _ = run(["climbot", "optimise", "--collisions", COLLISIONS, "--no-animation",
                       "--no-fly", "--out", out, *args], env)
        summary = json.loads((Path(out) / "summary.json").read_text())
    best = summary["best"]
    solver_s = sum(c.get("solve_time_s", 0.0) for c in summary["candidates"]
                   if not c.get("loaded"))
    return {"J": best["J"],
            "status": best["status"], "iterations": best["iterations"],
            "solve_s": best["solve_time_s"], "solves": summary["search"]["solves"],
            "all_solves_s": solver_s, "schedule": best["label"], "process_s": wall}


def rockit(problem: str, env: dict) -> dict:
    wall, out = run([sys.executable, str(HERE / "rockit_peer.py"), problem, "--mumps",
                     ROCKIT_MUMPS], env)
    res = json.loads(out.strip().splitlines()[-1])
    res["process_s"] = wall
    return res


def median(rows: list[dict], key: str) -> float:
    return statistics.median(r[key] for r in rows)


def peer(repeat: int, cycle: bool) -> dict:
    cache = tempfile.mkdtemp(prefix="climbot-bench-cache-")
    env = {**os.environ, "CLIMBOT_CACHE": cache}
    env.pop("CLIMBOT_BACKEND", None)
    cases = {"step 1": (["--step", "1", "--passive", "tau_e"], "step")}
    if cycle:
        cases["cycle, one schedule"] = (["--schedule", BEST_SCHEDULE], "cycle")
        cases["cycle, whole search (2 workers)"] = (["--workers", "2"], None)
    out = {}
    for name, (args, problem) in cases.items():
        cold = climbot(args, env)
        print(f"{name}: climbot cold cache {cold['process_s']:.1f} s", flush=True)
        ours, theirs = [], []
        for _ in range(repeat):
            ours.append(climbot(args, env))
            print(f"  climbot  J = {ours[-1]['J']:.6f}  {ours[-1]['iterations']} it  solve "
                  f"{ours[-1]['solve_s']:.2f} s  process {ours[-1]['process_s']:.2f} s  "
                  f"({ours[-1]['solves']} solves)", flush=True)
            if problem is not None and not SKIP_ROCKIT:
                theirs.append(rockit(problem, env))
                print(f"  rockit   J = {theirs[-1]['J']:.6f}  {theirs[-1]['iterations']} it  "
                      f"solve {theirs[-1]['solve_s']:.2f} s  process "
                      f"{theirs[-1]['process_s']:.2f} s  {theirs[-1]['status']}", flush=True)
        row = {"climbot_cold": cold, "climbot": ours, "rockit": theirs}
        if theirs:
            row["process_ratio_climbot_over_rockit"] = (median(ours, "process_s")
                                                        / median(theirs, "process_s"))
            row["J_difference_percent"] = 100 * (median(ours, "J") - median(theirs, "J")) / \
                median(theirs, "J")
            print(f"  ratio of whole-process medians climbot / rockit = "
                  f"{row['process_ratio_climbot_over_rockit']:.2f}; J differs by "
                  f"{row['J_difference_percent']:+.2f} %", flush=True)
        out[name] = row
    if cycle and not SKIP_ROCKIT and out["cycle, one schedule"]["rockit"]:
        search = out["cycle, whole search (2 workers)"]["climbot"]
        one = out["cycle, one schedule"]["rockit"]
        out["search_over_rockit_one_schedule"] = (median(search, "process_s")
                                                  / median(one, "process_s"))
        print(f"whole climbot search / one rockit schedule = "
              f"{out['search_over_rockit_one_schedule']:.2f}", flush=True)
    return out


def forms(cycle: bool) -> list[dict]:
    from climbot.gait.steps import paper_gait
    from climbot.model.params import CollisionModel, Params
    from ocp.problem import GaitProblem, OCPOptions
    params = Params(collision=CollisionModel(enabled=False))
    gait = paper_gait(params)
    cache = tempfile.mkdtemp(prefix="climbot-bench-forms-")
    os.environ["CLIMBOT_CACHE"] = cache
    rows = []
    problems = [("step 1", 0, 0, ("tau_e",))]
    if cycle:
        problems.append(("cycle", 0, 4, tuple(BEST_SCHEDULE.split(","))))
    variants = [("lagrangian", "sx"), ("separated", "sx"), ("reduced", "sx"),
                ("separated", "compiled")]
    for name, first, last, schedule in problems:
        for N in (20, 40, 80):
            for form, backend in variants:
                if name == "cycle" and N == 80 and form == "reduced":
                    continue  # minutes of SX build for nothing new
                t0 = time.perf_counter()
                problem = GaitProblem(gait, first, last, OCPOptions(N=N, form=form,
                                                                    backend=backend),
                                      params.collision)
                build = time.perf_counter() - t0
                res = problem.solve(schedule, params, gait)
                row = {"problem": name, "N": N, "form": form, "backend": backend,
                       "variables": res.config["nlp_size"][0],
                       "constraints": res.config["nlp_size"][1], "J": res.cost,
                       "status": res.status, "iterations": res.iterations,
                       "solve_s": res.solve_time, "build_s": build,
                       "ms_per_iteration": 1e3 * res.solve_time / max(res.iterations, 1)}
                rows.append(row)
                print(f"{name:6s} N={N:<3d} {form:10s} {backend:8s} vars {row['variables']:6d}  "
                      f"J = {res.cost:.7f}  {res.iterations:4d} it  "
                      f"{row['ms_per_iteration']:6.1f} ms/it  solve {res.solve_time:6.2f} s  "
                      f"build {build:6.2f} s  {res.status}", flush=True)
    return rows


SKIP_ROCKIT = False


def main(argv=None) -> int:
    global SKIP_ROCKIT, COLLISIONS, ROCKIT_MUMPS
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--skip-rockit", action="store_true")
    ap.add_argument("--skip-forms", action="store_true")
    ap.add_argument("--skip-peer", action="store_true")
    ap.add_argument("--skip-cycle", action="store_true", help="step 1 only")
    ap.add_argument("--collisions", choices=("off", "on"), default="off",
                    help="climbot's collision model: off, as rockit's model (the matched "
                         "problem), or on, climbot's default (its separating lines: more "
                         "than rockit solves)")
    ap.add_argument("--rockit-mumps", choices=("automatic", "climbot"), default="automatic",
                    help="rockit's MUMPS settings: IPOPT's defaults, or climbot's "
                         "(ocp.solver.MUMPS_OPTIONS), to compare the formulations alone")
    args = ap.parse_args(argv)
    SKIP_ROCKIT, COLLISIONS = args.skip_rockit, args.collisions
    ROCKIT_MUMPS = args.rockit_mumps
    result = {}
    if not args.skip_peer:
        result["peer"] = peer(args.repeat, not args.skip_cycle)
    if not args.skip_forms:
        result["forms"] = forms(not args.skip_cycle)
    if args.json:
        from climbot.runtime.store import atomic_write_json
        atomic_write_json(args.json, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
