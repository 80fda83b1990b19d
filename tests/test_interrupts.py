"""Stopping, killing and resuming a search: nothing is lost, nothing interrupted is cached.

These run `climbot optimise` as a user would, in its own process group, and signal
it as a terminal (Ctrl-C to the group) or the kernel (SIGKILL) would.  N is small
(4: the first candidate of the cycle's search is in about 9 s, against 16 s at N = 6)
to keep them fast; the optima there are not physical, but they are deterministic.
"""

import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from climbot.runtime.store import NOT_FINAL

CLIMBOT = [sys.executable, "-m", "climbot.cli"]


def start(args, log: Path) -> subprocess.Popen:
    return subprocess.Popen([*CLIMBOT, *args], stdout=subprocess.DEVNULL,
                            stderr=open(log, "w"), start_new_session=True)


def wait_for(log: Path, text: str, proc: subprocess.Popen, limit: float = 300.0) -> None:
    t0 = time.monotonic()
    while text not in log.read_text():
        assert proc.poll() is None, log.read_text()
        assert time.monotonic() - t0 < limit, f"{text!r} never appeared:\n{log.read_text()}"
        time.sleep(0.2)


def without_times(data):
    """A record without its wall times (every key ending in time_s, at any depth)."""
    if isinstance(data, dict):
        return {k: without_times(v) for k, v in data.items() if not k.endswith("time_s")}
    if isinstance(data, list):
        return [without_times(v) for v in data]
    return data


def records(folder: Path) -> dict:
    """Candidate records by file name, without their wall times."""
    return {path.name: without_times(json.loads(path.read_text()))
            for path in sorted(folder.glob("*.json"))}


def alive(marker: str) -> list[int]:
    """Pids of processes whose command line contains `marker`."""
    pids = []
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                if marker in (proc / "cmdline").read_bytes().decode(errors="replace"):
                    pids.append(int(proc.name))
            except OSError:
                pass
    return pids


@pytest.mark.parametrize("workers", ["1", "2"])
def test_ctrl_c_stops_at_once_and_caches_only_finished_solves(tmp_path, workers):
    out, log = tmp_path / "run", tmp_path / "log"
    proc = start(["optimise", "--N", "4", "--policy", "enumerate", "--workers", workers,
                  "--out", str(out),
                  "--no-animation"], log)
    wait_for(log, "[1/32]", proc)
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
    code = proc.wait(timeout=30)
    text = log.read_text()
    assert code == 130, text
    assert "Traceback" not in text
    assert text.strip().splitlines()[-1].startswith("climbot optimise: interrupted;")
    finished = text.count("relaxation: ") + len(re.findall(r"\] \[\d+/32\] ", text))
    saved = records(out / "candidates")
    # a record is stored before its line is printed, so the interrupt may fall between
    assert finished >= 2 and finished <= len(saved) <= finished + 1
    assert not any(r["status"] in NOT_FINAL for r in saved.values())
    assert not alive(str(out))


def test_sigkill_of_the_parent_leaves_no_workers(tmp_path):
    out, log = tmp_path / "run", tmp_path / "log"
    proc = start(["optimise", "--N", "4", "--policy", "enumerate", "--workers", "2",
                  "--out", str(out),
                  "--no-animation"], log)
    wait_for(log, "[1/32]", proc)
    assert len(alive(str(out))) >= 2  # the parent and its workers
    proc.kill()
    proc.wait()
    t0 = time.monotonic()
    while alive(str(out)) and time.monotonic() - t0 < 10:
        time.sleep(0.2)
    assert not alive(str(out))


@pytest.mark.slow
def test_killed_ten_times_and_resumed_it_ends_as_an_uninterrupted_run(tmp_path):
    """Each attempt is killed (SIGKILL to its group) at a random moment up to 2 s after it
    has solved a candidate of its own, so with two workers each kill lands mid-search,
    while other candidates are being solved; the run that finishes loads at least one
    candidate per kill, and its files equal an uninterrupted run's."""
    # collisions off: at small N every schedule of the cycle may pass its limbs through each
    # other between the samples (seen with casadi 3.8), and this test is about resuming (so
    # the written motion is not flown either)
    args = ["optimise", "--N", "4", "--policy", "enumerate", "--workers", "2", "--no-animation",
            "--collisions", "off", "--no-fly"]
    ref = tmp_path / "ref"
    # the uninterrupted run goes on beside the killed ones, in its own folder and process
    # group (nothing else is shared: the interpreted NLPs use no cache): a killed attempt
    # is mostly one process importing and building, which would leave a core idle
    reference = start([*args, "--out", str(ref)], tmp_path / "ref.log")
    out, log = tmp_path / "run", tmp_path / "log"
    rng = random.Random(20261213)
    solved_one = re.compile(r"\] \[\d+/\d+\] tau_")  # a candidate this attempt solved
    landed = 0
    try:
        for _ in range(10):
            proc = start([*args, "--out", str(out)], log)
            t0 = time.monotonic()
            while not solved_one.search(log.read_text()) and proc.poll() is None:
                assert time.monotonic() - t0 < 300, log.read_text()
                time.sleep(0.1)
            time.sleep(rng.uniform(0.0, 2.0))
            if proc.poll() is not None:
                break
            os.killpg(proc.pid, signal.SIGKILL)  # alive a moment ago: still searching
            proc.wait()
            landed += 1
        final = subprocess.run([*CLIMBOT, *args, "--out", str(out)], capture_output=True,
                               text=True)
        assert final.returncode == 0, final.stderr
        assert reference.wait() == 0, (tmp_path / "ref.log").read_text()
    finally:
        if reference.poll() is None:
            os.killpg(reference.pid, signal.SIGKILL)
            reference.wait()
    assert landed >= 5, landed
    loaded = re.search(r"(\d+) of 32 candidates loaded", final.stderr)
    assert loaded and int(loaded.group(1)) >= landed, final.stderr
    for name in ("trajectory.csv", "comparison.csv", "comparison.md"):
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name
    assert records(out / "candidates") == records(ref / "candidates")
    left = sorted(p.name for p in (out / "candidates").iterdir())
    assert left == sorted(p.name for p in (ref / "candidates").iterdir())


@pytest.mark.slow
def test_a_pareto_front_killed_at_random_moments_resumes_to_the_undisturbed_files(tmp_path):
    """scripts/kill_resume.py on `pareto` (small N, three SIGKILLs): the points it had
    finished are loaded with their decision vectors, so the next point starts where it
    would have, and the front's files equal an undisturbed run's; no temporary is left.
    (plan, design and optimise: `python scripts/kill_resume.py STUDY --kills 10`.)"""
    import importlib.util
    path = Path(__file__).resolve().parents[1] / "scripts" / "kill_resume.py"
    spec = importlib.util.spec_from_file_location("kill_resume", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    verdict = module.kill_and_resume("pareto", 3, 20261217, tmp_path, say=lambda _: None)
    assert verdict["landed"] >= 1, verdict  # at least one kill fell mid-run
    assert verdict["ok"], verdict
