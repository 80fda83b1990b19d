"""docs/model.md files, the baseline and verify commands, malformed input."""

import csv
import json
import math
import re
from importlib.util import find_spec

import numpy as np
import pytest

import climbot

from conftest import assert_picture, assert_tables
from climbot.cli import main
from climbot.io.files import (BASE_COLUMNS, REACTION_COLUMNS, TrajectoryFileError,
                              read_trajectory, write_trajectory)
from climbot.model.params import Params
from climbot.sim.baseline import BaselineOptions, plan_baseline

needs_mujoco = pytest.mark.skipif(find_spec("mujoco") is None,
                                  reason="verify replays in MuJoCo (pip install mujoco)")


@pytest.fixture(scope="module")
def baseline_dir(tmp_path_factory, baseline_command_files):
    """`climbot baseline --samples 41`'s files (conftest's run, copied: verify writes here)."""
    import shutil
    out = tmp_path_factory.mktemp("baseline") / "base"
    shutil.copytree(baseline_command_files, out)
    return out


def test_baseline_writes_every_promised_file(baseline_dir):
    for name in ("trajectory.csv", "summary.json", "table2.md", "notes.md"):
        assert (baseline_dir / name).stat().st_size > 0, name
    for name in ("joints.png", "efforts.png"):
        assert_picture(baseline_dir / name)
    summary = json.loads((baseline_dir / "summary.json").read_text())
    assert [s["passive"] for s in summary["steps"]] == ["tau_e", "tau_f", "tau_f", "tau_e",
                                                         "tau_e"]
    assert summary["params"]["truss"] == {"W": 0.4, "h": 0.1, "H": 0.4, "top": 2.0}
    with open(baseline_dir / "trajectory.csv") as fh:
        header = next(csv.reader(fh))
    assert header == BASE_COLUMNS + list(REACTION_COLUMNS)  # the grasp reactions follow
    assert assert_tables(baseline_dir) == 4  # table2.md; actuators.md's efforts, speeds, grippers
    assert (baseline_dir / "actuators.md").read_text().startswith("# Actuators: baseline\n")


def test_csv_round_trip_is_exact(tmp_path):
    traj = plan_baseline(Params(), BaselineOptions("consistent", 11))
    write_trajectory(tmp_path / "trajectory.csv", traj)
    back = read_trajectory(tmp_path / "trajectory.csv")
    assert len(back.segments) == 5
    for a, b in zip(traj.segments, back.segments):
        assert (a.step, a.grasping, a.moving, a.passive) == (b.step, b.grasping, b.moving,
                                                             b.passive)
        for name in ("t", "q", "qd", "qdd", "u"):
            assert np.array_equal(getattr(a, name), getattr(b, name))


@needs_mujoco
def test_verify_passes_on_the_baseline(baseline_dir, capsys):
    assert main(["verify", str(baseline_dir)]) == 0
    assert "PASS" in capsys.readouterr().out
    report = json.loads((baseline_dir / "verify.json").read_text())
    assert report["passed"] and report["max_relative"] < 1e-9
    assert_picture(baseline_dir / "verify.png")


@needs_mujoco
def test_verify_fails_on_altered_efforts(baseline_dir, tmp_path, capsys):
    rows = list(csv.reader(open(baseline_dir / "trajectory.csv")))
    col = rows[0].index("F_b")
    rows[30][col] = repr(float(rows[30][col]) * 1.01)  # one sample, one percent
    bad = tmp_path / "trajectory.csv"
    with open(bad, "w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    assert main(["verify", str(bad)]) == 1
    assert "FAIL" in capsys.readouterr().out


def test_malformed_trajectory_files_are_named(tmp_path):
    rows = list(csv.reader(open(plan_and_write(tmp_path))))
    rows[3][rows[0].index("d_b")] = "abc"
    with open(tmp_path / "bad.csv", "w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    with pytest.raises(TrajectoryFileError, match=r"bad\.csv, row 4: column d_b = 'abc' is not"):
        read_trajectory(tmp_path / "bad.csv")
    (tmp_path / "short.csv").write_text("t,step\n0,1\n")
    with pytest.raises(TrajectoryFileError, match=r"missing columns grasping, moving"):
        read_trajectory(tmp_path / "short.csv")


def plan_and_write(tmp_path):
    path = tmp_path / "trajectory.csv"
    write_trajectory(path, plan_baseline(Params(), BaselineOptions("consistent", 5)))
    return path


def test_cli_reports_bad_input_in_one_line(capsys):
    assert main(["baseline", "--W", "1.0", "--out", "/nonexistent/never"]) == 2
    err = capsys.readouterr().err
    assert "climbot baseline: error: truss.W = 1.0: home pose" in err
    assert "W = 1.0000 m is unreachable" in err
    assert main(["baseline", "--variant", "fancy"]) == 2
    assert "--variant 'fancy' is invalid" in capsys.readouterr().err
    assert main(["verify", "/nonexistent/folder"]) == 2
    assert "no such file or folder" in capsys.readouterr().err


def test_model_command_prints_the_home_pose(capsys, tmp_path):
    assert main(["model", "--json", str(tmp_path / "m.json")]) == 0
    out = capsys.readouterr().out
    home = climbot.home_pose()
    grip_c = np.asarray(climbot.model_for().grippers(home))[:, 2]
    assert re.search(rf"phi_a\s+{math.degrees(home[6]):.3f}°", out)
    assert f"gripper c at ({grip_c[0]:.4f}, {grip_c[1]:.4f}) m" in out
    report = json.loads((tmp_path / "m.json").read_text())
    eff = report["static_efforts"]["tau_e"]["efforts"]
    assert eff["F_a"] == pytest.approx(eff["F_b"]) and eff["tau_e"] == 0.0


@needs_mujoco
def test_optimise_one_step_writes_its_files_and_passes_verify(tmp_path, capsys):
    out = tmp_path / "opt"
    assert main(["optimise", "--step", "1", "--passive", "tau_e", "--out", str(out),
                 "--pictures", "all", "--no-animation"]) == 0
    for name in ("trajectory.csv", "summary.json", "comparison.md", "comparison.csv",
                 "actuators.md"):
        assert (out / name).stat().st_size > 0, name
    assert_picture(out / "efforts.png")
    assert not (out / "cycle.gif").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["pictures"] == ["efforts.png"]
    step = summary["steps"][0]
    assert step["passive"] == "tau_e" and step["solver"]["status"] == "Solve_Succeeded"
    assert step["solver"]["iterations"] > 0 and step["solver"]["solve_time_s"] > 0
    rows = list(csv.DictReader(open(out / "comparison.csv")))
    j_row = next(r for r in rows if r["step"] == "total" and r["quantity"] == "J")
    assert float(j_row["optimised"]) < float(j_row["literal baseline"])
    capsys.readouterr()
    assert main(["verify", str(out / "trajectory.csv")]) == 0
    assert "PASS" in capsys.readouterr().out
    from conftest import check_report_page  # verify refreshed the page with its verdict
    assert check_report_page(out / "report.html")["verdicts"]["verify (MuJoCo replay)"][1] \
        == "pass"


def test_optimise_refuses_a_passive_joint_of_the_moving_limb(tmp_path, capsys):
    assert main(["optimise", "--step", "1", "--passive", "tau_f", "--out", str(tmp_path)]) == 2
    assert ("step 1: passive 'tau_f' is not a candidate of the paper design space for the "
            "grasping limbs ab; choose from tau_d, tau_e" in capsys.readouterr().err)
    assert main(["optimise", "--step", "1", "--passive", "F_a", "--out", str(tmp_path)]) == 2
    assert "extended adds F_a, F_b, none" in capsys.readouterr().err
    assert main(["optimise", "--step", "0", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--step 0 is invalid: this gait has steps 1..5" in err and "cycle" not in err


def test_a_one_step_run_draws_no_pictures_unless_asked(tmp_path):
    assert main(["optimise", "--step", "3", "--passive", "tau_d", "--N", "6",
                 "--out", str(tmp_path)]) == 0
    assert not list(tmp_path.glob("*.png")) and not list(tmp_path.glob("*.gif"))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["pictures"] == []
    # flown by default (no --fly given), and the flight's files beside the plan's
    assert summary["flight"]["flies"] and summary["flight"]["steps"] == 1
    assert (tmp_path / "flight" / "trajectory.csv").is_file()
    # comparison.md (its quantities hold |F_a|-like bars) and actuators.md, titled by
    # what was solved; the flight's actuators.md
    assert assert_tables(tmp_path) == 7  # comparison.md; actuators.md's three, twice
    assert r"\|" in (tmp_path / "comparison.md").read_text()
    assert (tmp_path / "actuators.md").read_text().startswith(
        "# Actuators: step 3 (optimise)\n")


def test_two_optimise_runs_write_identical_files(tmp_path):
    for name in ("one", "two"):
        assert main(["optimise", "--step", "3", "--passive", "tau_d", "--N", "20",
                     "--out", str(tmp_path / name), "--no-animation", "--no-fly"]) == 0
    for name in ("trajectory.csv", "comparison.csv", "comparison.md"):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes()
    one = json.loads((tmp_path / "one" / "summary.json").read_text())
    assert "flight" not in one and not (tmp_path / "one" / "flight").exists()  # --no-fly
    two = json.loads((tmp_path / "two" / "summary.json").read_text())

    def strip(d):  # wall times are the only thing allowed to differ
        if isinstance(d, dict):
            return {k: strip(v) for k, v in d.items() if not k.endswith("time_s")}
        if isinstance(d, list):
            return [strip(v) for v in d]
        return d

    assert strip(one) == strip(two)


def test_batched_limb_axes_are_the_single_calls():
    """limb_axes_along (two mapped calls for many configurations) gives, per
    configuration and limb, the vertex and gripper of single calls."""
    import climbot
    from climbot.model.collision import limb_axes_along
    model = climbot.model_for()
    rng = np.random.default_rng(3)
    qs = climbot.home_pose() + 0.2 * rng.normal(size=(7, 9))
    for q, axes in zip(qs, limb_axes_along(model, qs)):
        vertices, grippers = np.asarray(model.vertices(q)), np.asarray(model.grippers(q))
        for i, limb in enumerate("abc"):
            assert np.array_equal(axes[limb][0], vertices[:, i])
            assert np.array_equal(axes[limb][1], grippers[:, i])


def test_clearances_find_crossing_limbs_and_pass_the_baseline(baseline_dir):
    """A limb laid along the chassis edge into limb b is found crossing, also in a
    trajectory that only passes through that pose; the baseline keeps its limbs apart."""
    import climbot
    from climbot.io.files import read_trajectory
    from climbot.model.collision import clearances
    from climbot.model.params import CollisionModel
    from climbot.model.trajectory import Segment, Trajectory
    model = climbot.model_for()
    q0 = climbot.home_pose()
    q1 = q0.copy()
    q1[6] = 2 * np.pi - 0.3  # limb a swung towards vertex b
    q1[3] = 0.1
    col = CollisionModel()
    crossing = clearances(model, Trajectory((Segment(
        1, "ab", "c", "tau_e", np.array([0.0, 1.0]), np.array([q1, q1]), np.zeros((2, 9)),
        np.zeros((2, 9)), np.zeros((2, 6))),)), col)
    assert crossing.crossing() and crossing.limb_limb_at[1] == "ab"
    through = np.array([q0, q1, q0])
    assert clearances(model, Trajectory((Segment(
        1, "ab", "c", "tau_e", np.array([0.0, 1.0, 2.0]), through, np.zeros((3, 9)),
        np.zeros((3, 9)), np.zeros((3, 6))),)), col).crossing()
    base = clearances(model, read_trajectory(baseline_dir / "trajectory.csv"), col)
    assert not base.crossing() and base.limb_limb > 0.15


@needs_mujoco
def test_verify_checks_every_file_and_names_each_fault(baseline_dir, tmp_path, capsys):
    """A folder of one good file, one cut at a line boundary, one beside a bad summary:
    each is checked and reported, and the command fails."""
    import shutil
    for name in ("good", "cut", "badsummary"):
        shutil.copytree(baseline_dir, tmp_path / name)
    cut = tmp_path / "cut" / "trajectory.csv"
    lines = cut.read_text().splitlines(keepends=True)
    cut.write_text("".join(lines[:150]))
    (tmp_path / "badsummary" / "summary.json").write_text('{"params": {"robot": {')
    assert main(["verify", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert f"PASS {tmp_path / 'good' / 'trajectory.csv'}" in out
    assert (f"FAIL {cut}: 149 samples" in out
            and "of its summary.json have no samples (the file ends at t = " in out)
    assert f"FAIL {tmp_path / 'badsummary' / 'trajectory.csv'}: " in out
    assert f"{tmp_path / 'badsummary' / 'summary.json'}: not valid JSON" in out
    assert "verify: 1 of 3 files passed" in out


@pytest.mark.parametrize("tol", ["-1", "nan", "0"])
def test_verify_refuses_a_tolerance_that_is_not_positive(baseline_dir, capsys, tol):
    assert main(["verify", str(baseline_dir), "--tol", tol]) == 2
    assert f"--tol {float(tol)} is invalid" in capsys.readouterr().err


@pytest.mark.parametrize("flag", ["--out", "--json"])
def test_an_output_path_that_cannot_be_written_is_refused_before_work(tmp_path, capsys, flag):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    if flag == "--out":
        argv = ["optimise", "--step", "1", "--passive", "tau_e", "--out", str(blocker)]
        want = f"--out {blocker} is a file; give a folder"
    else:
        argv = ["model", "--json", str(blocker / "m.json")]
        want = f"--json (its folder) {blocker} is a file"
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert want in err[-1] and "Traceback" not in "\n".join(err)
