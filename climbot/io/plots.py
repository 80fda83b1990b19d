"""Figures: joint motions (like the paper's Fig. 10), efforts (Fig. 11), verification,
the animations, the truss, tracking, sweeps, fronts and designs.

Every function takes plain data and a path, writes one file and returns its path.
They share `climbot.io.style`: constrained layout, one colour per limb everywhere,
step switches marked and numbered, legends outside the data, and a failed status
written on the figure itself.  Matplotlib runs headless (Agg).
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from climbot.io.markdown import value_text  # noqa: E402
from climbot.io.style import (CHASSIS_COLOUR, LIMB_COLOURS, LIMIT_COLOUR,  # noqa: E402
                              MEASURE_NAMES, OBSTACLE_COLOUR, SERIES, TRUSS_COLOUR,
                              axis_label, figure, limb_title, mark_steps, save, styled,
                              title)
from climbot.model.kinematics import COORDINATES, EFFORT_COORDINATE, EFFORTS  # noqa: E402
from climbot.model.measures import UNITS  # noqa: E402
from climbot.model.trajectory import Trajectory  # noqa: E402

JOINTS = ("d_a", "d_b", "d_c", "phi_a", "phi_b", "phi_c")
EFFORT_UNITS = {"F_a": "N", "F_b": "N", "F_c": "N", "tau_d": "N·m", "tau_e": "N·m",
                "tau_f": "N·m"}


def _limb(name: str) -> str | None:
    """The limb a joint (d_a, phi_b, ...) or an effort (F_c, tau_d, ...) belongs to
    (docs/model.md: each effort acts on one coordinate, `EFFORT_COORDINATE`)."""
    if name in EFFORT_COORDINATE:
        name = COORDINATES[EFFORT_COORDINATE[name]]
    return name[-1] if name.startswith(("d_", "phi_")) else None


EFFORT_NAMES = {e: f"{e}, {'jack' if COORDINATES[EFFORT_COORDINATE[e]][0] == 'd' else 'motor'}"
                   f" {_limb(e)}" for e in EFFORTS}
"""Panel titles of the efforts: `F_a, jack a`, `tau_d, motor a`, ..."""
ACCEL_UNITS = {c: "rad/s²" if c.startswith(("psi", "phi")) else "m/s²" for c in COORDINATES}


def _stack(traj: Trajectory, attr: str) -> tuple[np.ndarray, np.ndarray]:
    t = np.concatenate([s.t for s in traj.segments])
    return t, np.concatenate([getattr(s, attr) for s in traj.segments])


def _series_style(label: str, i: int) -> dict:
    """Baselines dashed in grey tones under the result; the i-th other series in SERIES
    colours (the first in black)."""
    if "literal" in label:
        return {"color": "0.55", "ls": ":", "lw": 1.3}
    if "baseline" in label:
        return {"color": "0.45", "ls": "--", "lw": 1.1}
    return {"color": SERIES[i % len(SERIES)], "lw": 1.5}


def _six_panels(trajs: dict[str, Trajectory], path: Path, text: str, names, values,
                units, label_of=lambda n: n) -> Path:
    """One panel per joint or effort (titled in its limb's colour), every trajectory
    overlaid, the steps marked and numbered along the top, one legend above the panels.

    values(traj) -> (t, Y) with one column per panel; units(name) -> axis label.
    """
    fig, axes = figure(2, 3, figsize=(12, 6.8), sharex=True)
    handles = []
    others = [label for label in trajs if "baseline" not in label]
    for label, traj in trajs.items():
        t, y = values(traj)
        style = _series_style(label, others.index(label) if label in others else 0)
        for j, ax in enumerate(axes.flat):
            line, = ax.plot(t, y[:, j], label=label, **style)
        handles.append(line)
    steps = list(trajs.values())[-1].segments
    for k, (ax, name) in enumerate(zip(axes.flat, names)):
        mark_steps(ax, steps, label=k < 3)
        limb_title(ax, _limb(name), label_of(name), pad=14 if k < 3 else 6)
        ax.set_ylabel(units(name))
    for ax in axes[1]:
        ax.set_xlabel("t (s)")
    fig.legend(handles, list(trajs), loc="outside lower center", ncols=min(len(trajs), 4))
    title(fig, text)
    return save(fig, path)


@styled
def plot_joints(trajs: dict[str, Trajectory], path: Path, title: str = "") -> Path:
    """Jack extensions (mm) and motor angles (deg) over the motion, one panel per joint."""
    def values(traj):
        t, q = _stack(traj, "q")
        cols = [COORDINATES.index(n) for n in JOINTS]
        return t, np.column_stack([q[:, i] * 1000 if COORDINATES[i].startswith("d_")
                                   else np.degrees(q[:, i]) for i in cols])

    return _six_panels(trajs, path, title or "Joint motions (dotted lines: step switches)",
                       JOINTS, values, lambda n: "mm" if n.startswith("d_") else "deg")


@styled
def plot_efforts(trajs: dict[str, Trajectory], path: Path, title: str = "") -> Path:
    """The six efforts over the motion, one panel per actuator, trajectories overlaid."""
    return _six_panels(trajs, path, title or "Actuator efforts (zero where passive)",
                       EFFORTS, lambda traj: _stack(traj, "u"), EFFORT_UNITS.get,
                       EFFORT_NAMES.get)


@styled
def plot_verification(t: np.ndarray, ours: np.ndarray, theirs: np.ndarray, path: Path,
                      text: str, tol: float | None = None, self_check: str = "",
                      ok: bool = True) -> Path:
    """The file's accelerations against MuJoCo's, per coordinate (rows of three, each in
    its unit), and the largest relative difference at each sample against the tolerance.

    self_check: why the comparison is of MuJoCo with itself (a file flown on MuJoCo),
    written on the difference panel; empty for a file made by climbot's model.
    """
    fig = plt.figure(figsize=(13, 10), layout="constrained")
    axd = fig.subplot_mosaic([["x", "y", "psi"], ["d_a", "d_b", "d_c"],
                              ["phi_a", "phi_b", "phi_c"], ["err", "err", "err"]],
                             sharex=True)
    for i, name in enumerate(COORDINATES):
        ax = axd[name]
        ax.plot(t, ours[:, i], lw=1.8, color=SERIES[0], label="file")
        ax.plot(t, theirs[:, i], "--", lw=1.0, color=SERIES[1],
                label="MuJoCo (rigid pins)")
        limb_title(ax, _limb(name), f"{name} acceleration")
        ax.set_ylabel(ACCEL_UNITS[name])
    for name in ("phi_a", "phi_b", "phi_c"):
        axd[name].set_xlabel("t (s)")
        axd[name].tick_params(labelbottom=True)
    scale = max(np.abs(theirs).max(), 1e-300)
    err = np.abs(ours - theirs).max(axis=1) / scale
    ax = axd["err"]
    floor = 1e-17
    ax.semilogy(t, np.maximum(err, floor), color=SERIES[0], lw=1.2,
                label=f"max |file − MuJoCo| / max |q̈| (zeros drawn at {floor:g})")
    if tol:
        ax.axhline(tol, color=LIMIT_COLOUR, ls="--", lw=1, label=f"tolerance {tol:g}")
    if self_check:
        import textwrap
        ax.text(0.5, 0.5, textwrap.fill(self_check, 110), transform=ax.transAxes,
                ha="center", va="center", fontsize=8,
                bbox={"boxstyle": "round", "facecolor": "#FFF4CC", "edgecolor": "0.6"})
    ax.set_title("the largest relative difference at each sample")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("relative difference")
    handles, labels = axd["x"].get_legend_handles_labels()
    more, names = ax.get_legend_handles_labels()
    fig.legend(handles + more, labels + names, loc="outside lower center", ncols=4)
    title(fig, text, "verify failed", ok)
    return save(fig, path, dpi=100)


def _sites(truss, y0: float, y1: float) -> np.ndarray:
    """Heights of the truss's rungs (every h) from y0 to y1, m."""
    k0, k1 = math.floor(y0 / truss.h), math.ceil(y1 / truss.h)
    return np.array([k * truss.h for k in range(max(k0, 0), k1 + 1)])


def _draw_truss(ax, params, y0: float, y1: float, unusable=()) -> None:
    """Poles (thick), rungs (thin) and grasp sites (dots; unusable ones as red crosses)
    over heights y0..y1, with the scenario's obstacles."""
    t = params.truss
    for x in (0.0, t.W):
        ax.plot([x, x], [y0, y1], color=TRUSS_COLOUR, lw=5, zorder=0, solid_capstyle="butt")
    heights = _sites(t, y0, y1)
    for y in heights:
        ax.plot([0.0, t.W], [y, y], color=TRUSS_COLOUR, lw=1.2, zorder=0)
    bad = {(s.pole, round(s.height, 9)) for s in unusable}
    for pole, x in ((0, 0.0), (1, t.W)):
        ok = [y for y in heights if (pole, round(y, 9)) not in bad]
        ax.scatter([x] * len(ok), ok, s=12, color="0.35", zorder=1)
    if bad:
        ax.scatter([0.0 if p == 0 else t.W for p, _ in bad], [y for _, y in bad], marker="x",
                   s=70, color=LIMIT_COLOUR, zorder=4, label="unusable site")
    for ob in params.collision.obstacles:
        ax.add_patch(plt.Polygon(ob.vertices, closed=True, color=OBSTACLE_COLOUR, alpha=0.6,
                                 label=f"obstacle {ob.name}"))


def _at_site(point, truss, tol: float = 1e-3) -> bool:
    """The point (m) is within tol of a grasp site (a pole at a whole rung)."""
    x, y = float(point[0]), float(point[1])
    on_pole = min(abs(x), abs(x - truss.W)) < tol
    return on_pole and abs(y - round(y / truss.h) * truss.h) < tol and y > -tol


def _robot_frames(traj: Trajectory, params, per_step: int) -> list[tuple]:
    """(segment, t, vertices 3x2, grippers 2x3, holding per limb) at per_step evenly
    spaced samples of each step, world frame, m.  A gripper holds if its limb grasps in
    the step, or, at the step's last sample, if it has reached a grasp site."""
    from climbot.model.dynamics import model_for
    from climbot.model.params import LIMBS
    model = model_for(params)
    frames = []
    for seg in traj.segments:
        for i in np.linspace(0, len(seg.t) - 1, per_step).round().astype(int):
            q = seg.q[i]
            g = np.asarray(model.grippers(q))
            holding = [k in seg.grasping or (i == len(seg.t) - 1 and
                                             _at_site(g[:, j], params.truss))
                       for j, k in enumerate(LIMBS)]
            frames.append((seg, seg.t[i], np.asarray(model.vertices(q)).T, g, holding))
    return frames


def _robot_scene(ax, params, frames, pad: float = 0.08):
    """The truss behind the robot on axes fitted to every frame; returns draw(frame),
    which poses the chassis (grey), the limbs (their colours) and the grippers (filled
    squares holding, hollow circles moving), and the artists it moves."""
    from climbot.model.params import LIMBS
    pts = np.vstack([np.vstack([v, g.T]) for _, _, v, g, _ in frames])
    x0, x1 = min(pts[:, 0].min(), 0.0) - pad, max(pts[:, 0].max(), params.truss.W) + pad
    y0, y1 = pts[:, 1].min() - pad, pts[:, 1].max() + pad
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.grid(False)
    _draw_truss(ax, params, y0, y1)
    chassis = plt.Polygon(frames[0][2], closed=True, facecolor="0.85",
                          edgecolor=CHASSIS_COLOUR, lw=2, zorder=2)
    ax.add_patch(chassis)
    limbs = [ax.plot([], [], lw=4, color=LIMB_COLOURS[k], solid_capstyle="round",
                     zorder=3)[0] for k in LIMBS]
    grips = [ax.plot([], [], ms=8, color=LIMB_COLOURS[k], zorder=4)[0] for k in LIMBS]

    def draw(frame):
        _, _, verts, g, holding = frame
        chassis.set_xy(verts)
        for k, (line, grip) in enumerate(zip(limbs, grips)):
            colour = LIMB_COLOURS[LIMBS[k]]
            line.set_data([verts[k][0], g[0, k]], [verts[k][1], g[1, k]])
            grip.set_data([g[0, k]], [g[1, k]])
            grip.set_marker("s" if holding[k] else "o")
            grip.set_markerfacecolor(colour if holding[k] else "white")
            grip.set_markeredgecolor("black" if holding[k] else colour)
        return chassis, *limbs, *grips
    return draw, (x1 - x0, y1 - y0)


def _robot_legend(fig, ncols: int = 3) -> None:
    from climbot.model.params import LIMBS
    legend = [Line2D([], [], color=LIMB_COLOURS[k], lw=4, label=f"limb {k}") for k in LIMBS]
    legend += [Line2D([], [], ls="", marker="s", color="0.3", label="gripper holding"),
               Line2D([], [], ls="", marker="o", mfc="none", color="0.3",
                      label="gripper moving")]
    fig.legend(handles=legend, loc="outside lower center", ncols=ncols, fontsize=7)


def _frame_text(frame) -> str:
    seg, time = frame[0], frame[1]
    return (f"step {seg.step}: {', '.join(seg.grasping)} hold, passive "
            f"{seg.passive or 'none'}; t = {time:.2f} s")


@styled
def animate_cycle(traj: Trajectory, params, path: Path, frames_per_step: int = 12) -> Path:
    """An animated GIF of the robot on the truss through the trajectory's steps: the
    chassis in dark grey, each limb in its colour, holding grippers as filled squares and
    a moving gripper as a hollow circle (world frame, m).

    The still parts (axes, truss, legend) are laid out and drawn once; each frame redraws
    only the robot and the title over them (15 times faster than matplotlib's
    FuncAnimation, which lays out and draws the whole figure per frame)."""
    from PIL import Image
    frames = _robot_frames(traj, params, frames_per_step)
    fig = plt.figure(layout="constrained")
    ax = fig.add_subplot()
    draw, (w, h) = _robot_scene(ax, params, frames)
    fig.set_size_inches(4.8, 1.5 + 4.2 * h / w)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    label = ax.set_title("")
    _robot_legend(fig)

    moving = (*draw(frames[0]), label)
    label.set_text(_frame_text(frames[0]))
    fig.canvas.draw()  # the layout, once
    fig.set_layout_engine("none")
    for artist in moving:
        artist.set_animated(True)
    fig.canvas.draw()
    still = fig.canvas.copy_from_bbox(fig.bbox)
    images = []
    for frame in frames:
        fig.canvas.restore_region(still)
        label.set_text(_frame_text(frame))
        for artist in (*draw(frame), label):
            fig.draw_artist(artist)
        rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
        images.append(Image.fromarray(rgb).quantize(method=Image.Quantize.FASTOCTREE))
    plt.close(fig)
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:],
                   duration=100, loop=0)
    return Path(path)


@styled
def plot_filmstrip(traj: Trajectory, params, path: Path, text: str = "") -> Path:
    """The robot at the start and at the end of each step, side by side (world frame,
    m): a still of `animate_cycle`'s drawing, for a page that cannot play a GIF."""
    ends = _robot_frames(traj, params, 2)
    frames = ends[:1] + ends[1::2]
    fig, axes = figure(1, len(frames), sharey=True)
    for k, (ax, frame) in enumerate(zip(np.atleast_1d(axes), frames)):
        draw, (w, h) = _robot_scene(ax, params, frames)
        draw(frame)
        seg = frame[0]
        ax.set_title(("start" if k == 0 else f"end of step {seg.step}")
                     + f", t = {frame[1]:.2f} s\n{', '.join(seg.grasping)} hold, passive "
                     f"{seg.passive or 'none'}", fontsize=7)
        ax.set_xlabel("x (m)")
        if k == 0:
            ax.set_ylabel("y (m)")
    fig.set_size_inches(2.2 * len(frames), 2.2 * h / w + 1.6)
    _robot_legend(fig, ncols=5)
    title(fig, text or "The robot at the start and at the end of each step")
    return save(fig, path)


@styled
def plot_manipulation(results: dict, out: Path) -> list[Path]:
    """path.png (cf. Fig. 7), estimates.png (Fig. 8), inputs.png (Fig. 9)."""
    out = Path(out)
    paths = []
    fig, axes = figure(1, 2, figsize=(12, 4.5))
    any_res = next(iter(results.values()))
    axes[0].plot(any_res.ee_ref[:, 0], any_res.ee_ref[:, 1], "k--", lw=1.2, label="desired")
    for name, res in results.items():
        axes[0].plot(res.ee[:, 0], res.ee[:, 1], label=name)
        axes[1].semilogy(res.t, np.maximum(res.tracking_error(), 1e-12), label=name)
    axes[0].set_xlabel("x (m)")
    axes[0].set_ylabel("y (m)")
    axes[0].set_title("End-point path under the unknown load")
    axes[0].legend()
    axes[1].set_xlabel("t (s)")
    axes[1].set_ylabel("|position error| (m)")
    axes[1].set_title("Tracking error")
    axes[1].legend()
    for ax in axes:
        ax.grid(alpha=0.3)
    paths.append(out / "path.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    if "adaptive" in results:
        res = results["adaptive"]
        fig, axes = figure(1, 3, figsize=(13, 3.8))
        for i, (ax, name, unit) in enumerate(zip(axes, ("Fx", "Fy", "Mz"), ("N", "N", "N·m"))):
            ax.plot(res.t, res.F[:, i], "k--", label="true")
            ax.plot(res.t, res.F_hat[:, i], label="estimate")
            ax.set_title(name)
            ax.set_xlabel("t (s)")
            ax.set_ylabel(unit)
            ax.grid(alpha=0.3)
        axes[0].legend()
        fig.suptitle("Adaptive controller: estimated against true load (cf. Fig. 8)")
        paths.append(out / "estimates.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    fig, axes = figure(2, 3, figsize=(12, 6), sharex=True)
    for name, res in results.items():
        for j, ax in enumerate(axes.flat):
            ax.plot(res.t, res.u[:, j], label=name)
    for j, ax in enumerate(axes.flat):
        ax.set_title(EFFORTS[j])
        ax.set_ylabel(EFFORT_UNITS[EFFORTS[j]])
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("t (s)")
    axes.flat[0].legend()
    fig.suptitle("Control inputs (cf. Fig. 9; tau_e passive)")
    paths.append(out / "inputs.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths



def _sweep_maps(records: list[dict], axes: list[str], out: Path, panels, text: str,
                columns: int = 3) -> list[Path]:
    """maps.png over the first two axes (the others at their first value), in rows of
    `columns` panels.  `panels(grid, rows)` returns (title, values, cmap, categories) per
    panel, where grid(value_of_record, keep=all) is the (y, x) array of a record's value
    over the records `keep` takes; a panel with categories (a list of names) holds their
    indices and is drawn as categories: one colour and legend entry each on a map, one
    row each on a line.  A fifth element (vmin, vmax), where given, fixes a map's colour
    scale, so that panels side by side share it."""
    out = Path(out)
    xname = axes[0]
    yname = axes[1] if len(axes) > 1 else None
    rest = {a: records[0][a] for a in axes[2:]}
    rows = [r for r in records if all(r[a] == v for a, v in rest.items())]
    xs = sorted({r[xname] for r in rows})
    ys = sorted({r[yname] for r in rows}) if yname else [0.0]

    def grid(value, keep=lambda r: True):
        g = np.full((len(ys), len(xs)), np.nan)
        for r in filter(keep, rows):
            v = value(r)
            g[ys.index(r[yname]) if yname else 0, xs.index(r[xname])] = (
                np.nan if v is None else v)
        return g

    chosen = panels(grid, rows)
    ncols = min(columns, len(chosen))
    nrows = math.ceil(len(chosen) / ncols)
    fig, axs = figure(nrows, ncols, figsize=(4.6 * ncols, 3.7 * nrows + 0.6), squeeze=False)
    for ax in axs.flat[len(chosen):]:
        ax.axis("off")
    for ax, (name, g, cmap, categories, *limits) in zip(axs.flat, chosen):
        if yname is None:
            _sweep_line(ax, xs, g[0], categories)
            ax.set_ylabel(name)
        else:
            _sweep_image(fig, ax, xs, ys, g, cmap, categories, *limits)
            ax.set_ylabel(axis_label(yname))
        ax.set_title(name)
        ax.set_xlabel(axis_label(xname))
    title(fig, text + (" at " + ", ".join(f"{k} = {value_text(v)}" for k, v in rest.items())
                       if rest else "") + f": {len(rows)} points")
    return [save(fig, out / "maps.png", dpi=100)]


def _sweep_line(ax, xs, values, categories) -> None:
    """One axis of a sweep: values as a line with markers, categories as one row each."""
    if categories is None:
        ax.plot(xs, values, "o-", color=SERIES[0])
        return
    ax.grid(False, axis="y")
    for i in range(len(categories)):
        at = [x for x, v in zip(xs, values) if v == i]
        ax.scatter(at, [i] * len(at), s=60, marker="s", color=plt.get_cmap("tab10")(i),
                   zorder=3)
    ax.set_yticks(range(len(categories)), categories)
    ax.set_ylim(-0.6, len(categories) - 0.4)
    ax.set_xticks(xs, [value_text(x) for x in xs])


def _sweep_image(fig, ax, xs, ys, g, cmap, categories, limits=(None, None)) -> None:
    """Two axes of a sweep: a map, with a colour bar for values (over `limits`, or the
    values' own range) or a legend of the categories (each its own colour, a point with
    no value left white)."""
    from matplotlib.colors import BoundaryNorm, ListedColormap
    ax.grid(False)
    if categories is None:
        im = ax.imshow(g, origin="lower", aspect="auto", cmap=cmap, vmin=limits[0],
                       vmax=limits[1])
        fig.colorbar(im, ax=ax, shrink=0.85)
    else:
        colours = [plt.get_cmap("tab10")(i) for i in range(len(categories))]
        ax.imshow(g, origin="lower", aspect="auto", cmap=ListedColormap(colours),
                  norm=BoundaryNorm(np.arange(len(categories) + 1) - 0.5, len(categories)))
        ax.legend(handles=[Patch(color=c, label=n) for c, n in zip(colours, categories)],
                  loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7, frameon=False)
    ax.set_xticks(range(len(xs)), [value_text(v) for v in xs])
    ax.set_yticks(range(len(ys)), [value_text(v) for v in ys])


@styled
def plot_sweep(records: list[dict], axes: list[str], out: Path, paper_schedule: str
               ) -> list[Path]:
    """Maps of an optimisation sweep: J, peak F_a, peak tau_f, the status and whether the
    schedule is the paper's, the last two as categories (`_sweep_maps`)."""
    def panels(grid, rows):
        statuses = sorted({r["status"] for r in rows})
        kinds = ["paper's", "another", "none (no result)"]

        def kind(r):
            return kinds[2] if not r["schedule"] else kinds[int(r["schedule"] != paper_schedule)]
        return [(f"{MEASURE_NAMES['effort']} ({UNITS['effort']})", grid(lambda r: r["J"]),
                 "viridis", None),
                ("peak |F_a| (N)", grid(lambda r: r["peak_F_a"]), "magma", None),
                ("peak |tau_f| (N·m)", grid(lambda r: r["peak_tau_f"]), "magma", None),
                ("solver status", grid(lambda r: statuses.index(r["status"])), None, statuses),
                ("schedule (passive motors)", grid(lambda r: kinds.index(kind(r))), None,
                 kinds)]
    return _sweep_maps(records, axes, out, panels, "Optimisation sweep")


@styled
def plot_truss(traj: Trajectory, params, path: Path, unusable=(), sites_held=None,
               title_text: str = "") -> Path:
    """The truss (poles, rungs, grasp sites: usable as dots, unusable as red crosses) and
    each gripper's path through the trajectory, in its limb's colour (world frame, m).

    The paths are the model's gripper points at the file's samples, the same kinematics
    that `climbot verify` checks against MuJoCo.  The robot moves in a plane in front of
    the truss (at home its chassis spans three rungs), and the truss members are not
    obstacles of the collision model (docs/model.md, "Collisions"): a path may cross a
    pole or a rung in this projection without touching it.

    Args:
        sites_held: per gripper, the sites it grasps in order, e.g.
            {"c": [(1, Site), ...]}: (step, site) pairs; each is circled and numbered
            with the step that grasps it.
    """
    from climbot.model.dynamics import model_for
    from climbot.model.params import LIMBS
    model = model_for(params)
    t = params.truss
    qs = np.vstack([seg.q for seg in traj.segments])
    grips = np.asarray(model.grippers.map(qs.shape[0])(qs.T)).reshape(2, 3, -1, order="F")
    pad = 0.08
    y0, y1 = min(float(grips[1].min()), 0.0) - pad, float(grips[1].max()) + pad
    x0, x1 = min(float(grips[0].min()), 0.0) - pad, max(float(grips[0].max()), t.W) + pad
    fig, ax = figure(figsize=(5.2, 1.6 + 4.4 * (y1 - y0) / (x1 - x0)))
    ax.grid(False)
    _draw_truss(ax, params, y0, y1, unusable)
    for k, limb in enumerate(LIMBS):
        colour = LIMB_COLOURS[limb]
        ax.plot(grips[0, k], grips[1, k], color=colour, lw=1.4, label=f"gripper {limb}'s path")
        ax.plot(grips[0, k, 0], grips[1, k, 0], "s", color=colour, ms=6, mec="black")
        for step, site in (sites_held or {}).get(limb, []):
            x, y = site.position(t)
            ax.scatter([x], [y], s=70, facecolor="none", edgecolor=colour, lw=1.5, zorder=3)
            ax.annotate(str(step), (x, y), textcoords="offset points",
                        xytext=(7 if site.pole == 1 else -13, 3), fontsize=7, color=colour)
    handles, _ = ax.get_legend_handles_labels()
    handles += [Line2D([], [], ls="", marker="s", color="0.4", mec="black",
                       label="where each gripper starts"),
                Line2D([], [], ls="", marker="o", mfc="none", color="0.4", ms=8,
                       label="site grasped; number: the step that grasps it")]
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.legend(handles=handles, loc="outside lower center", ncols=2, fontsize=7)
    title(fig, title_text or "Truss, sites and the grippers' paths")
    return save(fig, path, dpi=120)


def _fit(ax, arrays, limit: float | None, unit: str) -> None:
    """y range fitted to the data, with the limit drawn only where it is in view; an
    off-scale limit is written in the corner instead."""
    data = np.concatenate([np.ravel(a) for a in arrays if np.size(a)])
    data = data[np.isfinite(data)]
    lo, hi = (float(data.min()), float(data.max())) if data.size else (-1.0, 1.0)
    span = max(hi - lo, 1e-9)
    lo, hi = lo - 0.08 * span, hi + 0.08 * span
    if limit is None:
        ax.set_ylim(lo, hi)
        return
    inview = [s * limit for s in (-1, 1) if lo - 0.5 * span <= s * limit <= hi + 0.5 * span]
    for v in inview:
        ax.axhline(v, color=LIMIT_COLOUR, ls="--", lw=0.9)
    lo = min([lo] + [v - 0.05 * span for v in inview])
    hi = max([hi] + [v + 0.05 * span for v in inview])
    ax.set_ylim(lo, hi)
    if len(inview) < 2:
        ax.text(0.99, 0.02, f"limit ±{limit:g} {unit}" + (" off scale" if not inview else
                                                           ": one side off scale"),
                transform=ax.transAxes, ha="right", va="bottom", fontsize=7,
                color=LIMIT_COLOUR)


@styled
def plot_tracking(result, path: Path, verdict: tuple | None = None) -> Path:
    """tracking.png of a `climbot.sim.track.TrackResult`: the moving gripper's error
    against the reference, with the capture distance, the push's time if there was one
    and, under the MPC, its predicted error over the horizon from a few solves (top);
    each effort applied (in its limb's colour) against the planned one (black, dashed)
    and its limit (red, dashed, when in view) below; the steps marked and numbered.
    verdict: (status, reason) of the run's summary (which adds a slip or a collision to
    the loop's own status); default the result's."""
    s = result.series
    o = result.options
    status, reason = verdict if verdict is not None else (result.status, result.reason)
    push, noise = getattr(o, "push", ()), getattr(o, "noise", ())
    fig = plt.figure(figsize=(13, 9), layout="constrained")
    axd = fig.subplot_mosaic([["err"] * 3, EFFORTS[:3], EFFORTS[3:]],
                             height_ratios=[1.3, 1, 1])
    if s["t"]:
        t, err, u = (np.concatenate(s[k]) for k in ("t", "grip_err", "u"))
    else:
        t, err, u = np.zeros(1), np.zeros(1), np.zeros((1, 6))
    planned = s.get("planned")
    steps = planned.segments if planned is not None else ()
    top = axd["err"]
    top.semilogy(t, np.maximum(err, 1e-12), lw=1, color=SERIES[0], label="flown")
    for i, (ht, herr) in enumerate(s.get("mpc_horizons", ())):
        top.semilogy(ht, np.maximum(herr, 1e-12), lw=1.4, color=SERIES[1], alpha=0.8,
                     label=f"MPC's prediction ({len(ht) - 1} stages)" if i == 0 else None)
        top.plot(ht[:1], np.maximum(herr[:1], 1e-12), "o", ms=3, color=SERIES[1])
    top.axhline(o.capture, color=LIMIT_COLOUR, ls="--", lw=1,
                label=f"capture distance {o.capture * 1e3:g} mm")
    if push:
        top.axvline(push[2], color="0.3", ls=":", lw=1.2,
                    label=f"push ({push[0]:g}, {push[1]:g}) N·s")
    mark_steps(top, steps)
    top.set_title("the moving gripper against its reference", pad=14)
    top.set_xlabel("t (s)")
    top.set_ylabel("moving gripper's distance\nfrom its reference (m)")
    top.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0))
    pt, pu = _stack(planned, "u") if planned is not None else (np.zeros(0), np.zeros((0, 6)))
    for j, name in enumerate(EFFORTS):
        ax = axd[name]
        ax.plot(t, u[:, j], lw=0.9, color=LIMB_COLOURS[_limb(name)], label="applied")
        if planned is not None:
            ax.plot(pt, pu[:, j], "--", lw=1.0, color="black", label="planned")
        mark_steps(ax, steps, label=False)
        _fit(ax, [u[:, j], pu[:, j]], float(s["u_max"][j]), EFFORT_UNITS[name])
        limb_title(ax, _limb(name), EFFORT_NAMES[name])
        ax.set_ylabel(EFFORT_UNITS[name])
        if j >= 3:
            ax.set_xlabel("t (s)")
    fig.legend(handles=[Line2D([], [], color="0.3", lw=1, label="applied (limb colour)"),
                        Line2D([], [], color="black", ls="--", lw=1, label="planned"),
                        Line2D([], [], color=LIMIT_COLOUR, ls="--", lw=1,
                               label="effort limit")],
               loc="outside lower center", ncols=3)
    text = f"{o.controller} on the {o.engine} plant, payload {o.payload:g} kg"
    if push:
        text += f", pushed ({push[0]:g}, {push[1]:g}) N·s at {push[2]:g} s"
    if noise:
        text += f", noise {noise[0]:g} m, {noise[1]:g} m/s"
    text += f": {status}"
    title(fig, text + (f"\n{reason}" if reason else ""), status, status == "ok")
    return save(fig, path)


@styled
def plot_track_sweep(records: list[dict], axes: list[str], out: Path) -> list[Path]:
    """Maps of a tracking sweep: the outcome (as categories), the gripper error, the
    largest grasp reaction and the largest peak effort over its limit (`_sweep_maps`).
    With a controller axis (track.controller) and others, the outcome and the gripper
    error of each controller, side by side over the other axes, on one colour scale."""
    rms = lambda r: None if not r.get("gripper_rms_m") else np.log10(r["gripper_rms_m"])  # noqa: E731
    if "track.controller" in axes and len(axes) > 1:
        names = list(dict.fromkeys(r["track.controller"] for r in records))
        outcomes = sorted({r["status"] for r in records})

        def by_controller(grid, rows):
            of = lambda c: (lambda r: r["track.controller"] == c)  # noqa: E731
            errors = {c: grid(rms, of(c)) for c in names}
            finite = np.concatenate([e[np.isfinite(e)] for e in errors.values()])
            scale = (finite.min(), finite.max()) if finite.size else (None, None)
            return ([(f"{c}: outcome", grid(lambda r: outcomes.index(r["status"]), of(c)),
                      None, outcomes) for c in names]
                    + [(f"{c}: log10 gripper RMS (m)", errors[c], "viridis", None, scale)
                       for c in names])
        return _sweep_maps(records, [a for a in axes if a != "track.controller"], out,
                           by_controller, "Tracking sweep", columns=len(names))

    def panels(grid, rows):
        outcomes = sorted({r["status"] for r in rows})
        return [("outcome", grid(lambda r: outcomes.index(r["status"])), None, outcomes),
                ("log10 gripper RMS error (m)", grid(rms), "viridis", None),
                ("largest grasp reaction (N)", grid(lambda r: r.get("largest_reaction_N")),
                 "magma", None),
                ("largest peak effort / limit", grid(lambda r: r.get("peak_over_limit")),
                 "magma", None)]
    return _sweep_maps(records, axes, out, panels, "Tracking sweep")


def _end_note(end: dict, step_time) -> str:
    """Which step-time bound an end of the front rides, from its record."""
    if not step_time or "steps_at_shortest" not in end:
        return ""
    n, m, total = end["steps_at_shortest"], end["steps_at_longest"], end["steps"]
    parts = ([f"{n} of {total} steps at the {step_time[0]:g} s step-time bound"] if n else [])
    parts += [f"{m} of {total} at the {step_time[1]:g} s bound"] if m else []
    return "; ".join(parts)


@styled
def plot_pareto(summary: dict, path: Path) -> Path:
    """pareto.png: the front (min y under x <= eps) with its two ends named by what
    binds there, and the reference motions marked, labelled with whether the front
    dominates them.  The axes fit the front; a reference outside them is drawn at the
    edge as an arrow towards it, with its values."""
    x, y = summary["x"], summary["y"]
    pts = sorted((r for r in summary["points"] if r["valid"]), key=lambda r: r[x])
    fig, ax = figure(figsize=(7.5, 5.4))
    fx, fy = [r[x] for r in pts], [r[y] for r in pts]
    ax.plot(fx, fy, "o-", color=SERIES[0], label="Pareto front (valid points)")
    ends = summary.get("ends", {})
    for name, end in ends.items():
        if end is None:
            continue
        note = _end_note(end, summary.get("step_time"))
        ax.plot(end[x], end[y], "*", ms=13, color=SERIES[1], mec="black", zorder=4)
        right = end[x] > 0.5 * (min(fx + [end[x]]) + max(fx + [end[x]]))
        ax.annotate(name.replace("_", " ") + (f"\n{note}" if note else ""), (end[x], end[y]),
                    textcoords="offset points", xytext=(-8 if right else 8, 8), fontsize=7,
                    ha="right" if right else "left")
    xs = fx + [e[x] for e in ends.values() if e]
    ys = fy + [e[y] for e in ends.values() if e]
    x0, x1, y0, y1 = min(xs), max(xs), min(ys), max(ys)
    dx, dy = max(x1 - x0, 1e-9), max(y1 - y0, 1e-9)
    box = (x0 - 0.12 * dx, x1 + 0.25 * dx, y0 - 0.12 * dy, y1 + 0.15 * dy)
    markers = "s^vD"
    for i, (name, m) in enumerate(summary["references"].items()):
        label = f"{name}{' (dominated)' if m['dominated'] else ''}"
        inner = (box[0] + 0.04 * dx, box[1] - 0.04 * dx, box[2] + 0.04 * dy, box[3] - 0.04 * dy)
        px = m[x] if box[0] <= m[x] <= box[1] else min(max(m[x], inner[0]), inner[1])
        py = m[y] if box[2] <= m[y] <= box[3] else min(max(m[y], inner[2]), inner[3])
        if (px, py) == (m[x], m[y]):
            ax.plot(m[x], m[y], markers[i % 4], ms=9, color=SERIES[2 + i % 3], label=label)
        else:
            ax.plot(px, py, markers[i % 4], ms=9, color=SERIES[2 + i % 3], mfc="none",
                    label=f"{label}: off scale at {x} {m[x]:.3g}, {y} {m[y]:.3g}")
            ax.annotate("", (px + 0.035 * dx * np.sign(m[x] - px),
                             py + 0.035 * dy * np.sign(m[y] - py)), (px, py),
                        arrowprops={"arrowstyle": "->", "color": SERIES[2 + i % 3]})
    ax.set_xlim(box[0], box[1])
    ax.set_ylim(box[2], box[3])
    ax.set_xlabel(f"{MEASURE_NAMES.get(x, x)} ({summary['units'][x]})")
    ax.set_ylabel(f"{MEASURE_NAMES.get(y, y)} ({summary['units'][y]})")
    ok = summary.get("valid_points", len(pts)) == len(summary["points"])
    ax.legend(loc="best")
    title(fig, f"min {y} subject to {x} ≤ ε, schedule {'-'.join(summary['schedule'])}",
          f"{len(summary['points']) - len(pts)} of {len(summary['points'])} points failed",
          ok)
    return save(fig, path)


@styled
def plot_design(summary: dict, start_params: list, design_params: list, path: Path) -> Path:
    """design.png: each case's J for the starting robot and the design (left), and both
    robots at home on the first case's truss, the design's full stroke dashed (right); a
    status other than converged is written on the figure in red."""
    from climbot.model.closure import home_pose
    from climbot.model.dynamics import model_for
    from climbot.model.kinematics import jack_index
    from climbot.model.params import LIMBS
    cases = summary["cases"]
    fig, (ax, ax2) = figure(1, 2, figsize=(11, 5), width_ratios=[1.4, 1])
    idx = np.arange(len(cases))
    ax.bar(idx - 0.2, [c["start_J"] for c in cases], 0.4, label="starting robot", color="0.6")
    ax.bar(idx + 0.2, [c["design_J"] for c in cases], 0.4, label="design", color=SERIES[2])
    ax.set_xticks(idx, [c["case"] for c in cases], rotation=20 if len(cases) > 3 else 0)
    ax.set_ylabel("effort J of the optimised motion (s)")
    ax.set_xlabel("case (its truss and gait)")
    ax.set_title(f"{summary['over']} J {summary['start_objective']:.4f} → "
                 f"{summary['objective']:.4f}")
    ax.grid(axis="x", visible=False)
    ax.legend(loc="upper right")
    truss = start_params[0].truss
    ax2.grid(False)
    poles = [ax2.plot([x, x], [-0.05, 0.5], color=TRUSS_COLOUR, lw=4, zorder=0)[0]
             for x in (0.0, truss.W)]
    top = 0.5
    for params, colour, name in ((start_params[0], "0.55", "starting robot"),
                                 (design_params[0], SERIES[2], "design")):
        model = model_for(params)
        q = home_pose(params)
        verts = np.asarray(model.vertices(q)).T
        grips = np.asarray(model.grippers(q))
        ax2.plot(*np.vstack([verts, verts[:1]]).T, color=colour, lw=2, label=name)
        for k in range(len(LIMBS)):
            ax2.plot([verts[k][0], grips[0, k]], [verts[k][1], grips[1, k]], color=colour,
                     lw=3, solid_capstyle="round")
        reach = q.copy()
        for limb in LIMBS:
            reach[jack_index(limb)] = params.limits.d_max
        far = np.asarray(model.grippers(reach))
        ax2.plot([grips[0, 2], far[0, 2]], [grips[1, 2], far[1, 2]], "--", color=colour, lw=1)
        top = max(top, float(far[1].max()) + 0.05)
    for pole in poles:
        pole.set_ydata([-0.05, top])
    ax2.set_aspect("equal")
    ax2.set_xlabel("x (m)")
    ax2.set_ylabel("y (m)")
    ax2.set_title("at home: " + ", ".join(f"{k.split('.')[1]} {v:.4f} m" for k, v in
                                          summary["design"].items()))
    ax2.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncols=2,
               title="dashed: gripper c at full stroke", title_fontsize=7)
    status = str(summary.get("status", "converged"))
    ok = status in ("converged", "ok")
    title(fig, f"Co-design over {len(cases)} case(s)", f"status {status}"
          + ("; climbot design exits 1" if not ok else ""), ok)
    return save(fig, path)
