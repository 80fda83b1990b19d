"""Bad input to the newer commands: files that are not what they claim, counts that would
run away, flags of the other kind of sweep, heights between rungs, trajectories that are
not the robot's, stale temporaries.  Each is one line on stderr, exit 2, before any work."""

import json
import os
import subprocess
import sys
import tracemalloc
from unittest import mock

import casadi as ca
import numpy as np
import pytest

from climbot.cli import main
from climbot.runtime.caps import CAPS, HARD, check_count
from climbot.runtime.errors import InputError
from climbot.runtime.store import atomic_write_text, sweep_stale, temp_folder


def _no_solver(*args, **kwargs):
    raise AssertionError("an NLP solver or integrator was built before the input was refused")


def _refused(capsys, argv, *words):
    """Run the command in-process; it must exit 2 with one line naming `words`, without
    building an NLP solver or an integrator first (each raises here)."""
    with mock.patch.object(ca, "nlpsol", _no_solver), \
            mock.patch.object(ca, "integrator", _no_solver):
        code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, (argv, err)
    assert len(err) == 1 and err[0].startswith(f"climbot {argv[0]}: error: "), err
    for w in words:
        assert w in err[0], (w, err[0])
    return err[0]


@pytest.fixture(scope="module")
def flown(tmp_path_factory, baseline_command_files):
    """A baseline's trajectory.csv and summary.json (`climbot baseline --samples 41`,
    conftest's run, copied), and a PNG that is not text."""
    import shutil
    out = tmp_path_factory.mktemp("flown")
    shutil.copytree(baseline_command_files, out / "base")
    png = out / "picture.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
    return out


def _copy(src, dst, rows=None, summary=True, edit=None):
    dst.mkdir(parents=True, exist_ok=True)
    lines = (src / "trajectory.csv").read_text().splitlines(keepends=True)
    (dst / "trajectory.csv").write_text("".join(lines if rows is None else lines[:rows]))
    if summary:
        data = json.loads((src / "summary.json").read_text())
        if edit:
            edit(data)
        (dst / "summary.json").write_text(json.dumps(data))
    return dst / "trajectory.csv"


@pytest.mark.parametrize("argv", [
    ["track", "{png}"],
    ["track", "{base}/trajectory.csv", "--robot", "{png}"],
    ["track", "{base}/trajectory.csv", "--plant", "{png}"],
    ["optimise", "--config", "{png}"],
    ["pareto", "--optimum", "{png}"],
    ["sweep", "--track", "{png}"],
    ["verify", "{png}"],
])
def test_a_binary_file_is_named_by_every_reader(flown, capsys, argv, tmp_path):
    argv = [a.format(png=flown / "picture.png", base=flown / "base") for a in argv]
    line = _refused(capsys, [*argv, "--out", str(tmp_path / "o")] if argv[0] != "verify"
                    else argv, "picture.png", "not")
    assert "UTF-8" in line or "not a" in line


def test_a_summary_that_is_not_json_is_named(flown, capsys, tmp_path):
    path = _copy(flown / "base", tmp_path / "f", summary=False)
    (tmp_path / "f" / "summary.json").write_text('{"params": ')
    _refused(capsys, ["track", str(path), "--out", str(tmp_path / "o")], "summary.json",
             "not valid JSON")


def test_a_file_cut_mid_row_names_the_row(flown, capsys, tmp_path):
    path = _copy(flown / "base", tmp_path / "f")
    path.write_text(path.read_text()[:3000])
    _refused(capsys, ["track", str(path), "--out", str(tmp_path / "o")], "row", "values for",
             "columns")


def test_track_refuses_a_file_cut_at_a_rows_end(flown, capsys, tmp_path):
    """Whole rows missing: every row reads, but the summary's later steps have no
    samples (it used to fly as "ok: 4 of 4 targets")."""
    path = _copy(flown / "base", tmp_path / "f", rows=120)
    _refused(capsys, ["track", str(path), "--out", str(tmp_path / "o")], "steps",
             "have no samples")
    assert not (tmp_path / "o").exists()


def test_track_refuses_an_altered_step_column(flown, capsys, tmp_path):
    """One row's step changed to 9: the file reads, but step 1 is split in two and step 9
    is not in its summary."""
    path = _copy(flown / "base", tmp_path / "f")
    lines = path.read_text().splitlines(keepends=True)
    cells = lines[10].split(",")
    cells[1] = "9"
    lines[10] = ",".join(cells)
    path.write_text("".join(lines))
    _refused(capsys, ["track", str(path), "--out", str(tmp_path / "o")],
             "step 1 appears twice")


def test_track_refuses_another_robots_motion(flown, capsys, tmp_path):
    """The file's motion with a summary whose L2 is 0.12 m: the held grippers would slide
    by millimetres, so the file is not this robot's motion."""
    def longer(data):
        data["params"]["robot"]["L2"] = 0.12
    path = _copy(flown / "base", tmp_path / "f", edit=longer)
    line = _refused(capsys, ["track", str(path), "--out", str(tmp_path / "o")],
                    "held gripper", "tolerance")
    moved = float(line.split(" moves ")[1].split(" m ")[0])
    assert 1e-3 < moved < 0.05, line


def test_track_without_a_summary_needs_the_robot(flown, capsys, tmp_path):
    path = _copy(flown / "base", tmp_path / "f", summary=False)
    _refused(capsys, ["track", str(path), "--out", str(tmp_path / "o")], "--robot SCENARIO",
             "no summary.json")
    code = main(["track", str(path), "--robot", "paper", "--out", str(tmp_path / "o"), "-q",
                 "--interpreted"])
    capsys.readouterr()
    assert code in (0, 1) and (tmp_path / "o" / "summary.json").is_file()
    flown_summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert flown_summary["tracking"]["steps_planned"] == 5


def test_the_grasp_check_passes_the_robots_own_files_and_fails_a_slid_one(flown):
    from climbot.io.files import read_trajectory
    from climbot.model.params import Params
    from climbot.sim.verify import GRASP_TOL, grasp_slip
    traj = read_trajectory(flown / "base" / "trajectory.csv")
    assert grasp_slip(traj, Params())[0] < 1e-9
    seg = traj.segments[2]
    seg.q[5:, 0] += 2 * GRASP_TOL  # the chassis shifts: both held grippers move with it
    worst, step, limb = grasp_slip(traj, Params())
    assert worst == pytest.approx(2 * GRASP_TOL, rel=1e-6) and step == seg.step
    assert limb in seg.grasping


@pytest.mark.parametrize("argv, words", [
    (["pareto", "--points", "1000000"], ("--points 1000000", "1,000,000 pareto points",
                                          "--large")),
    (["design", "--free", "robot.L2", "--trusses", "W=0.38:0.42:1000000"],
     ("--trusses W=0.38:0.42:1000000", "design cases", "--large")),
    (["sweep", "--vary", "robot.m_piston=1:3:40", "--vary", "robot.m_chassis=3:5:40"],
     ("1,600 sweep points", "--large")),
    (["sweep", "--vary", "robot.m_piston=1:3:2000000000"], ("axis values", "memory")),
    (["plan", "--to-height", "1e6"], ("--to-height 1e+06 m", "above the truss's top")),
    (["plan", "--to-height", "1.8", "--config", "{tall}"], ("18 plan rungs", "--large")),
    (["manipulate", "--T", "1e7"], ("--T 1e+07 s", "memory")),
    (["manipulate", "--T", "20000"], ("20,000,000 manipulation control steps", "--large")),
])
def test_runaway_counts_are_refused_before_any_work(capsys, tmp_path, argv, words,
                                                    monkeypatch):
    tall = tmp_path / "tall.toml"
    tall.write_text("[truss]\ntop = 5.0\n")
    monkeypatch.setitem(CAPS, "plan rungs", 10)  # the default cap, 50, needs a 5 m truss
    argv = [a.format(tall=tall) for a in argv]
    _refused(capsys, [*argv, "--out", str(tmp_path / "o")], *words)
    assert not (tmp_path / "o").exists()


def test_large_lifts_a_cap_but_not_the_memory_bound():
    check_count("pareto points", CAPS["pareto points"] + 1, "points", 101, large=True)
    with pytest.raises(InputError, match="large = True"):
        check_count("pareto points", CAPS["pareto points"] + 1, "points", 101)
    with pytest.raises(InputError, match="fit in memory"):
        check_count("sweep points", HARD + 1, None, "the grid", large=True)


def test_a_huge_axis_is_refused_without_allocating_it():
    from ocp.sweep import parse_axis
    tracemalloc.start()
    try:
        with pytest.raises(InputError, match="axis values"):
            parse_axis("W", f"0.3:0.5:{10 * HARD}")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1_000_000, peak  # bytes: the axis would take 8 * 10 * HARD


@pytest.mark.parametrize("height, words", [
    ("0.25", ("not a whole number of rungs", "give 0.2 or 0.3")),
    ("0.05", ("not a whole number of rungs", "give 0.1")),
    ("2.1", ("above the truss's top at 2 m",)),
])
def test_a_plan_height_between_rungs_names_the_nearest(capsys, tmp_path, height, words):
    _refused(capsys, ["plan", "--to-height", height, "--out", str(tmp_path / "o")], *words)


def test_a_plan_holds_no_site_above_the_truss_top():
    from climbot.gait.steps import Site
    from climbot.model.params import Params, Truss
    from ocp.plan import PlanOptions, usable_sites
    usable = usable_sites(Params(truss=Truss(top=0.5)), PlanOptions(0.3))
    assert usable(Site(1, 0.5)) and not usable(Site(1, 0.6))


@pytest.mark.parametrize("argv, words", [
    (["sweep", "--controller", "fbl", "--vary", "robot.m_piston=2,3"],
     ("--controller", "tracking sweep only", "--track")),
    (["sweep", "--interpreted", "--plant-engine", "mujoco"],
     ("--plant-engine, --interpreted", "tracking sweep only")),
    (["sweep", "--track", "{base}/trajectory.csv", "--schedules", "paper"],
     ("--schedules", "optimisation sweep")),
    (["sweep", "--track", "{base}/trajectory.csv", "--point-time-limit", "60"],
     ("--point-time-limit", "optimisation sweep")),
    (["sweep", "--track", "{base}/trajectory.csv", "--vary", "robot.L2=0.1,0.12"],
     ("the axis robot.L2", "geometry of the flown robot")),
    (["sweep", "--track", "{base}/trajectory.csv", "--W", "0.4,0.42"],
     ("the axis truss.W", "geometry of the flown robot")),
    (["sweep", "--track", "{base}/trajectory.csv", "--config", "wide-truss"],
     ("the scenario (its truss.W", "geometry of the flown robot")),
])
def test_each_sweep_flag_belongs_to_its_kind(flown, capsys, tmp_path, argv, words):
    argv = [a.format(base=flown / "base") for a in argv]
    _refused(capsys, [*argv, "--out", str(tmp_path / "o")], *words)
    assert not (tmp_path / "o").exists()


def test_stale_temporaries_of_dead_writers_go_and_live_ones_stay(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    pid = int(dead.stdout)
    (tmp_path / f".r.json.{pid}.abc123.tmp").write_text("half")
    (tmp_path / f".nlp_x.so.{pid}.q1w2e3.tmp").mkdir()
    (tmp_path / f".nlp_x.so.{pid}.q1w2e3.tmp" / "nlp.c").write_text("int x;")
    (tmp_path / ".legacy.json.zz9.tmp").write_text("half")  # no pid: from an older climbot
    live = tmp_path / f".r.json.{os.getpid()}.def456.tmp"
    live.write_text("being written")
    removed = sweep_stale(tmp_path)
    assert sorted(p.name for p in removed) == sorted([
        f".r.json.{pid}.abc123.tmp", f".nlp_x.so.{pid}.q1w2e3.tmp", ".legacy.json.zz9.tmp"])
    assert live.is_file() and sorted(p.name for p in tmp_path.iterdir()) == [live.name]


def test_every_temporary_is_named_for_its_writer(tmp_path):
    seen = []
    with temp_folder(tmp_path, "lib.so") as folder:
        seen.append(os.path.basename(folder))
        assert sweep_stale(tmp_path) == []  # ours, alive
    assert seen[0].startswith(f".lib.so.{os.getpid()}.") and seen[0].endswith(".tmp")
    assert not any(tmp_path.iterdir())
    atomic_write_text(tmp_path / "a.txt", "x")
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_an_output_folder_is_swept_of_a_killed_runs_temporaries(tmp_path):
    from climbot.io.files import writable_folder
    stale = tmp_path / ".trajectory.csv.999999999.abc.tmp"
    stale.write_text("cut")
    writable_folder(tmp_path)
    assert not stale.exists()


def test_a_design_report_says_which_folders_hold_no_result():
    from ocp.design.report import files_markdown, written_cases
    summary = {"status": "crossing", "cases": [
        {"case": "W=0.38", "written": True, "crossing": False, "resolve_status": "x"},
        {"case": "W=0.42", "written": False, "crossing": True, "resolve_status": "x"}]}
    text = "\n".join(files_markdown(summary))
    assert "`design/W=0.38/`: the design's motion" in text
    assert "`design/W=0.42/` holds no motion: its limbs pass through each other" in text
    assert "The design is not a result" in text and "`crossing`" in text
    assert written_cases(summary) == ["W=0.38"]
    summary["status"] = "ok"
    assert "The design is not a result" not in "\n".join(files_markdown(summary))


def test_a_design_round_clears_the_previous_rounds_motion(tmp_path):
    from ocp.design.study import CASE_FILES, _clear_case
    for name in (*CASE_FILES, "keep.txt"):
        (tmp_path / name).write_text("round 1")
    (tmp_path / "research").mkdir()
    _clear_case(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt", "research"]
    _clear_case(tmp_path / "missing")  # a case never written: nothing to clear


def test_the_truss_top_is_a_validated_scenario_value(tmp_path):
    from climbot.scenario import load
    path = tmp_path / "s.toml"
    path.write_text("[truss]\ntop = -1\n")
    with pytest.raises(InputError, match="top = -1"):
        load(path)
    path.write_text("[truss]\ntop = 3.5\n")
    assert load(path).params.truss.top == 3.5
    assert np.isclose(load("paper").params.truss.top, 2.0)


@pytest.mark.parametrize("argv, words", [
    (["optimise", "--config", ""], ("--config '' is empty",)),
    (["plan", "--to-height", "0.1", "--to-height", "0.3"],
     ("--to-height given twice (0.1 and 0.3)",)),
    (["sweep", "--W", "0.38,0.4", "--W", "0.42"], ("--W given twice",)),
    (["pareto", "--points", "many"], ("invalid int value: 'many'", "climbot pareto --help")),
    (["track", "x.csv", "--dt", "-1e-3"], ("--dt", "--flag=VALUE")),
    (["plan", "--to-height", "0.1000001"], ("--to-height 0.1000001 m", "give 0.1 or 0.2")),
    (["plan", "--to-height", "0.1", "--unusable", "1:0.1,,0:0.3"], ("an empty item",)),
    (["plan", "--to-height", "0.1", "--max-rise", "1000000"],
     ("--max-rise 1000000 is invalid", "from 1 to 20")),
    (["plan", "--to-height", "0.1", "--N", "1000000"], ("--N 1000000 is invalid",
                                                       "from 2 to 1000")),
    (["optimise", "--cycles", "1000"], ("--cycles 1000 is invalid",)),
    (["optimise", "--N", "0"], ("--N 0 is invalid",)),
    (["baseline", "--samples", "1000000000"], ("--samples 1000000000 is invalid",)),
    (["manipulate", "--T", "0"], ("--T 0.0 s is invalid",)),
    (["sweep", "--point-time-limit", "0"], ("--point-time-limit 0.0 s is invalid",)),
    (["plan", "--to-height", "0.1", "--H", "2.5"], ("top = 2.0 is invalid", "below H")),
    (["plan", "--to-height", "-0.1"], ("--to-height -0.1 m is invalid",)),
    (["optimise", "--W", "nan"], ("--W nan m is invalid",)),
    (["optimise", "--workers", "100000"], ("--workers 100000 is invalid",)),
    (["optimise", "--step", "1", "--max-time", "0.1"],
     ("--max-time 0.1 s is below the 1 step(s)' shortest time", "0.25 s")),
])
def test_argument_mistakes_of_every_kind_are_one_line(capsys, tmp_path, argv, words):
    """Repeated flags, argparse's own errors, counts that build huge NLPs, empty items:
    each one line on stderr with exit 2, naming the flag."""
    code = None
    try:
        code = main([*argv, "--out", str(tmp_path / "o")])
    except SystemExit as exc:  # argparse's errors exit from inside parse_args
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    for w in words:
        assert w in err[0], (w, err[0])
    assert not (tmp_path / "o").exists()


def test_a_file_too_big_to_be_climbots_is_refused_unread(tmp_path, capsys, monkeypatch):
    import climbot.runtime.reading as reading
    monkeypatch.setattr(reading, "MAX_TEXT_BYTES", 100)
    big = tmp_path / "big.toml"
    big.write_text("# " + "x" * 200 + "\n")
    _refused(capsys, ["optimise", "--config", str(big), "--out", str(tmp_path / "o")],
             "--config", "big.toml: over", "MB")


def test_a_summary_without_params_is_not_a_climbot_summary(flown, capsys, tmp_path):
    path = _copy(flown / "base", tmp_path / "f", edit=lambda d: d.pop("params"))
    _refused(capsys, ["track", str(path), "--out", str(tmp_path / "o")], "has no params")


def test_track_refuses_a_motion_on_another_truss(flown, capsys, tmp_path):
    """The file's robot with a summary whose poles are 0.42 m apart: the grasps hold, but
    not on that truss's poles."""
    def wider(data):
        data["params"]["truss"]["W"] = 0.42
    path = _copy(flown / "base", tmp_path / "f", edit=wider)
    _refused(capsys, ["track", str(path), "--out", str(tmp_path / "o")], "off the poles",
             "W = 0.42 m")


def test_track_never_writes_over_the_file_it_flies(flown, capsys, tmp_path):
    path = _copy(flown / "base", tmp_path / "f")
    before = path.read_bytes()
    _refused(capsys, ["track", str(path), "--out", str(path.parent)], "--out",
             "would overwrite trajectory.csv")
    assert path.read_bytes() == before


def test_a_control_period_that_would_not_fit_is_refused(flown, capsys, tmp_path):
    path = flown / "base" / "trajectory.csv"
    _refused(capsys, ["track", str(path), "--dt", "1e-9", "--out", str(tmp_path / "o")],
             "--dt 1e-09 s over the file's 5 s", "fit in memory")
    _refused(capsys, ["track", str(path), "--dt=1e-7", "--out", str(tmp_path / "o")],
             "50,000,000 track control steps", "--large")


def test_a_first_step_that_diverges_leaves_only_a_summary(flown, capsys, tmp_path):
    """A payload of 1e9 kg: the loop diverges at once; the run says so, exit 1, and its
    folder holds a summary.json saying nothing was flown and its page saying so (no
    traceback, no stale file)."""
    out = tmp_path / "o"
    out.mkdir()
    (out / "trajectory.csv").write_text("an earlier run's")
    code = main(["track", str(flown / "base" / "trajectory.csv"), "--payload", "1e9",
                 "--interpreted", "--out", str(out), "-q"])  # (gcc would add ~20 s)
    text = capsys.readouterr()
    assert code == 1 and "Traceback" not in text.err
    assert "nothing was flown" in text.out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "diverged" and summary["flown"] is False
    assert sorted(p.name for p in out.iterdir()) == ["report.html", "summary.json"]
    page = (out / "report.html").read_text()
    assert "FAILED" in page and "diverged" in page
