"""The four measures of a motion, whatever was minimised: effort, energy, peak, time.

  * effort J = ∫ Σ_j (u_j / u_ref_j)² dt (docs/model.md), dimensionless·s;
  * energy E = ∫ Σ_j P_j dt, J: the electrical energy the actuators draw.  With the
    drive model of `climbot.model.params.Drives`, P_j = R_j (u_j / K_j)² + u_j q̇_j (copper
    loss plus mechanical power); without regeneration each P_j counts only where it is
    positive, max(P_j, 0).  The optimiser keeps that exact and smooth with a slack
    s_j ≥ 0, s_j ≥ P_j per point, minimising ∫ Σ s_j (ocp.transcription);
  * peak = max_j,t |u_j / u_ref_j|, the largest effort as a fraction of its rating
    (the same ranking as against the limits, which are 3 ratings for both kinds);
  * time = the motion's duration, s.

`power_function` is the one definition of P_j: the optimiser's energy objective and
the reports below both evaluate it.  A report integrates over each step's samples with
`climbot.model.trajectory.integral`: on an OCP's step (nodes and midpoints) that is
Simpson's rule, the optimiser's own quadrature, so a report's measure is the one the
optimiser minimised.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from climbot.model.kinematics import EFFORT_COORDINATE, EFFORTS
from climbot.model.params import Params
from climbot.model.trajectory import Trajectory, integral

MEASURES = ("effort", "energy", "peak", "time")
UNITS = {"effort": "s", "energy": "J", "peak": "of the rating", "time": "s"}


@lru_cache(maxsize=1)
def power_function() -> ca.Function:
    """power(u (6), rate (6), drives (13)) -> P (6, W): each actuator's electrical power,
    R (u/K)² + u q̇, before any no-regeneration rule (drives = `Drives.vector()`)."""
    u, rate, d = ca.SX.sym("u", 6), ca.SX.sym("rate", 6), ca.SX.sym("drives", 13)
    k, r = d[0:6], d[6:12]
    return ca.Function("electrical_power", [u, rate, d], [r * (u / k) ** 2 + u * rate],
                       ["u", "rate", "drives"], ["P"])


def joint_rates(qd: np.ndarray) -> np.ndarray:
    """(n, 6) rates of each actuator's joint, EFFORTS order, from canonical q̇ (n, 9)."""
    return qd[:, [EFFORT_COORDINATE[n] for n in EFFORTS]]


def run_measures(traj: Trajectory, params: Params) -> dict:
    """{"effort", "energy", "peak", "time"} of a trajectory's samples (see module doc)."""
    ratings = np.array(params.limits.ratings())
    drives = params.drives.vector()
    effort = energy = peak = duration = 0.0
    for seg in traj.segments:
        n = len(seg.t)
        power = np.asarray(power_function().map(n)(seg.u.T, joint_rates(seg.qd).T, drives)).T
        if not params.drives.regeneration:
            power = np.maximum(power, 0.0)
        effort += integral(np.sum((seg.u / ratings) ** 2, axis=1), seg.t)
        energy += integral(power.sum(axis=1), seg.t)
        peak = max(peak, float(np.abs(seg.u / ratings).max()))
        duration += float(seg.t[-1] - seg.t[0])
    return {"effort": effort, "energy": energy, "peak": peak, "time": duration}
