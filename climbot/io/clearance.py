"""A motion's clearance in words: each smallest distance read against its gap.

The one wording of the clearance for the console (optimise, plan, verify) and for
`report.html`; the distances themselves are `climbot.model.collision.clearances`'s.
"""

from __future__ import annotations

GAP_SLACK = 1e-4
"""m: a smallest distance this close to its required gap, or below it, is "at the gap".
The OCP keeps the gap at the collocation points, to IPOPT's tolerance; the distance is
measured between them too (`climbot.model.collision.clearances`), where it can dip a
little below."""


GAP_DIP = 1e-3
"""m: how far below its gap a distance may dip between the collocation points and still be
read as "at the gap"; below that it is reported as below it."""


def _gap_text(what: str, smallest, required: float, enabled: bool) -> str:
    if smallest is None:
        return ""
    if not enabled:
        return f"smallest {what} distance {smallest:.4f} m (collisions off: no gap kept)"
    if smallest >= required + GAP_SLACK:
        return f"smallest {what} distance {smallest:.4f} m (gap kept: {required:.3f} m)"
    below = required - smallest
    if below > GAP_DIP:
        return (f"smallest {what} distance {smallest:.4f} m: {below * 1e3:.1f} mm BELOW the "
                f"gap of {required:.3f} m")
    return (f"smallest {what} distance {smallest:.5f} m: at the gap of {required:.3f} m, "
            f"which the OCP keeps at the collocation points"
            + (f" (between them {below * 1e3:.2f} mm below it)" if below > 0 else ""))


def clearance_lines(clear: dict, enabled: bool) -> list[str]:
    """The clearance of a motion in words: limb to limb, and limb to obstacle when there
    are obstacles, each against its gap; with whether the capsules overlap."""
    lines = [_gap_text("limb-limb", clear["min_limb_limb_m"], clear["required_limb_limb_m"],
                       enabled),
             _gap_text("limb-obstacle", clear.get("min_limb_obstacle_m"),
                       clear.get("required_limb_obstacle_m", 0.0), enabled)]
    lines = [line for line in lines if line]
    if clear.get("capsules_overlap"):
        lines.append("the limbs' capsules overlap between the samples")
    return lines
