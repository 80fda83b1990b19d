"""Run reports: summary JSON, Table II beside ours, and the notes on the differences."""

from __future__ import annotations

import math
import platform
from pathlib import Path

import casadi as ca
import numpy as np

from climbot.gait.schedules import PAPER_PASSIVE
from climbot.io.files import step_summaries, write_trajectory
from climbot.io.markdown import markdown_table
from climbot.model.kinematics import EFFORTS
from climbot.model.params import Params, params_to_dict
from climbot.model.trajectory import Trajectory, trajectory_effort
from climbot.runtime.store import atomic_write_json, atomic_write_text

PAPER_TABLE_II = {
    # Table II of the paper: peak effort per joint and step (N, N·m), signs as printed.
    "F_a": (37.0, -4.28, -4.28, 51.0, 82.3),
    "F_b": (49.3, 51.37, 51.37, 76.5, 81.0),
    "F_c": (5.0, -31.78, -31.78, 4.91, 5.0),
    "tau_d": (3.5, -1.94, -1.94, 4.0, 1.24),
    "tau_e": (0.0, -4.73, -4.73, 0.0, 0.0),
    "tau_f": (7.0, 0.0, 0.0, 7.86, -0.8),
}
"""The paper's Table II (climbing steps only; its manipulation column is not a gait step)."""


def versions() -> dict:
    import climbot
    return {"climbot": climbot.__version__, "casadi": ca.__version__,
            "numpy": np.__version__, "python": platform.python_version()}


def run_summary(traj: Trajectory, params: Params, command: str, extra: dict | None = None
                ) -> dict:
    """The summary.json record of a run: parameters, versions, per-step and cycle efforts,
    the four measures (`climbot.model.measures`: effort, energy, peak, time) and, for a
    planned motion, how well its samples resolve it (`climbot.model.resolution`)."""
    from climbot.model.measures import run_measures
    from climbot.model.resolution import FLOWN, resolution
    eff = trajectory_effort(traj, params.limits)
    summary = {"command": command, "params": params_to_dict(params), "versions": versions(),
               **(extra or {}), "steps": step_summaries(traj, eff),
               "cycle": {"J": eff["J"], "work": eff["work"], "peak_abs": eff["peak_abs"]},
               "measures": run_measures(traj, params)}
    if command not in FLOWN:  # a flight is sampled at its control rate, not on a grid
        summary["resolution"] = (extra or {}).get("resolution") or resolution(traj, params)
    return summary


def write_run(out: Path, traj: Trajectory, summary: dict) -> None:
    """trajectory.csv, summary.json (with its "actuators" record) and actuators.md into
    `out` (atomic writes); the actuators are measured against the summary's limits."""
    from climbot.io.actuators import actuator_report, actuators_markdown
    from climbot.model.params import params_from_dict
    from climbot.model.reactions import gripper_report, with_reactions
    out = Path(out)
    params = params_from_dict(summary["params"]) if "params" in summary else Params()
    report = actuator_report(traj, params.limits)
    traj = with_reactions(traj, params)
    report["grippers"] = gripper_report(traj, params)
    summary["actuators"] = report
    write_trajectory(out / "trajectory.csv", traj)
    atomic_write_text(out / "actuators.md", actuators_markdown(report, solved_label(summary)))
    atomic_write_json(out / "summary.json", summary)


def solved_kind(summary: dict) -> str:
    """What a run's summary is of, in a word or two: "plan", "step 3", "cycle",
    "2 cycles", or the command ("baseline", "track", "design", ...)."""
    command = summary.get("command", "")
    if "plan" in summary:
        return "plan"
    if command in ("optimise", "sweep", "pareto", "design"):
        steps = summary.get("steps_optimised") or [s["step"] for s in summary.get("steps", [])]
        in_gait = len(summary.get("gait", {}).get("steps", steps))
        if len(steps) == 1 and in_gait > 1:
            return f"step {steps[0]}"
        cycles = summary.get("cycles", 1) or 1
        return "cycle" if cycles == 1 else f"{cycles} cycles"
    return command


def solved_label(summary: dict) -> str:
    """The title of a run's reports: what was solved, and by which command ("plan",
    "step 2 (optimise)", "cycle (design, case wide)", "baseline")."""
    command = summary.get("command", "")
    kind = solved_kind(summary)
    if kind == "plan":
        to = summary["plan"].get("to_height")
        return f"plan to {to:g} m ({len(summary.get('steps', []))} steps)" if to else "plan"
    if kind == command:
        return command
    case = summary.get("case")
    return f"{kind} ({command}{', case ' + case if case else ''})"


def table2_markdown(summary: dict, label: str) -> str:
    """Table II beside our peaks (signed value of largest magnitude), per step and joint."""
    steps = summary["steps"]
    head = ["joint"] + [f"step {s['step']} {who}" for s in steps for who in ("paper", label)]
    rows = []
    for name in EFFORTS:
        cells = []
        for s in steps:
            paper = PAPER_TABLE_II[name][s["step"] - 1] if s["step"] <= 5 else float("nan")
            ours = s["peak_signed"][name]
            mark = " (passive)" if s["passive"] == name else ""
            cells += [f"{paper:g}", f"{ours:.2f}{mark}"]
        rows.append([name, *cells])
    rows.append(["passive"] + [v for s in steps
                               for v in (PAPER_PASSIVE[s["step"] - 1], s["passive"])])
    return markdown_table(head, rows) + "\n"


def baseline_notes(summary: dict, params: Params) -> str:
    """Why our numbers differ from Table II, with the figures of this run."""
    r = params.robot
    w_piston = r.m_piston * r.gravity
    total = r.weight
    steps = summary["steps"]
    fc = [s["peak_abs"]["F_c"] for s in steps]
    taus = [s["peak_abs"]["tau_f"] for s in steps]
    limb_hold = r.m_cylinder * r.gravity * r.L1 / 2 + r.m_piston * r.gravity * (
        r.L1 + r.L2 / 2)
    closure = summary.get("closure_error", {})
    viol = summary.get("limit_violations", {})
    lines = [
        f"# Why our efforts differ from the paper's Table II ({summary.get('variant', '')})",
        "",
        "Each point gives the figure from this run and a reading of the paper's model that "
        "could explain the gap. These are readings, not certainties: the paper does not "
        "print its model.",
        "",
        f"1. **F_c is about 5 N in Table II (steps 1, 4, 5) and {min(fc[0], fc[3], fc[4]):.1f}-"
        f"{max(fc[0], fc[3], fc[4]):.1f} N here.** With limb c near vertical, jack c holds "
        f"its own piston: m g = {r.m_piston:g} kg × {r.gravity:g} m/s² = {w_piston:.2f} N. "
        f"Table II's 5 N is a quarter of that ({w_piston / 4:.2f} N). Two readings fit. "
        f"(a) The piston's mass is {r.m_piston / 4:g} kg, i.e. Table I's 2 kg covers the "
        f"four moving parts of a limb pair. (b) The jack force is the gravity component "
        f"along limb c at its step-1 end angle of about 15°: {w_piston:.2f} × sin 15° = "
        f"{w_piston * math.sin(math.radians(15)):.2f} N. That gives the step's final "
        f"value, not its peak.",
        "2. **Table II's steps two and three are identical, and both are labelled 1-2 s.** "
        "That looks like a duplicated column. Step 2 grasps with b and c and moves a; "
        "step 3 grasps with a and c and moves b, so their efforts cannot coincide. Ours "
        "differ: "
        + ", ".join(f"{n} {steps[1]['peak_signed'][n]:.1f} vs {steps[2]['peak_signed'][n]:.1f}"
                    for n in ("F_a", "F_b", "F_c")) + ".",
        f"3. **Jacks a and b.** The robot weighs {total:.1f} N. At home each grasp carries "
        f"{total / 2:.1f} N vertically, and the static F_a = F_b is "
        f"{summary.get('home_static', {}).get('F_a', float('nan')):.1f} N. Table II's step 5 "
        f"(82.3 N and 81 N) is of that size. Its step 1 (37 N, 49.3 N) is below the static "
        f"load, which a rest-to-rest quintic cannot undercut by much. The paper's chassis "
        f"or limbs may therefore be lighter than Table I says, or the reported values "
        f"exclude gravity.",
        f"4. **Motor f.** Holding limb c horizontal takes {limb_hold:.2f} N·m "
        f"(cylinder CM at L1/2, piston CM at L1 + L2/2). Our peak τ_f in steps 1 and 4 is "
        f"{taus[0]:.2f} and {taus[3]:.2f} N·m, against Table II's 7 and 7.86 N·m. Reaching "
        f"7 N·m statically needs a lever about {7 / (r.m_cylinder + r.m_piston) / r.gravity:.2f} "
        f"m from the vertex for the limb's whole 4 kg. No reading of Table I gives that. "
        f"The gap is unexplained.",
        "5. **The cycle does not close.** " + (
            f"The literal plan (Eq. 10-11) ends {closure.get('chassis_position_m', 0) * 1000:.1f}"
            f" mm and {closure.get('chassis_angle_deg', 0):.2f}° from home + (0, h), with "
            f"joints off by up to {closure.get('max_jack_m', 0) * 1000:.1f} mm (jacks) and "
            f"{closure.get('max_motor_deg', 0):.1f}° (motors). The pseudo-inverse distributes "
            "the motion between the chassis and the limbs, so step 5's fixed increments of "
            "Eq. 11 cannot restore the pose exactly."
            if summary.get("variant") == "literal" else
            "The consistent variant ends exactly at home + (0, h) by construction."),
        "6. **Jack strokes.** " + (
            "The literal plan leaves the 0-0.1 m strokes by up to "
            f"{max(v for k, v in viol.items() if k.startswith('d_')) * 1000:.1f} mm. "
            "Moving gripper a up its pole by h = 0.1 m toward the chassis shortens limb a "
            "below its retracted length, as Eq. 11's step-5 increment "
            f"Δd = {summary.get('eq11', [0])[0] * 1000:.1f} mm also implies. The paper's "
            "jacks must therefore reach negative extensions."
            if summary.get("variant") == "literal" and any(viol.values()) else
            "Every joint stays inside its range."),
        "",
        "The paper also reports its Table II values from MATLAB runs that were checked "
        "against MSC-ADAMS with 'more than 80% accuracy'. That is a tolerance far looser "
        "than the differences above.",
    ]
    return "\n".join(lines) + "\n"


def write_baseline_report(out: Path, traj: Trajectory, params: Params, summary: dict) -> None:
    """All files of `climbot baseline` into `out`."""
    from climbot.io.plots import plot_efforts, plot_joints
    out = Path(out)
    write_run(out, traj, summary)
    label = summary.get("variant", "ours")
    atomic_write_text(out / "table2.md",
                      f"# Table II of the paper beside the {label} baseline\n\n"
                      "Peak effort per joint and step: the signed value of largest magnitude "
                      "(N for F, N·m for tau).\n\n" + table2_markdown(summary, label))
    atomic_write_text(out / "notes.md", baseline_notes(summary, params))
    plot_joints({label: traj}, out / "joints.png",
                f"Joint motions, {label} baseline (cf. the paper's Fig. 10)")
    plot_efforts({label: traj}, out / "efforts.png",
                 f"Actuator efforts, {label} baseline (cf. the paper's Fig. 11)")
    from climbot.io.report_page import write_report_page
    write_report_page(out)


COMPARISON_COLUMNS = ("paper Table II", "literal baseline", "consistent baseline", "optimised")


def comparison_rows(params: Params, baselines: dict, optimised: Trajectory, steps, chosen
                    ) -> list[dict]:
    """Rows of comparison.csv: per step and joint the peak |effort|, J, work; passive joints."""
    eff = {"literal baseline": trajectory_effort(baselines["literal"], params.limits),
           "consistent baseline": trajectory_effort(baselines["consistent"], params.limits),
           "optimised": trajectory_effort(optimised, params.limits)}
    opt_by_step = {s.step: e for s, e in zip(optimised.segments, eff["optimised"]["steps"])}
    rows = []
    for k in steps:
        k0 = (k - 1) % len(PAPER_PASSIVE)  # a later cycle repeats the baselines' cycle
        base = {name: eff[name]["steps"][k0] for name in ("literal baseline",
                                                          "consistent baseline")}
        for joint in EFFORTS:
            rows.append({"step": k, "quantity": f"peak |{joint}|",
                         "paper Table II": abs(PAPER_TABLE_II[joint][k0]),
                         **{n: base[n]["peak_abs"][joint] for n in base},
                         "optimised": opt_by_step[k]["peak_abs"][joint]})
        for q in ("J", "work"):
            rows.append({"step": k, "quantity": q, "paper Table II": None,
                         **{n: base[n][q] for n in base}, "optimised": opt_by_step[k][q]})
        rows.append({"step": k, "quantity": "passive", "paper Table II": PAPER_PASSIVE[k0],
                     "literal baseline": PAPER_PASSIVE[k0],
                     "consistent baseline": PAPER_PASSIVE[k0],
                     "optimised": chosen[list(steps).index(k)] or "none (all active)"})
    for q in ("J", "work"):
        total = {n: sum(eff[n]["steps"][(k - 1) % len(PAPER_PASSIVE)][q] for k in steps)
                 for n in ("literal baseline", "consistent baseline")}
        rows.append({"step": "total", "quantity": q, "paper Table II": None, **total,
                     "optimised": sum(opt_by_step[k][q] for k in steps)})
    return rows


def comparison_csv(rows: list[dict]) -> str:
    import csv
    import io
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["step", "quantity", *COMPARISON_COLUMNS])
    for r in rows:
        w.writerow([r["step"], r["quantity"], *("" if r[c] is None else
                                                (repr(r[c]) if isinstance(r[c], float)
                                                 else r[c]) for c in COMPARISON_COLUMNS)])
    return buf.getvalue()


def comparison_markdown(rows: list[dict], summary: dict, steps) -> str:
    """comparison.md: headline ratios, then the full table."""
    totals = {r["quantity"]: r for r in rows if r["step"] == "total"}
    j = totals["J"]
    lines = [f"# Optimised against the paper's baseline (steps {', '.join(map(str, steps))})", ""]
    lit, con = j["literal baseline"], j["consistent baseline"]
    lines.append(f"- J = ∫Σ(u/u_ref)² dt: optimised {j['optimised']:.4f}, literal baseline "
                 f"{lit:.4f} (ratio {j['optimised'] / lit:.3f}), consistent baseline "
                 f"{con:.4f} (ratio {j['optimised'] / con:.3f}).")
    w = totals["work"]
    lines.append(f"- Mechanical work: optimised {w['optimised']:.2f} J, literal "
                 f"{w['literal baseline']:.2f} J, consistent {w['consistent baseline']:.2f} J.")
    best = summary["best"]
    chosen = ", ".join(name or "none" for name in best["schedule"])
    lines.append(f"- Chosen passive joints: {chosen} "
                 f"(paper: {', '.join(summary['paper_schedule'])}).")
    relax = summary.get("relaxation")
    if relax:
        lines.append(f"- All six active in every step (the relaxation, a lower bound): J = "
                     f"{relax['J']:.4f} ({relax['status']}).")
    valid = sum(c["valid"] for c in summary["candidates"])
    lines.append(f"- Candidates solved: {len(summary['candidates'])}, valid: {valid}. "
                 f"IPOPT status of the best: {best['status']}, {best['iterations']} iterations.")
    lines += ["", "Peak efforts are in N (F) and N·m (tau). J and work are "
              "trapezoidal integrals over each file's own samples, computed the same way for "
              "every column. Table II gives peaks only.", "",
              markdown_table(["step", "quantity", *COMPARISON_COLUMNS], [
                  [r["step"], r["quantity"], *(
                      None if r[c] is None else f"{r[c]:.3f}" if isinstance(r[c], float)
                      else r[c] for c in COMPARISON_COLUMNS)] for r in rows])]
    return "\n".join(lines) + "\n"


def flight_line(record: dict) -> str:
    """One console line of a flight record."""
    plant = record["plant"]
    head = (f"flown on MuJoCo (pistons x{plant['piston_factor']:g}, payload "
            f"{plant['payload_kg']:g} kg, {record['controller']} law): ")
    if record["flies"]:
        return head + (f"flies: {record['targets_reached']} of {record['steps']} targets within "
                       f"{record['largest_target_miss_m'] * 1e3:.3f} mm, no effort saturated")
    return head + f"DOES NOT FLY: {record['status']}: {record['reason']}"
