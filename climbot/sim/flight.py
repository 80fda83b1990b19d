"""Flown before trusted: a written motion flown in closed loop on a robot that is not the
model, before a command calls it a result (`--fly`).

The plant is the model's robot with its pistons `[fly] piston_factor` times as heavy and a
`[fly] payload` (kg) at the chassis centroid, neither known to the controller, integrated
by MuJoCo (its grasps switched by eq_active); the controller is `climbot track`'s
default, the adaptive law, at 1 kHz.  The motion flies when every grasp target is
reached within the capture distance (1 mm) with no collision, no gripper past what it
holds and no joint past its hardware stop (`climbot track`'s status `ok`, which allows
1e-6 m or rad of rounding: `LIMIT_TOLERANCE`; with `limits.margin` > 0 the plan keeps
inside the stops, and the flight records by how much a joint passed one) and no effort
saturated longer than one control period in all.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from climbot.runtime.store import atomic_write_json


def fly_run(folder: Path, settings, progress=None) -> dict:
    """Fly `folder`/trajectory.csv (a run a command has just written) with `settings` (a
    `climbot.scenario.FlySettings`); write the flight to `folder`/flight/ and its record
    into `folder`/summary.json's "flight"; return that record."""
    import json

    from climbot.sim.mujoco_twin import require_mujoco
    from climbot.sim.track import TrackOptions, track, with_payload
    from climbot.sim.verify import flight_input
    require_mujoco("--fly")
    folder = Path(folder)
    given = flight_input(folder / "trajectory.csv", None, out=folder / "flight")
    model = given.model
    plant = replace(model, robot=replace(
        model.robot, m_piston=model.robot.m_piston * settings.piston_factor))
    opts = TrackOptions(engine="mujoco", payload=settings.payload)
    result = track(given.trajectory, model, with_payload(plant, settings.payload), opts,
                   source=str(folder / "trajectory.csv"), progress=progress)
    summary = result.write(folder / "flight")
    t = summary["tracking"]
    saturated = max(t["saturated_s"].values())
    misses = [s["tracking"]["target_miss_m"] for s in summary["steps"]]
    flies = bool(summary["climbed"] and saturated <= opts.dt * (1 + 1e-9))
    reason = summary["reason"] or ("" if flies else
                                   f"an effort saturates for {saturated:.3f} s in all")
    record = {"flies": flies, "status": summary["status"], "reason": reason,
              "targets_reached": t["targets_reached"], "steps": t["steps_planned"],
              "largest_target_miss_m": max(misses) if misses else None,
              "gripper_max_m": t["gripper_max_m"], "saturated_s": saturated,
              "joint_limit_excess": t["joint_limit_excess"],
              "largest_reaction_N": t["largest_reaction_N"],
              "plant": {"piston_factor": settings.piston_factor,
                        "payload_kg": settings.payload},
              "engine": "mujoco", "controller": opts.controller, "dt": opts.dt,
              "folder": "flight"}
    path = folder / "summary.json"
    written = json.loads(path.read_text())
    atomic_write_json(path, {**written, "flight": record})
    if (folder / "report.html").is_file():  # its page shows the verdict and links flight/
        from climbot.io.report_page import write_report_page
        write_report_page(folder)
    return record
