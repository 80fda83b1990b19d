"""The paper's climbing cycle as a baseline: quintic planning and computed torque (Eq. 7-14).

Two variants:

`literal` follows the paper.  Steps 1-4 move the free gripper along a
quintic in the workspace (Eq. 7-9) by the ΔP of Eq. 10.  Redundancy is
resolved by the pseudo-inverse of Eq. 12-13 (`climbot.model.redundancy`).  Step 5
is the joint-space pull-up of Eq. 11.  How we read Eq. 10:

  * ΔP_i is written in a local frame rotated about z by θ_i: 0 in step 1,
    90° in step 2 (x along the pole joining b and c) and 180° − atan2(H − h, W)
    ≈ 143.13° in step 3 (the paper's "about 143°": with it, Eq. 10's
    (0.06, −0.08) becomes (0, 0.1), gripper b straight up its pole), 0 in
    step 4.  All three components follow the same normalised quintic, so
    the rotation changes nothing: the gripper moves on the straight line
    from its start to start + R(θ_i) ΔP_i.  `paper_delta_p` gives both
    forms, and a test checks they agree with Eq. 10's numbers.
  * Translations go from the gripper's start to its grasp site (steps 1-3),
    and in step 4 back by −ΔP_1, to gripper c's home place (not raised by h).
  * Angle increments: Δφ1 = atan2(H − y_vc, W − x_vc) − 90°, with v_c the home
    vertex of c (Eq. 10: −atan(0.2 / (0.4 − 0.4 sin 60°)) = −75°);
    Δφ2 = 60° + Δφ1; Δφ3 = 60° − atan(2 sin 60° − 1) (the paper's number,
    not re-derived for other trusses); Δφ4 = −Δφ1.
  * Step 5 moves (d_a, d_b, γ) by Eq. 11's increments with limb c's joints
    locked (d_c and phi_c constant: "the serial free arm's joints should
    have zero motion").  γ = 2π − phi_a.

The joint rates are integrated with CVODES (rtol = atol = 1e-12).  Each
sample is then projected onto the grasp constraints by Newton, with the
active coordinates held.  Joint limits are not enforced: the paper's plan
leaves the jack strokes, and the summary reports by how much.

`consistent` interpolates each step's five active coordinates with a
joint-space quintic between the closed boundary configurations of
`climbot.gait.steps.boundary_configurations`.  These are the configurations the
optimiser uses, all inside the joint ranges.  The dependent coordinates
come from the closed form.

Efforts are computed by inverse dynamics with the paper's passive joints
(Eq. 14); the passive effort is exactly zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from climbot.gait.boundary import boundary_configurations
from climbot.gait.steps import Gait, Step, is_paper_cycle, paper_gait, quintic
from climbot.model.closure import close_chain_closed_form, close_chain_newton, home_pose
from climbot.model.dynamics import model_for
from climbot.model.kinematics import NQ, jack_index, motor_index
from climbot.model.params import LIMBS, Params
from climbot.model.redundancy import resolver
from climbot.model.trajectory import Segment, Trajectory
from climbot.runtime.errors import InputError

VARIANTS = ("literal", "consistent")


MAX_SAMPLES = 100_000
"""Samples per step of a baseline, at most (201 by default; 1e5 is a 10 µs grid)."""


@dataclass(frozen=True)
class BaselineOptions:
    """Options of the baseline planners.

    Attributes:
        variant: "literal" (the paper's Eq. 10-11) or "consistent" (joint
            quintics between the boundary configurations).
        samples: samples per step, ends included (>= 3).
        metric: the pseudo-inverse's metric ("paper", "joint" or five weights).
        step_duration: seconds per step.
    """

    variant: str = "literal"
    samples: int = 201
    metric: str | tuple = "paper"
    step_duration: float = 1.0

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise InputError(f"variant = {self.variant!r} is invalid: use one of "
                             f"{', '.join(VARIANTS)}", "variant")
        if not (isinstance(self.samples, int) and 3 <= self.samples <= MAX_SAMPLES):
            raise InputError(f"samples = {self.samples!r} is invalid: give an integer from 3 "
                             f"to {MAX_SAMPLES} per step", "samples")
        if not (math.isfinite(self.step_duration) and self.step_duration > 0):
            raise InputError(f"step_duration = {self.step_duration!r} s must be > 0")


class PlanningError(InputError):
    """A step of the plan cannot be carried out; the message names the step."""


def paper_delta_p(params: Params | None = None) -> list[dict]:
    """Eq. 10 for steps 1-4: the local-frame ΔP, the frame angle θ and R(θ)ΔP (global).

    Each entry has keys "local" (Δx, Δy, Δφ in the rotated frame),
    "frame" (θ, rad) and "global" (Δx, Δy, Δφ in the world frame).
    """
    params = params or Params()
    t = params.truss
    model = model_for(params)
    q0 = home_pose(params)
    r = params.robot
    vertex_c = np.asarray(model.bodies(q0))[:2, 0] + np.array([0.0, r.vertex_radius])
    grip_c = np.asarray(model.grippers(q0))[:, 2]
    dphi1 = math.atan2(t.H - vertex_c[1], t.W - vertex_c[0]) - math.pi / 2
    moves = [
        (np.array([t.W, t.H]) - grip_c, dphi1, 0.0),
        (np.array([0.0, t.h]), math.pi / 3 + dphi1, math.pi / 2),
        (np.array([0.0, t.h]), math.pi / 3 - math.atan(2 * math.sin(math.pi / 3) - 1),
         math.pi - math.atan2(t.H - t.h, t.W)),
        (grip_c - np.array([t.W, t.H]), -dphi1, 0.0),
    ]
    out = []
    for move, dphi, frame in moves:
        c, s = math.cos(frame), math.sin(frame)
        local = np.array([[c, s], [-s, c]]) @ move
        out.append({"local": (*local.tolist(), dphi), "frame": frame,
                    "global": (*move.tolist(), dphi)})
    return out


def paper_pull_up() -> tuple[float, float, float]:
    """Eq. 11: (Δd_a, Δd_b, Δγ) of step 5, m, m, rad."""
    beta = math.atan(2 * math.sin(math.pi / 3) - 1)
    dd = -0.1 / math.cos(beta) + 0.2
    return dd, dd, math.pi / 6 - math.atan(1 / (2 * math.sin(math.pi / 3) - 1))


# ------------------------------------------------------------------ segments
def _efforts(model, step: Step, q, qd, qdd) -> np.ndarray:
    inv = model.inverse_dynamics_function(step.grasping, step.passive).map(len(q))
    u, _, cond = inv(q.T, qd.T, qdd.T, np.zeros((3, len(q))))
    if np.min(np.asarray(cond)) < 1e-9:
        k = int(np.argmin(np.asarray(cond)))
        raise PlanningError(f"step {step.index}: the active set with {step.passive} passive is "
                            f"singular at sample {k} (q = {np.round(q[k], 4).tolist()})")
    return np.asarray(u).T


def _segment(model, step: Step, t, q, qd, qdd, info) -> Segment:
    return Segment(step.index, step.grasping, step.moving, step.passive, t, q, qd, qdd,
                   _efforts(model, step, q, qd, qdd), info=info)


def joint_quintic_segment(params: Params, step: Step, anchors, q_start, q_end_active,
                          t0: float, samples: int, info: dict | None = None) -> Segment:
    """A step whose five active coordinates follow quintics from q_start to q_end_active.

    Args:
        anchors: (4,) the grasping pair's sites.
        q_start: (9,) closed configuration at the start.
        q_end_active: (5,) active coordinates at the end (order of EFFORTS minus passive).
    """
    model = model_for(params)
    red = model.reduced_function(step.grasping, step.passive)
    ind = model.independent_indices(step.passive)
    tau = np.linspace(0.0, 1.0, samples)
    s, ds, dds = quintic(tau)
    delta = np.asarray(q_end_active, float) - q_start[ind]
    T = step.duration
    q_all, qd_all, qdd_all = (np.zeros((samples, NQ)) for _ in range(3))
    q = q_start.copy()
    for k in range(samples):
        trial = q.copy()
        trial[ind] = q_start[ind] + delta * s[k]
        try:
            q = close_chain_closed_form(model, step.grasping, anchors, trial, step.passive)
        except ValueError as exc:
            raise PlanningError(f"step {step.index} at t = {t0 + T * tau[k]:.3f} s: {exc}") \
                from exc
        qdn = delta * ds[k] / T
        qddn = delta * dds[k] / T ** 2
        gmat = np.asarray(red(q, np.zeros(NQ))[3])
        qd = gmat @ qdn
        gdot_qdn = np.asarray(red(q, qd)[5]).ravel()
        q_all[k], qd_all[k], qdd_all[k] = q, qd, gmat @ qddn + gdot_qdn
    return _segment(model, step, t0 + T * tau, q_all, qd_all, qdd_all,
                    {"planner": "joint quintic", **(info or {})})


@lru_cache(maxsize=32)
def _workspace_integrator(model, grasping: str, passive: str, metric, samples: int):
    """CVODES integrator of dq/dτ = G P(q) Δ s'(τ) on τ in [0, 1] (built once per structure).

    In normalised time the quintic's duration drops out: q̇ = (dq/dτ) / T.
    Parameters p = Δ (Δx, Δy, Δφ); outputs the states at τ = k/(samples-1), k >= 1.
    """
    res = resolver(model, grasping, passive, metric)
    q = ca.SX.sym("q", NQ)
    delta = ca.SX.sym("delta", 3)
    tau = ca.SX.sym("tau")
    _, dq_dtau = res.rates(q, delta * 30 * tau ** 2 * (1 - tau) ** 2)
    grid = np.linspace(0.0, 1.0, samples)[1:]
    return ca.integrator(f"workspace_{grasping}_{passive}", "cvodes",
                         {"x": q, "p": delta, "t": tau, "ode": dq_dtau}, 0.0, grid,
                         {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 200000})


def workspace_quintic_segment(params: Params, step: Step, anchors, q_start, delta_pose,
                              t0: float, samples: int, metric="paper") -> Segment:
    """A step whose moving gripper follows a quintic in the workspace by delta_pose (Eq. 7-13).

    The redundancy is resolved by the pseudo-inverse with `metric`; each
    integrated sample is projected onto the grasps (active coordinates held).
    """
    model = model_for(params)
    res = resolver(model, step.grasping, step.passive, metric)
    T = step.duration
    tau = np.linspace(0.0, 1.0, samples)
    delta = np.asarray(delta_pose, float)
    integ = _workspace_integrator(model, step.grasping, step.passive, metric, samples)
    try:
        states = np.asarray(integ(x0=q_start, p=delta)["xf"]).T
    except RuntimeError as exc:
        raise PlanningError(f"step {step.index}: integrating the pseudo-inverse rates failed "
                            f"(a singular configuration on the way?): {exc}") from exc
    s, ds, dds = quintic(tau)
    q_all, qd_all, qdd_all = (np.zeros((samples, NQ)) for _ in range(3))
    drift = 0.0
    for k in range(samples):
        q = np.asarray(q_start, float) if k == 0 else states[k - 1]
        projected = close_chain_newton(model, step.grasping, anchors, q, step.passive)
        drift = max(drift, float(np.abs(projected - q).max()))
        q = projected
        v = delta * ds[k] / T
        a = delta * dds[k] / T ** 2
        qd = np.asarray(res.rates(q, v)[1]).ravel()
        qdd = np.asarray(res.accelerations(q, qd, v, a)[1]).ravel()
        q_all[k], qd_all[k], qdd_all[k] = q, qd, qdd
    return _segment(model, step, t0 + T * tau, q_all, qd_all, qdd_all,
                    {"planner": "workspace quintic + pseudo-inverse",
                     "metric": metric if isinstance(metric, str) else list(metric),
                     "delta_pose": delta.tolist(), "projection_max_correction": drift})


# ------------------------------------------------------------------- cycles
def literal_cycle(params: Params, gait: Gait, opts: BaselineOptions) -> Trajectory:
    """The paper's cycle: Eq. 10 workspace quintics for steps 1-4, Eq. 11 for step 5."""
    model = model_for(params)
    deltas = paper_delta_p(params)
    q = home_pose(params)
    segments = []
    for step, t0 in zip(gait.steps, gait.start_times()):
        anchors = step.anchors(params.truss)
        if step.index <= 4:
            seg = workspace_quintic_segment(params, step, anchors, q, deltas[step.index - 1]
                                            ["global"], t0, opts.samples, opts.metric)
        else:
            dd_a, dd_b, dgamma = paper_pull_up()
            ind = model.independent_indices(step.passive)
            end = q.copy()
            end[jack_index("a")] += dd_a
            end[jack_index("b")] += dd_b
            end[motor_index("a")] -= dgamma  # γ = 2π − phi_a
            seg = joint_quintic_segment(params, step, anchors, q, end[ind], t0, opts.samples,
                                        {"eq11": [dd_a, dd_b, dgamma]})
        segments.append(seg)
        q = seg.q[-1]
    home_next = home_pose(params, lift=params.truss.h)
    return Trajectory(tuple(segments), {"variant": "literal",
                                        "closure_error": closure_error(q, home_next)})


def consistent_cycle(params: Params, gait: Gait, opts: BaselineOptions) -> Trajectory:
    """Joint-space quintics between the boundary configurations C0..C5."""
    model = model_for(params)
    configs = boundary_configurations(params, gait)
    segments = []
    for k, (step, t0) in enumerate(zip(gait.steps, gait.start_times())):
        ind = model.independent_indices(step.passive)
        start, end = configs[k], configs[k + 1]
        seg = joint_quintic_segment(params, step, step.anchors(params.truss), start,
                                    end[ind], t0, opts.samples)
        segments.append(seg)
    return Trajectory(tuple(segments), {"variant": "consistent",
                                        "closure_error": closure_error(segments[-1].q[-1],
                                                                       configs[-1])})


def closure_error(q_end, q_target) -> dict:
    """How far a cycle ends from the raised home pose, per coordinate and in total."""
    from climbot.model.kinematics import COORDINATES
    diff = np.asarray(q_end) - np.asarray(q_target)
    return {"per_coordinate": dict(zip(COORDINATES, diff.tolist())),
            "chassis_position_m": float(np.hypot(diff[0], diff[1])),
            "chassis_angle_deg": math.degrees(diff[2]),
            "max_jack_m": float(np.abs(diff[3:6]).max()),
            "max_motor_deg": math.degrees(float(np.abs(diff[6:9]).max()))}


def plan_baseline(params: Params | None = None, opts: BaselineOptions | None = None,
                  gait: Gait | None = None) -> Trajectory:
    """The baseline cycle for `params` with the paper's passive joints.

    Raises:
        UnreachableError, BoundaryError: the truss is out of the robot's reach
            (the message names the step and the joint or spacing).
        PlanningError: a step passes through a singular or unreachable pose.
    """
    params = params or Params()
    opts = opts or BaselineOptions()
    gait = gait or paper_gait(params, opts.step_duration)
    boundary_configurations(params, gait)  # fails early, naming the step, out of reach
    if opts.variant == "literal":
        if gait.cycles != 1 or not is_paper_cycle(gait, passive=False):
            pairs = [st.grasping for st in gait.steps]
            raise InputError(f"the literal baseline is the paper's own cycle (Eq. 10-11); this "
                             f"gait grasps with {', '.join(pairs)}: use the consistent variant")
        return literal_cycle(params, gait, opts)
    return consistent_cycle(params, gait, opts)


def limit_violations(traj: Trajectory, params: Params) -> dict:
    """Largest excursion (≥ 0) of each jack beyond its stroke and each motor beyond its range."""
    lim = params.limits
    q = np.concatenate([s.q for s in traj.segments])
    out = {}
    for k in LIMBS:
        d = q[:, jack_index(k)]
        out[f"d_{k}_m"] = float(max(0.0, lim.d_min - d.min(), d.max() - lim.d_max))
        lo, hi = lim.motor_range(k)
        phi = q[:, motor_index(k)]
        out[f"phi_{k}_deg"] = math.degrees(max(0.0, lo - phi.min(), phi.max() - hi))
    return out
