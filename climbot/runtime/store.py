"""The one record store: keys, atomic writes, corrupt records set aside, stale temps swept.

Every cache of climbot keeps its records here: the search's candidates, the planner's
transitions, a sweep's points, a Pareto front's points and the co-design's solves.  A
record is a JSON object `<key>.json`, with its arrays beside it in `<key>.npz` when it
has any.  The rules are the same for all of them:

* **Keys.**  `record_key(kind, **parts)` hashes the parts as sorted JSON together with
  `code_digest()`, the hash of every source file of `climbot` and `ocp` (found by
  walking both packages, never from a list) and of CasADi's version.  An edit anywhere
  in the code can only make a record unreachable, never stale.
* **Atomic writes.**  Every file is written to a temporary file in its folder and
  renamed into place, the arrays before the JSON, so a kill leaves the old record, no
  record, or a whole new one, never half of one.
* **Final or not.**  A record whose status is in `NOT_FINAL` (a time limit, an
  interrupt) is written, so it can be seen, but never loaded as a result: a rerun
  solves it again.
* **Corrupt records** (a cut JSON, a broken `.npz`, a record that fails its own
  check) are renamed to `*.corrupt`, reported once through `warn`, and solved again.
* **Stale temporaries.**  Every temporary file or build folder is named
  `.<name>.<pid>.<random>.tmp`, with the process that writes it.  `sweep_stale` removes
  those whose process is gone (a kill left them) when a store opens its folder and when a
  compiled cache is used, and never a live writer's.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import shutil
import tempfile
import zipfile
from functools import lru_cache
from pathlib import Path

import numpy as np

NOT_FINAL = ("Maximum_WallTime_Exceeded", "User_Requested_Stop", "NonIpopt_Exception_Thrown",
             "Maximum_CpuTime_Exceeded", "timeout", "worker_lost")
"""Outcomes caused by a time limit, an interrupt or a lost worker: recorded, never taken
as final."""

PACKAGES = ("climbot", "ocp")
"""The packages whose source determines a result: all of it is hashed into every key."""

UNREADABLE = (OSError, ValueError, KeyError, TypeError, EOFError, AttributeError,
              zipfile.BadZipFile)
"""What reading a cut or foreign record can raise."""


CODE_ROOT = Path(__file__).resolve().parents[2]
"""The folder that holds this checkout's or installation's packages (PACKAGES)."""


def source_files(root: Path | None = None) -> list[Path]:
    """Every .py file of the packages below `root` (default: this checkout or install),
    sorted by their path relative to root."""
    root = Path(root) if root is not None else CODE_ROOT
    files = [p for pkg in PACKAGES for p in (root / pkg).rglob("*.py")
             if "__pycache__" not in p.parts]
    return sorted(files, key=lambda p: p.relative_to(root).as_posix())


def digest_of(root: Path | None = None) -> str:
    """Hash of CasADi's version and every source file below root (see source_files)."""
    import casadi as ca
    root = Path(root) if root is not None else CODE_ROOT
    return content_key(ca.__version__, *(part for path in source_files(root) for part in (
        path.relative_to(root).as_posix().encode() + b"\0", path.read_bytes())))


@lru_cache(maxsize=1)
def code_digest() -> str:
    """`digest_of` this installation's code, computed once per process."""
    return digest_of()


def content_key(*parts: bytes | str, length: int = 16) -> str:
    """sha256 of the parts in order, as hex of `length` digits (for content-addressed
    caches such as the compiled libraries, whose key is their own generated code)."""
    h = hashlib.sha256()
    for part in parts:
        h.update(part.encode() if isinstance(part, str) else part)
    return h.hexdigest()[:length]


def record_key(kind: str, **parts) -> str:
    """The key of a record of `kind` determined by `parts` (plain data; anything else is
    hashed by its str), with the code digest: 16 hex digits."""
    blob = json.dumps({"kind": kind, **parts, "code": code_digest()}, sort_keys=True,
                      default=str)
    return content_key(blob)


def atomic_write_bytes(path: Path, write) -> None:
    """Call write(fh) on a temporary binary file beside `path`, then rename it into
    place; on any failure the temporary is removed and `path` is left as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=_temp_prefix(path.name), suffix=".tmp")
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # as an ordinary open() would create it
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Write text (UTF-8) to path atomically."""
    atomic_write_bytes(path, lambda fh: fh.write(text.encode()))


def atomic_write_json(path: Path, data) -> None:
    """Write data as indented JSON to path atomically."""
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=False, allow_nan=True) + "\n")


def atomic_save_npz(path: Path, arrays: dict) -> None:
    """Write named arrays as an .npz to path atomically."""
    atomic_write_bytes(path, lambda fh: np.savez(fh, **arrays))


def atomic_save_npy(path: Path, array) -> None:
    """Write one array as an .npy to path atomically."""
    atomic_write_bytes(path, lambda fh: np.save(fh, np.asarray(array)))


def set_aside(path: Path) -> Path:
    """Rename an unreadable file to `<name>.corrupt` (`.corrupt.2`, ... if taken); never
    delete it, so whoever looks can see what was there."""
    path = Path(path)
    target, n = path.with_name(path.name + ".corrupt"), 1
    while target.exists():
        n += 1
        target = path.with_name(f"{path.name}.corrupt.{n}")
    os.replace(path, target)
    return target


def _temp_prefix(name: str) -> str:
    return f".{name}.{os.getpid()}."


_OWNER = re.compile(r"\.(\d+)\.[^.]+\.tmp$")


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


@contextlib.contextmanager
def temp_folder(parent: Path, name: str = "build"):
    """A temporary folder in `parent` for building a file that is then renamed into place
    (a compiled library), named as `sweep_stale` expects and removed on exit."""
    parent = Path(parent)
    parent.mkdir(parents=True, exist_ok=True)
    folder = tempfile.mkdtemp(dir=parent, prefix=_temp_prefix(name), suffix=".tmp")
    try:
        yield folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def sweep_stale(folder: Path) -> list[Path]:
    """Remove the temporary files and build folders that a killed writer left in
    `folder`: those whose writing process no longer runs (or that name none).  Returns
    what was removed."""
    folder = Path(folder)
    removed = []
    if folder.is_dir():
        for stale in folder.glob(".*.tmp"):
            owner = _OWNER.search(stale.name)
            if owner is not None and _alive(int(owner.group(1))):
                continue
            if stale.is_dir() and not stale.is_symlink():
                shutil.rmtree(stale, ignore_errors=True)
            else:
                stale.unlink(missing_ok=True)
            removed.append(stale)
    return removed


class RecordStore:
    """Records in one folder: `<name>.json` plus `<name>.npz` when a record has arrays.

    Args:
        folder: where the records live (None: the store keeps nothing, and loads nothing).
        what: the kind of record, for messages ("candidate", "sweep point", ...).
        warn: called with one line when a corrupt record is set aside (None: silent).
    """

    def __init__(self, folder: Path | None, what: str = "record", warn=None):
        self.folder = None if folder is None else Path(folder)
        self.what = what
        self.warn = warn
        if self.folder is not None:
            sweep_stale(self.folder)

    def paths(self, key: str, name: str | None = None) -> tuple[Path, Path]:
        stem = name or key
        return self.folder / f"{stem}.json", self.folder / f"{stem}.npz"

    def load(self, key: str, check=None, name: str | None = None, final_only: bool = True
             ) -> tuple[dict, dict | None] | None:
        """(record, arrays or None) stored under key, or None: none stored, stored under
        another key (a fixed `name` holds the key in the record), not final (NOT_FINAL,
        unless final_only is False), or unreadable.  `check(record, arrays)` raises
        ValueError for a record that reads but is not whole; an unreadable record and its
        arrays are set aside and `warn` says so."""
        if self.folder is None:
            return None
        rec_path, arr_path = self.paths(key, name)
        if not rec_path.is_file():
            return None
        try:
            record = json.loads(rec_path.read_text())
            if not isinstance(record, dict):
                raise ValueError("not a JSON object")
            arrays = None
            if arr_path.is_file():
                with np.load(arr_path) as data:
                    arrays = {k: data[k] for k in data.files}
            if check is not None:
                check(record, arrays)
        except UNREADABLE as exc:
            self.discard(key, f"could not be read ({type(exc).__name__}: {exc})", name)
            return None
        if name is not None and record.get("key") != key:
            return None
        if final_only and record.get("status") in NOT_FINAL:
            return None
        return record, arrays

    def discard(self, key: str, why: str, name: str | None = None) -> None:
        """Set a record that cannot be used aside as `*.corrupt`, and say why."""
        rec_path, arr_path = self.paths(key, name)
        for path in (rec_path, arr_path):
            if path.exists():
                set_aside(path)
        if self.warn is not None:
            self.warn(f"{self.what} record {rec_path} {why}; set aside as "
                      f"{rec_path.name}.corrupt, solving it again")

    def save(self, key: str, record: dict, arrays: dict | None = None,
             name: str | None = None) -> None:
        """Store record (and arrays) under key, atomically, the arrays first."""
        if self.folder is None:
            return
        rec_path, arr_path = self.paths(key, name)
        if arrays is not None:
            atomic_save_npz(arr_path, arrays)
        elif arr_path.exists():
            arr_path.unlink()
        atomic_write_json(rec_path, {**record, "key": key} if name is not None else record)
