"""Kill a command with SIGKILL at random moments, resume it, and compare with a clean run.

    python scripts/kill_resume.py plan [--kills 10] [--seed 1] [--window 0.05,0.95]
                                       [--keep DIR] [--json FILE]
    python scripts/kill_resume.py design|pareto|optimise ...

For the chosen study (a small-N command line from STUDIES) it runs:

1. the command once, undisturbed, into ref/ (with its own climbot cache);
2. the same command into run/ (another cache), killed with SIGKILL on its whole
   process group at a moment drawn uniformly from `--window` (default [5 %, 95 %]) of
   the undisturbed run's wall time, `--kills` times, each attempt resuming the last.
   A resumed attempt is shorter, so a kill late in the window may find it finished; a
   narrower window (0.05,0.35) lands more of them mid-run;
3. the command once more to the end.

Then the run's result files must equal the reference's: byte for byte for the CSV
files, and for the JSON ones with every wall time removed (keys containing `time_s`,
`solve_time`, ...) and the counts of what was loaded rather than solved; and no
temporary file (`.*.tmp`) may be left in the run folder or its cache.  Prints one line
per kill and a verdict; exits 1 when a file differs or a temporary is left.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STUDIES = {
    "optimise": (["optimise", "--N", "6", "--policy", "enumerate", "--collisions", "off",
                  "--no-animation", "--no-fly"],
                 ["trajectory.csv", "comparison.csv", "summary.json"]),
    "plan": (["plan", "--to-height", "0.1", "--N", "8", "--collisions", "off",
              "--pictures", "none"],
             ["trajectory.csv", "summary.json"]),
    "pareto": (["pareto", "--points", "4", "--N", "8", "--collisions", "off",
                "--schedule", "tau_e,tau_f,tau_f,tau_e,tau_e"],
               ["pareto.csv", "pareto.json"]),
    "design": (["design", "--free", "robot.L2", "--N", "8", "--collisions", "off",
                "--schedule", "tau_e,tau_f,tau_f,tau_e,tau_e", "--no-pictures"],
               ["design.json", "design/W=0.4/trajectory.csv"]),
}
"""Each study's command line (small N, collisions off: this is about resuming) and the
files its rerun must reproduce."""

TIMES = ("time_s", "solve_time", "build_time", "wall_time")
ACCOUNTING = ("cache_hits", "transitions_solved", "loaded", "solves")
"""Keys that count what this run solved and what it loaded: a resumed run loads more."""


def without_times(data):
    """JSON data without its wall times (any key containing one of TIMES) and without
    the counts of ACCOUNTING."""
    if isinstance(data, dict):
        return {k: without_times(v) for k, v in data.items()
                if not any(t in k for t in TIMES) and k not in ACCOUNTING}
    if isinstance(data, list):
        return [without_times(v) for v in data]
    return data


def _run(args: list, out: Path, cache: Path, timeout: float | None = None,
         kill_after: float | None = None) -> tuple[int | None, float]:
    env = {**os.environ, "CLIMBOT_CACHE": str(cache)}
    command = [sys.executable, "-m", "climbot.cli", *args, "--out", str(out), "-q"]
    if args[0] == "plan":
        command += ["--cache", str(cache / "transitions")]
    t0 = time.perf_counter()
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        code = proc.wait(timeout=kill_after if kill_after is not None else timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        code = None
    return code, time.perf_counter() - t0


def differences(ref: Path, run: Path, files: list[str]) -> list[str]:
    """The result files that differ between two run folders (or are missing)."""
    bad = []
    for name in files:
        a, b = ref / name, run / name
        if not b.is_file():
            bad.append(f"{name}: missing")
        elif name.endswith(".json"):
            if without_times(json.loads(a.read_text())) != without_times(
                    json.loads(b.read_text())):
                bad.append(f"{name}: differs (wall times aside)")
        elif a.read_bytes() != b.read_bytes():
            bad.append(f"{name}: differs")
    return bad


def temporaries(*folders: Path) -> list[Path]:
    return [p for f in folders for p in Path(f).rglob(".*.tmp")]


def kill_and_resume(study: str, kills: int, seed: int, root: Path, say=print,
                    window: tuple = (0.05, 0.95)) -> dict:
    """Steps 1-3 of the module doc in `root`; returns the verdict as plain data."""
    args, files = STUDIES[study]
    code, ref_time = _run(args, root / "ref", root / "ref-cache")
    if code not in (0, 1):
        raise SystemExit(f"the undisturbed {study} run failed with exit {code}")
    say(f"{study}: undisturbed run {ref_time:.1f} s, exit {code}")
    rng = random.Random(seed)
    landed = 0
    for k in range(kills):
        at = rng.uniform(*window) * ref_time
        got, took = _run(args, root / "run", root / "run-cache", kill_after=at)
        landed += got is None
        say(f"  kill {k + 1}: at {at:.1f} s: " + ("killed mid-run" if got is None else
                                                 f"had finished (exit {got})"))
    final, took = _run(args, root / "run", root / "run-cache")
    bad = differences(root / "ref", root / "run", files)
    left = temporaries(root / "run", root / "run-cache")
    verdict = {"study": study, "kills": kills, "landed": landed, "final_exit": final,
               "reference_exit": code, "reference_s": ref_time, "resume_s": took,
               "differences": bad, "temporaries": [str(p) for p in left],
               "ok": not bad and not left and final == code}
    say(f"{study}: {landed} of {kills} kills landed mid-run; resumed in {took:.1f} s, exit "
        f"{final}; " + ("files identical to the undisturbed run's, no temporaries left"
                        if verdict["ok"] else f"DIFFERENT: {bad}, temporaries {left}"))
    return verdict


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", choices=sorted(STUDIES))
    ap.add_argument("--kills", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--window", default="0.05,0.95",
                    help="fractions of the undisturbed run's time between which to kill")
    ap.add_argument("--keep", type=Path, default=None, help="work in this folder and keep it")
    ap.add_argument("--json", type=Path, default=None, help="write the verdict here")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        window = tuple(float(v) for v in args.window.split(","))
        verdict = kill_and_resume(args.study, args.kills, args.seed, root, window=window)
    if args.json:
        args.json.write_text(json.dumps(verdict, indent=2) + "\n")
    return 0 if verdict["ok"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
