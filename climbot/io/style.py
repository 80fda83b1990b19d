"""The one look of climbot's figures: colours, layout, step marks and verdict banners.

Every figure of `climbot.io.plots` is made through `figure()` and saved through `save()`,
so they share one style: constrained layout, the same font sizes, and the same colour
for the same thing everywhere (limb a is always `LIMB_COLOURS["a"]`, in the joint
panels, the animations, the truss and the tracking plots).  The palette is Okabe and
Ito's, which stays distinct under the common colour-vision deficiencies.
"""

from __future__ import annotations

import functools
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.transforms as mtransforms  # noqa: E402

LIMB_COLOURS = {"a": "#D55E00", "b": "#0072B2", "c": "#009E73"}
"""Limb a vermilion, b blue, c green: the limb, its jack, its motor and its gripper."""
CHASSIS_COLOUR = "#333333"
TRUSS_COLOUR = "0.72"
LIMIT_COLOUR = "#CC0000"
FAIL_COLOUR = "#B00020"
OBSTACLE_COLOUR = "#999999"
SERIES = ("#000000", "#E69F00", "#56B4E9", "#CC79A7", "#F0E442")
"""Colours of overlaid series that are not limbs (an optimum, baselines, controllers)."""

RC = {"font.size": 9, "axes.titlesize": 9, "axes.labelsize": 9, "legend.fontsize": 8,
      "xtick.labelsize": 8, "ytick.labelsize": 8, "figure.titlesize": 11,
      "axes.grid": True, "grid.alpha": 0.3, "axes.spines.top": False,
      "axes.spines.right": False, "savefig.facecolor": "white",
      "figure.facecolor": "white"}


def styled(plot):
    """Run a figure function under climbot's style (`RC`): every text it sets, at any
    point, takes the style's sizes."""
    @functools.wraps(plot)
    def wrapper(*args, **kw):
        with plt.rc_context(RC):
            return plot(*args, **kw)
    return wrapper


def figure(nrows: int = 1, ncols: int = 1, **kw):
    """plt.subplots with constrained layout."""
    return plt.subplots(nrows, ncols, layout="constrained", **kw)


def save(fig, path: Path, dpi: int = 110) -> Path:
    """Write the figure as a PNG and close it."""
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return Path(path)


def mark_steps(ax, segments, label: bool = True) -> None:
    """A grey line at each step switch and, with `label`, the step numbers along the top
    of the axes (above the data, at each step's middle)."""
    for seg in segments[1:]:
        ax.axvline(seg.t[0], color="0.6", lw=0.8, ls=":", zorder=0)
    if not label:
        return
    top = mtransforms.blended_transform_factory(ax.transData, ax.transAxes)
    for seg in segments:
        ax.text(0.5 * (seg.t[0] + seg.t[-1]), 1.0, f"step {seg.step}", transform=top,
                ha="center", va="bottom", fontsize=7, color="0.35", clip_on=False)


def limb_title(ax, limb: str | None, text: str, pad: float = 6.0) -> None:
    """A panel title in the colour of `limb` (black for none; pad, in points, above the
    axes: room for `mark_steps`'s numbers)."""
    ax.set_title(text, color=LIMB_COLOURS.get(limb, "black"), pad=pad)

PARAMETER_UNITS = {
    "b": "m", "L1": "m", "L2": "m", "W": "m", "h": "m", "H": "m", "top": "m",
    "d_min": "m", "d_max": "m", "limb_radius": "m", "clearance": "m",
    "m_chassis": "kg", "m_cylinder": "kg", "m_piston": "kg", "payload": "kg",
    "I_chassis": "kg·m²", "I_cylinder": "kg·m²", "I_piston": "kg·m²",
    "gravity": "m/s²", "motor_half_range": "rad", "jack_rating": "N", "motor_rating": "N·m",
    "jack_force_max": "N", "motor_torque_max": "N·m", "step_duration": "s", "N": "intervals",
}
"""The unit of a scenario key's last part (docs/scenarios.md), for axis labels."""

MEASURE_NAMES = {"effort": "effort J = ∫Σ(u/u_rating)² dt", "energy": "electrical energy",
                 "peak": "peak effort", "time": "cycle time"}
"""Axis names of the four measures (`climbot.model.measures`, which gives their units)."""


def axis_label(key: str) -> str:
    """`robot.m_piston (kg)`: a scenario key with its unit, where one is known."""
    unit = PARAMETER_UNITS.get(key.rsplit(".", 1)[-1])
    return f"{key} ({unit})" if unit else key


def title(fig, text: str, status: str = "ok", ok: bool = True) -> None:
    """The figure's title; a failed status turns it red and says so on its first line."""
    if ok:
        fig.suptitle(text)
    else:
        fig.suptitle(f"NOT A RESULT: {status}\n{text}", color=FAIL_COLOUR, fontweight="bold")
