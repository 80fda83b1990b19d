"""The figures say what they show: every panel with data has its labels, no legend sits on
the data, the axes fit it, categories are drawn as categories, and a failed status is on
the figure.  Each figure function is called on a real trajectory (the paper's baseline)
or on records of the shape its command writes; its figure is checked as drawn, before it
is saved, and the PNG it writes must not be blank.  No snapshot: nothing here compares
pixels with a stored image."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import matplotlib.pyplot as plt
import numpy as np
import pytest
from conftest import assert_picture
from matplotlib.image import AxesImage
from matplotlib.lines import Line2D

import climbot.io.plots as plots
from climbot.io.style import LIMB_COLOURS
from climbot.model.kinematics import EFFORTS
from climbot.model.params import Params
from climbot.model.trajectory import Trajectory

DRAWN = []


@pytest.fixture(autouse=True)
def keep_figures(monkeypatch):
    """Each figure, drawn, as `plots.save` receives it (then saved as usual)."""
    DRAWN.clear()
    real = plots.save

    def save(fig, path, dpi=110):
        fig.draw_without_rendering()
        DRAWN.append(fig)
        return real(fig, path, dpi)
    monkeypatch.setattr(plots, "save", save)


def _data_axes(fig):
    return [ax for ax in fig.axes if ax.axison and (ax.lines or ax.images or ax.collections
                                                    or ax.patches)
            and ax.get_label() != "<colorbar>"]


def _points(ax) -> np.ndarray:
    """Display coordinates of every data vertex of the axes' lines (a line with one point,
    a marker, counts too)."""
    pts = [ax.transData.transform(np.column_stack(line.get_data()).astype(float))
           for line in ax.lines if len(line.get_xdata())]
    return np.vstack(pts) if pts else np.zeros((0, 2))


def check_figure(fig) -> None:
    """Labels on every data panel, a title, and no legend over any data point."""
    axes = _data_axes(fig)
    assert axes, "a figure with no data"
    assert fig.get_suptitle() or all(ax.get_title() for ax in axes)
    for ax in axes:  # a panel sharing its neighbour's y axis, tick labels hidden, needs none
        shown = any(t.get_visible() and t.get_text() for t in ax.yaxis.get_ticklabels())
        assert ax.get_ylabel() or not shown, ax
        assert ax.get_title() or len(axes) == 1, ax
    columns = {}
    for ax in axes:
        box = ax.get_position()
        columns.setdefault(round(box.x0, 2), []).append(ax)
    for col in columns.values():
        assert min(col, key=lambda a: a.get_position().y0).get_xlabel(), col
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend()] + list(fig.legends)
    for legend in legends:
        box = legend.get_window_extent()
        for ax in axes:
            pts = _points(ax)
            inside = ((pts[:, 0] > box.x0) & (pts[:, 0] < box.x1) & (pts[:, 1] > box.y0)
                      & (pts[:, 1] < box.y1))
            clip = ax.get_window_extent()
            inside &= ((pts[:, 0] >= clip.x0) & (pts[:, 0] <= clip.x1)
                       & (pts[:, 1] >= clip.y0) & (pts[:, 1] <= clip.y1))
            assert not inside.any(), (legend.get_texts()[0].get_text(), int(inside.sum()))


@pytest.fixture(scope="module")
def cycle(paper_baselines) -> Trajectory:
    return paper_baselines["consistent"]


def test_the_effort_and_joint_panels_are_labelled_and_numbered_by_step(cycle, tmp_path):
    plots.plot_efforts({"consistent baseline": cycle, "optimised": cycle},
                       tmp_path / "efforts.png", "Efforts")
    fig = DRAWN[-1]
    check_figure(fig)
    titles = [ax.get_title() for ax in _data_axes(fig)]
    assert titles == list(plots.EFFORT_NAMES.values())
    for ax, name in zip(_data_axes(fig), EFFORTS):
        assert ax.title.get_color() == LIMB_COLOURS[plots.EFFORT_NAMES[name][-1]]
    steps = [t.get_text() for t in _data_axes(fig)[0].texts]
    assert steps == [f"step {s.step}" for s in cycle.segments]
    assert_picture(tmp_path / "efforts.png")
    plots.plot_joints({"consistent baseline": cycle}, tmp_path / "joints.png")
    check_figure(DRAWN[-1])
    assert {ax.get_ylabel() for ax in _data_axes(DRAWN[-1])} == {"mm", "deg"}


def test_a_failed_verify_and_a_self_check_say_so_on_the_figure(tmp_path):
    rng = np.random.default_rng(3)
    t = np.linspace(0, 1, 50)
    ours = rng.normal(size=(50, 9))
    plots.plot_verification(t, ours, ours + 1e-3, tmp_path / "verify.png", "file: FAIL",
                            tol=1e-6, ok=False)
    fig = DRAWN[-1]
    check_figure(fig)
    assert fig.get_suptitle().startswith("NOT A RESULT")
    assert [ax.get_xlabel() for ax in fig.axes if ax.get_xlabel()].count("t (s)") == 4
    plots.plot_verification(t, ours, ours, tmp_path / "self.png", "file: PASS", tol=1e-6,
                            self_check="MuJoCo against itself")
    fig = DRAWN[-1]
    assert "NOT A RESULT" not in fig.get_suptitle()
    assert any("itself" in txt.get_text() for ax in fig.axes for txt in ax.texts)
    assert_picture(tmp_path / "self.png")


def _tracked(cycle: Trajectory, status="ok", reason="", scale=1.0):
    """A TrackResult's plotted parts, flown = planned × scale on the cycle's samples."""
    t = [seg.t for seg in cycle.segments]
    u = [seg.u * scale for seg in cycle.segments]
    err = [np.full(len(seg.t), 1e-5) for seg in cycle.segments]
    limits = Params().limits
    u_max = [limits.jack_force_max] * 3 + [limits.motor_torque_max] * 3
    return SimpleNamespace(
        series={"t": t, "grip_err": err, "u": u, "u_max": u_max, "planned": cycle},
        options=SimpleNamespace(controller="adaptive", engine="mujoco", payload=1.0,
                                capture=1e-3),
        steps=[{"t_start": float(seg.t[0])} for seg in cycle.segments],
        status=status, reason=reason)


def test_tracking_draws_the_plan_and_fits_the_efforts_not_their_limits(cycle, tmp_path):
    plots.plot_tracking(_tracked(cycle), tmp_path / "tracking.png")
    fig = DRAWN[-1]
    check_figure(fig)
    assert "NOT A RESULT" not in fig.get_suptitle()
    for ax in _data_axes(fig)[1:]:
        labels = [line.get_label() for line in ax.lines]
        assert "applied" in labels and "planned" in labels
        applied = next(line for line in ax.lines if line.get_label() == "applied")
        y = np.asarray(applied.get_ydata())
        lo, hi = ax.get_ylim()
        if np.ptp(y) > 0:  # the curve fills the panel: the 300 N limit is not in view
            assert np.ptp(y) / (hi - lo) > 0.6, (ax.get_title(), np.ptp(y), hi - lo)
    assert fig.legends
    plots.plot_tracking(_tracked(cycle, "missed_grasp", "step 2: gripper a ended 4 mm "
                                 "from its target"), tmp_path / "missed.png")
    assert DRAWN[-1].get_suptitle().startswith("NOT A RESULT: missed_grasp")
    assert_picture(tmp_path / "missed.png")
    pushed = _tracked(cycle)
    pushed.options.push, pushed.options.noise = (0.0, -6.0, 3.5), (1e-4, 1e-3)
    plots.plot_tracking(pushed, tmp_path / "slipped.png",
                        ("slipped", "step 4: gripper b takes 300.3 N along it"))
    fig = DRAWN[-1]
    assert fig.get_suptitle().startswith("NOT A RESULT: slipped")
    assert "pushed (0, -6) N·s at 3.5 s" in fig.get_suptitle()
    assert "noise 0.0001 m, 0.001 m/s" in fig.get_suptitle()
    marks = [line for line in _data_axes(fig)[0].lines if line.get_label().startswith("push")]
    assert len(marks) == 1 and np.allclose(marks[0].get_xdata(), 3.5)


def test_an_effort_near_its_limit_shows_the_limit_line(cycle, tmp_path):
    worst = max(np.abs(seg.u[:, 0]).max() for seg in cycle.segments)
    plots.plot_tracking(_tracked(cycle, scale=0.95 * Params().limits.jack_force_max / worst),
                        tmp_path / "tracking.png")
    ax = _data_axes(DRAWN[-1])[1]
    limit = Params().limits.jack_force_max
    assert any(np.allclose(line.get_ydata(), limit) for line in ax.lines)


def _sweep_records(ys=(0.0,)):
    recs = []
    for i, m in enumerate((2.0, 2.5, 3.0)):
        for y in ys:
            recs.append({"robot.m_piston": m, "truss.W": y, "J": 5.0 + i + y,
                         "peak_F_a": 80.0 + i, "peak_tau_f": 7.0 - i,
                         "status": "Solve_Succeeded" if i < 2 else "Infeasible_Problem_Detected",
                         "schedule": "" if i == 2 else
                         ("tau_e-tau_f-tau_f-tau_e-tau_e" if i == 0 else "tau_d-tau_e")})
    return recs


def test_a_one_axis_sweep_draws_status_and_schedule_as_categories(tmp_path):
    plots.plot_sweep(_sweep_records(), ["robot.m_piston"], tmp_path,
                     "tau_e-tau_f-tau_f-tau_e-tau_e")
    fig = DRAWN[-1]
    check_figure(fig)
    axes = _data_axes(fig)
    assert all(ax.get_xlabel() == "robot.m_piston (kg)" for ax in axes)
    by_title = {ax.get_title(): ax for ax in axes}
    status = by_title["solver status"]
    assert not status.lines  # categories, not a line through them
    assert [t.get_text() for t in status.get_yticklabels()] == [
        "Infeasible_Problem_Detected", "Solve_Succeeded"]
    schedule = by_title["schedule (passive motors)"]
    assert [t.get_text() for t in schedule.get_yticklabels()] == [
        "paper's", "another", "none (no result)"]
    width, height = fig.get_size_inches()
    assert width / height < 3  # rows of panels, not a strip
    assert_picture(tmp_path / "maps.png")


def test_a_two_axis_sweep_maps_categories_with_a_legend(tmp_path):
    plots.plot_sweep(_sweep_records((0.4, 0.45)), ["robot.m_piston", "truss.W"], tmp_path,
                     "tau_e-tau_f-tau_f-tau_e-tau_e")
    fig = DRAWN[-1]
    check_figure(fig)
    status = next(ax for ax in fig.axes if ax.get_title() == "solver status")
    assert isinstance(status.images[0], AxesImage)
    assert [t.get_text() for t in status.get_legend().get_texts()] == [
        "Infeasible_Problem_Detected", "Solve_Succeeded"]
    assert status.get_ylabel() == "truss.W (m)"


def test_side_by_side_controllers_share_one_colour_scale_for_their_errors(tmp_path):
    """A tracking sweep with a controller axis: each controller's gripper-error map uses
    the same colour limits, the smallest and largest error of all controllers, so that a
    colour means one error everywhere (each map's own range would paint both the same)."""
    records = []
    for c, base in (("adaptive", 1e-5), ("mpc", 1e-3)):
        for i, m in enumerate((2.0, 3.0)):
            for j, pay in enumerate((0.0, 4.0)):
                records.append({"robot.m_piston": m, "track.payload": pay,
                                "track.controller": c, "status": "climbed" if j == 0
                                else "missed_grasp", "gripper_rms_m": base * 10 ** (i + j)})
    plots.plot_track_sweep(records, ["robot.m_piston", "track.payload", "track.controller"],
                           tmp_path)
    fig = DRAWN[-1]
    maps = [ax for ax in fig.axes if ax.get_title().endswith("log10 gripper RMS (m)")]
    assert [ax.get_title().split(":")[0] for ax in maps] == ["adaptive", "mpc"]
    limits = {ax.images[0].get_clim() for ax in maps}
    assert limits == {(-5.0, -1.0)}
    assert_picture(tmp_path / "maps.png")


def _front(references):
    pts = [{"valid": True, "time": 0.5 + 0.1 * k, "effort": 3.0 - 0.4 * k} for k in range(5)]
    return {"x": "time", "y": "effort", "units": {"time": "s", "effort": "s"},
            "schedule": ["tau_d"] * 5, "points": pts, "references": references,
            "valid_points": 5, "step_time": [0.1, 4.0],
            "ends": {"min_effort": {"time": 0.5, "effort": 3.0, "steps": 5,
                                    "steps_at_shortest": 5, "steps_at_longest": 0},
                     "min_time": {"time": 0.9, "effort": 1.4, "steps": 5,
                                  "steps_at_shortest": 0, "steps_at_longest": 0}}}


def test_the_front_fills_its_axes_and_names_the_bound_at_its_end(tmp_path):
    far = {"consistent baseline": {"time": 5.0, "effort": 7.8, "dominated": True}}
    plots.plot_pareto(_front(far), tmp_path / "pareto.png")
    fig = DRAWN[-1]
    check_figure(fig)
    ax = fig.axes[0]
    assert ax.get_xlim()[1] < 2.0 and ax.get_ylim()[1] < 5.0  # not stretched to 5 s
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("off scale at time 5" in t for t in legend)
    notes = [t.get_text() for t in ax.texts]
    assert any("5 of 5 steps at the 0.1 s step-time bound" in t for t in notes)
    assert "effort J" in ax.get_ylabel() and ax.get_xlabel() == "cycle time (s)"
    assert_picture(tmp_path / "pareto.png")


def test_a_design_that_did_not_converge_says_so_on_its_figure(tmp_path):
    start = Params()
    design = replace(start, robot=replace(start.robot, L2=0.08))
    summary = {"cases": [{"case": "paper", "start_J": 5.65, "design_J": 2.7}],
               "over": "mean", "start_objective": 5.65, "objective": 2.7,
               "design": {"robot.L2": 0.08}, "status": "crossing"}
    plots.plot_design(summary, [start], [design], tmp_path / "design.png")
    fig = DRAWN[-1]
    check_figure(fig)
    assert fig.get_suptitle().startswith("NOT A RESULT: status crossing")
    plots.plot_design({**summary, "status": "ok"}, [start], [design], tmp_path / "ok.png")
    assert "NOT A RESULT" not in DRAWN[-1].get_suptitle()


def test_the_truss_explains_its_numbers_and_fits_the_paths(cycle, tmp_path):
    from climbot.gait.stance import Site
    plots.plot_truss(cycle, Params(), tmp_path / "truss.png",
                     sites_held={"c": [(1, Site(1, 0.4))]})
    fig = DRAWN[-1]
    check_figure(fig)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("number: the step that grasps it" in t for t in labels)
    ax = fig.axes[0]
    top = max(np.max(line.get_ydata()) for line in ax.lines
              if line.get_label().endswith("path"))
    assert ax.get_ylim()[1] - top < 0.1  # no empty truss above the motion
    assert_picture(tmp_path / "truss.png")


def test_the_animation_colours_each_limb_apart_from_the_chassis(cycle, tmp_path,
                                                                monkeypatch):
    from matplotlib.figure import Figure
    from PIL import Image
    drawn = []  # every artist a frame draws over the still background, in order
    original = Figure.draw_artist

    def recording(fig, artist):
        if isinstance(artist, Line2D):
            drawn.append({"marker": artist.get_marker(), "width": artist.get_linewidth(),
                          "colour": artist.get_color(), "points": len(artist.get_xdata())})
        elif isinstance(artist, plt.Text):
            drawn.append({"text": artist.get_text(),
                          "labels": (artist.axes.get_xlabel(), artist.axes.get_ylabel()),
                          "ylim": artist.axes.get_ylim()})
        return original(fig, artist)
    monkeypatch.setattr(Figure, "draw_artist", recording)
    plots.animate_cycle(Trajectory(cycle.segments[:3]), Params(), tmp_path / "cycle.gif",
                        frames_per_step=3)
    per_frame = [i for i, d in enumerate(drawn) if "text" in d]
    assert len(per_frame) == 9  # three frames in each of three steps
    frames = []
    for end in (per_frame[0], per_frame[-1]):
        lines = drawn[end - 6:end]
        frames.append({"labels": drawn[end]["labels"], "ylim": drawn[end]["ylim"],
                       "limbs": [d["colour"] for d in lines if d["width"] == 4],
                       "holding": [d["marker"] == "s" for d in lines
                                   if d["points"] == 1 and d["marker"] in ("s", "o")]})
    assert drawn[per_frame[0]]["text"].startswith("step 1: a, b hold")
    with Image.open(tmp_path / "cycle.gif") as gif:
        assert gif.n_frames == 9 and gif.info["loop"] == 0
        stills = []
        for n in (0, 8):
            gif.seek(n)
            stills.append(np.asarray(gif.convert("RGB"), float))
    assert np.abs(stills[0] - stills[1]).max() > 100  # the robot moves between them
    first, last = frames
    assert first["labels"] == ("x (m)", "y (m)")
    assert first["limbs"] == [LIMB_COLOURS[k] for k in "abc"]
    assert first["holding"] == [True, True, False]  # step 1: a and b hold, c moves
    # step 3's last sample: b has grasped 1:0.1, so all three hold
    assert last["holding"] == [True, True, True]
    assert first["ylim"][1] < 1.0


def test_the_filmstrip_shows_each_step_end_with_the_grasp_made(cycle, tmp_path):
    plots.plot_filmstrip(cycle, Params(), tmp_path / "strip.png")
    fig = DRAWN[-1]
    check_figure(fig)
    axes = _data_axes(fig)
    assert len(axes) == len(cycle.segments) + 1
    assert [ax.get_title().split(",")[0] for ax in axes] == ["start"] + [
        f"end of step {s.step}" for s in cycle.segments]
    # at the end of step 1 gripper c has grasped 1:0.4: a filled square in c's colour
    c = [line for line in axes[1].lines if line.get_marker() == "s"
         and line.get_markerfacecolor() != "white"]
    assert len(c) == 3
    assert_picture(tmp_path / "strip.png")
