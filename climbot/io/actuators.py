"""Actuator sizing: what each of the six actuators did in a run, against its limits.

For each actuator (jacks F_a, F_b, F_c in N and m/s; motors tau_d, tau_e, tau_f in
N·m and rad/s), from a trajectory's samples:

  * peak |u| and RMS u over the run (`climbot.model.trajectory.integral` per step);
  * peak |q̇| of its joint;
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
from climbot.model.trajectory import Trajectory, integral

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


def actuator_report(traj: Trajectory, limits: Limits) -> dict:
    """{name: measures} for the six actuators (see the module doc), plus "duration_s"."""
    ratings, maxima = limits.ratings(), limits.effort_limits()
    per = {}
    for j, name in enumerate(EFFORTS):
        peak = rms_sq = 0.0
        speed = p_peak = energy = above = 0.0
        duration = 0.0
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
                     "over_limit": peak > maxima[j] * (1 + 1e-9)}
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
    return "\n".join(lines) + "\n"
