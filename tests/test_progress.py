"""The progress component: its ETA with several workers (a fake clock), its lines, and
when the command line draws its bar; the markdown tables' one renderer."""

import io
import logging

import pytest

from climbot.io.markdown import cell, markdown_table, table_columns, tables
from climbot.runtime.progress import Eta, Progress, bar_wanted, duration, enable_bar


class Clock:
    """A clock the test moves."""

    def __init__(self, t: float = 0.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def two_at_a_time(items: int = 8, build: float = 60.0, each: float = 10.0):
    """An Eta of `items` items of `each` s on 2 workers, begun after a `build`; the
    completions two at a time.  Yields (done, ETA, actual time left) after each one."""
    clock = Clock()
    eta = Eta(items, 2, clock)
    clock.t = build
    eta.begin()
    end = build + each * items / 2
    for k in range(items):
        clock.t = build + each * (k // 2 + 1)
        eta.complete()
        yield eta.done, eta.eta(), end - clock.t


def test_the_eta_of_two_workers_is_the_time_left_at_a_quarter_a_half_and_three_quarters():
    seen = {done: (eta, left) for done, eta, left in two_at_a_time()}
    for done in (2, 4, 6):  # 25 %, 50 %, 75 %
        eta, left = seen[done]
        assert eta == pytest.approx(left), (done, eta, left)
    # between the two of a pair, it is off by half an item's time (the second is due)
    for done in (1, 3, 5, 7):
        eta, left = seen[done]
        assert abs(eta - left) <= 5.0 + 1e-9, (done, eta, left)
    assert seen[8][0] == 0.0


def test_the_old_estimates_would_not_have_been_honest():
    """What the sweep printed before (the mean time per item since a start that included
    the build), and the per-item time not divided by the workers, are far off where the
    Eta is right: the test of the Eta above can tell them apart."""
    build, each = 60.0, 10.0
    done, t, left = 2, build + each, 30.0
    from_run_start = t / done * (8 - done)
    per_item_time = each * (8 - done)
    assert from_run_start > 3 * left and per_item_time > 1.9 * left
    assert dict((d, e) for d, e, _ in two_at_a_time())[2] == pytest.approx(left)


def test_the_rate_is_recent_and_follows_a_change_of_pace():
    clock = Clock()
    eta = Eta(40, 1, clock)
    for _ in range(10):  # 10 s each, then 2 s each
        clock.t += 10.0
        eta.complete()
    for _ in range(10):
        clock.t += 2.0
        eta.complete()
    assert eta.per_item() == pytest.approx(2.0)
    assert eta.rate() == pytest.approx(0.5)
    assert eta.eta() == pytest.approx(20 * 2.0)
    clock.t += 3.0  # between completions the ETA counts down
    assert eta.eta(clock()) == pytest.approx(37.0)


def test_without_a_total_or_an_item_there_is_no_eta():
    clock = Clock()
    eta = Eta(None, 2, clock)
    assert eta.per_item() is None and eta.eta() is None
    clock.t = 4.0
    eta.complete(2)
    assert eta.per_item() == pytest.approx(2.0) and eta.eta() is None
    assert duration(None) == "?" and duration(42.4) == "42 s"
    assert duration(185) == "3 min 05 s" and duration(3725) == "1 h 02 min"


def test_a_task_says_count_rate_and_eta_in_its_line():
    clock = Clock()
    stream = io.StringIO()
    say = Progress(stream, clock=clock)
    with say.task("sweep points", 4, 2, "point") as task:
        clock.t = 10.0
        task.begin()
        clock.t = 22.0
        task.advance("m_piston=2: ok")
        clock.t = 23.0
        task.advance("m_piston=2.5: ok")
    lines = stream.getvalue().splitlines()
    assert lines[0] == ("[   22.0 s] [1/4] m_piston=2: ok; sweep points 25 %, 6.0 s per point, "
                        "ETA 18 s")
    assert lines[1].endswith("[2/4] m_piston=2.5: ok; sweep points 50 %, 6.5 s per point, "
                             "ETA 13 s")
    kid = say.child("sequence: ")
    kid("relaxation")
    assert stream.getvalue().splitlines()[-1] == "[   23.0 s] sequence: relaxation"


def test_the_lines_go_to_the_progress_logger_for_a_library_user(caplog):
    with caplog.at_level(logging.INFO, logger="climbot.progress"):
        task = Progress(True).task("graph search", None)
        task.advance("expanded home")
        task.close()
    assert [r.name for r in caplog.records] == ["climbot.progress"]
    assert "[1] expanded home; graph search" in caplog.records[0].getMessage()


class Stream(io.StringIO):
    def __init__(self, tty: bool):
        super().__init__()
        self.tty = tty

    def isatty(self):
        return self.tty


def test_the_bar_is_off_without_a_terminal_on_with_progress_and_off_with_quiet():
    assert not bar_wanted(False, 0, Stream(False))
    assert bar_wanted(False, 0, Stream(True))
    assert bar_wanted(True, 0, Stream(False))
    assert not bar_wanted(True, -1, Stream(True))
    assert not bar_wanted(False, -1, Stream(True))


@pytest.mark.parametrize("drawn", [False, True])
def test_the_bar_draws_only_when_enabled_and_the_lines_print_either_way(drawn):
    bar, lines = Stream(False), io.StringIO()
    enable_bar(drawn, bar)
    try:
        with Progress(lines).task("transition catalogue", 3, 2, "transition") as task:
            task.advance("one")
            task.note("iteration 7")
    finally:
        enable_bar(False)
    assert "[1/3] one; transition catalogue 33 %" in lines.getvalue()
    assert ("transition catalogue" in bar.getvalue()) == drawn
    assert ("\x1b[" in bar.getvalue()) == drawn


def test_the_command_line_takes_progress_on_every_command():
    from climbot.cli import build_parser
    parser = build_parser()
    for name in ("optimise", "plan", "sweep", "design", "pareto", "track", "verify"):
        extra = {"plan": ["--to-height", "0.3"], "design": ["--free", "robot.L2"],
                 "track": ["x.csv"], "verify": ["x"]}.get(name, [])
        args = parser.parse_args([name, "--progress", *extra])
        assert args.progress is True
    assert parser.parse_args(["optimise"]).progress is False


# -- markdown tables ----------------------------------------------------------------------


def test_a_cell_escapes_pipes_and_newlines():
    assert cell("peak |F_a|") == r"peak \|F_a\|"
    assert cell("two\nlines") == "two lines"
    assert cell(None) == "" and cell(0.5) == "0.5"
    assert cell(r"already \| escaped") == r"already \| escaped"


def test_a_table_keeps_its_columns_whatever_its_cells_hold():
    text = markdown_table(["step", "quantity", "optimised"],
                          [[1, "peak |F_a|", "3.2"], ["total", "J\n(sum)", None]])
    lines = text.splitlines()
    assert lines[1] == "|---|---|---|"
    assert [table_columns(line) for line in lines] == [3, 3, 3, 3]
    assert lines[2] == r"| 1 | peak \|F_a\| | 3.2 |"
    with pytest.raises(ValueError, match="2 cells for 3 columns"):
        markdown_table(["a", "b", "c"], [[1, 2]])


def test_the_column_count_sees_an_unescaped_pipe():
    assert table_columns("| 1 | peak |F_a| | 3.2 |") == 5  # what comparison.md had
    assert table_columns(r"| 1 | peak \|F_a\| | 3.2 |") == 3
    found = tables("# T\n\n| a | b |\n|---|---|\n| 1 | 2 |\n\ntext\n| c |\n|---|\n")
    assert [len(t) for t in found] == [3, 2]


def test_the_clearance_reads_against_its_gap_and_names_the_obstacle_gap():
    from climbot.io.clearance import clearance_lines
    lines = clearance_lines({"min_limb_limb_m": 0.04994, "required_limb_limb_m": 0.05,
                             "min_limb_obstacle_m": 0.0412, "required_limb_obstacle_m": 0.03,
                             "capsules_overlap": False}, True)
    assert lines == ["smallest limb-limb distance 0.04994 m: at the gap of 0.050 m, which the "
                     "OCP keeps at the collocation points (between them 0.06 mm below it)",
                     "smallest limb-obstacle distance 0.0412 m (gap kept: 0.030 m)"]
    apart = clearance_lines({"min_limb_limb_m": 0.1832, "required_limb_limb_m": 0.05,
                             "min_limb_obstacle_m": None, "capsules_overlap": False}, True)
    assert apart == ["smallest limb-limb distance 0.1832 m (gap kept: 0.050 m)"]
    crossed = clearance_lines({"min_limb_limb_m": 0.0, "required_limb_limb_m": 0.05,
                               "min_limb_obstacle_m": None, "capsules_overlap": True}, True)
    assert crossed == ["smallest limb-limb distance 0.0000 m: 50.0 mm BELOW the gap of "
                       "0.050 m", "the limbs' capsules overlap between the samples"]


def test_a_bound_is_named_by_what_holds_it():
    from ocp.design.space import what_binds
    assert what_binds("limits.d_max", "upper", 0.1, 0.05, 0.2, True) == \
        "the stroke rule d_max <= L1"
    assert what_binds("limits.d_max", "upper", 0.2, 0.05, 0.2, True) == "its upper bound 0.2 m"
    assert what_binds("robot.L1", "lower", 0.1, 0.05, 0.2, True) == \
        "the stroke rule d_max <= L1"
    assert what_binds("robot.L2", "lower", 0.05, 0.05, 0.2, True) == "its lower bound 0.05 m"
    assert what_binds("robot.L2", "", 0.12, 0.05, 0.2, True) == ""


def test_reports_are_titled_by_what_was_solved():
    from climbot.io.reports import solved_kind, solved_label
    gait = {"steps": [{}] * 5}
    assert solved_label({"command": "optimise", "steps_optimised": [2], "gait": gait}) == \
        "step 2 (optimise)"
    assert solved_kind({"command": "optimise", "steps_optimised": [1, 2, 3, 4, 5],
                        "gait": gait, "cycles": 1}) == "cycle"
    plan = {"command": "optimise", "plan": {"to_height": 0.3}, "steps": [{}] * 4}
    assert solved_kind(plan) == "plan" and solved_label(plan) == "plan to 0.3 m (4 steps)"
    assert solved_label({"command": "baseline"}) == "baseline"


def test_with_the_items_own_durations_the_eta_credits_the_items_in_flight():
    """A 2-worker sweep of 4 unequal points, as measured (docs/performance.md): begun at
    147 s, the points ended at 442, 577, 707 and 721 s after 295, 430, 130 and 279 s of
    their own.  Without the credit, the ETA at 75 % was 140 s for 14 s left."""
    clock = Clock(147.0)
    eta = Eta(4, 2, clock)
    seen = {}
    for end, took in ((442.0, 295.0), (577.0, 430.0), (707.0, 130.0), (721.0, 279.0)):
        clock.t = end
        eta.complete(duration=took)
        seen[eta.done] = (eta.eta(), 721.0 - end)
    assert seen[1][0] == pytest.approx(295.0) and seen[1][1] == 279.0  # 25 %
    assert seen[3][0] == pytest.approx(20.0) and seen[3][1] == 14.0  # 75 %
    assert seen[2][0] < 300.0  # 50 %: 144 s left; the next point was the fastest
    assert eta.in_flight(721.0) == 0.0 and seen[4][0] == 0.0
    plain = Eta(4, 2, Clock(147.0))  # the same without the durations: no credit
    for end in (442.0, 577.0, 707.0):
        plain.complete(t=end)
    assert plain.eta() > 5 * seen[3][0]


def test_an_upper_bound_of_a_total_shows_its_eta_as_one():
    clock, stream = Clock(), io.StringIO()
    with Progress(stream, clock=clock).task("transition catalogue", 10, 2, "transition",
                                            bound=True) as task:
        clock.t = 4.0
        task.advance("batch")
    assert stream.getvalue().rstrip().endswith("2.0 s per transition, ETA <= 18 s")
