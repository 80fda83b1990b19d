"""The one record store: keys that follow every source file, atomic writes, corrupt
records set aside, records that are not final never loaded, stale temporaries swept."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from climbot.runtime import store as store_module
from climbot.runtime.store import (NOT_FINAL, RecordStore, atomic_write_bytes, atomic_write_json,
                                   code_digest, digest_of, record_key, source_files)

ROOT = Path(store_module.__file__).resolve().parents[2]

# Modules that shape a result but were missing from the hand-kept list the digest used
# before it walked the packages (the power function enters the NLP; the solver holds the
# tolerances; the objectives the cost).
ONCE_UNLISTED = ("climbot/model/measures.py", "ocp/solver.py", "ocp/objectives.py")


@pytest.fixture(scope="module")
def copy_of_code(tmp_path_factory):
    root = tmp_path_factory.mktemp("code")
    for pkg in ("climbot", "ocp"):
        shutil.copytree(ROOT / pkg, root / pkg,
                        ignore=shutil.ignore_patterns("__pycache__"))
    return root


def test_the_digest_is_of_the_installed_code():
    assert digest_of(ROOT) == code_digest()
    assert source_files() == source_files(ROOT)  # the default root is this checkout's
    found = {p.relative_to(ROOT).as_posix() for p in source_files(ROOT)}
    on_disk = {p.relative_to(ROOT).as_posix() for pkg in ("climbot", "ocp")
               for p in (ROOT / pkg).rglob("*.py") if "__pycache__" not in p.parts}
    assert found == on_disk
    assert set(ONCE_UNLISTED) <= found


@pytest.mark.parametrize("module", ONCE_UNLISTED)
def test_an_edit_to_any_module_changes_every_key(copy_of_code, module):
    before = digest_of(copy_of_code)
    path = copy_of_code / module
    text = path.read_text()
    try:
        path.write_text(text + "\n# an edit\n")
        assert digest_of(copy_of_code) != before
    finally:
        path.write_text(text)
    assert digest_of(copy_of_code) == before


def test_a_new_module_changes_the_digest(copy_of_code):
    before = digest_of(copy_of_code)
    extra = copy_of_code / "ocp" / "extra_study.py"
    extra.write_text("X = 1\n")
    try:
        assert digest_of(copy_of_code) != before
    finally:
        extra.unlink()


def test_keys_follow_their_parts_and_kind():
    k = record_key("candidate", a=1, b=[1, 2])
    assert k == record_key("candidate", b=[1, 2], a=1)
    assert k != record_key("candidate", a=1, b=[2, 1])
    assert k != record_key("transition", a=1, b=[1, 2])
    assert len(k) == 16 and int(k, 16) >= 0


def test_save_and_load_a_record_with_arrays(tmp_path):
    s = RecordStore(tmp_path, "thing")
    s.save("k1", {"status": "Solve_Succeeded", "J": 1.5}, {"x": np.arange(3.0)})
    record, arrays = s.load("k1")
    assert record == {"status": "Solve_Succeeded", "J": 1.5}
    np.testing.assert_array_equal(arrays["x"], np.arange(3.0))
    assert s.load("missing") is None
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.parametrize("status", NOT_FINAL)
def test_a_record_that_is_not_final_is_kept_but_never_loaded(tmp_path, status):
    s = RecordStore(tmp_path)
    s.save("k", {"status": status})
    assert (tmp_path / "k.json").is_file()
    assert s.load("k") is None
    assert s.load("k", final_only=False)[0]["status"] == status


@pytest.mark.parametrize("damage", ["cut json", "cut npz", "fails its check", "not an object"])
def test_a_corrupt_record_is_set_aside_and_reported(tmp_path, damage):
    said = []
    s = RecordStore(tmp_path, "thing", said.append)
    s.save("k", {"status": "ok", "J": 2.0}, {"x": np.ones(4)})
    rec, npz = tmp_path / "k.json", tmp_path / "k.npz"
    if damage == "cut json":
        rec.write_text(rec.read_text()[:10])
    elif damage == "cut npz":
        npz.write_bytes(npz.read_bytes()[:20])
    elif damage == "not an object":
        rec.write_text("[1, 2]")

    def check(record, arrays):
        if damage == "fails its check":
            raise ValueError("no J")

    assert s.load("k", check) is None
    assert not rec.exists() and not npz.exists()
    assert (tmp_path / "k.json.corrupt").is_file() and (tmp_path / "k.npz.corrupt").is_file()
    assert len(said) == 1 and "k.json" in said[0] and "corrupt" in said[0]
    s.save("k", {"status": "ok", "J": 2.0})  # solved again: a second aside keeps the first
    rec.write_text("{")
    assert s.load("k") is None
    assert (tmp_path / "k.json.corrupt.2").is_file()


def test_a_named_record_is_loaded_only_under_its_own_key(tmp_path):
    s = RecordStore(tmp_path)
    s.save("key-a", {"status": "ok", "valid": True}, name="point")
    assert json.loads((tmp_path / "point.json").read_text())["key"] == "key-a"
    assert s.load("key-a", name="point")[0]["valid"] is True
    assert s.load("key-b", name="point") is None


def test_opening_a_store_sweeps_what_a_killed_write_left(tmp_path):
    (tmp_path / ".k.json.abc.tmp").write_text("half")
    atomic_write_json(tmp_path / "k.json", {"status": "ok"})
    RecordStore(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k.json"]


def test_a_failed_write_leaves_the_old_record(tmp_path):
    s = RecordStore(tmp_path)
    s.save("k", {"status": "ok", "J": 1.0})

    def half_then_fail(fh):
        fh.write(b'{"status": "ok", "J": 2')
        raise RuntimeError("killed mid-write")

    with pytest.raises(RuntimeError):
        atomic_write_bytes(tmp_path / "k.json", half_then_fail)
    assert s.load("k")[0]["J"] == 1.0
    assert not list(tmp_path.glob(".*.tmp"))
