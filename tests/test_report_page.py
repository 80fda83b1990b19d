"""report.html: self-contained, whole, its verdicts those of the files, rebuilt the same by
`climbot report`, and opened in headless Chromium (`check_in_browser`).  The pages of the
optimised cycle, a plan, a design and a sweep (and a sweep where no point solved) are
opened where their tests already write them: test_track, test_plan, test_design and
test_sweep."""

import json
import shutil

import pytest
from conftest import check_in_browser, check_report_page

from climbot.cli import main
from climbot.io.report_page import PAGE, write_report_page


def test_a_flight_that_leaves_the_strokes_is_a_failed_page(baseline_command_files, tmp_path,
                                                          capsys):
    """The paper's literal baseline flown in closed loop leaves jack c's stroke: track
    exits 1, and its page says FAILED with the summary's status and reason as its verdict
    (`check_report_page` checks every verdict against the files).  The baseline's page,
    which has no solver, opens too."""
    out = tmp_path / "track"
    assert main(["track", str(baseline_command_files / "trajectory.csv"), "--interpreted",
                 "--out", str(out), "-q"]) == 1
    capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] not in ("ok", "climbed")
    page = check_report_page(out / PAGE)
    assert page["verdicts"]["status"][1] == "fail" and page["overall"] == "fail"
    shutil.copytree(baseline_command_files, tmp_path / "baseline")
    assert "solver status" not in check_report_page(tmp_path / "baseline" / PAGE)["verdicts"]
    assert check_in_browser(tmp_path) == 2  # one browser for both pages


def test_the_command_rebuilds_the_same_page_and_refuses_a_folder_without_a_record(
        baseline_command_files, tmp_path, capsys):
    folder = tmp_path / baseline_command_files.name  # the page's title names the folder
    shutil.copytree(baseline_command_files, folder)
    written = (folder / PAGE).read_bytes()
    (folder / PAGE).unlink()
    assert main(["report", str(folder), "-q"]) == 0
    assert (folder / PAGE).read_bytes() == written  # the same files give the same page
    capsys.readouterr()
    empty = tmp_path / "empty"
    empty.mkdir()
    for bad, words in ((tmp_path / "missing", "no such folder"),
                       (folder / "summary.json", "is a file"),
                       (empty, "no summary.json")):
        assert main(["report", str(bad)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(bad) in err[0] and words in err[0], err
        assert "summary.json" in err[0] and "sweep.csv" in err[0]  # what would be valid


def test_a_report_is_escaped_and_an_animation_embedded(baseline_command_files, tmp_path):
    """A copy of the baseline's folder, given a two-frame GIF of its two figures (climbot's
    own animation takes seconds per frame; the page only embeds the file) and a report
    with raw HTML and a row with a bare |: the HTML is shown as text (no element is made
    of it), the bad row is flagged above its table, and the GIF is embedded and shown
    (check_in_browser)."""
    from PIL import Image
    folder = tmp_path / "base"
    shutil.copytree(baseline_command_files, folder)
    frames = [Image.open(folder / name).convert("RGB").resize((600, 400))
              for name in ("efforts.png", "joints.png")]
    frames[0].save(folder / "cycle.gif", save_all=True, append_images=frames[1:],
                   duration=200, loop=0)
    (folder / "extra.md").write_text("# Extra\n\n<script>alert(1)</script> <img src=x>\n\n"
                                     "| a | b |\n|---|---|\n| peak |F_a| | 1 |\n")
    text = write_report_page(folder).read_text()
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in text and "<script" not in text
    assert "extra.md: 1 table row(s) whose count of cells is not their header's" in text
    (folder / "extra.md").unlink()  # check_report_page's assert_tables reads the folder
    write_report_page(folder)
    page = check_report_page(folder / PAGE)
    assert any(v.startswith("data:image/gif;base64,") for t, _, v in page["refs"] if t == "img")
    assert check_in_browser(folder) == 1


def test_verify_refreshes_the_page_of_the_folder_it_checked(baseline_command_files, tmp_path,
                                                           capsys):
    pytest.importorskip("mujoco")
    folder = tmp_path / "base"
    shutil.copytree(baseline_command_files, folder)
    assert check_report_page(folder / PAGE)["verdicts"]["verify (MuJoCo replay)"][1] == "info"
    assert main(["verify", str(folder)]) == 0
    capsys.readouterr()
    passed = json.loads((folder / "verify.json").read_text())["passed"]
    text, state = check_report_page(folder / PAGE)["verdicts"]["verify (MuJoCo replay)"]
    assert passed and state == "pass" and text.startswith("passed")


def test_a_run_whose_record_cannot_be_read_is_named_in_the_index(baseline_command_files,
                                                                 tmp_path, capsys):
    """A folder of runs, one of them with a cut summary.json: the others' pages are built
    and linked, the cut one is listed with the reading error and no link, and `climbot
    report` still succeeds; on the cut run itself it is a one-line error, exit 2."""
    top = tmp_path / "top"
    shutil.copytree(baseline_command_files, top)
    for name in ("a", "b"):
        shutil.copytree(baseline_command_files, top / "points" / name)
    cut = top / "points" / "b" / "summary.json"
    cut.write_text(cut.read_text()[:100])
    (top / "points" / "b" / PAGE).unlink()
    assert main(["report", str(top), "-q"]) == 0
    page = check_report_page(top / PAGE)
    links = {v for t, _, v in page["refs"] if t == "a"}
    assert "points/a/report.html" in links and "points/b/report.html" not in links
    assert (top / "points" / "a" / PAGE).is_file() and not (top / "points" / "b" / PAGE).exists()
    assert f"unreadable: {cut}: not valid JSON" in (top / PAGE).read_text()
    capsys.readouterr()
    assert main(["report", str(cut.parent)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{cut}: not valid JSON" in err[0], err


def test_a_design_page_says_which_cases_fly(baseline_command_files, tmp_path):
    """A design folder whose design.json records `--fly`'s flights, one that flies and one
    that does not: the page's verdict counts them, names the one that does not, and
    fails; with both flying it passes (`check_report_page` matches it to design.json)."""
    top = tmp_path / "design"
    for case in ("W=0.4", "W=0.44"):
        shutil.copytree(baseline_command_files, top / "design" / case)
    record = {"status": "ok", "flight": {"W=0.4": {"flies": True}, "W=0.44": {"flies": False}}}
    (top / "design.json").write_text(json.dumps(record))
    write_report_page(top)
    verdict = check_report_page(top / PAGE)["verdicts"]["cases flown on MuJoCo"]
    assert verdict == ("1 of 2 fly (not: W=0.44)", "fail")
    record["flight"]["W=0.44"]["flies"] = True
    (top / "design.json").write_text(json.dumps(record))
    write_report_page(top)
    assert check_report_page(top / PAGE)["verdicts"]["cases flown on MuJoCo"][1] == "pass"
