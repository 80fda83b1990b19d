"""The files on disk of docs/model.md: trajectory CSV and per-step summary JSON.

Trajectory CSV columns, one row per sample:
    t, step, cycle, grasping, moving, passive,
    x, y, psi, d_a, d_b, d_c, phi_a, phi_b, phi_c,   (the same with _dot, _ddot)
    F_a, F_b, F_c, tau_d, tau_e, tau_f
    [ee_x, ee_y, ee_phi, ee_x_ref, ee_y_ref, ee_phi_ref, Fx, Fy, Mz, Fx_hat, Fy_hat, Mz_hat]
    [x_ref, y_ref, ..., phi_c_ref]   (a tracked run's reference configuration)
    [R_a_x, R_a_y, R_b_x, R_b_y, R_c_x, R_c_y]   (the grasp reactions, N, world frame)
Numbers are written with 17 significant digits, so a file read back gives
the same doubles.  Every write is atomic: written to a temporary file in the
same folder, then renamed.
"""

from __future__ import annotations

import csv
import io
import os
import tempfile
from pathlib import Path

import numpy as np

from climbot.model.kinematics import COORDINATES, EFFORTS
from climbot.model.reactions import COLUMNS
from climbot.model.trajectory import Segment, Trajectory
from climbot.runtime.errors import InputError
from climbot.runtime.reading import read_text_file
from climbot.runtime.store import atomic_write_text, sweep_stale

STATE_COLUMNS = (list(COORDINATES) + [f"{c}_dot" for c in COORDINATES]
                 + [f"{c}_ddot" for c in COORDINATES])
BASE_COLUMNS = ["t", "step", "cycle", "grasping", "moving", "passive", *STATE_COLUMNS,
                *EFFORTS]
OPTIONAL_COLUMNS = ("cycle",)
"""Columns a reader does without (files of the model page's first edition have no `cycle`)."""
LOAD_COLUMNS = ["ee_x", "ee_y", "ee_phi", "ee_x_ref", "ee_y_ref", "ee_phi_ref",
                "Fx", "Fy", "Mz", "Fx_hat", "Fy_hat", "Mz_hat"]
REFERENCE_COLUMNS = [f"{c}_ref" for c in COORDINATES]
REACTION_COLUMNS = COLUMNS
"""Each grasping gripper's reaction, the force the truss exerts on it, N, world frame
(`climbot.model.reactions`; empty for a gripper that does not grasp)."""
"""A tracked run's reference configuration, beside the flown one (`climbot track`)."""


class TrajectoryFileError(InputError):
    """A trajectory file is malformed; the message names the file, row and column."""


def writable_folder(path, flag: str = "--out") -> Path:
    """The folder `path`, created if missing, after proving that a file can be written
    there; the temporaries that a killed run left in it are removed
    (`climbot.runtime.store.sweep_stale`).

    Raises:
        InputError: naming the flag, the path and why (a file is in the way, or it cannot
            be created or written), before any work is done.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{flag} {path} is a file; give a folder (created if missing)")
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=path, prefix=".write-test.")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"{flag} {path} cannot be written ({exc.strerror or exc}); give a "
                         f"folder you can write to") from None
    sweep_stale(path)
    return path


def writable_file(path, flag: str) -> Path:
    """A file path whose folder can be written (see writable_folder); not a folder itself."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{flag} {path} is a folder; give a file name")
    writable_folder(path.parent if str(path.parent) else Path("."), flag + " (its folder)")
    return path


def _fmt(value) -> str:
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return ""
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value)


def trajectory_csv_text(traj: Trajectory) -> str:
    """The trajectory as docs/model.md CSV text."""
    with_load = any("Fx" in seg.extra for seg in traj.segments)
    with_ref = any("x_ref" in seg.extra for seg in traj.segments)
    with_reactions = any("R_a_x" in seg.extra for seg in traj.segments)
    extras = (LOAD_COLUMNS if with_load else []) + (REFERENCE_COLUMNS if with_ref else []) \
        + (list(REACTION_COLUMNS) if with_reactions else [])
    columns = BASE_COLUMNS + extras
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for seg in traj.segments:
        for k in range(len(seg.t)):
            row = [seg.t[k], seg.step, seg.cycle, seg.grasping, seg.moving, seg.passive,
                   *seg.q[k], *seg.qd[k], *seg.qdd[k], *seg.u[k]]
            row += [seg.extra[c][k] if c in seg.extra else None for c in extras]
            writer.writerow([_fmt(v) for v in row])
    return buf.getvalue()


def write_trajectory(path: Path, traj: Trajectory) -> None:
    atomic_write_text(Path(path), trajectory_csv_text(traj))


def read_trajectory(path: Path) -> Trajectory:
    """Read a docs/model.md trajectory CSV into segments (one per run of equal step and grasp).

    Raises:
        TrajectoryFileError: missing columns, non-numeric or non-finite values,
            unknown grasping pair; the message names the file, row and column.
    """
    path = Path(path)
    if not path.exists():
        raise TrajectoryFileError(f"{path}: no such trajectory file")
    text = read_text_file(path, "a trajectory CSV (docs/model.md)")
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        header = reader.fieldnames or []
        missing = [c for c in BASE_COLUMNS if c not in header and c not in OPTIONAL_COLUMNS]
        if missing:
            raise TrajectoryFileError(f"{path}: missing columns {', '.join(missing)} (not a "
                                      f"trajectory CSV of docs/model.md?)")
        has_load = all(c in header for c in LOAD_COLUMNS)
        rows = list(reader)
    except csv.Error as exc:
        raise TrajectoryFileError(f"{path}: not a CSV file ({exc})") from None
    for n, row in enumerate(rows, start=2):
        values = [v for k, v in row.items() if k is not None and v is not None]
        values += row.get(None, [])
        if len(values) != len(header):
            raise TrajectoryFileError(f"{path}, row {n}: {len(values)} values for "
                                      f"{len(header)} columns (a cut or altered file?)")
    if not rows:
        raise TrajectoryFileError(f"{path}: no samples")
    numeric = ["t", *STATE_COLUMNS, *EFFORTS]
    groups: list[list] = []
    for n, row in enumerate(rows, start=2):
        key = (row["step"], row.get("cycle") or "1", row["grasping"], row["moving"],
               row["passive"])
        if row["grasping"] not in ("ab", "bc", "ac"):
            raise TrajectoryFileError(f"{path}, row {n}: grasping = {row['grasping']!r} is not "
                                      f"one of ab, bc, ac")
        values = {}
        for col in numeric:
            try:
                values[col] = float(row[col])
            except (TypeError, ValueError):
                raise TrajectoryFileError(
                    f"{path}, row {n}: column {col} = {row[col]!r} is not a number") from None
            if not np.isfinite(values[col]):
                raise TrajectoryFileError(f"{path}, row {n}: column {col} is not finite")
        if has_load:
            for col in LOAD_COLUMNS:
                values[col] = float(row[col]) if row[col] not in ("", None) else np.nan
        if not groups or groups[-1][0] != key:
            groups.append([key, []])
        groups[-1][1].append(values)
    segments = []
    for (step, cycle, grasping, moving, passive), samples in groups:
        arr = lambda cols: np.array([[s[c] for c in cols] for s in samples])  # noqa: E731
        try:
            step_no, cycle_no = int(step), int(cycle)
        except ValueError:
            raise TrajectoryFileError(f"{path}: step = {step!r} or cycle = {cycle!r} is not an "
                                      f"integer") from None
        extra = {c: arr([c])[:, 0] for c in LOAD_COLUMNS} if has_load else {}
        segments.append(Segment(step_no, grasping, moving, passive, arr(["t"])[:, 0],
                                arr(COORDINATES), arr([f"{c}_dot" for c in COORDINATES]),
                                arr([f"{c}_ddot" for c in COORDINATES]), arr(EFFORTS),
                                extra=extra, cycle=cycle_no))
    return Trajectory(tuple(segments))


def step_summaries(traj: Trajectory, efforts: dict) -> list[dict]:
    """the model page's per-step summary records: grasp, moving, passive, peaks, J, work, info."""
    out = []
    for seg, eff in zip(traj.segments, efforts["steps"]):
        out.append({"step": seg.step, "cycle": seg.cycle, "grasping": seg.grasping,
                    "moving": seg.moving, "passive": seg.passive, "t_start": float(seg.t[0]),
                    "t_end": float(seg.t[-1]), "peak_abs": eff["peak_abs"],
                    "peak_signed": eff["peak_signed"], "J": eff["J"], "work": eff["work"],
                    **seg.info})
    return out
