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
and the code (`climbot.runtime.store.code_digest`).  The point's docs/model.md files go to
`DIR/points/<key>/`.  `DIR/sweep.csv` is rewritten from the records after
each point, in point order, so an interrupted sweep resumes by loading what
exists.  A finished sweep's CSV does not depend on the interruption or on
the worker count.

Failures are data.  An unreachable geometry, a point whose solves all fail,
and a point over its wall-clock limit are each recorded with the reason, and
the sweep goes on.

A sweep can also fly one trajectory file in closed loop at every point
(`SweepOptions.track`, `climbot sweep --track FILE`): the scenario values
are then the *plant's* (e.g. robot.m_piston, the controller keeping the
file's model), `track.payload` is an axis of the unknown payload (kg), and
each record says whether the climb succeeded, with its tracking errors,
peaks and reactions (`TRACK_COLUMNS`).  Same keys, records and resume.

Executors: a local process pool (default; BLAS threads at 1 per worker), or an
existing Dask distributed cluster (`scheduler="tcp://host:port"`).  Both
dispatch one point at a time, because solve times vary between points.
"""

from __future__ import annotations

import collections
import csv
import io
import itertools
import math
import os
import time
import uuid
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from climbot.gait.boundary import BoundaryError, boundary_configurations
from climbot.gait.schedules import PAPER_PASSIVE, schedule_label
from climbot.io.markdown import value_text
from climbot.model.closure import UnreachableError
from climbot.model.density import follow_lengths
from climbot.model.kinematics import EFFORTS
from climbot.runtime.caps import check_count
from climbot.runtime.errors import InputError
from climbot.runtime.pool import THREAD_VARIABLES, connect, run_parallel
from climbot.runtime.progress import Progress
from climbot.runtime.store import (UNREADABLE, RecordStore, atomic_save_npy, atomic_write_text,
                                   content_key, record_key, set_aside)
from climbot.scenario import Scenario, ScenarioError, check, scenario_to_dict
from ocp.problem import OCPOptions, gait_problem
from ocp.refine import trusted_refined
from ocp.search import run_search

SCHEDULES = ("search", "paper")
RESULT_COLUMNS = ["status", "reason", "schedule", "J", "work",
                  *[f"peak_{n}" for n in EFFORTS], "iterations", "solves", "warm_start",
                  "solve_time_s", "key"]


TRACK_COLUMNS = ["status", "reason", "targets_reached", "gripper_rms_m", "gripper_max_m",
                 "largest_reaction_N", "peak_over_limit", "saturated_s", "J",
                 "solve_time_s", "key"]
"""The record columns of a tracking sweep (status: climbed, missed_grasp, diverged)."""
TRACK_AXES = ("track.payload", "track.controller")
"""Axes of a tracking sweep that are not scenario values: the unknown payload (kg) and the
controller (`climbot.sim.track.with_controller`'s specs, e.g. adaptive,mpc+estimate)."""


def parse_vary(text: str) -> tuple[str, list[float]]:
    """`section.key=AXIS` of --vary, e.g. robot.m_piston=1:3:5 or limits.d_max=0.08,0.1."""
    name, sep, axis = text.partition("=")
    if not sep or "." not in name:
        raise ScenarioError(f"--vary {text!r} is invalid: write SECTION.KEY=AXIS, e.g. "
                            f"robot.m_piston=1:3:5 or limits.d_max=0.08,0.1,0.12")
    if name.strip() == "track.controller":
        return name.strip(), parse_controllers(axis)
    return name.strip(), parse_axis(name.strip(), axis,
                                    allow_zero=name.strip() in TRACK_AXES)


def parse_controllers(text: str) -> list[str]:
    """The controller axis of --vary track.controller=a,b,...: each a spec of
    `climbot.sim.track.with_controller`, given once."""
    from climbot.sim.track import TrackOptions, with_controller
    specs = [v.strip() for v in text.split(",")]
    for spec in specs:
        try:
            with_controller(TrackOptions(), spec)
        except InputError as exc:
            raise ScenarioError(f"--vary track.controller={text!r}: {exc}") from None
    twice = sorted(v for v, n in collections.Counter(specs).items() if n > 1)
    if twice:
        raise ScenarioError(f"--vary track.controller={text!r} gives {', '.join(twice)} "
                            f"twice: give each controller once")
    return specs


def parse_axis(name: str, text: str, allow_zero: bool = False) -> list[float]:
    """Values of one sweep axis: "START:STOP:NUM" (inclusive, NUM >= 1) or "a,b,c";
    positive, or (allow_zero) non-negative.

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
        else:
            n = 0
    except ValueError:
        raise ScenarioError(form) from None
    check_count("axis values", n, None, f"--{name} {text!r}", large=True)  # before any array
    try:
        if ":" in text:
            values = list(np.linspace(float(start), float(stop), n)) if n > 1 \
                else [float(start)]
        else:
            values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ScenarioError(form) from None
    if not values or not all(np.isfinite(values)) or min(values) < 0 or (
            min(values) == 0 and not allow_zero):
        raise ScenarioError(form + "; every value must be a " + (
            "number >= 0" if allow_zero else "positive number"))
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
        schedules: "search" (the neighbourhood search of `optimise`, `ocp.search`: the
            relaxation, its rounding and one-step flips while they gain: 7 to 15
            solves per point on the paper's cycle) or "paper" (the paper's schedule
            only: one solve per point).
        point_time_limit: wall seconds per point; solves stop there (IPOPT's
            max_wall_time), and the point is recorded as "timeout".
        track: fly this trajectory at every point instead of optimising (None).
        masses: "fixed", or "follow": each point's masses and inertias follow its lengths
            from the base scenario's robot by `climbot.model.density` (as `climbot design`'s).
    """

    ocp: OCPOptions = OCPOptions()
    schedules: str = "search"
    point_time_limit: float = 1800.0
    track: "TrackSweep | None" = None
    masses: str = "fixed"

    def __post_init__(self):
        if self.schedules not in SCHEDULES:
            raise InputError(f"schedules = {self.schedules!r} is invalid: use one of "
                             f"{', '.join(SCHEDULES)}", "schedules")
        if self.masses not in ("fixed", "follow"):
            raise InputError(f"masses = {self.masses!r} is invalid: use fixed or follow",
                             "masses")
        if not (isinstance(self.point_time_limit, (int, float))
                and math.isfinite(self.point_time_limit) and self.point_time_limit > 0):
            raise InputError(f"point_time_limit = {self.point_time_limit!r} s is invalid: "
                             f"give wall seconds > 0, e.g. 1800", "point_time_limit")


@dataclass(frozen=True)
class TrackSweep:
    """What a tracking sweep flies: a trajectory file (its text's digest in every key),
    its model's parameters (from the summary.json beside it) and the tracking options."""

    trajectory: str
    digest: str
    model: object
    options: object

    @classmethod
    def of(cls, path, options) -> "TrackSweep":
        from climbot.sim.track import check_periods
        from climbot.sim.verify import flight_input
        path = Path(path)
        given = flight_input(path)  # a malformed or foreign file fails here
        check_periods(given.trajectory, options)
        model = given.model
        blob = path.read_bytes()
        if path.with_name("summary.json").is_file():
            blob += path.with_name("summary.json").read_bytes()
        return cls(str(path.resolve()), content_key(blob), model, options)


def point_key(scenario: Scenario, opts: SweepOptions, values: dict | None = None) -> str:
    if opts.track is not None:
        t = opts.track
        return record_key("tracked point", scenario=scenario_to_dict(scenario),
                          trajectory=t.digest, track=repr(t.options), values=values or {})
    return record_key("sweep point", scenario=scenario_to_dict(scenario), ocp=asdict(opts.ocp),
                      schedules=opts.schedules)


def _ocp(scenario: Scenario, sweep: SweepOptions) -> OCPOptions:
    return OCPOptions.of(scenario.options, sweep.ocp, ipopt=tuple(sweep.ocp.ipopt) + (
        ("ipopt.max_wall_time", float(sweep.point_time_limit)),))


def solve_point(task: dict) -> dict:
    """Worker: one point from plain data; returns its record (never raises on failure)."""
    for var in THREAD_VARIABLES:  # a Dask worker's process: 1 unless its owner chose
        os.environ.setdefault(var, "1")
    scenario, sweep = task["scenario"], task["sweep"]
    if sweep.track is not None:
        return track_point(task)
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
    record["iterations"] = sum(c["iterations"] for c in found.candidates) + (
        found.relaxation["iterations"] if found.relaxation else 0)
    record["solves"] = found.solves
    best = found.best
    statuses = [c["status"] for c in found.candidates]
    if best is None:
        status = "timeout" if "Maximum_WallTime_Exceeded" in statuses else "failed"
        return {**record, "status": status, "solve_time_s": elapsed,
                "reason": "no valid solve: " + ", ".join(sorted(set(statuses)))}
    from climbot.io.reports import run_summary, write_run
    pick, refined = trusted_refined(found, params, gait, opts, (0, len(gait.steps) - 1))
    elapsed = time.perf_counter() - t0  # the refinement included: the point's own time
    if pick.record is None:
        why = (f"limbs overlap between the samples ({pick.crossing[0]['label']}: smallest "
               f"limb-limb distance {pick.crossing[0]['min_limb_limb_m']:.4f} m)"
               if not pick.unresolved else
               f"not resolved between the samples ({pick.unresolved[0]['label']}: "
               f"{pick.unresolved[0]['line']}; refined: {refined.reason})")
        return {**record, "status": "unresolved" if pick.unresolved else "crossing",
                "solve_time_s": elapsed, "reason": f"no valid schedule to write: {why}"}
    best, traj = pick.record, pick.trajectory
    summary = run_summary(traj, params, "sweep", {"best": best, "schedule": best["schedule"],
                                                  "clearance": pick.clearance.as_dict(),
                                                  "resolution": pick.resolution,
                                                  **({"refinement": refined.as_dict()}
                                                     if refined is not None else {})})
    folder = Path(task["out"]) / "points" / task["key"]
    write_run(folder, traj, summary)
    _save_warm(folder, found.seed_x)
    peaks = summary["cycle"]["peak_abs"]
    return {**record, "status": "ok", "schedule": schedule_label(best["schedule"]),
            "J": summary["cycle"]["J"], "work": summary["cycle"]["work"],
            "solve_time_s": elapsed, **{f"peak_{n}": peaks[n] for n in EFFORTS}}


def track_options(t: TrackSweep, values: dict):
    """The TrackOptions of a tracked point: the sweep's, with its payload and controller
    axes' values."""
    from climbot.sim.track import with_controller
    opts = replace(t.options, payload=float(values.get("track.payload", t.options.payload)))
    if "track.controller" in values:
        opts = with_controller(opts, values["track.controller"])
    return opts


def track_point(task: dict) -> dict:
    """Worker: fly the sweep's trajectory on this point's plant; its record (never raises
    on a failed climb: that is the result)."""
    from climbot.io.files import read_trajectory
    from climbot.sim.track import track, with_payload
    t0 = time.perf_counter()
    t = task["sweep"].track
    opts = track_options(t, task["values"])
    payload = opts.payload
    record = {**task["values"], "key": task["key"], "status": "", "reason": ""}
    try:
        plant = with_payload(task["scenario"].params, payload)
        result = track(read_trajectory(Path(t.trajectory)), t.model, plant, opts,
                       source=t.trajectory)
    except InputError as exc:
        return {**record, "status": "unreachable", "reason": str(exc),
                "solve_time_s": time.perf_counter() - t0}
    summary = result.write(Path(task["out"]) / "points" / task["key"])
    tr = summary["tracking"]
    status = "climbed" if summary["climbed"] else summary["status"]
    return {**record, "status": status, "reason": summary["reason"],
            "targets_reached": tr["targets_reached"], "gripper_rms_m": tr["gripper_rms_m"],
            "gripper_max_m": tr["gripper_max_m"], "largest_reaction_N": tr["largest_reaction_N"],
            "peak_over_limit": max(tr["peak_over_limit"].values()),
            "saturated_s": sum(tr["saturated_s"].values()), "J": summary["cycle"]["J"],
            "solve_time_s": time.perf_counter() - t0}


def _check_point(record: dict, arrays) -> None:
    if "status" not in record:
        raise ValueError("no status")


def _save_warm(folder: Path, x) -> None:
    """The decision vector a neighbour can start from (atomic write)."""
    if x is not None:
        atomic_save_npy(folder / "warm.npy", x)


def _load_warm(task: dict):
    """The neighbour's decision vector, or None (none, or cut by a kill: set aside)."""
    if not task.get("warm_from"):
        return None
    path = Path(task["out"]) / "points" / task["warm_from"] / "warm.npy"
    if not path.is_file():
        return None
    try:
        return np.load(path)
    except UNREADABLE:
        set_aside(path)
        return None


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


def sweep_csv(records: list[dict], axes: list[str], columns=None) -> str:
    columns = RESULT_COLUMNS if columns is None else columns
    buf = io.StringIO()
    w = csv.DictWriter(buf, axes + columns, lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for r in records:
        w.writerow({c: ("" if r.get(c) is None else
                        repr(r[c]) if isinstance(r.get(c), float) else r.get(c))
                    for c in axes + columns})
    return buf.getvalue()


@dataclass(frozen=True)
class SweepResult:
    """A finished sweep: one record per grid point, in grid order (the first axis slowest).

    Attributes:
        records: per point its axes' values, status ("ok", "failed", "unreachable",
            "timeout", "crossing" or "unresolved": no valid schedule whose limbs keep apart
            and whose efforts produce its motion between the samples; a tracking sweep:
            "climbed" or the failure) and reason, and the
            point's measures (see RESULT_COLUMNS, TRACK_COLUMNS).
        axes: scenario key -> the values of that axis.
        tracking: whether the points flew a trajectory (`--track`) instead of optimising.
    """

    records: list
    axes: dict
    tracking: bool = False

    @property
    def good(self) -> str:
        """The status of a point that succeeded."""
        return "climbed" if self.tracking else "ok"

    @property
    def succeeded(self) -> list:
        return [r for r in self.records if r["status"] == self.good]

    @property
    def status(self) -> str:
        """"ok" when some point succeeded (a tracking sweep's failed climbs are its
        findings), else "no point solved"."""
        return "ok" if self.succeeded or self.tracking else "no point solved"

    def write(self, out: Path, pictures: bool = True) -> None:
        """sweep.csv and (pictures) maps.png; the records and points were written as they
        arrived."""
        out = Path(out)
        columns = TRACK_COLUMNS if self.tracking else RESULT_COLUMNS
        atomic_write_text(out / "sweep.csv", sweep_csv(self.records, list(self.axes), columns))
        from climbot.io.report_page import write_report_page
        if not pictures:
            write_report_page(out)
            return
        if self.tracking:
            from climbot.io.plots import plot_track_sweep
            plot_track_sweep(self.records, list(self.axes), out)
        else:
            from climbot.io.plots import plot_sweep
            plot_sweep(self.records, list(self.axes), out, schedule_label(PAPER_PASSIVE))
        write_report_page(out)


def check_grid(axes: dict, large: bool = False) -> int:
    """The number of points of the grid of `axes` ({key: values}), refused over the cap of
    `climbot.runtime.caps` unless `large`."""
    size = int(np.prod([len(v) for v in axes.values()], dtype=object))
    check_count("sweep points", size, None, "the grid (" + " x ".join(
        f"{k} {len(v)}" for k, v in axes.items()) + ")", large)
    return size


def run_sweep(base: Scenario, axes: dict, opts: SweepOptions, out: Path, workers: int = 1,
              scheduler: str | None = None, overwrite: bool = False,
              progress=True, continuation: bool = False, pictures: bool = False,
              large: bool = False) -> SweepResult:
    """Solve every point of the grid not yet recorded, and write sweep.csv (and, with
    `pictures`, maps.png).

    Args:
        base: the scenario every point starts from.
        axes: scenario key ("truss.W", "robot.m_piston", ...) -> values, in grid order.
        scheduler: a Dask scheduler's address (tcp://host:port), a connected
            distributed.Client, or None for the local pool.

    With `continuation`, points are solved in waves outward from the grid's centre, each
    warm-started from its nearest point of an earlier wave (`waves`); the neighbour is
    fixed by the grid, not by timing, so results do not depend on the worker count.
    It is off by default: measured in scripts/bench_sweep.py it saves 2 % of the
    iterations, and the waves cost more parallelism than that.

    Raises:
        ScenarioError: an axis names an unknown key or a value is invalid there
            (checked for every point before any solve).
        InputError: a grid over the cap (`check_grid`) without `large`, or, when
            tracking, a point whose robot geometry or truss is not the file's.

    Long because: the study's entry point: the problem, then one keyword per setting
    of its command; `climbot.api` offers it from a scenario.
    """
    out = Path(out)
    grid, points = grid_points(base, axes, opts, large)
    say = Progress(progress)
    names = list(axes)
    keys = [point_key(p, opts, {k: v for k, v in g.items() if k in TRACK_AXES})
            for p, g in zip(points, grid)]
    columns = RESULT_COLUMNS if opts.track is None else TRACK_COLUMNS
    client = connect(scheduler) if isinstance(scheduler, str) else scheduler  # before writing
    (out / "records").mkdir(parents=True, exist_ok=True)
    store = RecordStore(out / "records", "sweep point", lambda msg: say(f"sweep: {msg}"))
    order, neighbour = waves(tuple(len(v) for v in axes.values())) if continuation else (
        [list(range(len(points)))], {i: None for i in range(len(points))})
    records: dict[str, dict] = {}
    todo_waves = []
    for wave in order:
        todo_waves.append([])
        for i in wave:
            hit = None if overwrite else store.load(keys[i], _check_point)
            if hit is not None:
                records[keys[i]] = hit[0]
                continue
            n = neighbour[i]
            todo_waves[-1].append({
                "scenario": points[i], "values": grid[i], "sweep": opts, "key": keys[i],
                "out": str(out), "warm_from": None if n is None else keys[n]})
    todo = [t for w in todo_waves for t in w]
    if len(todo) < len(points):
        say(f"sweep: {len(points) - len(todo)} of {len(points)} points loaded from {out}")
    task = say.task("sweep points", len(todo), 1 if scheduler else workers, "point")

    def arrived(record, done):
        records[record["key"]] = record
        store.save(record["key"], record)
        atomic_write_text(out / "sweep.csv", sweep_csv([records[k] for k in keys
                                                        if k in records], names, columns))
        task.advance(_point_line(record, names, opts),  # a Dask point's start is unknown
                     duration=None if scheduler else record.get("solve_time_s"))

    with task:
        _solve_waves(todo_waves, arrived, base, opts, workers, scheduler, client, task)
    result = SweepResult([records[k] for k in keys], dict(axes), opts.track is not None)
    result.write(out, pictures)
    return result


def grid_points(base: Scenario, axes: dict, opts: SweepOptions, large: bool = False
                ) -> tuple[list[dict], list[Scenario]]:
    """The grid of `axes` (its size checked by `check_grid`), as each point's values, and
    each point's scenario, checked (keys, types, ranges, a tracked file's geometry): what
    `run_sweep` solves, refused before any solve."""
    check_grid(axes, large)
    names = list(axes)
    grid = [dict(zip(names, vals)) for vals in itertools.product(*axes.values())]
    return grid, _points(base, grid, names, opts)


def _points(base: Scenario, grid: list, names: list, opts: SweepOptions) -> list:
    """The scenario of every grid point, checked (keys, types, ranges) before any solve."""
    if opts.track is None and any(n in TRACK_AXES for n in names):
        raise ScenarioError(f"{', '.join(n for n in names if n in TRACK_AXES)} is an axis of "
                            f"a tracking sweep only: add --track TRAJECTORY")
    points = [base.with_values({k: v for k, v in values.items() if k not in TRACK_AXES},
                               reach=False) for values in grid]  # bad keys: at once
    if opts.track is not None:
        for point in points:
            _check_geometry(base.params, point.params, opts.track)
    if opts.masses == "follow":
        try:
            points = [replace(pt, params=replace(pt.params, robot=follow_lengths(
                base.params.robot, pt.params.robot))) for pt in points]
        except ValueError as exc:
            raise ScenarioError(f"--masses follow: {exc}") from None
    return points


def _check_geometry(base, params, track: "TrackSweep") -> None:
    """A tracking sweep's point flies the file's geometry (climbot.sim.track)."""
    from climbot.sim.track import geometry_difference
    differs = geometry_difference(track.model, params)
    if differs is not None:
        key, want, _ = differs
        start = geometry_difference(track.model, base)
        how = (f"the axis {key}" if start is None or start[0] != key else
               f"the scenario (its {key} = {start[2]:g})")
        raise InputError(f"{how} changes the geometry of the flown robot: "
                         f"{track.trajectory} was planned with {key} = {want:g}, and a "
                         f"tracking sweep varies the plant's masses, limits, payload and "
                         f"drives only; sweep the geometry without track, or plan a "
                         f"trajectory for each")


def _point_line(record: dict, names: list, opts: SweepOptions) -> str:
    """A finished point's progress line: where, status and its main figure or reason."""
    where = " ".join(f"{n}={value_text(record[n])}" for n in names)
    if opts.track is not None:
        detail = (f", gripper RMS {record['gripper_rms_m']:.2e} m"
                  if record.get("gripper_rms_m") is not None else "") + (
            f" ({record['reason'][:80]})" if record["reason"] else "")
    else:
        detail = (f", J = {record['J']:.4f} ({record['schedule']})" if record["J"] else
                  f" ({record['reason'][:80]})")
    return f"{where}: {record['status']}{detail}"


DASK_TOPIC = "climbot-sweep-start"
"""The Dask event each point logs when a worker starts it: a point started twice was
retried, because the worker that had it was lost."""


def _on_dask_worker(task: dict, run: str) -> dict:
    """solve_point on a Dask worker, which first logs that it started the point for the
    sweep `run` (a scheduler may serve many sweeps, and the same one again)."""
    from distributed import get_worker
    worker = get_worker()
    worker.log_event(DASK_TOPIC, {"run": run, "key": task["key"], "worker": worker.address})
    return solve_point(task)


def _dask_record(fut, task: dict) -> dict:
    """The point's record, or a `worker_lost` one (not final: a rerun solves it) when Dask
    gave up on it after losing every worker it tried."""
    from distributed import KilledWorker
    try:
        return fut.result()
    except KilledWorker as exc:
        return {**task["values"], "key": task["key"], "status": "worker_lost",
                "reason": f"Dask lost every worker that started this point ({exc})"}


def _retried(client, run: str, starts: dict, say) -> None:
    """Say which points of the sweep `run` a new worker started again since the last
    call."""
    for _, msg in client.get_events(DASK_TOPIC):
        if msg.get("run") != run:
            continue
        seen = starts.setdefault(msg["key"], [])
        if msg["worker"] not in seen:
            seen.append(msg["worker"])
            if len(seen) > 1:
                say(f"sweep: point {msg['key']} started again on {msg['worker']}: its "
                    f"worker {seen[-2]} was lost (Dask retries it; one record is kept)")


def _solve_waves(todo_waves: list, arrived, base: Scenario, opts: SweepOptions,
                 workers: int, scheduler, client, task) -> None:
    """Solve the tasks wave by wave, on Dask, serially or on the pool; `arrived(record,
    done)` takes each record as it comes; the progress `task` begins once the solving
    starts (after the shared build, which its ETA leaves out), and its lines say which
    Dask points were retried."""
    say = task.say
    done = 0
    todo = [t for w in todo_waves for t in w]
    if scheduler:
        from distributed import as_completed as dask_completed
        starts: dict = {}
        run = uuid.uuid4().hex
        with client:
            for wave in todo_waves:
                futures = {client.submit(_on_dask_worker, t, run, pure=False): t
                           for t in wave}
                for fut in dask_completed(list(futures)):
                    done += 1
                    _retried(client, run, starts, say)
                    arrived(_dask_record(fut, futures[fut]), done)
        return
    if not todo:
        return
    try:  # built first (before the fork, so every worker inherits it; cached in this
        # process for a serial run), so that the ETA counts the solves only
        if opts.track is not None:
            from climbot.sim.track import prepare
            ways = {repr(o): o for o in (track_options(opts.track, t["values"]) for t in todo)}
            for o in ways.values():
                prepare(opts.track.trajectory, opts.track.model, o)
        else:
            gait = base.climb()
            gait_problem(gait, 0, len(gait.steps) - 1, _ocp(base, opts),
                         base.params.collision)
    except ScenarioError:
        pass  # the base point itself may be unreachable; its record will say so
    task.begin()
    if workers <= 1 or len(todo) <= 1:  # in order, in this process
        for _, record in run_parallel(solve_point, todo, 1):
            done += 1
            arrived(record, done)
        return
    for wave in todo_waves:
        for _, record in run_parallel(solve_point, wave, workers):
            done += 1
            arrived(record, done)
