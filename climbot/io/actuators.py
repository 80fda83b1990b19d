"""Actuator sizing: what each of the six actuators did in a run, against its limits.

For each actuator (jacks F_a, F_b, F_c in N and m/s; motors tau_d, tau_e, tau_f in
N·m and rad/s), from a trajectory's samples:

  * peak |u| and RMS u over the run (`climbot.model.trajectory.integral` per step);
  * peak |q̇| of its joint and peak |du/dt|, between the samples too: on a collocation grid
    along the interpolants the OCP used (the velocity's quadratic through node, midpoint
    and node, and the efforts' quadratic), elsewhere by finite differences; against the
    speed and rate limits (`[limits]`);
  * peak and mean mechanical power u·q̇ (W; mean of the signed power over the run, and
    peak of its magnitude);
  * time with |u| above its rating u_ref (s: the sample intervals where it is, split
    linearly where the crossing falls);
  * the scenario's rating and effort limit, and the smallest that would do: a peak limit
    of at least peak |u|, and a continuous rating of at least the RMS (the thermal load);
  * "over" when the peak exceeds the effort limit.

Every command that writes a trajectory writes this beside it (`reports.write_run`):
`actuators.md`, and the same numbers in summary.json's "actuators".
"""

from __future__ import annotations

import numpy as np

from climbot.io.markdown import markdown_table
from climbot.model.kinematics import EFFORT_COORDINATE, EFFORTS
from climbot.model.params import Limits
from climbot.model.trajectory import Segment, Trajectory, end_slopes, integral, simpson_grid

LIMIT_SLACK = 1e-6
"""Relative round-off allowed above a speed or rate limit (the OCP holds both between the
samples: `ocp.transcription.speed_control_points`, `effort_rates`)."""

UNITS = {"F_a": ("N", "m/s"), "F_b": ("N", "m/s"), "F_c": ("N", "m/s"),
         "tau_d": ("N·m", "rad/s"), "tau_e": ("N·m", "rad/s"), "tau_f": ("N·m", "rad/s")}


def _time_above(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """Time (s) that |y| spends above level, with linear interpolation between samples."""
    a = np.abs(y) - level
    total = 0.0
    for k in range(len(t) - 1):
        dt, y0, y1 = t[k + 1] - t[k], a[k], a[k + 1]
        if dt <= 0:
            continue
        if y0 > 0 and y1 > 0:
            total += dt
        elif y0 > 0 or y1 > 0:
            total += dt * max(y0, y1) / (abs(y0) + abs(y1))
    return float(total)


def _quadratic_peaks(y0: np.ndarray, ym: np.ndarray, y1: np.ndarray) -> np.ndarray:
    """Largest |p(s)| over s in [0, 1] of the quadratics through (0, y0), (1/2, ym),
    (1, y1), elementwise (exact: the ends and the vertex)."""
    a, b = 2 * (y0 - 2 * ym + y1), -3 * y0 + 4 * ym - y1
    peak = np.maximum(np.abs(y0), np.abs(y1))
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(a != 0, -b / (2 * a), -1.0)
    inside = (s > 0) & (s < 1)
    vertex = np.abs(y0 + b * s + a * s ** 2)
    return np.where(inside, np.maximum(peak, vertex), peak)


def between_samples(seg: Segment) -> tuple[np.ndarray, np.ndarray]:
    """(peak |q̇| (9,), peak |du/dt| (6,)) of a step between its samples: on a collocation
    grid along its interpolants (the rate's quadratic slope is largest at an interval's
    end), otherwise from the samples (finite differences for the rate)."""
    if not simpson_grid(seg.t):
        rates = np.abs(np.diff(seg.u, axis=0) / np.diff(seg.t)[:, None]) if len(seg.t) > 1 \
            else np.zeros((1, 6))
        return np.abs(seg.qd).max(axis=0), rates.max(axis=0, initial=0.0)
    h = seg.t[2] - seg.t[0]
    v0, vm, v1 = seg.qd[0:-1:2], seg.qd[1::2], seg.qd[2::2]
    start, end = end_slopes(seg.u.T)
    slopes = np.maximum(np.abs(start), np.abs(end)) / h
    return _quadratic_peaks(v0, vm, v1).max(axis=0), slopes.max(axis=1)


def actuator_report(traj: Trajectory, limits: Limits) -> dict:
    """{name: measures} for the six actuators (see the module doc), plus "duration_s"."""
    ratings, maxima = limits.ratings(), limits.effort_limits()
    speeds, rates = limits.speed_limits(), limits.rate_limits()
    inter = [between_samples(seg) for seg in traj.segments]
    per = {}
    for j, name in enumerate(EFFORTS):
        peak = rms_sq = 0.0
        speed = p_peak = energy = above = 0.0
        duration = 0.0
        c = EFFORT_COORDINATE[name]
        speed_between = max(float(v[c]) for v, _ in inter)
        rate_between = max(float(r[j]) for _, r in inter)
        for seg in traj.segments:
            u = seg.u[:, j]
            rate = seg.qd[:, EFFORT_COORDINATE[name]]
            power = u * rate
            peak = max(peak, float(np.abs(u).max()))
            speed = max(speed, float(np.abs(rate).max()))
            p_peak = max(p_peak, float(np.abs(power).max()))
            rms_sq += integral(u ** 2, seg.t)
            energy += integral(power, seg.t)
            above += _time_above(seg.t, u, ratings[j])
            duration += float(seg.t[-1] - seg.t[0])
        rms = float(np.sqrt(rms_sq / duration)) if duration > 0 else 0.0
        per[name] = {"peak": peak, "rms": rms, "peak_speed": speed, "peak_power_W": p_peak,
                     "mean_power_W": energy / duration if duration > 0 else 0.0,
                     "time_above_rating_s": above, "rating": ratings[j], "limit": maxima[j],
                     "smallest_limit": peak, "smallest_rating": rms,
                     "over_limit": peak > maxima[j] * (1 + 1e-9),
                     "peak_speed_between": speed_between, "speed_limit": float(speeds[c]),
                     "peak_rate": rate_between, "rate_limit": float(rates[j]),
                     "over_speed": bool(speed_between > speeds[c] * (1 + LIMIT_SLACK)),
                     "over_rate": bool(rate_between > rates[j] * (1 + LIMIT_SLACK))}
    return {"duration_s": sum(float(s.t[-1] - s.t[0]) for s in traj.segments),
            "actuators": per}


def _actuator_rows(report: dict) -> list:
    rows = []
    for name, a in report["actuators"].items():
        e, v = UNITS[name]
        rows.append((name, f"{a['peak']:.2f} {e}", f"{a['rms']:.2f} {e}",
                     f"{a['peak_speed']:.3f} {v}", f"{a['peak_power_W']:.2f} W",
                     f"{a['mean_power_W']:.2f} W", f"{a['time_above_rating_s']:.3f} s",
                     f"{a['rating']:g} {e}", f"{a['limit']:g} {e}",
                     f"{a['smallest_limit']:.2f} {e}", f"{a['smallest_rating']:.2f} {e}",
                     "**OVER ITS LIMIT**" if a["over_limit"] else ""))
    return rows


def grippers_markdown(rows: list[dict]) -> list[str]:
    """The gripper section of actuators.md: per step and held gripper, the peak force
    along and across its member against what the gripper holds."""
    table = [(f"{r['step']}", r["gripper"], f"{r['site']} ({r['member']})",
              f"{r['along_N']:.1f} N", f"{r['along_limit_N']:g} N",
              f"{r['across_N']:.1f} N", f"{r['across_limit_N']:g} N",
              f"{100 * r['slip_margin']:.0f} %", "holds" if r["holds"] else "**SLIPS OR BREAKS**")
             for r in rows]
    bad = [f"step {r['step']} gripper {r['gripper']}" for r in rows if not r["holds"]]
    return ["## Grippers", "",
            "The force the truss exerts on each held gripper, recomputed from the samples "
            "(`climbot.model.reactions`), along and across the member it clamps: slip "
            "along it at friction times the clamp force, break across it at its rating "
            "(`[grippers]`).", "",
            markdown_table(("step", "gripper", "site", "peak along", "holds along",
                            "peak across", "holds across", "margin to slip", ""), table), "",
            f"Past a gripper's limit: {', '.join(bad)}." if bad else "Every grasp holds."]


def actuators_markdown(report: dict, title: str = "") -> str:
    """actuators.md: one row per actuator, the over-limit ones flagged."""
    lines = [f"# Actuators{': ' + title if title else ''}", "",
             f"Over {report['duration_s']:.3f} s of motion, from the trajectory's samples. "
             "The smallest limit that would do is the peak; the smallest continuous rating, "
             "the RMS.", "",
             markdown_table(
                 ("actuator", "peak", "RMS", "peak speed", "peak power", "mean power",
                  "time above rating", "rating", "limit", "smallest limit", "smallest rating",
                  ""), _actuator_rows(report))]
    over = [n for n, a in report["actuators"].items() if a["over_limit"]]
    lines += ["", f"Over their limits: {', '.join(over)}." if over else
              "Every actuator stays within its limit."]
    acts = report["actuators"]
    if "peak_rate" in next(iter(acts.values())):
        rows = []
        for name, a in acts.items():
            e, v = UNITS[name]
            flags = [w for w, k in (("SPEED", "over_speed"), ("RATE", "over_rate")) if a[k]]
            rows.append((name, f"{a['peak_speed_between']:.3f} {v}",
                         f"{a['speed_limit']:g} {v}", f"{a['peak_rate']:.0f} {e}/s",
                         f"{a['rate_limit']:g} {e}/s",
                         f"**{' AND '.join(flags)} OVER ITS LIMIT**" if flags else ""))
        fast = [n for n, a in acts.items() if a["over_speed"] or a["over_rate"]]
        lines += ["", "## Speeds and effort rates, between the samples", "",
                  "Along the interpolants the optimiser used (a collocation grid: the "
                  "velocity's and the efforts' quadratics through each interval's node, "
                  "midpoint and node), or from the samples (a flown file).", "",
                  markdown_table(("actuator", "peak speed", "speed limit", "peak rate",
                                  "rate limit", ""), rows), "",
                  f"Past their speed or rate limits: {', '.join(fast)}." if fast else
                  "Every actuator stays within its speed and rate limits."]
    if report.get("grippers"):
        lines += ["", *grippers_markdown(report["grippers"])]
    return "\n".join(lines) + "\n"
