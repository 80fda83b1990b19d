"""Benchmark: planning time against the target height, cold and warm transition cache,
for this tree and, side by side, for the code of an earlier commit.

    python scripts/bench_plan.py [--heights 0.1,0.5,1.0:rounding] [--workers 2] [--N 40]
                                 [--against REV] [--json FILE]

A height may name the sequence's search policy (`1.0:rounding`); without one, each
code runs `climbot plan`'s own default.

Each run is a whole `climbot plan --to-height Y` process (imports, graph search,
sequence OCP, files; no pictures), so the figures are what a user waits for.
Per height and code, three runs:
  * cold: an empty transition cache and a new output folder.  Each code has a
    climbot cache of its own (`CLIMBOT_CACHE`, empty at the start), so a run pays
    the gcc builds of structures its code has not built yet, and the table counts
    them;
  * warm: the same transition cache, a new output folder.  The graph search
    solves nothing, and the sequence OCP is solved again;
  * rerun: the same cache and folder.  Everything is loaded.
"peak RSS" is the largest resident set of any one process of the run (the command,
its pool's workers, gcc), from the kernel's accounting of a wrapper's children.

`--against REV` is the peer: the same runs on that commit's code (`git archive` into a
temporary folder, put first on PYTHONPATH), height by height, the commit's first, and
a ratio per run of this tree's wall time to its.  No other tool plans a switching
closed-chain climber (issue 11), so an earlier climbot is the only peer; without
`--against`, the cold run is, and warm/cold is the share that the cache saves.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

PEAK = ("import resource, subprocess, sys; "
        "code = subprocess.run(sys.argv[1:]).returncode; "
        "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, file=sys.stderr); "
        "sys.exit(code)")
"""A wrapper that runs a command and prints, last on stderr, the peak RSS (kB) of the
largest process of its tree."""


def run(height: float, cache: Path, out: Path, workers: int, N: int, policy: str | None,
        code: Path, climbot_cache: Path) -> dict:
    cmd = [sys.executable, "-c", PEAK, sys.executable, "-m", "climbot.cli", "plan",
           "--to-height", str(height), "--cache", str(cache), "--out", str(out),
           "--workers", str(workers), "--N", str(N), "--pictures", "none",
           *(["--policy", policy] if policy else [])]
    env = {**os.environ, "CLIMBOT_CACHE": str(climbot_cache), "PYTHONPATH": os.pathsep.join(
        [str(code), *filter(None, [os.environ.get("PYTHONPATH")])])}
    libraries = set((climbot_cache / "nlp").glob("*.so"))
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=code, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd[3:])} failed ({proc.returncode}) in {code}:\n"
                         f"{proc.stderr[-2000:]}")
    peak_kb = int(proc.stderr.strip().splitlines()[-1])
    summary = json.loads((out / "summary.json").read_text())
    plan = summary["plan"]
    compiled = len(set((climbot_cache / "nlp").glob("*.so")) - libraries)
    return {"height": height, "wall_s": wall, "graph_s": plan["search_time_s"],
            "sequence_s": wall - plan["search_time_s"], "steps": len(summary["steps"]),
            "J": summary["cycle"]["J"], "lower_bound": plan["cost_lower_bound"],
            "expanded": plan["states_expanded"], "solved": plan["transitions_solved"],
            "hits": plan["cache_hits"], "sequence_solves": summary["search"]["solves"],
            "policy_run": summary["search"]["policy"], "compiled": compiled,
            "peak_rss_gb": peak_kb / 1024 ** 2}


def checkout(rev: str, into: Path) -> str:
    """The commit `rev` names, its tree extracted into `into`."""
    sha = subprocess.run(["git", "rev-parse", "--verify", f"{rev}^{{commit}}"], cwd=ROOT,
                         capture_output=True, text=True)
    if sha.returncode != 0:
        raise SystemExit(f"--against {rev!r}: not a commit of {ROOT} ({sha.stderr.strip()})")
    archive = into / "code.tar"
    subprocess.run(["git", "archive", "--format=tar", "-o", str(archive), sha.stdout.strip()],
                   cwd=ROOT, check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(into / "code", filter="data")
    return sha.stdout.strip()[:7]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--heights", default="0.1,0.5,1.0:rounding")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--N", type=int, default=40)
    ap.add_argument("--against", default=None, metavar="REV",
                    help="also run the code of this commit, side by side")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    os.environ.pop("CLIMBOT_BACKEND", None)
    rows = []
    with tempfile.TemporaryDirectory() as peer_dir:
        codes = [("this tree", ROOT)]
        if args.against:
            sha = checkout(args.against, Path(peer_dir))
            codes.insert(0, (sha, Path(peer_dir) / "code"))
        print(f"climbot plan, {args.workers} workers, N = {args.N}, collisions on, "
              f"default truss")
        print("| height (m) | code | policy | run | wall (s) | graph search (s) | sequence (s) | "
              "steps | J | edge bound | expanded | solved | cache hits | sequence solves | "
              "NLPs compiled | peak RSS (GB) |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        for item in args.heights.split(","):
            text, _, policy = item.partition(":")
            height = float(text)
            for i, (name, code) in enumerate(codes):
                with tempfile.TemporaryDirectory() as tmp:
                    tmp = Path(tmp)
                    for label, out in (("cold", "a"), ("warm", "b"), ("rerun", "b")):
                        rec = {"run": label, "code": name,
                               **run(height, tmp / "cache", tmp / out, args.workers, args.N,
                                     policy or None, code, Path(peer_dir) / f"climbot-{i}")}
                        rows.append(rec)
                        print(f"| {height:g} | {name} | {rec['policy_run']} | {label} | "
                              f"{rec['wall_s']:.1f} | {rec['graph_s']:.1f} | "
                              f"{rec['sequence_s']:.1f} | {rec['steps']} | {rec['J']:.6f} | "
                              f"{rec['lower_bound']:.4f} | {rec['expanded']} | "
                              f"{rec['solved']} | {rec['hits']} | {rec['sequence_solves']} | "
                              f"{rec['compiled']} | {rec['peak_rss_gb']:.2f} |", flush=True)
    for height in sorted({r["height"] for r in rows}):
        mine = {r["run"]: r for r in rows if r["height"] == height and r["code"] == "this tree"}
        same = abs(mine["cold"]["J"] - mine["warm"]["J"]) < 1e-9
        print(f"{height:g} m: warm/cold {mine['warm']['wall_s'] / mine['cold']['wall_s']:.2f}; "
              f"same plan and J cold and warm: {same}")
        peer = {r["run"]: r for r in rows if r["height"] == height and r["code"] != "this tree"}
        if peer:
            ratios = ", ".join(f"{k} {mine[k]['wall_s'] / peer[k]['wall_s']:.2f}"
                               for k in ("cold", "warm", "rerun"))
            print(f"{height:g} m against {args.against}: wall time ratio {ratios}; J "
                  f"{mine['warm']['J']:.6f} against {peer['warm']['J']:.6f}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
