"""Mutation testing of the safety-critical modules, one target at a time (cosmic-ray).

    python scripts/mutation.py collision [--out results/mutation] [--fresh] [--sample K --seed S]
    python scripts/mutation.py --list

A target (scripts/mutation.toml) names a module, optionally the definitions in it to
mutate, and the tests that must kill its mutants.  The script:

1. copies the tracked tree (`git ls-files`) into <out>/<target>/tree, so that the
   checkout itself is never mutated;
2. lets cosmic-ray list every mutant of the module (operators, comparisons, numbers,
   booleans, loops, ...), and skips those outside the target's definitions;
3. runs the target's tests once per mutant in the copy, with the mutant applied:
   a failing test (or a timeout) kills it;
4. writes <out>/<target>.json and <out>/<target>.md: the kill rate and every surviving
   mutant with its line and diff, for a person to explain.

cosmic-ray stores each mutant's outcome in <out>/<target>/session.sqlite as it goes:
an interrupted run resumes where it stopped (`--fresh` starts over).  After new tests
are written, `--retest` copies tests/ into the tree again and runs the survivors only.
The tests run with the suite's interpreted backend and a private cache.
"""

from __future__ import annotations

import argparse
import ast
import os
import random
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TARGETS = Path(__file__).with_name("mutation.toml")


def run_group(cmd: list, **kwargs) -> None:
    """Run `cmd` in a process group of its own, and kill the whole group when it ends or
    when this script stops (Ctrl-C, SIGTERM, an error): a mutant that makes its tests
    loop would otherwise keep a core busy after the run is gone."""
    proc = subprocess.Popen(cmd, start_new_session=True, **kwargs)
    try:
        code = proc.wait()
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    if code != 0:
        raise subprocess.CalledProcessError(code, cmd)


def targets() -> dict:
    return {k: v for k, v in tomllib.loads(TARGETS.read_text()).items() if k != "options"}


def options() -> dict:
    return tomllib.loads(TARGETS.read_text()).get("options", {})


def copy_tree(dest: Path) -> None:
    """The tracked files of the checkout (as they are on disk) under dest."""
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, check=True,
                           capture_output=True).stdout.decode().split("\0")
    for name in filter(None, files):
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)


def definition_lines(source: str, names: list[str]) -> list[tuple[int, int]]:
    """(first, last) line of each named definition (`f` or `Class.method`) in source."""
    found: dict[str, tuple[int, int]] = {}

    def visit(node, prefix=""):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = prefix + child.name
                found[name] = (child.lineno, child.end_lineno)
                visit(child, name + ".")

    visit(ast.parse(source))
    missing = [n for n in names if n not in found]
    if missing:
        raise SystemExit(f"error: {', '.join(missing)} not found in the target module "
                         f"(scripts/mutation.toml); it defines {', '.join(sorted(found))}")
    return [found[n] for n in names]


def config_text(target: dict, python: str) -> str:
    tests = " ".join(target["tests"])
    return (f'[cosmic-ray]\nmodule-path = "{target["module"]}"\n'
            f'timeout = {float(target.get("timeout", 120))}\nexcluded-modules = []\n'
            f'test-command = "{python} -m pytest -x -q -p no:cacheprovider '
            f'{tests}"\n\n[cosmic-ray.distributor]\nname = "local"\n')


def select(session: Path, ranges: list[tuple[int, int]] | None, skip: list[str],
           sample: int | None, seed: int) -> dict:
    """Mark as skipped the mutants outside the line ranges (None: the whole module), those
    of a skipped operator and, with `sample`, all but a seeded uniform sample of the rest.
    How many each rule skipped."""
    from cosmic_ray.work_db import use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult
    patterns = [re.compile(s) for s in skip]
    counts = {"outside the target": 0, "operator left out": 0, "not in the sample": 0}
    with use_db(str(session)) as db:
        kept = []
        for item in sorted(db.pending_work_items, key=lambda i: i.job_id):
            m = item.mutations[0]
            reason = None
            if ranges is not None and not any(lo <= m.start_pos[0] <= hi for lo, hi in ranges):
                reason = "outside the target"
            elif any(p.search(m.operator_name) for p in patterns):
                reason = "operator left out"
            if reason is None:
                kept.append(item)
                continue
            counts[reason] += 1
            db.set_result(item.job_id, WorkResult(worker_outcome=WorkerOutcome.SKIPPED,
                                                  output=reason))
        if sample is not None and sample < len(kept):
            def order(item):
                m = item.mutations[0]
                return m.start_pos, m.operator_name, m.occurrence
            keys = sorted(kept, key=order)
            chosen = set(i.job_id for i in random.Random(seed).sample(keys, sample))
            for item in kept:
                if item.job_id not in chosen:
                    counts["not in the sample"] += 1
                    db.set_result(item.job_id, WorkResult(
                        worker_outcome=WorkerOutcome.SKIPPED, output="not in the sample"))
    return counts


def requeue_survivors(session: Path) -> int:
    """Forget the survivors' outcomes, so that the next exec tests them again; how many."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome
    with use_db(str(session), WorkDB.Mode.open) as db:
        ids = [job for job, res in db.results if res.test_outcome == TestOutcome.SURVIVED]
    with sqlite3.connect(session) as con:
        con.executemany("DELETE FROM work_results WHERE job_id = ?", [(i,) for i in ids])
    return len(ids)


def summarise(name: str, target: dict, session: Path, seconds: float) -> dict:
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome
    killed, timeouts, survivors, pending = 0, 0, [], 0
    with use_db(str(session), WorkDB.Mode.open) as db:
        results = dict(db.results)
        for item in db.work_items:
            res = results.get(item.job_id)
            if res is None:
                pending += 1
                continue
            if res.worker_outcome == WorkerOutcome.SKIPPED:
                continue
            m = item.mutations[0]
            if res.test_outcome == TestOutcome.SURVIVED:
                survivors.append({"line": m.start_pos[0], "operator": m.operator_name,
                                  "occurrence": m.occurrence, "diff": res.diff or ""})
            else:
                killed += 1
                timeouts += res.output == "timeout"
    tested = killed + len(survivors)
    return {"target": name, "module": target["module"],
            "functions": target.get("functions", []), "tests": target["tests"],
            "mutants": tested, "killed": killed, "killed_by_timeout": timeouts,
            "survived": len(survivors), "pending": pending,
            "kill_rate": killed / tested if tested else None, "wall_time_s": seconds,
            "survivors": sorted(survivors, key=lambda s: s["line"])}


def markdown(report: dict) -> str:
    rate = report["kill_rate"]
    lines = [f"# Mutation testing: {report['target']}", "",
             f"- module: `{report['module']}`" + (
                 f" (definitions: {', '.join(report['functions'])})"
                 if report["functions"] else ""),
             f"- tests: {', '.join(report['tests'])}",
             f"- mutants tested: {report['mutants']}, killed {report['killed']} "
             f"(of them by timeout {report['killed_by_timeout']}), survived "
             f"{report['survived']}, pending {report['pending']}",
             f"- kill rate: {rate:.1%}" if rate is not None else "- kill rate: none tested",
             f"- wall time: {report['wall_time_s'] / 60:.1f} min", "", "## Survivors", ""]
    for s in report["survivors"]:
        lines += [f"### line {s['line']}: {s['operator']} #{s['occurrence']}", "",
                  "```diff", s["diff"].strip(), "```", ""]
    if not report["survivors"]:
        lines.append("None.")
    return "\n".join(lines) + "\n"


def run(name: str, out: Path, fresh: bool, sample: int | None = None, seed: int = 1,
        retest: bool = False) -> dict:
    sys.path.insert(0, str(ROOT))
    from climbot.runtime.store import atomic_write_json, atomic_write_text
    target = targets()[name]
    work = out / name
    tree, session = work / "tree", work / "session.sqlite"
    if fresh and work.exists():
        shutil.rmtree(work)
    cr = [sys.executable, "-m", "cosmic_ray.cli"]
    env = dict(os.environ, PYTHONPATH=str(tree.resolve()), CLIMBOT_BACKEND="sx",
               CLIMBOT_CACHE=tempfile.mkdtemp(prefix="climbot-mutation-"))
    if not session.exists():
        if tree.exists():
            shutil.rmtree(tree)
        tree.mkdir(parents=True)
        copy_tree(tree)
        shutil.copy2(tree / target["module"], work / "pristine.py")
        (work / "cosmic-ray.toml").write_text(config_text(target, sys.executable))
        subprocess.run(cr + ["init", str((work / "cosmic-ray.toml").resolve()),
                             str(session.resolve())], cwd=tree, env=env, check=True)
        ranges = (definition_lines((tree / target["module"]).read_text(), target["functions"])
                  if target.get("functions") else None)
        counts = select(session, ranges, options().get("skip_operators", []), sample, seed)
        print(f"{name}: mutants skipped: " + ", ".join(f"{v} {k}" for k, v in counts.items()))
    elif retest:
        shutil.rmtree(tree / "tests")
        shutil.copytree(ROOT / "tests", tree / "tests",
                        ignore=shutil.ignore_patterns("__pycache__"))
        print(f"{name}: {requeue_survivors(session)} survivors to test again")
    # a run killed mid-mutant leaves its mutant in the tree: start from the module as it was
    shutil.copy2(work / "pristine.py", tree / target["module"])
    baseline = subprocess.run(
        [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
         *target["tests"]], cwd=tree, env=env, capture_output=True, text=True)
    if baseline.returncode != 0:
        raise SystemExit(f"error: the tests of {name} fail without a mutant:\n"
                         f"{baseline.stdout[-2000:]}")
    t0 = time.perf_counter()
    run_group(cr + ["exec", str((work / "cosmic-ray.toml").resolve()), str(session.resolve())],
              cwd=tree, env=env)
    report = summarise(name, target, session, time.perf_counter() - t0)
    atomic_write_json(out / f"{name}.json", report)
    atomic_write_text(out / f"{name}.md", markdown(report))
    return report


def main(argv=None) -> int:
    known = targets()
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("target", nargs="?", help=f"one of: {', '.join(known)}")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "mutation")
    ap.add_argument("--fresh", action="store_true", help="start over, not resume")
    ap.add_argument("--sample", type=int, default=None,
                    help="test a seeded uniform sample of this many mutants (a new session)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--retest", action="store_true",
                    help="copy tests/ again and test the survivors again")
    ap.add_argument("--list", action="store_true", help="list the targets")
    args = ap.parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # so run_group cleans up
    if args.list or not args.target:
        for name, t in known.items():
            print(f"{name:15s} {t['module']}  tests: {' '.join(t['tests'])}")
        return 0
    if args.target not in known:
        print(f"error: target {args.target!r} is unknown: use one of {', '.join(known)}",
              file=sys.stderr)
        return 2
    if args.sample is not None and args.sample < 1:
        print(f"error: --sample {args.sample} is invalid: use a positive count",
              file=sys.stderr)
        return 2
    report = run(args.target, args.out, args.fresh, args.sample, args.seed, args.retest)
    rate = report["kill_rate"]
    print(f"{args.target}: {report['killed']}/{report['mutants']} killed"
          + (f" ({rate:.1%})" if rate is not None else "")
          + f", {report['survived']} survived; see {args.out / (args.target + '.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
