"""Search over passive choices: per step, and per cycle (2^5 schedules in the paper's space).

How the cycle search finds the best schedule: by enumeration.  Every schedule
is solved on the *same* built NLP (the passive effort is a bound), so the
enumeration costs solves, not builds.  Each schedule starts from one fixed
warm start, so results do not depend on the order, the worker count or the
timing:
  * the "relaxation": all six efforts active in every step.  Its feasible set
    contains that of every schedule, so its J is a lower bound for all of
    them (up to local optimality), and the gap of the best schedule to it is
    reported.  It is solved from the consistent baseline;
  * each schedule: from the relaxation's solution (its passive efforts
    clipped to zero by their bounds), or from the baseline when the
    relaxation failed.
No decomposition by steps is claimed to be exact: the switch configurations
couple the steps, so the choice in one step can change what is best in another.

Every candidate's outcome is written as it finishes, to
`DIR/candidates/<key>.json` plus an `.npz` of its trajectory, with atomic
writes.  The key hashes the parameters, the options, the schedule and the
code version.  A rerun loads what exists and solves only the rest.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path

import numpy as np

from climbot.files import atomic_write_json
from climbot.params import Params, params_from_dict, params_to_dict
from climbot.trajectory import Segment, Trajectory

from .step import OCPOptions, candidates, gait_problem

CODE_VERSION = "ocp-1"
"""Bump when a change to the transcription changes results, so caches are not reused."""


def schedule_label(schedule: tuple) -> str:
    return "-".join(s or "all" for s in schedule)


def candidate_key(params: Params, opts: OCPOptions, steps: tuple, schedule: tuple) -> str:
    blob = json.dumps({"params": params_to_dict(params), "opts": asdict(opts),
                       "steps": list(steps), "schedule": list(schedule),
                       "code": CODE_VERSION}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _record(result, schedule) -> dict:
    return {"schedule": list(schedule), "label": schedule_label(schedule), **result.stats()}


ARRAYS = ("t", "q", "qd", "qdd", "u")


def pack(traj: Trajectory) -> tuple[dict, list]:
    """Plain data of a trajectory: named arrays and per-segment metadata."""
    arrays = {f"{i}_{n}": getattr(seg, n) for i, seg in enumerate(traj.segments) for n in ARRAYS}
    meta = [{"step": s.step, "grasping": s.grasping, "moving": s.moving, "passive": s.passive}
            for s in traj.segments]
    return arrays, meta


def unpack(arrays, meta: list) -> Trajectory:
    """Inverse of pack (arrays may be a dict or an opened .npz)."""
    return Trajectory(tuple(Segment(m["step"], m["grasping"], m["moving"], m["passive"],
                                    *(arrays[f"{i}_{n}"] for n in ARRAYS))
                            for i, m in enumerate(meta)))


def _save(folder: Path, key: str, record: dict, traj: Trajectory) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    arrays, meta = pack(traj)
    tmp = folder / f".{key}.npz.tmp"
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
    os.replace(tmp, folder / f"{key}.npz")
    atomic_write_json(folder / f"{key}.json", {**record, "segments": meta})


def _load(folder: Path, key: str) -> tuple[dict, Trajectory] | None:
    rec_path, arr_path = folder / f"{key}.json", folder / f"{key}.npz"
    if not (rec_path.is_file() and arr_path.is_file()):
        return None
    record = json.loads(rec_path.read_text())
    meta = record.pop("segments")
    return record, unpack(np.load(arr_path), meta)


def _solve_one(task: dict) -> tuple[dict, dict]:
    """Worker: build (or reuse) the problem from plain data, solve one schedule."""
    params = params_from_dict(task["params"])
    opts = OCPOptions(**task["opts"])
    problem = gait_problem(params, tuple(task["steps"]), opts)
    x0 = None if task["x0"] is None else np.asarray(task["x0"])
    res = problem.solve(tuple(task["schedule"]), params, x0)
    arrays, meta = pack(res.trajectory)
    return _record(res, task["schedule"]), {"arrays": arrays, "meta": meta,
                                             "x": res.x if task.get("want_x") else None}


def _traj_from(payload: dict) -> Trajectory:
    return unpack(payload["arrays"], payload["meta"])


def _init_worker():
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"


def search(params: Params, opts: OCPOptions, steps: tuple, schedules: list[tuple],
           folder: Path | None, workers: int = 1, relaxation: bool = True,
           progress=True) -> dict:
    """Solve `schedules` (and the relaxation) for `steps`; return records and the best.

    `progress`: True for the current sys.stderr, False or None for silence, or a stream.

    Returns a dict with "candidates" (records in schedule order), "relaxation"
    (its record or None), "best" (the valid record of least J or None) and
    "best_trajectory".
    """
    folder = Path(folder) if folder is not None else None
    base = {"params": params_to_dict(params), "opts": asdict(opts), "steps": list(steps)}
    results: dict[tuple, tuple[dict, Trajectory]] = {}
    t_start = time.perf_counter()

    stream = sys.stderr if progress is True else (progress or None)

    def say(msg):
        if stream is not None:
            print(f"[{time.perf_counter() - t_start:7.1f} s] {msg}", file=stream, flush=True)

    def cached(schedule):
        if folder is None:
            return None
        return _load(folder, candidate_key(params, opts, steps, schedule))

    def store(schedule, record, traj):
        results[schedule] = (record, traj)
        if folder is not None:
            _save(folder, candidate_key(params, opts, steps, schedule), record, traj)

    relax_record, x_relax = None, None
    all_active = tuple("" for _ in steps)
    if relaxation:
        hit = cached(all_active)
        need_x = any(cached(s) is None for s in schedules if s != all_active)
        if hit is not None and not need_x:
            relax_record = hit[0]
            say(f"relaxation (all active): loaded, J = {relax_record['J']:.5f}")
        else:
            say("relaxation (all six efforts active in every step): building and solving ...")
            record, payload = _solve_one({**base, "schedule": all_active, "x0": None,
                                          "want_x": True})
            store(all_active, record, _traj_from(payload))
            relax_record = record
            if record["valid"]:
                x_relax = payload["x"]
            say(f"relaxation: {record['status']}, J = {record['J']:.5f}, "
                f"{record['iterations']} iterations, {record['solve_time_s']:.2f} s")
    todo, loaded = [], 0
    for s in schedules:
        if s in results:
            continue
        hit = cached(s)
        if hit is not None:
            results[s] = hit
            loaded += 1
        else:
            todo.append(s)
    if loaded:
        say(f"{loaded} of {len(schedules)} candidates loaded from {folder}")
    tasks = [{**base, "schedule": s, "x0": None if x_relax is None else x_relax.tolist()}
             for s in todo]
    done = 0

    def report(record):
        nonlocal done
        done += 1
        elapsed = time.perf_counter() - t_start
        eta = elapsed / done * (len(tasks) - done)
        flag = "" if record["valid"] else "  (not valid)"
        say(f"[{done}/{len(tasks)}] {record['label']}: {record['status']}, "
            f"J = {record['J']:.5f}, {record['iterations']} it, {record['solve_time_s']:.2f} s"
            f"{flag}; ETA {eta:.0f} s")

    if workers <= 1 or len(tasks) <= 1:
        for task in tasks:
            record, payload = _solve_one(task)
            store(tuple(task["schedule"]), record, _traj_from(payload))
            report(record)
    else:
        with ProcessPoolExecutor(max_workers=workers, initializer=_init_worker) as pool:
            futures = {pool.submit(_solve_one, t): tuple(t["schedule"]) for t in tasks}
            from concurrent.futures import as_completed
            for fut in as_completed(futures):
                record, payload = fut.result()
                store(futures[fut], record, _traj_from(payload))
                report(record)
    records = [results[s][0] for s in schedules]
    valid = [(r["J"], i) for i, r in enumerate(records) if r["valid"]]
    best = None
    best_traj = None
    if valid:
        _, i = min(valid)
        best = records[i]
        best_traj = results[schedules[i]][1]
    return {"candidates": records, "relaxation": relax_record, "best": best,
            "best_trajectory": best_traj}


def schedules_for(steps: tuple, design_space: str, gait, fixed: str | None = None
                  ) -> list[tuple]:
    """Candidate schedules: every combination of each step's candidates (or one fixed)."""
    per_step = []
    for k in steps:
        st = gait.steps[k - 1]
        if fixed is not None:
            if fixed not in candidates(st.grasping, "extended") and fixed != "":
                raise ValueError(
                    f"step {k}: --passive {fixed!r} is not an actuator of the grasping limbs "
                    f"{st.grasping}; choose from "
                    f"{', '.join(c for c in candidates(st.grasping, 'extended') if c)}")
            per_step.append([fixed])
        else:
            per_step.append(candidates(st.grasping, design_space))
    return list(itertools.product(*per_step))
