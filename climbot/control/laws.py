"""The control laws, each written once, in the five active joints (paper Sec. 5).

The manipulation phase (`climbot.sim.manipulation`) and the tracking of a climb
(`climbot.control.tracking`, per step, with the masses estimated too) build their
closed loops from these same expressions.

All laws act on the reduced model of `RobotModel.reduced_function(pair,
passive)`: D, C, g and the end-point Jacobian J (Eq. 4) in the active
coordinates q_n, with Ḋ − 2C skew.  The plant obeys

    D q̈_n + C q̇_n + g = τ − Jᵀ F

where F is the task wrench the end point exerts (docs/model.md), so holding a
load costs the actuators Jᵀ F.  Every law returns the five active efforts
τ (the passive one is zero) as an SX expression.  The simulator builds each
law once into its closed-loop Function.

Laws:
  * `computed_torque`: Eq. 17 with a given wrench F_model (zero: plain CTM);
  * `feedback_linearisation`: Eq. 15,
        τ = D q̈_d + C q̇ + g + D(−K_v ė − K_p e),
    gains by pole placement: a double pole at −ω per joint, K_p = ω², K_v = 2ω;
  * `adaptive`: Eq. 18-27 (Slotine-Li),
        q̇_r = q̇_d − Λ e,  S = q̇_n − q̇_r,
        Y = [τ_FreeEnd, Jᵀ],  τ_FreeEnd = D q̈_r + C q̇_r + g,
        τ = Y â − K_D S,  â̇ = −Γ⁻¹ Yᵀ S,  K_D = kd · D(q0),  Γ⁻¹ = ω_a² (J D⁻¹ Jᵀ)⁻¹(q0).
    The first parameter, the known 1 multiplying τ_FreeEnd, is held at 1,
    not estimated: only F̂ = (F̂x, F̂y, M̂z) adapts, with F̂̇ = −Γ_F⁻¹ J S.
    Then V = ½ SᵀDS + ½ F̃ᵀ Γ_F F̃ has V̇ = −SᵀK_D S for a constant load.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from climbot.runtime.errors import InputError

CONTROLLERS = ("ctm", "fbl", "adaptive")
"""The laws a climb can be tracked with, the default last."""
TRACK_CONTROLLERS = (*CONTROLLERS, "mpc")
"""What `climbot track --controller` takes: the laws, and the model-predictive controller
(`climbot.control.mpc`, with "ctm" as its inner loop)."""
MANIPULATION_CONTROLLERS = (*CONTROLLERS, "ctm_known")
"""The manipulation phase's laws: these, and computed torque that knows the true load."""


@dataclass(frozen=True)
class Gains:
    """Controller gains (SI units, per active joint or per wrench component).

    Defaults, chosen on the paper's scenario: with ω = 10 rad/s FBL diverges
    within 0.2 s under the unknown Mz = 30 N·m, so ω = 50 rad/s.  The adaptive
    law uses kd = 100 /s and a critically damped estimate at ω_a = 50 rad/s,
    the fastest pair for which RK4 at 1 ms still changes the positions by
    less than 1e-6 when the step is halved (ω_a = 80 gives 1.4e-6).

    Attributes:
        omega: FBL closed-loop pole, rad/s (K_p = ω², K_v = 2ω on every joint).
        lam: sliding-surface slope Λ = lam·I, 1/s.
        kd: K_D = kd · D(q0), with D at the initial pose, 1/s (so it scales with inertia).
        adapt_omega: bandwidth of the estimate, rad/s.  The adaptation rate is
            Γ⁻¹ = ω_a² (J D⁻¹ Jᵀ)⁻¹ at the initial pose, so that near it the
            estimate's error obeys s̈ + kd ṡ + ω_a² s = 0 in every wrench
            channel: critically damped for ω_a = kd / 2.  (A single scalar rate
            for all channels puts a lightly damped 630 rad/s mode into the Mz
            channel, which acts on limb c's small inertia.)
        adapt_power: P_a, W: a climb's adaptive law (`climbot.control.tracking`) slows its
            estimates by 1 / (1 + sᵀ K_D s / P_a), so that a push, which makes the
            sliding variable s jump, is not learnt as a change of the masses.  Over
            docs/commands/track.md's 24 pushes the adaptive law climbs at 11 with 10 W
            and at 2 without the normaliser, and on the robustness grid at 14 of 16
            with either.
    """

    omega: float = 50.0
    lam: float = 20.0
    kd: float = 100.0
    adapt_omega: float = 50.0
    adapt_power: float = 10.0

    def __post_init__(self):
        for name in ("omega", "lam", "kd", "adapt_omega", "adapt_power"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InputError(f"Gains.{name} = {value!r} is invalid: it must be > 0")

    def gamma_inv(self, D0: np.ndarray, J0: np.ndarray) -> np.ndarray:
        """Γ⁻¹ = ω_a² (J D⁻¹ Jᵀ)⁻¹ from D and J at the initial pose (N/m, N·m/rad...)."""
        return self.adapt_omega ** 2 * np.linalg.inv(J0 @ np.linalg.solve(D0, J0.T))


def computed_torque(D, C, g, J, qddn_d, qdn, F_model) -> ca.SX:
    """Eq. 17: the efforts that produce q̈_d under the modelled wrench F_model."""
    return D @ qddn_d + C @ qdn + g + J.T @ F_model


def feedback_linearisation(D, C, g, qdn, qddn_d, e, edot, omega) -> ca.SX:
    """Eq. 15 with pole-placement gains (a double pole at -omega, rad/s); no load term.

    e, edot: the tracking error q_n - q_d and its rate, in the five active joints.
    """
    return D @ (qddn_d - 2 * omega * edot - omega ** 2 * e) + C @ qdn + g


def slotine_li(D, C, g, J, qdn, qdn_d, qddn_d, e, edot, F_hat, K_D, lam
               ) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Eq. 25, the adaptive law's efforts: (τ, τ_free, s).

    τ_free = D q̈_r + C q̇_r + g is the part linear in the robot's masses (its Jacobian in
    them is the regressor an estimator of the masses needs); s = q̇_n − q̇_r with the
    reference velocity q̇_r = q̇_d − λ e; τ = τ_free + Jᵀ F̂ − K_D s.

    Long because: its inputs are the terms of Eq. 25, named as in the paper.
    """
    qdr = qdn_d - lam * e
    qddr = qddn_d - lam * edot
    s = qdn - qdr
    tau_free = D @ qddr + C @ qdr + g
    return tau_free + J.T @ F_hat - K_D @ s, tau_free, s


def adaptive(D, C, g, J, qn, qdn, qn_d, qdn_d, qddn_d, F_hat, K_D, gamma_inv,
             gains: Gains) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Eq. 25 and 27 with the wrench alone estimated: (τ, dF̂/dt, S); gamma_inv is Γ⁻¹
    (3x3).

    Long because: its inputs are the terms of Eq. 25 and 27, named as in the paper.
    """
    e, edot = qn - qn_d, qdn - qdn_d
    tau, _, s = slotine_li(D, C, g, J, qdn, qdn_d, qddn_d, e, edot, F_hat, K_D, gains.lam)
    return tau, -ca.DM(gamma_inv) @ (J @ s), s
