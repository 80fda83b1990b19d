"""Sweeps over truss geometry: one cycle optimisation per (W, h, H) point.

Each point is a plain-data task.  A worker builds (or reuses, per process)
the cycle NLP for the robot.  The truss enters through p, so one build serves
every point.  It then solves the point's schedules and returns a record.
Records are written when they arrive, with atomic writes, as
`DIR/records/<key>.json`.  The key hashes the point's inputs, the options and
the code version.  The point's MODEL.md files go to `DIR/points/<key>/`.
`DIR/sweep.csv` is rewritten from the records after each point, in point
order, so an interrupted sweep resumes by loading what exists.  A finished
sweep's CSV does not depend on the interruption or on the worker count.

Failures are data.  An unreachable geometry, a point whose solves all fail,
and a point over its wall-clock limit are each recorded with the reason, and
the sweep goes on.

Executors: a local process pool (default; BLAS threads at 1 per worker), or an
existing Dask distributed cluster (`scheduler="tcp://host:port"`).  Both
dispatch one point at a time, because solve times vary between points.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from climbot.closure import UnreachableError
from climbot.files import atomic_write_json, atomic_write_text
from climbot.gait import PAPER_PASSIVE, BoundaryError, boundary_configurations, paper_gait
from climbot.kinematics import EFFORTS
from climbot.params import Params, Truss, params_from_dict, params_to_dict

from .search import CODE_VERSION, schedule_label, schedules_for
from .step import OCPOptions, gait_problem

SCHEDULES = ("search", "paper")
CSV_COLUMNS = ["W", "h", "H", "status", "reason", "schedule", "J", "work",
               *[f"peak_{n}" for n in EFFORTS], "iterations", "warm_start", "solve_time_s",
               "key"]


def parse_axis(name: str, text: str) -> list[float]:
    """Values of one sweep axis: "START:STOP:NUM" (inclusive, NUM >= 1) or "a,b,c" (m).

    Raises:
        ValueError: naming the axis, the text and the two accepted forms.
    """
    form = f"--{name} {text!r} is invalid: use START:STOP:NUM (e.g. 0.36:0.44:5) or a " \
           f"comma-separated list (e.g. 0.38,0.4)"
    try:
        if ":" in text:
            start, stop, num = text.split(":")
            n = int(num)
            if n < 1:
                raise ValueError
            values = list(np.linspace(float(start), float(stop), n)) if n > 1 \
                else [float(start)]
        else:
            values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ValueError(form) from None
    if not values or not all(np.isfinite(values)) or min(values) <= 0:
        raise ValueError(form + "; every value must be a positive number")
    return [round(float(v), 12) for v in values]


@dataclass(frozen=True)
class SweepOptions:
    """Options of a sweep.

    Attributes:
        ocp: the OCP options passed through (N, design space, ...).
        schedules: "search" (the 32 schedules and the relaxation, as `optimise`)
            or "paper" (the paper's schedule only: one solve per point).
        point_time_limit: wall seconds per point; solves stop there (IPOPT's
            max_wall_time), and the point is recorded as "timeout".
    """

    ocp: OCPOptions = OCPOptions()
    schedules: str = "search"
    point_time_limit: float = 1800.0

    def __post_init__(self):
        if self.schedules not in SCHEDULES:
            raise ValueError(f"schedules = {self.schedules!r} is invalid: use one of "
                             f"{', '.join(SCHEDULES)}")
        if not (self.point_time_limit > 0):
            raise ValueError(f"point_time_limit = {self.point_time_limit!r} s must be > 0")


def point_key(params: Params, opts: SweepOptions) -> str:
    blob = json.dumps({"params": params_to_dict(params), "ocp": asdict(opts.ocp),
                       "schedules": opts.schedules, "code": CODE_VERSION}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def solve_point(task: dict) -> dict:
    """Worker: one point from plain data; returns its record (never raises on failure)."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    params = params_from_dict(task["params"])
    sweep = SweepOptions(OCPOptions(**task["ocp"]), task["schedules"], task["time_limit"])
    t = params.truss
    record = {"W": t.W, "h": t.h, "H": t.H, "key": task["key"], "status": "", "reason": "",
              "schedule": "", "J": None, "work": None, "solve_time_s": 0.0,
              **{f"peak_{n}": None for n in EFFORTS}}
    t0 = time.perf_counter()
    try:
        boundary_configurations(params)
    except (UnreachableError, BoundaryError) as exc:
        return {**record, "status": "unreachable", "reason": str(exc)}
    problem = _problem(params, sweep)
    gait = paper_gait(params)
    warm = _load_warm(task)
    iterations = 0
    if sweep.schedules == "paper":
        schedules = [tuple(PAPER_PASSIVE)]
        x0 = warm
        seed_x = None
    else:
        relax = problem.solve(("",) * 5, params, warm)
        iterations += relax.iterations
        x0 = relax.x if relax.valid else None
        seed_x = x0
        schedules = schedules_for((1, 2, 3, 4, 5), "paper", gait)
    record["warm_start"] = task.get("warm_from") or ""
    best, statuses = None, []
    for sched in schedules:
        if time.perf_counter() - t0 > sweep.point_time_limit:
            return {**record, "status": "timeout", "solve_time_s": time.perf_counter() - t0,
                    "reason": f"over the {sweep.point_time_limit:g} s limit after "
                              f"{len(statuses)} of {len(schedules)} schedules"}
        res = problem.solve(sched, params, x0)
        iterations += res.iterations
        statuses.append(res.status)
        if res.valid and (best is None or res.cost < best.cost):
            best = res
    elapsed = time.perf_counter() - t0
    record["iterations"] = iterations
    if best is None:
        status = "timeout" if "Maximum_WallTime_Exceeded" in statuses else "failed"
        return {**record, "status": status, "solve_time_s": elapsed,
                "reason": "no valid solve: " + ", ".join(sorted(set(statuses)))}
    from climbot.reports import run_summary, write_run
    summary = run_summary(best.trajectory, params, "sweep", {"best": best.stats(),
                                                              "schedule": list(best.passive)})
    folder = Path(task["out"]) / "points" / task["key"]
    write_run(folder, best.trajectory, summary)
    _save_warm(folder, seed_x if seed_x is not None else best.x)
    peaks = summary["cycle"]["peak_abs"]
    return {**record, "status": "ok", "schedule": schedule_label(best.passive),
            "J": summary["cycle"]["J"], "work": summary["cycle"]["work"],
            "solve_time_s": elapsed, **{f"peak_{n}": peaks[n] for n in EFFORTS}}


def _problem(params: Params, sweep: SweepOptions):
    """The cycle problem of a sweep (cached per process; the truss is not in the key)."""
    ocp = replace(sweep.ocp, ipopt=tuple(sweep.ocp.ipopt) + (
        ("ipopt.max_wall_time", float(sweep.point_time_limit)),))
    return gait_problem(params, (1, 2, 3, 4, 5), ocp)


def _save_warm(folder: Path, x: np.ndarray) -> None:
    """The decision vector a neighbour can start from (atomic write)."""
    tmp = folder / ".warm.npy.tmp"
    with open(tmp, "wb") as fh:
        np.save(fh, x)
    os.replace(tmp, folder / "warm.npy")


def _load_warm(task: dict):
    if not task.get("warm_from"):
        return None
    path = Path(task["out"]) / "points" / task["warm_from"] / "warm.npy"
    return np.load(path) if path.is_file() else None


def waves(shape: tuple[int, ...]) -> tuple[list[list[int]], dict[int, int | None]]:
    """Continuation order over a grid of `shape`: waves of flat indices by Chebyshev
    distance from the centre, and for each point its warm-start neighbour (the nearest
    point of an earlier wave, ties to the lowest index; None for the centre)."""
    cells = list(itertools.product(*[range(n) for n in shape]))
    centre = tuple((n - 1) // 2 for n in shape)
    dist = [max(abs(a - b) for a, b in zip(c, centre)) for c in cells]
    order = [[i for i, d in enumerate(dist) if d == k] for k in range(max(dist) + 1)]
    neighbour: dict[int, int | None] = {}
    for k, wave in enumerate(order):
        earlier = [i for w in order[:k] for i in w]
        for i in wave:
            neighbour[i] = None if not earlier else min(
                earlier, key=lambda j: (max(abs(a - b) for a, b in zip(cells[i], cells[j])), j))
    return order, neighbour


def sweep_csv(records: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in records:
        w.writerow({c: ("" if r.get(c) is None else
                        repr(r[c]) if isinstance(r.get(c), float) else r.get(c))
                    for c in CSV_COLUMNS})
    return buf.getvalue()


def run_sweep(base: Params, Ws, hs, Hs, opts: SweepOptions, out: Path, workers: int = 1,
              scheduler: str | None = None, overwrite: bool = False,
              progress=True, continuation: bool = False) -> list[dict]:
    """Solve every (W, h, H) point not yet recorded; return the records in point order.

    With `continuation`, points are solved in waves outward from the grid's centre, each
    warm-started from its nearest point of an earlier wave (`waves`); the neighbour is
    fixed by the grid, not by timing, so results do not depend on the worker count.
    It is off by default: measured in scripts/bench_sweep.py it saves 2 % of the
    iterations, and the waves cost more parallelism than that.
    The CSV has a stable row order (W, then h, then H).
    """
    out = Path(out)
    (out / "records").mkdir(parents=True, exist_ok=True)
    stream = sys.stderr if progress is True else (progress or None)
    points = [replace(base, truss=Truss(W=W, h=h, H=H))
              for W, h, H in itertools.product(Ws, hs, Hs)]
    keys = [point_key(p, opts) for p in points]
    order, neighbour = waves((len(Ws), len(hs), len(Hs))) if continuation else (
        [list(range(len(points)))], {i: None for i in range(len(points))})
    records: dict[str, dict] = {}
    todo_waves = []
    for wave in order:
        todo_waves.append([])
        for i in wave:
            key = keys[i]
            path = out / "records" / f"{key}.json"
            if path.is_file() and not overwrite:
                records[key] = json.loads(path.read_text())
                continue
            n = neighbour[i]
            todo_waves[-1].append({
                "params": params_to_dict(points[i]), "ocp": asdict(opts.ocp),
                "schedules": opts.schedules, "time_limit": opts.point_time_limit,
                "key": key, "out": str(out), "warm_from": None if n is None else keys[n]})
    todo = [t for w in todo_waves for t in w]
    t_start = time.perf_counter()

    def say(msg):
        if stream is not None:
            print(msg, file=stream, flush=True)

    if len(todo) < len(points):
        say(f"sweep: {len(points) - len(todo)} of {len(points)} points loaded from {out}")

    def arrived(record, done):
        records[record["key"]] = record
        atomic_write_json(out / "records" / f"{record['key']}.json", record)
        atomic_write_text(out / "sweep.csv", sweep_csv([records[k] for k in keys
                                                        if k in records]))
        elapsed = time.perf_counter() - t_start
        eta = elapsed / done * (len(todo) - done)
        bar = "#" * int(20 * done / len(todo))
        say(f"[{bar:20s}] {done}/{len(todo)} W={record['W']:.3f} h={record['h']:.3f} "
            f"H={record['H']:.3f}: {record['status']}"
            + (f", J = {record['J']:.4f} ({record['schedule']})" if record["J"] else
               f" ({record['reason'][:80]})") + f"; ETA {eta:.0f} s")

    done = 0
    if scheduler:
        from distributed import Client
        from distributed import as_completed as dask_completed
        with Client(scheduler) as client:
            for wave in todo_waves:
                futures = [client.submit(solve_point, t, pure=False) for t in wave]
                for fut in dask_completed(futures):
                    done += 1
                    arrived(fut.result(), done)
    elif workers <= 1 or len(todo) <= 1:
        for task in todo:
            done += 1
            arrived(solve_point(task), done)
    else:
        _problem(base, opts)  # built before the fork, so every worker inherits it
        pool = ProcessPoolExecutor(max_workers=workers)
        try:
            for wave in todo_waves:
                futures = [pool.submit(solve_point, t) for t in wave]
                for fut in as_completed(futures):
                    done += 1
                    arrived(fut.result(), done)
        except KeyboardInterrupt:  # stop at once; what landed stays, a rerun resumes
            for proc in list(getattr(pool, "_processes", {}).values()):
                proc.terminate()  # a worker mid-solve would otherwise finish its queue
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown()
    ordered = [records[k] for k in keys]
    atomic_write_text(out / "sweep.csv", sweep_csv(ordered))
    return ordered
