"""Benchmark: MUMPS's ordering and scalings inside IPOPT, on one cycle schedule, side by side.

    python scripts/bench_mumps.py [--repeat 2] [--collisions on|off] [--json FILE]

Solves the cycle's schedule (tau_d, tau_e, tau_d, tau_d, tau_d) at N = 40 from the
consistent baseline with each MUMPS setting in turn, `--repeat` rounds, alternated so
that the machine's noise falls on all of them alike. Each setting is a different IPOPT
option set over the same NLP (its compiled library is shared). Reports iterations, solve
time and J per run, and each setting's median against MUMPS's automatic choices.

The settings: "automatic" (MUMPS's own: ordering 7, permuting scaling 7, scaling 77, as
IPOPT defaults them) and climbot's `ocp.solver.MUMPS_OPTIONS` (AMD, no scalings), with
the pieces of the latter alone between them.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SCHEDULE = ("tau_d", "tau_e", "tau_d", "tau_d", "tau_d")
AUTOMATIC = {"ipopt.mumps_pivot_order": 7, "ipopt.mumps_permuting_scaling": 7,
             "ipopt.mumps_scaling": 77}
SETTINGS = {
    "automatic": AUTOMATIC,
    "permuting scaling off": {**AUTOMATIC, "ipopt.mumps_permuting_scaling": 0},
    "both scalings off": {**AUTOMATIC, "ipopt.mumps_permuting_scaling": 0,
                          "ipopt.mumps_scaling": 0},
    "QAMD, scalings off": {"ipopt.mumps_pivot_order": 6, "ipopt.mumps_permuting_scaling": 0,
                           "ipopt.mumps_scaling": 0},
    "AMD, scalings off (climbot)": None,  # ocp.solver.MUMPS_OPTIONS, as every OCP runs
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--collisions", choices=("on", "off"), default="on")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    from climbot.api import load_scenario
    from climbot.gait.steps import paper_gait
    from ocp.problem import OCPOptions, gait_problem
    from ocp.solver import MUMPS_OPTIONS
    params = load_scenario().params
    if args.collisions == "off":
        params = replace(params, collision=replace(params.collision, enabled=False))
    gait = paper_gait(params)
    settings = {name: MUMPS_OPTIONS if opts is None else opts
                for name, opts in SETTINGS.items()}
    runs = {name: [] for name in settings}
    for r in range(args.repeat):
        for name, opts in settings.items():
            problem = gait_problem(gait, 0, 4, OCPOptions(ipopt=tuple(opts.items())),
                                   params.collision)
            res = problem.solve(SCHEDULE, params, gait)
            runs[name].append({"status": res.status, "iterations": res.iterations,
                               "solve_s": res.solve_time, "J": res.cost})
            print(f"round {r + 1}  {name:30s} {res.status:16s} {res.iterations:4d} it  "
                  f"{res.solve_time:6.2f} s  J = {res.cost:.15f}", flush=True)
    base = statistics.median(x["solve_s"] for x in runs["automatic"])
    print(f"\ncollisions {args.collisions}; median solve against MUMPS's automatic choices:")
    for name, rows in runs.items():
        med = statistics.median(x["solve_s"] for x in rows)
        print(f"  {name:30s} {med:6.2f} s  ratio {med / base:.2f}")
    if args.json:
        from climbot.runtime.store import atomic_write_json
        atomic_write_json(args.json, {"collisions": args.collisions, "runs": runs})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
