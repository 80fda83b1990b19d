"""Sweeps over any scenario value: one optimisation per point of a grid.

An axis is a scenario key (`truss.W`, `robot.m_piston`, `limits.d_max`,
`collision.clearance`, ...) with its values.  Each point is a plain-data
task: the base scenario and the point's values.  A worker builds (or reuses,
per process) the gait's NLP.  The robot, its limits, the truss and the
collision gaps all enter through p and the bounds, so one build serves every
point, on a robot-parameter axis as on a truss axis.  Each point runs the
search policy of `climbot optimise` (`ocp.search.run_search`) and returns a
record.  Records are written when they arrive, with atomic writes, as
`DIR/records/<key>.json`.  The key hashes the point's scenario, the options
and the code (`ocp.search.code_digest`).  The point's MODEL.md files go to
`DIR/points/<key>/`.  `DIR/sweep.csv` is rewritten from the records after
each point, in point order, so an interrupted sweep resumes by loading what
exists.  A finished sweep's CSV does not depend on the interruption or on
the worker count.

Failures are data.  An unreachable geometry, a point whose solves all fail,
and a point over its wall-clock limit are each recorded with the reason, and
the sweep goes on.

Executors: a local process pool (default; BLAS threads at 1 per worker), or an
existing Dask distributed cluster (`scheduler="tcp://host:port"`).  Both
dispatch one point at a time, because solve times vary between points.
"""

from __future__ import annotations

import collections
import csv
import hashlib
import io
import itertools
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from climbot.closure import UnreachableError
from climbot.files import atomic_write_json, atomic_write_text, set_aside
from climbot.gait import PAPER_PASSIVE, BoundaryError, boundary_configurations
from climbot.kinematics import EFFORTS
from climbot.scenario import Scenario, ScenarioError, check, scenario_to_dict

from .pool import run_parallel
from .search import code_digest, run_search, schedule_label
from .step import OCPOptions, gait_problem

SCHEDULES = ("search", "paper")
RESULT_COLUMNS = ["status", "reason", "schedule", "J", "work",
                  *[f"peak_{n}" for n in EFFORTS], "iterations", "solves", "warm_start",
                  "solve_time_s", "key"]


def parse_vary(text: str) -> tuple[str, list[float]]:
    """`section.key=AXIS` of --vary, e.g. robot.m_piston=1:3:5 or limits.d_max=0.08,0.1."""
    name, sep, axis = text.partition("=")
    if not sep or "." not in name:
        raise ScenarioError(f"--vary {text!r} is invalid: write SECTION.KEY=AXIS, e.g. "
                            f"robot.m_piston=1:3:5 or limits.d_max=0.08,0.1,0.12")
    return name.strip(), parse_axis(name.strip(), axis)


def parse_axis(name: str, text: str) -> list[float]:
    """Values of one sweep axis: "START:STOP:NUM" (inclusive, NUM >= 1) or "a,b,c".

    Raises:
        ValueError: naming the axis, the text and the two accepted forms.
    """
    form = f"--{name} {text!r} is invalid: use START:STOP:NUM (e.g. 0.36:0.44:5) or a " \
           f"comma-separated list (e.g. 0.38,0.4)"
    if ":" not in text and text.strip() and any(not v.strip() for v in text.split(",")):
        raise ScenarioError(f"--{name} {text!r} has an empty item: give values separated by "
                            f"single commas, e.g. 0.38,0.4")
    try:
        if ":" in text:
            start, stop, num = text.split(":")
            n = int(num)
            if n < 1:
                raise ValueError
            values = list(np.linspace(float(start), float(stop), n)) if n > 1 \
                else [float(start)]
        else:
            values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ScenarioError(form) from None
    if not values or not all(np.isfinite(values)) or min(values) <= 0:
        raise ScenarioError(form + "; every value must be a positive number")
    values = [round(float(v), 12) for v in values]
    twice = sorted(v for v, n in collections.Counter(values).items() if n > 1)
    if twice:
        raise ScenarioError(f"--{name} {text!r} gives {', '.join(f'{v:g}' for v in twice)} "
                            f"twice: give each value once")
    return values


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


def point_key(scenario: Scenario, opts: SweepOptions) -> str:
    blob = json.dumps({"scenario": scenario_to_dict(scenario), "ocp": asdict(opts.ocp),
                       "schedules": opts.schedules, "code": code_digest()}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _ocp(scenario: Scenario, sweep: SweepOptions) -> OCPOptions:
    o = scenario.options
    return replace(sweep.ocp, N=o.N, design_space=o.design_space,
                   singularity_margin=o.singularity_margin,
                   ipopt=tuple(sweep.ocp.ipopt) + (
                       ("ipopt.max_wall_time", float(sweep.point_time_limit)),))


def solve_point(task: dict) -> dict:
    """Worker: one point from plain data; returns its record (never raises on failure)."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    scenario, sweep = task["scenario"], task["sweep"]
    record = {**task["values"], "key": task["key"], "status": "", "reason": "",
              "schedule": "", "J": None, "work": None, "solve_time_s": 0.0, "solves": 0,
              **{f"peak_{n}": None for n in EFFORTS}}
    t0 = time.perf_counter()
    params = scenario.params
    try:
        check(scenario)
        gait = scenario.climb()
        boundary_configurations(params, gait)
    except (UnreachableError, BoundaryError, ScenarioError) as exc:
        return {**record, "status": "unreachable", "reason": str(exc)}
    opts = _ocp(scenario, sweep)
    fixed = (tuple(PAPER_PASSIVE) * gait.cycles) if sweep.schedules == "paper" else None
    found = run_search(params, gait, opts, (0, len(gait.steps) - 1), None, 1, fixed=fixed,
                       progress=False, seed=_load_warm(task))
    elapsed = time.perf_counter() - t0
    record["warm_start"] = task.get("warm_from") or ""
    record["iterations"] = sum(c["iterations"] for c in found["candidates"]) + (
        found["relaxation"]["iterations"] if found["relaxation"] else 0)
    record["solves"] = found["solves"]
    best = found["best"]
    statuses = [c["status"] for c in found["candidates"]]
    if best is None:
        status = "timeout" if "Maximum_WallTime_Exceeded" in statuses else "failed"
        return {**record, "status": status, "solve_time_s": elapsed,
                "reason": "no valid solve: " + ", ".join(sorted(set(statuses)))}
    from climbot.reports import run_summary, write_run
    traj = found["best_trajectory"]
    summary = run_summary(traj, params, "sweep", {"best": best, "schedule": best["schedule"]})
    folder = Path(task["out"]) / "points" / task["key"]
    write_run(folder, traj, summary)
    _save_warm(folder, found["seed_x"])
    peaks = summary["cycle"]["peak_abs"]
    return {**record, "status": "ok", "schedule": schedule_label(best["schedule"]),
            "J": summary["cycle"]["J"], "work": summary["cycle"]["work"],
            "solve_time_s": elapsed, **{f"peak_{n}": peaks[n] for n in EFFORTS}}


def _load_record(path: Path, warn) -> dict | None:
    """A point's record, or None: missing, a timeout (not final), or unreadable (then set
    aside as `*.corrupt`, with a warning naming it)."""
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
        if not isinstance(record, dict) or "status" not in record:
            raise ValueError("no status")
    except (OSError, ValueError) as exc:
        set_aside(path)
        warn(f"sweep: record {path} could not be read ({exc}); set aside as "
             f"{path.name}.corrupt, solving the point again")
        return None
    return None if record["status"] == "timeout" else record


def _save_warm(folder: Path, x) -> None:
    """The decision vector a neighbour can start from (atomic write)."""
    if x is None:
        return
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


def connect(scheduler: str, timeout: float = 10.0):
    """A Dask client of the scheduler at `scheduler` (tcp://host:port).

    Raises:
        ScenarioError: `distributed` is not installed (with the install command), or the
            scheduler does not answer within `timeout` seconds.
    """
    try:
        from distributed import Client
    except ImportError:
        raise ScenarioError("--scheduler needs Dask's distributed package: pip install "
                            "distributed (or run without --scheduler on a local pool)") from None
    try:
        return Client(scheduler, timeout=f"{timeout}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise ScenarioError(f"--scheduler {scheduler}: no Dask scheduler answered within "
                            f"{timeout:g} s ({type(exc).__name__}); give the address of a "
                            f"running one, tcp://host:port") from None


def sweep_csv(records: list[dict], axes: list[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, axes + RESULT_COLUMNS, lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for r in records:
        w.writerow({c: ("" if r.get(c) is None else
                        repr(r[c]) if isinstance(r.get(c), float) else r.get(c))
                    for c in axes + RESULT_COLUMNS})
    return buf.getvalue()


def run_sweep(base: Scenario, axes: dict, opts: SweepOptions, out: Path, workers: int = 1,
              scheduler: str | None = None, overwrite: bool = False,
              progress=True, continuation: bool = False) -> list[dict]:
    """Solve every point of the grid not yet recorded; return the records in point order.

    Args:
        base: the scenario every point starts from.
        scheduler: a Dask scheduler's address (tcp://host:port), a connected
            distributed.Client, or None for the local pool.
        axes: scenario key ("truss.W", "robot.m_piston", ...) -> values, in grid order.

    With `continuation`, points are solved in waves outward from the grid's centre, each
    warm-started from its nearest point of an earlier wave (`waves`); the neighbour is
    fixed by the grid, not by timing, so results do not depend on the worker count.
    It is off by default: measured in scripts/bench_sweep.py it saves 2 % of the
    iterations, and the waves cost more parallelism than that.
    The CSV has a stable row order (the first axis slowest).

    Raises:
        ScenarioError: an axis names an unknown key or a value is invalid there
            (checked for every point before any solve).
    """
    out = Path(out)
    stream = sys.stderr if progress is True else (progress or None)
    names = list(axes)
    grid = [dict(zip(names, vals)) for vals in itertools.product(*axes.values())]
    points = [base.with_values(values, reach=False) for values in grid]  # bad keys: at once
    keys = [point_key(p, opts) for p in points]
    client = connect(scheduler) if isinstance(scheduler, str) else scheduler  # before writing
    (out / "records").mkdir(parents=True, exist_ok=True)
    order, neighbour = waves(tuple(len(v) for v in axes.values())) if continuation else (
        [list(range(len(points)))], {i: None for i in range(len(points))})
    records: dict[str, dict] = {}
    todo_waves = []

    def say(msg):
        if stream is not None:
            print(msg, file=stream, flush=True)

    for wave in order:
        todo_waves.append([])
        for i in wave:
            key = keys[i]
            path = out / "records" / f"{key}.json"
            record = None if overwrite else _load_record(path, say)
            if record is not None:
                records[key] = record
                continue
            n = neighbour[i]
            todo_waves[-1].append({
                "scenario": points[i], "values": grid[i], "sweep": opts, "key": key,
                "out": str(out), "warm_from": None if n is None else keys[n]})
    todo = [t for w in todo_waves for t in w]
    t_start = time.perf_counter()

    if len(todo) < len(points):
        say(f"sweep: {len(points) - len(todo)} of {len(points)} points loaded from {out}")

    def arrived(record, done):
        records[record["key"]] = record
        atomic_write_json(out / "records" / f"{record['key']}.json", record)
        atomic_write_text(out / "sweep.csv", sweep_csv([records[k] for k in keys
                                                        if k in records], names))
        elapsed = time.perf_counter() - t_start
        eta = elapsed / done * (len(todo) - done)
        bar = "#" * int(20 * done / len(todo))
        where = " ".join(f"{n}={record[n]:g}" for n in names)
        say(f"[{bar:20s}] {done}/{len(todo)} {where}: {record['status']}"
            + (f", J = {record['J']:.4f} ({record['schedule']})" if record["J"] else
               f" ({record['reason'][:80]})") + f"; ETA {eta:.0f} s")

    done = 0
    if scheduler:
        from distributed import as_completed as dask_completed
        with client:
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
        try:  # built before the fork, so every worker inherits it
            gait = base.climb()
            gait_problem(gait, 0, len(gait.steps) - 1, _ocp(base, opts), base.params.collision)
        except ScenarioError:
            pass  # the base point itself may be unreachable; its record will say so
        for wave in todo_waves:
            for _, record in run_parallel(solve_point, wave, workers):
                done += 1
                arrived(record, done)
    ordered = [records[k] for k in keys]
    atomic_write_text(out / "sweep.csv", sweep_csv(ordered, names))
    return ordered
