"""Replay a trajectory file in MuJoCo, as the paper checks MATLAB against MSC-ADAMS.

For every sample the file's efforts (and task load, if the file has one)
are applied to the MuJoCo twin of the robot with the sample's grasps.  The
rigid-pin accelerations (see `climbot.sim.mujoco_twin`) are then compared with
the file's q̈.  The file passes when the largest difference, relative to the
largest |q̈| in the file, is below the tolerance, its samples cover the steps
and times that the summary.json beside it lists, and no two limbs' capsules
overlap (nor a capsule and an obstacle) at the samples or between them
(`climbot.model.collision`, with the collision model in summary.json).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from climbot.io.files import read_trajectory
from climbot.io.plots import plot_verification
from climbot.model.collision import clearances
from climbot.model.dynamics import model_for
from climbot.model.kinematics import COORDINATES
from climbot.model.params import Params, params_from_dict
from climbot.model.reactions import gripper_report
from climbot.model.resolution import planned, resolution
from climbot.runtime.errors import InputError
from climbot.runtime.reading import read_json_file
from climbot.runtime.store import atomic_write_json


@dataclass(frozen=True)
class VerifyReport:
    """Agreement of one trajectory file with MuJoCo.

    Attributes:
        path: the trajectory file.
        passed: max relative difference below tol, no limbs overlapping, the samples
            covering the summary's steps, and, for a motion sampled on a collocation grid,
            every interval resolved (its efforts, flown from a node, reach the next node
            within `climbot.model.resolution.TOLERANCE`), and every grasp within what
            its gripper holds (`climbot.model.reactions.gripper_report`).
        max_relative: max |q̈_file − q̈_MuJoCo| / max |q̈_file| over all samples.
        per_joint: coordinate name -> max |difference| (m/s² or rad/s²).
        samples: number of samples replayed.
        tol: the tolerance used.
        clearance: climbot.model.collision.Clearances.as_dict() of the file.
        coverage_gap: why the samples do not cover summary.json's steps (None if they do).
        resolution: None for a flown file (`climbot.model.resolution.planned`), else
            climbot.model.resolution.resolution() of the file against the summary's
            robot: how far its efforts, flown between the samples, miss the next node.
        grippers: per step and held gripper, the peak force along and across its member
            against its limits (`climbot.model.reactions.gripper_report`).
    """

    path: Path
    passed: bool
    max_relative: float
    per_joint: dict
    samples: int
    tol: float
    clearance: dict
    coverage_gap: str | None = None
    resolution: dict | None = None
    grippers: list | None = None


def summary_beside(path: Path) -> tuple[Params, dict | None]:
    """The parameters and the summary in summary.json next to a trajectory file (the
    defaults and None if there is none).

    Raises:
        InputError: the summary cannot be read or its parameters are invalid (naming it).
    """
    summary = Path(path).with_name("summary.json")
    if not summary.exists():
        return Params(), None
    data = read_json_file(summary, "the summary.json that climbot wrote beside the trajectory")
    if "params" not in data:
        raise InputError(f"{summary}: has no params, so it does not say which robot the "
                         f"trajectory is for; give the summary.json that climbot wrote "
                         f"beside it")
    try:
        params = params_from_dict(data["params"])
    except (ValueError, TypeError, AttributeError) as exc:
        raise InputError(f"{summary}: cannot be read as a climbot summary ({exc})") from None
    return params, data


GRASP_TOL = 1e-6
"""m: how far a held gripper may move within a step of a file to be flown.  An optimised
or baseline motion holds its grasps to 1e-13 m; the same motion under a robot whose L2
is 20 % longer (0.12 m) moves them by 7-10 mm."""


@dataclass(frozen=True)
class FlightInput:
    """A trajectory file checked for flying (`flight_input`).

    Attributes:
        path: the trajectory file.
        trajectory: its samples.
        model: the robot it was planned for: its summary's, or the one given.
        summary: the summary.json beside it (None if there is none).
    """

    path: Path
    trajectory: object
    model: Params
    summary: dict | None


def flight_input(path, robot: Params | None = None, tol: float = GRASP_TOL,
                 out=None) -> FlightInput:
    """A trajectory file, its summary and its robot, checked before anything flies it.

    Args:
        robot: the robot the file was planned for; None takes the summary.json's.
        tol: m, the largest motion of a held gripper within a step (GRASP_TOL).
        out: the folder the flown run goes to, which must not be the file's own (the
            run would overwrite the file and its summary).

    Raises:
        InputError: the file or its summary cannot be read; there is no summary and no
            robot; the samples do not cover the summary's steps and times; or a held
            gripper moves within a step under the robot (another robot's motion).
    """
    path = Path(path)
    if out is not None and Path(out).resolve() == path.resolve().parent:
        raise InputError(f"out = {out} is the folder of the file flown: the tracked run "
                         f"would overwrite {path.name} and its summary; give another folder",
                         "out")
    traj = read_trajectory(path)
    model, summary = summary_beside(path)
    if robot is not None:
        model = robot
    elif summary is None:
        raise InputError(f"{path}: there is no summary.json beside it to say which robot it "
                         f"was planned for; give robot = SCENARIO, or fly a file that "
                         f"climbot wrote with its summary", "robot")
    gap = coverage_gap(traj, summary)
    if gap is not None:
        raise InputError(f"{path}: {gap}; fly a whole file")
    source = "the given robot" if robot is not None else "its summary.json's robot"
    worst, step, limb = grasp_slip(traj, model)
    if worst > tol:
        raise InputError(f"{path}: under {source}, held gripper {limb} moves {worst:.3g} m "
                         f"in step {step} (tolerance {tol:g} m); the file is another robot's "
                         f"motion or was altered")
    off, step, limb = off_the_poles(traj, model)
    if off > tol:
        raise InputError(f"{path}: under {source}, held gripper {limb} is {off:.3g} m off "
                         f"the poles (x = 0 and x = W = {model.truss.W:g} m) in step {step}; "
                         f"the file is a motion on another truss, or was altered")
    return FlightInput(path, traj, model, summary)


def _held_paths(traj, params: Params):
    """(step, limb, 2 x n positions, m, world frame) of every held gripper of every
    segment, under `params`."""
    grippers = model_for(params).grippers
    for seg in traj.segments:
        at = np.asarray(grippers.map(len(seg.t))(seg.q.T)).reshape(2, 3, -1, order="F")
        for limb in seg.grasping:
            yield seg.step, limb, at[:, "abc".index(limb), :]


def grasp_slip(traj, params: Params) -> tuple[float, int, str]:
    """(m, step, limb): the largest distance a held gripper moves from where it is at its
    step's first sample, under `params`, and where."""
    worst = (0.0, 0, "")
    for step, limb, path in _held_paths(traj, params):
        moved = float(np.linalg.norm(path - path[:, :1], axis=0).max())
        if moved > worst[0]:
            worst = (moved, step, limb)
    return worst


def off_the_poles(traj, params: Params) -> tuple[float, int, str]:
    """(m, step, limb): the largest horizontal distance of a held gripper from the nearer
    pole of params.truss (x = 0 or x = W), and where."""
    worst = (0.0, 0, "")
    for step, limb, path in _held_paths(traj, params):
        off = float(np.minimum(np.abs(path[0]), np.abs(path[0] - params.truss.W)).max())
        if off > worst[0]:
            worst = (off, step, limb)
    return worst


def coverage_gap(traj, summary: dict | None) -> str | None:
    """Why the file's samples do not cover its summary's steps and times (None if they do)."""
    if not summary or not isinstance(summary.get("steps"), list):
        return None
    try:
        want = {int(s["step"]): (float(s["t_start"]), float(s["t_end"]))
                for s in summary["steps"]}
    except (KeyError, TypeError, ValueError):
        return "its summary.json lists steps without step, t_start and t_end"
    have = {}
    for seg in traj.segments:
        if seg.step in have:
            return (f"step {seg.step} appears twice, apart, among its rows (one step is one "
                    f"run of rows: an altered step column?)")
        have[seg.step] = (seg.t[0], seg.t[-1])
    extra = sorted(set(have) - set(want))
    if extra:
        return (f"steps {', '.join(map(str, extra))} of the file are not in its "
                f"summary.json (an altered step column, or another run's summary?)")
    missing = sorted(set(want) - set(have))
    if missing:
        return (f"steps {', '.join(map(str, missing))} of its summary.json have no samples "
                f"(the file ends at t = {max(t for _, t in have.values()):g} s)")
    for step, (t0, t1) in want.items():
        h0, h1 = have[step]
        if abs(h0 - t0) > 1e-9 or abs(h1 - t1) > 1e-9:
            return (f"step {step} is sampled over [{h0:g}, {h1:g}] s, its summary.json says "
                    f"[{t0:g}, {t1:g}] s (a cut or altered file?)")
    return None


SELF_CHECK = ("This file was flown on the MuJoCo plant (climbot track --plant-engine mujoco): "
              "its accelerations are MuJoCo's own, so this replay compares MuJoCo with "
              "itself. Its difference is round-off: it checks that the file is whole and "
              "consistent, not climbot's model.")
"""What verify.png says of a file whose accelerations MuJoCo computed."""


def verify_file(path: Path, tol: float = 1e-6, plot: bool = True) -> VerifyReport:
    """Replay one trajectory CSV in MuJoCo; write verify.png and verify.json beside it."""
    from climbot.sim.mujoco_twin import MujocoReplica
    path = Path(path)
    traj = read_trajectory(path)
    params, summary = summary_beside(path)
    gap = coverage_gap(traj, summary)
    replicas: dict[str, MujocoReplica] = {}
    t_all, ours, theirs = [], [], []
    for seg in traj.segments:
        if seg.grasping not in replicas:  # built once per pair, not once per segment
            replicas[seg.grasping] = MujocoReplica(params.robot, seg.grasping)
        rep = replicas[seg.grasping]
        load = None
        if "Fx" in seg.extra:
            load = np.column_stack([np.nan_to_num(seg.extra[c]) for c in ("Fx", "Fy", "Mz")])
        for k in range(len(seg.t)):
            force = None if load is None else load[k]
            theirs.append(rep.rigid_accelerations(seg.q[k], seg.qd[k], seg.u[k], force))
            ours.append(seg.qdd[k])
            t_all.append(seg.t[k])
    ours_a, theirs_a = np.array(ours), np.array(theirs)
    diff = np.abs(ours_a - theirs_a)
    scale = max(float(np.abs(ours_a).max()), 1e-12)
    max_rel = float(diff.max() / scale)
    clear = clearances(model_for(params), traj, params.collision)
    res = resolution(traj, params) if planned(summary) else None
    resolved = res is None or res["resolved"] or not res["steps"]
    grips = gripper_report(traj, params)
    report = VerifyReport(path, max_rel < tol and not clear.crossing() and gap is None
                          and resolved and all(g["holds"] for g in grips), max_rel,
                          dict(zip(COORDINATES, diff.max(axis=0).tolist())),
                          len(ours), tol, clear.as_dict(), gap, res, grips)
    atomic_write_json(path.with_name("verify.json"), {
        "file": path.name, "passed": report.passed, "max_relative": max_rel, "tol": tol,
        "clearance": report.clearance, "coverage_gap": gap, "resolution": report.resolution,
        "grippers": grips,
        "per_joint_max_abs": report.per_joint, "samples": report.samples,
        "method": "MuJoCo rigid-pin KKT from mj_fullM, qfrc_bias, efc_J, mj_jacDot"})
    if plot:
        verdict = "PASS" if report.passed else "FAIL"
        flown = (summary or {}).get("command") == "track" and \
            (summary or {}).get("engine") == "mujoco"
        plot_verification(np.array(t_all), ours_a, theirs_a, path.with_name("verify.png"),
                          f"{path.parent.name}/{path.name}: {verdict}, max relative "
                          f"difference {max_rel:.2e} (tol {tol:g})", tol,
                          SELF_CHECK if flown else "", report.passed)
    return report


def find_trajectories(target: Path) -> list[Path]:
    """trajectory.csv files at target: the file itself, or every one below a folder."""
    target = Path(target)
    if target.is_file():
        return [target]
    if not target.is_dir():
        raise InputError(f"{target}: no such file or folder; give a trajectory.csv or a folder "
                         f"that holds some")
    found = sorted(target.rglob("trajectory.csv"))
    if not found:
        raise InputError(f"{target}: no trajectory.csv in this folder or below it")
    return found
