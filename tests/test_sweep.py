"""Sweeps: failures are data, records resume, Dask gives the local pool's results."""

import csv
import json

import pytest

from conftest import assert_tables
from climbot.cli import main
from climbot.io.files import read_trajectory
from climbot.model.trajectory import trajectory_effort
from climbot.scenario import Scenario
from ocp.problem import OCPOptions
from ocp.sweep import SweepOptions, parse_axis, run_sweep

FAST = SweepOptions(OCPOptions(), schedules="paper")
BASE = Scenario().with_values({"options.N": 20})
AXES = {"truss.W": [0.38, 0.7]}


def test_axes_parse_both_forms_and_reject_bad_text():
    assert parse_axis("W", "0.36:0.44:5") == [0.36, 0.38, 0.4, 0.42, 0.44]
    assert parse_axis("h", "0.08,0.1") == [0.08, 0.1]
    with pytest.raises(ValueError, match=r"--truss.W '0.3:0.4' is invalid: use START:STOP:NUM"):
        parse_axis("truss.W", "0.3:0.4")
    with pytest.raises(ValueError, match=r"every value must be a positive number"):
        parse_axis("h", "-0.1,0.1")


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    records = run_sweep(BASE, AXES, FAST, out, progress=False).records
    return out, records


def test_an_unreachable_point_is_a_failure_with_its_reason(swept):
    out, records = swept
    ok, bad = records
    assert ok["status"] == "ok"
    # the record's J is its written motion's effort (the file's samples, read back)
    motion = read_trajectory(out / "points" / ok["key"] / "trajectory.csv")
    assert ok["J"] == pytest.approx(trajectory_effort(motion, BASE.params.limits)["J"],
                                    rel=1e-6)
    assert bad["status"] == "unreachable" and "W = 0.7000 m is unreachable" in bad["reason"]
    rows = (out / "sweep.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[0].startswith("truss.W,status,reason,schedule,J")
    assert (out / "points" / ok["key"] / "trajectory.csv").is_file()


def test_the_index_and_each_points_page_open_in_a_browser(swept):
    """As the sweep wrote them (before the tests below verify or rerun it): the index
    and the page of each point that solved, each verdict that of its files."""
    from conftest import check_in_browser
    out, records = swept
    pages = check_in_browser(out)
    assert pages == 1 + sum(r["status"] == "ok" for r in records)


def test_a_points_files_pass_verify_with_its_limbs_apart(swept):
    pytest.importorskip("mujoco")
    from climbot.sim.verify import verify_file
    out, records = swept
    report = verify_file(out / "points" / records[0]["key"] / "trajectory.csv", plot=False)
    assert report.passed and not report.clearance["capsules_overlap"]
    assert_tables(out / "points")  # each point's actuators.md


def test_an_interrupted_sweep_resumes_and_ends_with_the_same_csv(swept, capsys):
    out, records = swept
    before = (out / "sweep.csv").read_text()
    (out / "records" / f"{records[0]['key']}.json").unlink()  # as if killed before it landed
    stream = __import__("io").StringIO()
    again = run_sweep(BASE, AXES, FAST, out, progress=stream).records
    assert "1 of 2 points loaded" in stream.getvalue()
    assert stream.getvalue().count("] [1/1] ") == 1  # only the missing point was solved
    assert "sweep points 100 %" in stream.getvalue() and "[2/" not in stream.getvalue()
    import csv
    import io
    strip = lambda text: [{k: v for k, v in row.items() if k != "solve_time_s"}  # noqa: E731
                          for row in csv.DictReader(io.StringIO(text))]
    assert strip((out / "sweep.csv").read_text()) == strip(before)  # all but the wall time
    assert again[0]["J"] == records[0]["J"]


def test_the_command_fails_only_when_every_point_failed(tmp_path, capsys):
    assert main(["sweep", "--W", "0.7,0.8", "--out", str(tmp_path), "--schedules", "paper"]) == 1
    err_out = capsys.readouterr().out
    assert "0 of 2 points solved" in err_out and "unreachable" in err_out
    from conftest import check_in_browser  # the index says FAILED: no point solved
    assert check_in_browser(tmp_path) == 1


def test_continuation_waves_go_outward_from_the_centre():
    from ocp.sweep import waves
    order, neighbour = waves((5, 3, 1))
    assert order[0] == [7]  # the centre (2, 1, 0)
    assert neighbour[7] is None
    assert all(neighbour[i] in order[0] for i in order[1])
    assert sorted(i for w in order for i in w) == list(range(15))


def test_dask_local_cluster_gives_the_local_results(swept, tmp_path):
    distributed = pytest.importorskip("distributed")
    _, local = swept
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address="127.0.0.1:0") as cluster:
        remote = run_sweep(BASE, AXES, FAST, tmp_path,
                           scheduler=cluster.scheduler_address, progress=False).records
    assert len(remote) == len(local) == 2
    for a, b in zip(local, remote):
        for field in ("status", "schedule", "J", "work", "peak_F_a", "peak_tau_f", "key"):
            assert a[field] == b[field], field
    saved = json.loads((tmp_path / "records" / f"{remote[0]['key']}.json").read_text())
    assert saved["J"] == local[0]["J"]


def test_a_dask_worker_killed_mid_point_is_retried_and_said(swept, tmp_path):
    """SIGKILL to the worker that started the reachable point: Dask gives the point to
    another worker, the sweep ends with the undisturbed records (one per point) and its
    progress says which point was started again."""
    import io
    import os
    import signal
    import threading
    import time
    distributed = pytest.importorskip("distributed")
    from ocp.sweep import DASK_TOPIC
    _, local = swept
    stream = io.StringIO()
    killed = []
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address="127.0.0.1:0") as cluster:
        def kill_the_first_starter():
            with distributed.Client(cluster.scheduler_address) as watcher:
                pids = watcher.run(os.getpid)
                t0 = time.monotonic()
                while time.monotonic() - t0 < 120:
                    for _, msg in watcher.get_events(DASK_TOPIC):
                        if msg["key"] == local[0]["key"]:
                            os.kill(pids[msg["worker"]], signal.SIGKILL)
                            killed.append(msg["worker"])
                            return
                    time.sleep(0.02)
        thread = threading.Thread(target=kill_the_first_starter)
        thread.start()
        remote = run_sweep(BASE, AXES, FAST, tmp_path, scheduler=cluster.scheduler_address,
                           progress=stream).records
        thread.join()
    assert killed, "the kill never landed"
    said = stream.getvalue()
    assert f"point {local[0]['key']} started again on " in said, said
    assert f"its worker {killed[0]} was lost" in said
    assert len(remote) == len(local) == 2
    for a, b in zip(local, remote):
        for field in ("status", "schedule", "J", "work", "peak_F_a", "key"):
            assert a[field] == b[field], field
    assert sorted(p.name for p in (tmp_path / "records").glob("*.json")) == sorted(
        f"{r['key']}.json" for r in local)


def test_a_robot_parameter_axis_runs_on_the_same_machinery(tmp_path):
    """At the default N = 40 both points are resolved as solved (at N = 20, or with 3 kg
    pistons, each needs a refined solve: 150 s instead of 30 s in the suite)."""
    records = run_sweep(Scenario(), {"robot.m_piston": [2.0, 2.5]}, FAST, tmp_path,
                        progress=False).records
    assert [r["status"] for r in records] == ["ok", "ok"]
    assert records[1]["J"] > records[0]["J"]
    assert records[0]["robot.m_piston"] == 2.0
    assert (tmp_path / "sweep.csv").read_text().startswith("robot.m_piston,status")


def test_an_unknown_axis_key_is_refused_before_any_solve(tmp_path, capsys):
    assert main(["sweep", "--vary", "robot.m_pistn=1,2", "--out", str(tmp_path / "s")]) == 2
    assert "robot.m_pistn: unknown key" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize("argv, message", [
    (["--W", ""], r"--W '' is invalid"),
    (["--W", "0.4,,0.5"], r"--W '0.4,,0.5' has an empty item"),
    (["--W", "0.4,0.4"], r"--W '0.4,0.4' gives 0.4 twice: give each value once"),
    (["--W", "0.3:0.5:1000000"], r"the grid \(truss.W 1000000\) asks for 1,000,000 sweep "
                                 r"points, over the 1,000 that run without --large"),
    (["--workers", "0"], r"--workers 0 is invalid: use an integer from 1 to"),
    (["--scheduler", "tcp://127.0.0.1:1"], r"--scheduler tcp://127.0.0.1:1: no Dask scheduler "
                                           r"answered within 1 s"),
])
def test_bad_sweep_arguments_exit_2_in_one_line_and_write_nothing(tmp_path, capsys, argv,
                                                                   message, monkeypatch):
    import re
    monkeypatch.setenv("CLIMBOT_DASK_TIMEOUT", "1")  # the default 10 s, for the test's sake
    out = tmp_path / "s"
    assert main(["sweep", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert re.search(message, err[-1]), err
    assert len(err[-1].splitlines()) == 1 and "Traceback" not in "\n".join(err)
    assert not out.exists()


def test_the_command_succeeds_when_only_some_points_failed(tmp_path, capsys):
    assert main(["sweep", "--W", "0.38,0.7", "--N", "20", "--schedules", "paper",
                 "--out", str(tmp_path)]) == 0
    assert "1 of 2 points solved" in capsys.readouterr().out
    # the solved point's time is its own, refinement included (the ETA's durations)
    row = next(r for r in csv.DictReader((tmp_path / "sweep.csv").open())
               if r["status"] == "ok")
    summary = json.loads((tmp_path / "points" / row["key"] / "summary.json").read_text())
    refined = summary.get("refinement") or {"rounds": []}
    spent = sum(r.get("build_time_s", 0.0) + r.get("solve_time_s", 0.0)
                for r in refined["rounds"])
    assert float(row["solve_time_s"]) >= spent > 0, (row["solve_time_s"], refined)


def test_a_truncated_record_is_set_aside_and_solved_again(swept):
    out, records = swept
    path = out / "records" / f"{records[0]['key']}.json"
    path.write_text(path.read_text()[:40])
    stream = __import__("io").StringIO()
    again = run_sweep(BASE, AXES, FAST, out, progress=stream).records
    assert f"record {path} could not be read" in stream.getvalue()
    assert path.with_name(path.name + ".corrupt").is_file()
    assert again[0]["J"] == records[0]["J"] and path.is_file()
