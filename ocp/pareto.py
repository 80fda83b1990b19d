"""Pareto fronts between two measures by the ε-constraint method, with warm starts.

`pareto_front(params, gait, opts, x, y, points, out)` traces min y subject to x ≤ ε
for `points` values of ε.  The ends are the two single-objective optima: min x alone
gives the front's smallest x, and min y alone gives the x beyond which the bound no
longer binds (the front's largest x; min y is solved from the default guess and from
the min-x motion, and the better kept).  The ε are evenly spaced between them, the
first 1 % of the span above min x (at min x itself the feasible set is nearly one
motion, on the effort limits, and IPOPT may not converge there); the
points are solved from the smallest ε up, each warm-started from the last.  The
passive schedule is fixed at the y-optimum's: the search policy of `climbot optimise`
runs once, for min y, and the front is traced with its best schedule (a schedule per
point would be a search per point).

Measures (`climbot.model.measures`): effort, energy, peak, time.  A front with time on
either axis frees the step durations within `Objective.step_time`.

Every point's docs/model.md files go to `out/points/<k>/` as it is solved, with its record
in `out/points/<k>/point.json`; a rerun with the same problem loads finished points
(a point that did not converge is recorded with its status and solved again by a
rerun).  `out/pareto.csv` and `pareto.json` list the points; `pareto.png` draws the
front with the paper's baseline and the fixed-time optimum marked, and whether each
is dominated.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from climbot.gait.schedules import schedule_label
from climbot.gait.steps import Gait
from climbot.model.collision import clearances
from climbot.model.dynamics import model_for
from climbot.model.measures import MEASURES, UNITS, run_measures
from climbot.model.params import Params, params_to_dict
from climbot.runtime.caps import check_count
from climbot.runtime.errors import InputError, SolveFailed
from climbot.runtime.progress import Progress
from climbot.runtime.store import RecordStore, atomic_write_json, atomic_write_text, record_key
from ocp.objectives import Objective
from ocp.problem import OCPOptions, gait_problem
from ocp.search import gait_to_dict, run_search


def _key(params, gait, opts, x, y, eps, schedule) -> str:
    return record_key("pareto point", params=params_to_dict(params), gait=gait_to_dict(gait),
                      opts=asdict(replace(opts, objective=None)), x=x, y=y, eps=eps,
                      schedule=list(schedule))


def check_front(x: str, y: str, points: int, large: bool = False) -> None:
    """Raises InputError unless x and y are two different measures and points >= 2 (and
    within the cap of `climbot.runtime.caps`, unless `large`)."""
    if x not in MEASURES or y not in MEASURES or x == y:
        raise InputError(f"x = {x!r} y = {y!r} are invalid: give two different measures "
                         f"of {', '.join(MEASURES)}", ("x", "y"))
    if not (isinstance(points, int) and points >= 2):
        raise InputError(f"points = {points!r} is invalid: give an integer >= 2", "points")
    check_count("pareto points", points, "points", points, large)


def _at_bounds(traj, step_time) -> dict:
    """How many of a motion's steps last the shortest or the longest duration allowed
    (within 1e-6 s): where an end of the front is held by the step-time bound."""
    durations = [float(seg.t[-1] - seg.t[0]) for seg in traj.segments]
    return {"steps": len(durations),
            "steps_at_shortest": sum(abs(d - step_time[0]) < 1e-6 for d in durations),
            "steps_at_longest": sum(abs(d - step_time[1]) < 1e-6 for d in durations)}


def dominated(point: dict, front: list[dict], x: str, y: str) -> bool:
    """Some front point is no worse in both measures and better in one."""
    return any(p[x] <= point[x] + 1e-9 and p[y] <= point[y] + 1e-9
               and (p[x] < point[x] - 1e-9 or p[y] < point[y] - 1e-9) for p in front)


class NoFront(SolveFailed):
    """An end of the front did not converge, or the two measures do not conflict."""


@dataclass(frozen=True)
class ParetoResult:
    """A traced front: min y subject to x <= eps at each eps.

    Attributes:
        x, y: the bounded and the minimised measure.
        schedule: the passive schedule the front was traced with.
        points: each eps's record (eps, status, valid, iterations, the four measures).
        ends: the measures of the two single-objective optima (min y, min x).
        monotone: y never rises as x grows along the valid points.
        references: name -> measures of motions marked, with whether the front
            dominates them.
        step_time: the shortest and longest step duration allowed, s (each end's record
            counts its steps at either bound).
    """

    x: str
    y: str
    schedule: tuple
    points: list
    ends: dict
    monotone: bool
    references: dict
    step_time: tuple = (0.1, 4.0)

    @property
    def valid_points(self) -> int:
        return sum(1 for r in self.points if r["valid"])

    @property
    def status(self) -> str:
        return "ok" if self.valid_points == len(self.points) else (
            f"{len(self.points) - self.valid_points} of {len(self.points)} points failed")

    @property
    def summary(self) -> dict:
        """What pareto.json holds."""
        x, y = self.x, self.y
        return {"x": x, "y": y, "units": {x: UNITS[x], y: UNITS[y]},
                "schedule": list(self.schedule), "points": self.points, "ends": self.ends,
                "monotone": self.monotone, "references": self.references,
                "valid_points": self.valid_points, "step_time": list(self.step_time)}

    def write(self, out: Path) -> None:
        """pareto.json, pareto.csv and pareto.png (the points' own files are written as
        they are solved)."""
        out = Path(out)
        summary = self.summary
        atomic_write_json(out / "pareto.json", summary)
        lines = [f"k,eps,status,{','.join(MEASURES)}"]
        for r in self.points:
            lines.append(",".join([str(r["k"]), repr(r["eps"]), r["status"]]
                                  + ["" if r.get(m) is None else repr(r[m])
                                     for m in MEASURES]))
        atomic_write_text(out / "pareto.csv", "\n".join(lines) + "\n")
        from climbot.io.plots import plot_pareto
        plot_pareto(summary, out / "pareto.png")
        from climbot.io.report_page import write_report_page
        write_report_page(out)


def _check_point(record: dict, arrays) -> None:
    """A valid point's record holds the decision vector that the next point starts from."""
    if record.get("valid") and (arrays is None or "x" not in arrays):
        raise ValueError("a valid point without its decision vector x")


class _Front:
    """The solves of one front: one built problem, re-solved with each objective."""

    def __init__(self, params: Params, gait: Gait, opts: OCPOptions, x: str, y: str,
                 step_time: tuple, say: Progress):
        self.params, self.gait, self.opts, self.x, self.y, self.say = (
            params, gait, opts, x, y, say)
        self.loose = {"step_time": step_time}
        if "time" in (x, y):
            self.loose["max_time"] = step_time[1] * len(gait.steps)  # frees it, never binds
        self.y_alone = Objective(y, **self.loose)
        self.base = replace(opts, objective=self.y_alone)
        self.span = (0, len(gait.steps) - 1)
        self.model = model_for(params)
        self.schedule = None
        self.problem = None

    def choose_schedule(self, schedule, out: Path, workers: int) -> None:
        """The given schedule, or the search's best for min y; then build the problem."""
        if schedule is None:
            found = run_search(self.params, self.gait, self.base, self.span,
                               out / "candidates", workers, progress=self.say)
            if found.best is None:
                raise NoFront(f"no valid solve of min {self.y}: " + ", ".join(
                    sorted({c['status'] for c in found.candidates})))
            schedule = tuple(found.best["schedule"])
        self.schedule = tuple(schedule)
        self.problem = gait_problem(self.gait, *self.span, self.base, self.params.collision)

    def solve(self, obj, x0):
        """(result, measures or None) of one objective from x0 (None: the default guess);
        limbs that cross between the samples make it invalid."""
        res = self.problem.solve(self.schedule, self.params, self.gait, x0, objective=obj)
        if res.valid and clearances(self.model, res.trajectory,
                                    self.params.collision).crossing():
            res = replace(res, valid=False,
                          status=res.status + " (limbs cross between collocation points)")
        meas = run_measures(res.trajectory, self.params) if res.valid else None
        return res, meas

    def ends(self):
        """(min-x result and measures, min-y measures): the front's two ends."""
        x, y = self.x, self.y
        self.say(f"pareto: schedule {schedule_label(self.schedule)}; the ends: min {y}, "
                 f"min {x}")
        res_x, m_x = self.solve(Objective(x, **self.loose), None)
        if not res_x.valid:
            raise NoFront(f"pareto: min {x} did not converge ({res_x.status}); no front")
        # min y from the default guess and from the min-x motion: the better of the two (a
        # local solver's optimum depends on its start)
        tries = [self.solve(self.y_alone, None), self.solve(self.y_alone, res_x.x)]
        good = [(r, m) for r, m in tries if r.valid]
        if not good:
            raise NoFront(f"pareto: min {y} did not converge ({tries[0][0].status}); no "
                          f"front")
        res_y, m_y = min(good, key=lambda rm: rm[0].measures[y])
        if res_y.measures[x] <= res_x.measures[x] * (1 + 1e-6):
            raise NoFront(f"pareto: min {y} already has the least {x} "
                          f"({res_y.measures[x]:.6g}): the two measures do not conflict "
                          f"here, there is no front")
        return res_x, m_x, res_y, m_y

    def trace(self, lo: float, hi: float, tag: str, points: int, x0, out: Path,
              t0: float) -> list[dict]:
        """Each eps of linspace(lo, hi, points) from the smallest up, warm-started from
        the last; a finished point is loaded from out/points/<tag><k>/ with its decision
        vector, so the next point starts where it would have in an uninterrupted run."""
        rows: list = []
        with self.say.task(f"pareto points{' (traced again)' if tag else ''}", points, 1,
                           "point") as task:
            for k, eps in enumerate(float(v) for v in np.linspace(lo, hi, points)):
                x0 = self._point(k, eps, tag, x0, out, rows, task, points)
        return rows

    def _point(self, k: int, eps: float, tag: str, x0, out: Path, rows: list,
               task, points: int):
        """Point k of a trace (loaded, or solved from x0 and stored); appended to rows;
        the next point's start."""
        from climbot.io.reports import run_summary, write_run
        x, y = self.x, self.y
        folder = out / "points" / f"{tag}{k:02d}"
        key = _key(self.params, self.gait, self.opts, x, y, eps, self.schedule)
        store = RecordStore(folder, "pareto point", self.say)
        hit = store.load(key, _check_point, name="point")
        if hit is not None and hit[0].get("valid"):
            rows.append(hit[0])
            task.set_total(task.total - 1)  # the ETA counts the solves only
            self.say(f"[{k + 1}/{points}] {x} <= {eps:.6g}: loaded")
            return hit[1]["x"]
        res, meas = self.solve(Objective(y, **{**self.loose, f"max_{x}": eps}), x0)
        rec = {"k": k, "eps": eps, "key": key, "status": res.status, "valid": res.valid,
               "iterations": res.iterations, "solve_time_s": res.solve_time,
               **{f"nlp_{n}": v for n, v in (res.measures or {}).items()},
               **(meas or {})}
        if res.valid:
            x0 = res.x
            write_run(folder, res.trajectory, run_summary(
                res.trajectory, self.params, "pareto",
                {"pareto": {"x": x, "y": y, "eps": eps},
                 "schedule": list(self.schedule)}))
        store.save(key, rec, {"x": res.x} if res.valid else None, name="point")
        rows.append(rec)
        task.advance(f"{x} <= {eps:.6g}: {res.status}"
                     + (f", {y} {meas[y]:.6g}, {x} {meas[x]:.6g}" if meas else ""))
        return x0


def pareto_front(params: Params, gait: Gait, opts: OCPOptions, x: str, y: str, points: int,
                 out: Path, schedule: tuple | None = None, workers: int = 1, progress=True,
                 references: dict | None = None, step_time: tuple = (0.1, 4.0),
                 large: bool = False) -> ParetoResult:
    """Trace the front (module doc) and write its files to out.

    Args:
        x, y: measures (x is bounded, y minimised); different.
        points: how many eps (>= 2), the two ends included.
        schedule: the passive schedule; None searches it for min y.
        references: name -> measures dict of motions to mark (e.g. the baselines).
        step_time: the shortest and longest step duration, s, when the time is free.
        large: allow more points than `climbot.runtime.caps.CAPS` does.

    Raises:
        InputError: an unknown or repeated measure, too few points or too many.
        NoFront: an end did not converge, or the measures do not conflict.

    Long because: the study's entry point: the problem, then one keyword per setting
    of its command; `climbot.api` offers it from a scenario.
    """
    check_front(x, y, points, large)
    out = Path(out)
    (out / "points").mkdir(parents=True, exist_ok=True)
    say = Progress(progress)
    t0 = time.perf_counter()
    front = _Front(params, gait, opts, x, y, step_time, say)
    front.choose_schedule(schedule, out, workers)
    res_x, m_x, res_y, m_y = front.ends()
    hi, lo = res_y.measures[x], res_x.measures[x]
    # at x = min x exactly the feasible set is (nearly) one motion, with the effort limits
    # active; the front starts 1 % of the span inside it
    lo = lo + 0.01 * (hi - lo)
    rows = front.trace(lo, hi, "", points, res_x.x, out, t0)
    best = min((r for r in rows if r["valid"]), key=lambda r: r[y], default=None)
    inactive = [r for r in rows if r["valid"] and r[x] < r["eps"] - 1e-6 * abs(r["eps"])]
    if best is not None and len(inactive) > 1 and best[x] > lo * (1 + 1e-6):
        # the continuation found min y at a smaller x than the single solve: the points
        # beyond it repeat it; trace [lo, that x] again for a front of distinct points
        say(f"pareto: min {y} is at {x} {best[x]:.6g}, not {hi:.6g}: tracing up to it")
        rows = front.trace(lo, best[x], "b", points, res_x.x, out, t0)
    valid = sorted((r for r in rows if r["valid"]), key=lambda r: r[x])
    result = ParetoResult(
        x=x, y=y, schedule=front.schedule, points=rows,
        ends={f"min_{y}": {**m_y, **_at_bounds(res_y.trajectory, step_time)},
              f"min_{x}": {**m_x, **_at_bounds(res_x.trajectory, step_time)}},
        step_time=tuple(step_time),
        monotone=all(b[y] <= a[y] + 1e-6 for a, b in zip(valid, valid[1:])),
        references={name: {**m, "dominated": dominated(m, valid, x, y)}
                    for name, m in (references or {}).items()})
    result.write(out)
    return result
