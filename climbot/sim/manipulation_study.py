"""The manipulation study of `climbot manipulate`: FBL against the adaptive controller.

Runs both controllers on the scenario, writes their docs/model.md trajectories
with the load columns, the figures (cf. the paper's Figs. 7-9), and a
summary with tracking errors, estimate settling times, the effort
difference and the paper's claims beside what we measured.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from climbot.io.files import write_trajectory
from climbot.model.kinematics import EFFORTS
from climbot.model.params import Params, params_to_dict
from climbot.runtime.store import atomic_write_json
from climbot.sim.manipulation import ManipulationSetup, SimResult, simulate

COMPONENTS = ("Fx", "Fy", "Mz")


def settling_times(res: SimResult, band: float = 0.1) -> dict:
    """Per load component, when the estimate enters and stays within band × the truth.

    The band is relative to the truth's largest magnitude over the run: the
    relative error is undefined where a sine load crosses zero.  None if it
    never settles.
    """
    out = {}
    for i, name in enumerate(COMPONENTS):
        err = np.abs(res.F_hat[:, i] - res.F[:, i])
        tol = band * max(np.abs(res.F[:, i]).max(), 1e-12)
        outside = np.flatnonzero(err > tol)
        if outside.size == 0:
            out[name] = 0.0
        elif outside[-1] == len(err) - 1:
            out[name] = None
        else:
            out[name] = float(res.t[outside[-1] + 1])
    return out


def tracking_stats(res: SimResult) -> dict:
    e = res.tracking_error()
    ang = np.abs(res.ee[:, 2] - res.ee_ref[:, 2])
    return {"rms_m": float(np.sqrt(np.mean(e ** 2))), "max_m": float(e.max()),
            "final_m": float(e[-1]), "max_angle_deg": float(np.degrees(ang.max()))}


def reference_limits(res: SimResult, params: Params) -> dict:
    """When the joint reference leaves the jack strokes or motor ranges (None if never)."""
    lim = params.limits
    q_ref = res.x[:, 18:27]
    first = None
    which = None
    for i, name in ((3, "d_a"), (4, "d_b"), (5, "d_c")):
        bad = np.flatnonzero((q_ref[:, i] < lim.d_min - 1e-12) | (q_ref[:, i] > lim.d_max + 1e-12))
        if bad.size and (first is None or res.t[bad[0]] < first):
            first, which = float(res.t[bad[0]]), name
    for i, limb in ((6, "a"), (7, "b"), (8, "c")):
        lo, hi = lim.motor_range(limb)
        bad = np.flatnonzero((q_ref[:, i] < lo) | (q_ref[:, i] > hi))
        if bad.size and (first is None or res.t[bad[0]] < first):
            first, which = float(res.t[bad[0]]), f"phi_{limb}"
    return {"first_violation_s": first, "joint": which,
            "end_point_travel_m": float(res.ee_ref[-1, 0] - res.ee_ref[0, 0])}


def run_study(params: Params, scenario: ManipulationSetup, out: Path,
              compiled: bool = True) -> dict:
    """FBL and adaptive on the scenario, plus a constant-load check run; files into out."""
    from climbot.io.plots import plot_manipulation
    out = Path(out)
    results = {c: simulate(params, scenario, c, compiled) for c in ("fbl", "adaptive")}
    constant = simulate(params, replace(scenario, load="constant"), "adaptive", compiled)
    for name, res in results.items():
        (out / name).mkdir(parents=True, exist_ok=True)
        write_trajectory(out / name / "trajectory.csv", res.trajectory())
        atomic_write_json(out / name / "summary.json", {
            "command": "manipulate", "controller": name, "params": params_to_dict(params),
            "scenario": {**asdict(scenario), "gains": asdict(scenario.gains)},
            "tracking": tracking_stats(res)})
    fbl, ad = results["fbl"], results["adaptive"]
    du = np.abs(ad.u - fbl.u).max(axis=0)
    peak_fbl = np.abs(fbl.u).max(axis=0)
    track = {name: tracking_stats(r) for name, r in results.items()}
    settle = settling_times(ad)
    rel = {n: (float(du[i] / peak_fbl[i]) if peak_fbl[i] > 0 else None)
           for i, n in enumerate(EFFORTS)}
    v_increase = float(np.max(np.diff(constant.V), initial=0.0))
    summary = {
        "command": "manipulate", "params": params_to_dict(params),
        "scenario": {**asdict(scenario), "gains": asdict(scenario.gains)},
        "tracking": track,
        "estimate_settling_s": settle,
        "peak_effort_change": {"abs": dict(zip(EFFORTS, du.tolist())),
                               "relative_to_fbl_peak": rel},
        "peak_effort": {name: dict(zip(EFFORTS, np.abs(r.u).max(axis=0).tolist()))
                        for name, r in results.items()},
        "reference_limits": reference_limits(ad, params),
        "constant_load_run": {"F_true": list(scenario.constant_load),
                              "F_hat_final": constant.F_hat[-1].tolist(),
                              "lyapunov_max_increase": v_increase,
                              "V_start": float(constant.V[0]), "V_end": float(constant.V[-1]),
                              "tracking": tracking_stats(constant)},
        "wall_time_s": {name: r.wall_time for name, r in results.items()},
    }
    from climbot.sim.manipulation import check_convergence
    summary["integration_check"] = {
        c: check_convergence(params, replace(scenario, T=min(scenario.T, 1.0)), c)
        for c in ("fbl", "adaptive")}
    summary["paper_claims"] = claims(summary)
    atomic_write_json(out / "summary.json", summary)
    plot_manipulation(results, out)
    from climbot.io.report_page import write_report_page
    write_report_page(out)
    return summary


def claims(summary: dict) -> list[dict]:
    """The paper's three claims about Figs. 7-9 beside our measurement."""
    t = summary["tracking"]
    settle = summary["estimate_settling_s"]
    rel = [v for v in summary["peak_effort_change"]["relative_to_fbl_peak"].values() if v]
    worst = max(rel) if rel else 0.0
    pe = summary["peak_effort"]
    total = {k: sum(v.values()) for k, v in pe.items()}
    return [
        {"claim": "the estimates are right after about 1 s",
         "measured": f"within 10 % of the load's peak after {settle} s (Fx, Fy, Mz)"},
        {"claim": "the adaptive controller tracks better than feedback linearisation",
         "measured": f"RMS end-point error {t['adaptive']['rms_m']:.2e} m adaptive against "
                     f"{t['fbl']['rms_m']:.2e} m FBL"},
        {"claim": "it uses about 30 % more effort (generalised force) in some periods",
         "measured": f"largest change in any effort between the two: {100 * worst:.0f} % of "
                     f"FBL's peak in that joint; sum of peak efforts {total['adaptive']:.1f} "
                     f"adaptive against {total['fbl']:.1f} FBL"},
    ]
