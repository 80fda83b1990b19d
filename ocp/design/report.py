"""The design's report: design.md from design.json's summary."""

from __future__ import annotations

import math

from climbot.gait.schedules import schedule_label
from climbot.io.markdown import markdown_table
from ocp.design.space import what_binds


def design_markdown(summary: dict) -> str:
    """design.md: the design against the starting robot, per case, with the checks."""
    what = summary["options"]["objective"]
    what = "J" if what == "effort" else f"{what['minimise']} objective"
    lines = [f"# Co-design ({summary['over']} J over {len(summary['cases'])} case(s), "
             f"masses {summary['masses']}, stroke rule "
             f"{'on' if summary['stroke_rule'] else 'off'})", ""]
    rows = []
    for name, (lo, hi) in zip(summary["free"], summary["bounds"]):
        held = what_binds(name, summary["at_bound"][name], summary["design"][name], lo, hi,
                          summary["stroke_rule"])
        rows.append([name, f"{summary['start_design'][name]:.5f}",
                     f"{summary['design'][name]:.5f}", f"[{lo:g}, {hi:g}]",
                     held or "nothing (inside)",
                     f"{summary['gradient'][name]:+.3e}"
                     f"{'' if summary['gradient_ok'][name] else ' NOT AT AN OPTIMUM'}",
                     ", ".join(f"{c['gradient'].get(name, math.nan):+.2e}"
                               for c in summary["cases"])])
    lines.append(markdown_table(["parameter", "start", "design", "bounds", "held by",
                                 f"d({summary['over']} {what})/dθ (1/m)", "per case"], rows))
    rows = [[c["case"], schedule_label(c["schedule"]), f"{c['start_J']:.6f}",
             f"{c['design_J']:.6f}",
             f"{c['resolve_J']:.6f} ({c['resolve_status']}, {c['resolve_iterations']} it)",
             f"{c['ratio']:.4f}", _resolved_cell(c),
             f"{schedule_label(c['research_schedule'] or [])} {c['research_J']:.6f}",
             f"{c['restart_J']:.6f}"] for c in summary["cases"]]
    lines += ["", markdown_table(["case", "schedule", f"{what}, starting robot",
                                  "in the design", "re-solved, design fixed", "ratio",
                                  "resolved between the samples (ratio)",
                                  "search at the design", "IPOPT restarted"], rows)]
    r = summary["rounds"][-1]
    lines += ["", f"{summary['over']} {what}: {summary['start_objective']:.6f} (starting robot) → "
              f"{summary['objective']:.6f} (design), {summary['objective_resolved']:.6f} "
              f"re-solved (difference {summary['difference']:.1e}). Last design solve "
              f"(round {r['round']} of {len(summary['rounds'])}): {r['status']}, "
              f"{r['iterations']} iterations, {r['solve_time_s']:.1f} s (build "
              f"{r['build_time_s']:.1f} s). Status: {summary['status']}.", ""]
    return "\n".join(lines + files_markdown(summary))


def _resolved_cell(case: dict) -> str:
    """The case's written motion: its J and ratio to the start, and its refined mesh."""
    if case.get("resolved_J") is None:
        return "NOT RESOLVED: no motion written"
    ref = case.get("refinement")
    mesh = f", refined to {ref['mesh']} intervals per step" if ref and ref["resolved"] else ""
    ratio = case.get("resolved_ratio")
    return f"{case['resolved_J']:.6f} ({ratio:.4f}{mesh})" if ratio else \
        f"{case['resolved_J']:.6f}{mesh}"


def written_cases(summary: dict) -> list[str]:
    """The cases whose design's motion is in design/<case>/ (valid and not crossing)."""
    return [c["case"] for c in summary["cases"] if c.get("written")]


def files_markdown(summary: dict) -> list[str]:
    """What the run folder's files are: which hold a result, and which do not."""
    lines = ["## Files", "",
             "- `start/<case>/`: the starting robot's optimum per case (a result of "
             "`climbot optimise`)."]
    for c in summary["cases"]:
        if c.get("written"):
            lines.append(f"- `design/{c['case']}/`: the design's motion on this truss "
                         f"(trajectory.csv, summary.json, actuators.md, efforts.png), "
                         f"re-solved with the design fixed.")
        else:
            why = ("its limbs pass through each other" if c.get("crossing") else
                   f"the fixed-design solve ended {c['resolve_status']}"
                   if not c.get("resolve_valid") else
                   "its efforts do not produce its motion between the samples")
            lines.append(f"- `design/{c['case']}/` holds no motion: {why}, so none was "
                         f"written (the table's numbers for it are not a result).")
    if summary["status"] != "ok":
        lines += ["", f"**The design is not a result**: it failed its check "
                      f"`{summary['status']}`. The design values and the gain above are "
                      f"where the solver stopped; only the files listed as a motion are "
                      f"motions a robot can make, of that unchecked design."]
    return lines + [""]


