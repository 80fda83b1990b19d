"""Fly a trajectory file in closed loop, step by step, on a robot that is not the model.

`track(traj, model, plant, options)` runs the file's steps in order.  Each
step uses its own grasping pair and passive effort (`climbot.control.tracking`), with
the file's samples interpolated as the reference (`climbot.control.reference`).  The
controller knows only the model's parameters.  The plant is another robot
(`plant`, e.g. 10 % heavier pistons), with a payload at the chassis centroid,
and optionally a constant wrench that the moving gripper exerts.

Two plants, one controller:
  * "climbot": the rigid-grasp dynamics of the plant's parameters, RK4 at the
    control period, compiled (`tracking.horizon_functions`);
  * "mujoco": MuJoCo's own integration of the plant's MJCF twin.  The three
    grippers' `connect` constraints are switched at the step boundaries with
    `eq_active`, so nothing of climbot's dynamics is in the loop
    (`MujocoPlant`).

At each step's end the moving gripper must lie within `capture` (1 mm) of its
target, the site where the file's gripper ends.  It then closes where it
is: that grasp anchors at its actual position, and the velocity is projected
onto the new grasps as a plastic impact, q̇⁺ = q̇ − M⁻¹Aᵀ(AM⁻¹Aᵀ)⁻¹A q̇
(with the plant's M and A).  A gripper that misses stops the climb there: the
run is reported as `missed_grasp`, and what was flown so far is written.

The written trajectory samples every `sample_every` periods.  Its efforts are
those applied (saturated), and its q̈ are the plant's rigid-grasp accelerations
under them.  For the MuJoCo plant they come from MuJoCo's rigid-pin KKT
(`MujocoReplica`) at MuJoCo's states.  So `climbot verify` checks either file
against the plant's parameters, which its summary.json carries.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from climbot.control.laws import TRACK_CONTROLLERS, Gains
from climbot.control.mpc import MpcOptions
from climbot.control.reference import Reference
from climbot.control.tracking import (CHUNKS, ESTIMATED, ESTIMATED_MASSES, HOLDS,
                                      MASS_INDEX, NA, NOUT, NREF,
                                      StepStructure, control_function, horizon_functions,
                                      pack_constants, step_gains, structure_for)
from climbot.model.collision import clearances
from climbot.model.dynamics import model_for, symbolic_model
from climbot.model.kinematics import COORDINATES, EFFORT_COORDINATE, EFFORTS, NQ, joint_bounds
from climbot.model.params import LIMBS, Params, params_to_dict
from climbot.model.trajectory import Segment, Trajectory
from climbot.runtime.caps import check_count
from climbot.runtime.compiled import BufferCall
from climbot.runtime.errors import InputError
from climbot.runtime.progress import Progress
from climbot.runtime.store import atomic_write_json

ENGINES = ("climbot", "mujoco")
LIMIT_TOLERANCE = 1e-6
"""Largest excursion beyond a joint's hardware stop (m or rad) of a run whose limits held:
rounding, not an allowance.  A plan keeps `limits.margin` (default 3 mm, 3 mrad) inside
the stops, so a flown robot that tracks it stays inside them.  One planned with margin 0
rides the stops, its flown robot passes them by its tracking error (0.13 and 0.14 mm
measured on MuJoCo), and it is reported as limits_exceeded, as the hardware would hit
its stop; so is a reference that leaves a range (the literal baseline: 0.1 m).  The
excess is always reported."""


@dataclass(frozen=True)
class MujocoSettings:
    """How the MuJoCo plant is integrated and how soft its grasps are.

    Attributes:
        substeps: MuJoCo steps per control period (timestep = dt / substeps).
        timeconst, dampratio: the grasps' solref, s and -.  MuJoCo needs
            timeconst >= 2 timesteps to be stable.
        impedance: the grasps' solimp d (d0 = d_width), in (0, 1): the fraction
            of the constraint that is enforced; 1 would be rigid.
    """

    substeps: int = 4
    timeconst: float = 5e-4
    dampratio: float = 1.0
    impedance: float = 0.9999

    def __post_init__(self):
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise InputError(f"MuJoCo substeps = {self.substeps!r} must be an integer >= 1")
        if not (math.isfinite(self.timeconst) and self.timeconst > 0):
            raise InputError(f"MuJoCo timeconst = {self.timeconst!r} s must be > 0")
        if not (0 < self.impedance < 1):
            raise InputError(f"MuJoCo impedance = {self.impedance!r} must lie in (0, 1)")


@dataclass(frozen=True)
class TrackOptions:
    """Options of a tracked run.

    Attributes:
        controller: "ctm", "fbl" or "adaptive" (`climbot.control.tracking`).
        engine: "climbot" or "mujoco" plant.
        dt: control period, s (1 ms = a 1 kHz loop).
        payload: point mass at the chassis centroid that the controller does not know, kg.
        wrench: (Fx, Fy, Mz) that the moving gripper exerts, constant, unknown to the
            controller, N and N·m (the model page's sign: what the end point exerts).
        capture: largest distance, m, at which a gripper still closes on its target.
        continue_on_miss: after a missed target, close the gripper where it is anyway and
            fly on (to see every step of a failing controller; the run stays
            `missed_grasp`).  By default the climb stops at the miss.
        sample_every: control periods between written samples.
        gains: the controller gains (`climbot.control.laws.Gains`).
        compiled: compile the climbot plant's loop with gcc (cached on disk).
        hold: "zoh", a digital loop: the command is computed at each period's start and
            held; or "continuous", the law evaluated at every RK4 stage (the climbot
            plant only; the limit of a fast loop, used to check plant = model).
        mujoco: the MuJoCo plant's settings.
        push: () or (Jx, Jy, at): an impulse (N·s, world frame) at the chassis centroid
            at time `at` (s), the held grasps taking their share (a plastic impact): the
            same push for every controller and plant.
        mpc: the model-predictive controller's settings (controller "mpc": it re-plans
            every 1 / mpc.rate seconds, and mpc.inner tracks its prediction at dt between).
        noise: () or (sigma_q, sigma_v): white Gaussian errors of the state the controller
            reads at each control period, with these standard deviations on every
            coordinate (m or rad) and on every rate (m/s or rad/s): the chassis pose as a
            pose sensor's and the joints as encoders'.  The plant moves with the true
            state; the MPC solves from the same noisy reading as the inner law.
        noise_seed: the seed of the noise's generator: the same seed, the same noise.
        large: allow more control periods than `climbot.runtime.caps.CAPS` does.
    """

    controller: str = "adaptive"
    engine: str = "climbot"
    dt: float = 1e-3
    payload: float = 0.0
    wrench: tuple = (0.0, 0.0, 0.0)
    capture: float = 1e-3
    continue_on_miss: bool = False
    sample_every: int = 10
    gains: Gains = field(default_factory=Gains)
    compiled: bool = True
    hold: str = "zoh"
    mujoco: MujocoSettings = field(default_factory=MujocoSettings)
    mpc: MpcOptions = field(default_factory=MpcOptions)
    push: tuple = ()
    noise: tuple = ()
    noise_seed: int = 0
    large: bool = False

    @property
    def law(self) -> str:
        """The law the 1 kHz loop runs: the controller's; under the MPC, mpc.inner tracking
        its prediction."""
        if self.controller == "mpc":
            return self.mpc.inner
        return self.controller

    def __post_init__(self):
        if self.controller not in TRACK_CONTROLLERS:
            raise InputError(f"controller = {self.controller!r} is invalid: use one of "
                             f"{', '.join(TRACK_CONTROLLERS)}", "controller")
        if self.controller == "mpc" and self.hold != "zoh":
            raise InputError("hold = 'continuous' is for the laws: the MPC's inner loop is "
                             "digital (zoh)", "hold")
        if self.engine not in ENGINES:
            raise InputError(f"engine = {self.engine!r} is invalid: use one of "
                             f"{', '.join(ENGINES)}", "engine")
        if not (math.isfinite(self.dt) and 0 < self.dt <= 0.01):
            raise InputError(f"dt = {self.dt!r} s is invalid: use a period in (0, 0.01] s "
                             f"(the feedback poles are at about 50 rad/s)", "dt")
        if not (math.isfinite(self.payload) and self.payload >= 0):
            raise InputError(f"payload = {self.payload!r} kg is invalid: use a mass >= 0",
                             "payload")
        if len(self.wrench) != 3 or not all(math.isfinite(float(v)) for v in self.wrench):
            raise InputError(f"wrench = {self.wrench!r} is invalid: give FX,FY,MZ (N, N, N·m)",
                             "wrench")
        if self.push and (len(self.push) != 3 or not all(math.isfinite(float(v))
                                                         for v in self.push)
                          or self.push[2] < 0):
            raise InputError(f"push = {self.push!r} is invalid: give JX,JY,AT (N·s, N·s, s "
                             f"with AT >= 0) or J,AT", "push")
        if self.noise and (len(self.noise) != 2 or not all(
                math.isfinite(float(v)) and float(v) >= 0 for v in self.noise)):
            raise InputError(f"noise = {self.noise!r} is invalid: give SIGMA_Q,SIGMA_V (m or "
                             f"rad, m/s or rad/s), each >= 0", "noise")
        if not (isinstance(self.noise_seed, int) and self.noise_seed >= 0):
            raise InputError(f"noise_seed = {self.noise_seed!r} is invalid: use an integer "
                             f">= 0", "noise_seed")
        if not (math.isfinite(self.capture) and self.capture > 0):
            raise InputError(f"capture = {self.capture!r} m must be > 0")
        if not (isinstance(self.sample_every, int) and self.sample_every >= 1):
            raise InputError(f"sample_every = {self.sample_every!r} must be an integer >= 1")
        if self.hold not in HOLDS:
            raise InputError(f"hold = {self.hold!r} is invalid: use one of {', '.join(HOLDS)}")
        if self.hold == "continuous" and self.engine == "mujoco":
            raise InputError("hold = 'continuous' needs the climbot plant: MuJoCo's loop is "
                             "digital (zoh)")
        if self.engine == "mujoco":
            from climbot.sim.mujoco_twin import require_mujoco
            require_mujoco("the MuJoCo plant (--plant-engine mujoco)")


CONTROLLER_MODIFIERS = {"estimate": {"estimate": True}, "free-rates": {"rate_limits": False},
                        "ctm": {"inner": "ctm"}}
"""What may follow "mpc+" in a controller spec (`with_controller`): its MpcOptions."""


def with_controller(opts: TrackOptions, spec: str) -> TrackOptions:
    """The options with the controller of a spec: a name of TRACK_CONTROLLERS, and after
    mpc any of "+estimate", "+free-rates" and "+ctm" (the inner law), e.g.
    "mpc+estimate": what `climbot sweep --vary track.controller=adaptive,mpc+estimate`
    compares.  The spec says all three: what it leaves out is MpcOptions' default (plain
    "mpc" does not estimate, whatever opts.mpc did); the MPC's rate, horizon, solver and
    grip margin are opts'.

    Raises:
        InputError: naming the spec and what is valid.
    """
    name, *mods = [part.strip() for part in str(spec).split("+")]
    valid = (f"use one of {', '.join(TRACK_CONTROLLERS)}, mpc followed by any of "
             f"{', '.join('+' + m for m in CONTROLLER_MODIFIERS)} (e.g. mpc+estimate)")
    if name not in TRACK_CONTROLLERS or (mods and name != "mpc") or any(
            m not in CONTROLLER_MODIFIERS for m in mods) or len(set(mods)) < len(mods):
        raise InputError(f"controller {spec!r} is invalid: {valid}", "controller")
    default = MpcOptions()
    changes = {"estimate": default.estimate, "rate_limits": default.rate_limits,
               "inner": default.inner}
    for m in mods:
        changes.update(CONTROLLER_MODIFIERS[m])
    return replace(opts, controller=name, mpc=replace(opts.mpc, **changes))


def with_payload(plant: Params, payload: float) -> Params:
    """The plant with a point mass `payload` (kg) at the chassis centroid (the chassis CM)."""
    if payload == 0:
        return plant
    return replace(plant, robot=replace(plant.robot, m_chassis=plant.robot.m_chassis + payload))


# ----------------------------------------------------------------------------- plants
class ClimbotPlant:
    """The rigid-grasp plant of climbot's model, integrated by the compiled loop."""

    name = "climbot"

    def __init__(self, plant: Params, opts: TrackOptions):
        self.params, self.opts = plant, opts
        self.theta = plant.robot.vector()
        sym = symbolic_model()
        self._mass = sym.mass_matrix
        self._sym = sym
        self._buffers: dict = {}

    def start(self, q, qd, pair):
        self.q, self.qd = np.asarray(q, float), np.asarray(qd, float)
        self.pair = pair

    def prepare(self, st, controller):
        """Build (or load) the step's Functions: outside the timed loop."""
        self._calls(st, controller)

    def _calls(self, st, controller) -> dict:
        key = (st, controller)
        if key not in self._buffers:
            fns = horizon_functions(st, controller, self.opts.hold, self.opts.compiled)
            self._buffers[key] = {n: BufferCall(f) for n, f in fns.items()}
        return self._buffers[key]

    def run(self, st, controller, refs, c, ahat, h, noise):
        """Periods of one step: X (n+1, NX) true states at t_k, OUT (n, NOUT); noise (n, 18)
        is what the law's reading of (q, q̇) is off by in each period."""
        calls = self._calls(st, controller)
        x = np.concatenate([self.q, self.qd, ahat])
        xs, outs = [x[None, :]], []
        n, k = len(refs), 0
        while k < n:
            m = next(size for size in CHUNKS if size <= n - k)
            call = calls[m]
            call.inputs[0][:, 0] = x
            call.inputs[1][:] = refs[k:k + m].T
            call.inputs[2][:] = c[:, None]
            call.inputs[3][:] = noise[k:k + m].T
            X, OUT = (o.reshape(-1, m, order="F").T.copy() for o in call())
            xs.append(X)
            outs.append(OUT)
            x = X[-1]
            k += m
            if not np.all(np.isfinite(x)):
                break
        X = np.vstack(xs)
        self.q, self.qd = X[-1, :NQ], X[-1, NQ:2 * NQ]
        return X, np.vstack(outs)

    def rigid_accelerations(self, pair, q, qd, u) -> np.ndarray:
        """q̈ (9,) of the plant with the pair's grasps rigid, under efforts u and the
        options' wrench (climbot's forward dynamics)."""
        fd = self._sym.forward_dynamics_function(pair)
        return np.asarray(fd(q, qd, u, np.asarray(self.opts.wrench, float), self.theta)[0]
                          ).ravel()

    def grasp(self, pair):
        """Close the new pair where the grippers are: plastic impact onto its grasps."""
        self.pair = pair
        self._kick(np.zeros(NQ))

    def impulse(self, impulse: np.ndarray) -> None:
        """A push: the generalised impulse (9, N·s or N·m·s) applied at once, the grasps
        holding (q̇⁺ = P(q̇ + M⁻¹ι), P the projection onto the held pair's grasps)."""
        self._kick(np.asarray(impulse, float))

    def _kick(self, impulse: np.ndarray) -> None:
        M = np.asarray(self._mass(self.q, self.theta))
        A = np.asarray(self._sym.grasp(self.pair).jacobian(self.q, self.theta))
        qd = self.qd + np.linalg.solve(M, impulse)
        minv_at = np.linalg.solve(M, A.T)
        self.qd = qd - minv_at @ np.linalg.solve(A @ minv_at, A @ qd)

    def state(self):
        return self.q, self.qd


class MujocoPlant:
    """MuJoCo's integration of the plant's twin, with all three grasps as `connect`
    constraints switched by `eq_active` (climbot's dynamics are not used)."""

    name = "mujoco"

    def __init__(self, plant: Params, opts: TrackOptions):
        from climbot.sim.mujoco_twin import mjcf, require_mujoco
        mj = require_mujoco()
        s = opts.mujoco
        self._mj, self.params, self.opts = mj, plant, opts
        xml = mjcf(plant.robot, "abc", timestep=opts.dt / s.substeps,
                   solref=(s.timeconst, s.dampratio), solimp=(s.impedance, s.impedance, 0.001))
        self.model = mj.MjModel.from_xml_string(xml)
        self.data = mj.MjData(self.model)
        self.perm = np.array([self.model.jnt_dofadr[self.model.joint(n).id] for n in COORDINATES])
        self.sites = {k: self.model.site(f"gripper_{k}").id for k in LIMBS}
        self.eq = {k: i for i, k in enumerate(LIMBS)}
        self._replicas = {}
        self._law = {}
        self.wrench = np.asarray(opts.wrench, float)

    def start(self, q, qd, pair):
        d = self.data
        d.qpos[self.perm] = q
        d.qvel[self.perm] = qd
        self._mj.mj_forward(self.model, d)
        self.pair = ""
        self.grasp(pair, project=False)

    def grasp(self, pair, project=True):
        """Activate the grasps of `pair`, each anchored where its gripper is now; project
        the velocity onto them (a plastic impact, MuJoCo's M and site Jacobians)."""
        mj, m, d = self._mj, self.model, self.data
        mj.mj_kinematics(m, d)
        for k in LIMBS:
            eq = self.eq[k]
            hold = k in pair
            if hold and k not in self.pair:
                m.eq_data[eq, 3:6] = d.site_xpos[self.sites[k]]
            d.eq_active[eq] = 1 if hold else 0
        self.pair = pair
        if project:
            self._project(np.zeros(m.nv))
        mj.mj_forward(m, d)

    def impulse(self, impulse: np.ndarray) -> None:
        """A push: the generalised impulse (9, in climbot's coordinates) applied at once,
        the held grasps projected onto with MuJoCo's M and site Jacobians."""
        full = np.zeros(self.model.nv)
        full[self.perm] = impulse
        self._project(full)
        self._mj.mj_forward(self.model, self.data)

    def _project(self, impulse: np.ndarray) -> None:
        """q̇⁺ = P(q̇ + M⁻¹ι) onto the held grasps (a plastic impact), MuJoCo's dof order."""
        from climbot.sim.mujoco_twin import _full_mass_matrix
        mj, m, d = self._mj, self.model, self.data
        mj.mj_forward(m, d)
        mass = _full_mass_matrix(mj, m, d)
        d.qvel[:] = d.qvel + np.linalg.solve(mass, impulse)
        rows = []
        for k in self.pair:
            jacp = np.zeros((3, m.nv))
            mj.mj_jacSite(m, d, jacp, None, self.sites[k])
            rows.append(jacp[:2])
        A = np.vstack(rows)
        minv_at = np.linalg.solve(mass, A.T)
        d.qvel[:] = d.qvel - minv_at @ np.linalg.solve(A @ minv_at, A @ d.qvel)

    def _reactions(self) -> np.ndarray:
        d = self.data
        out = []
        for k in self.pair:
            rows = np.flatnonzero((d.efc_type == self._mj.mjtConstraint.mjCNSTR_EQUALITY)
                                  & (d.efc_id == self.eq[k]))
            out.extend(d.efc_force[rows[:2]])
        return np.asarray(out)

    def prepare(self, st, controller):
        """Build (or load) the step's control law: outside the timed loop."""
        from climbot.runtime.compiled import compile_function
        key = (st, controller)
        if key not in self._law:
            law = control_function(st, controller)
            self._law[key] = BufferCall(compile_function(law) if self.opts.compiled else law)
        return self._law[key]

    def run(self, st, controller, refs, c, ahat, h, noise):
        mj, m, d = self._mj, self.model, self.data
        law = self.prepare(st, controller)
        m.opt.timestep = h / self.opts.mujoco.substeps
        n = len(refs)
        X = np.zeros((n + 1, 2 * NQ + NA))
        OUT = np.full((n, 6 + 6 + NQ + 4), np.nan)
        body = m.site_bodyid[self.sites[{"ab": "c", "bc": "a", "ac": "b"}[st.pair]]]
        moving_site = self.sites[{"ab": "c", "bc": "a", "ac": "b"}[st.pair]]
        for k in range(n):
            q, qd = d.qpos[self.perm].copy(), d.qvel[self.perm].copy()
            X[k] = np.concatenate([q, qd, ahat])
            read = (q + noise[k, :NQ], qd + noise[k, NQ:], ahat, refs[k, :NREF], c)
            for i, value in enumerate(read):
                law.inputs[i][:, 0] = value
            u, u_cmd, ahat_dot = (o.ravel().copy() for o in law())
            applied = np.zeros(m.nv)
            for j, name in enumerate(EFFORTS):
                applied[self.perm[EFFORT_COORDINATE[name]]] = u[j]
            for _ in range(self.opts.mujoco.substeps):
                d.qfrc_applied[:] = applied
                if np.any(self.wrench):
                    mj.mj_applyFT(m, d, -np.array([self.wrench[0], self.wrench[1], 0.0]),
                                  -np.array([0.0, 0.0, self.wrench[2]]),
                                  d.site_xpos[moving_site].copy(), body, d.qfrc_applied)
                mj.mj_step(m, d)
            OUT[k, 0:6], OUT[k, 6:12] = u, u_cmd
            lam = self._reactions()
            OUT[k, 21:21 + len(lam)] = lam
            ahat = ahat + h * ahat_dot
            if not np.all(np.isfinite(d.qpos)):
                X[k + 1:] = np.nan
                return X[:k + 2], OUT[:k + 1]
        X[n] = np.concatenate([d.qpos[self.perm], d.qvel[self.perm], ahat])
        return X, OUT

    def rigid_accelerations(self, pair, q, qd, u) -> np.ndarray:
        from climbot.sim.mujoco_twin import MujocoReplica
        if pair not in self._replicas:  # one MuJoCo model per pair, not per sample
            self._replicas[pair] = MujocoReplica(self.params.robot, pair)
        rep = self._replicas[pair]
        return rep.rigid_accelerations(q, qd, u, self.wrench if np.any(self.wrench) else None)

    def state(self):
        return self.data.qpos[self.perm].copy(), self.data.qvel[self.perm].copy()


# ----------------------------------------------------------------------------- results
@dataclass
class TrackResult:
    """A tracked run.

    Attributes:
        options: what was run.
        model, plant: the controller's parameters and the plant's (payload included).
        trajectory: the flown trajectory at the samples (reference columns in extra).
        steps: per-step tracking records (see `summary`).
        status: "ok", "missed_grasp" (a gripper ended beyond `capture` of its target),
            "limits_exceeded" (a joint left the plant's stroke or motor range),
            "diverged" (non-finite state) or "mpc_failed" (an MPC solve failed: its
            status is in `reason`); the summary adds "collision" (limbs overlap).
        reason: why the run stopped early ("" when ok).
        wall_time: seconds in the plant loop (the builds excluded).
        simulated: seconds of climb flown.
        series: per-period arrays for the plots (t, gripper error, u, u_max) and the
            planned trajectory flown ("planned").
    """

    options: TrackOptions
    model: Params
    plant: Params
    trajectory: Trajectory
    steps: list
    status: str
    reason: str
    wall_time: float
    simulated: float
    series: dict
    source: str = ""

    @property
    def real_time_factor(self) -> float:
        return self.simulated / self.wall_time if self.wall_time > 0 else float("inf")

    def _mpc_summary(self) -> dict | None:
        """The MPC's settings and its solves over the run (wall times in ms), or None."""
        o = self.options
        if o.controller != "mpc":
            return None
        walls = np.concatenate(self.series.get("mpc_ms") or [np.zeros(0)])
        periods = [s["mpc"]["period_s"] for s in self.steps if "mpc" in s]
        return {"rate_hz": o.mpc.rate, "horizon": o.mpc.horizon, "solver": o.mpc.solver,
                "period_s": max(periods) if periods else 1.0 / o.mpc.rate,
                "solves": int(len(walls)),
                "median_ms": float(np.median(walls)) if len(walls) else math.nan,
                "p95_ms": float(np.percentile(walls, 95)) if len(walls) else math.nan,
                "max_ms": float(walls.max()) if len(walls) else math.nan,
                "overruns": int(sum(s["mpc"]["overruns"] for s in self.steps if "mpc" in s)),
                "overrun_policy": "counted; the solve's result is applied in lockstep",
                "iterations_median": float(np.median(
                    [s["mpc"]["iterations_median"] for s in self.steps if "mpc" in s]))
                if periods else math.nan}

    def summary(self) -> dict:
        """summary.json: the model page's per-step records with a `tracking` record each."""
        from climbot.io.reports import run_summary
        o = self.options
        clear = clearances(model_for(self.plant), self.trajectory, self.plant.collision)
        status, reason = self.status, self.reason
        if status == "ok" and clear.crossing():
            status, reason = "collision", clear.reason()
        if status == "ok" and self.trajectory.segments:
            from climbot.model.reactions import gripper_report
            slipped = [g for g in gripper_report(self.trajectory, self.plant) if not g["holds"]]
            if slipped:
                g = slipped[0]
                status, reason = "slipped", (
                    f"step {g['step']}: gripper {g['gripper']} on the {g['member']} at "
                    f"{g['site']} takes {g['along_N']:.1f} N along it (holds "
                    f"{g['along_limit_N']:g} N) and {g['across_N']:.1f} N across (holds "
                    f"{g['across_limit_N']:g} N): it would slip or break")
        extra = {
            "source": self.source, "controller": o.controller, "engine": o.engine,
            "dt": o.dt, "payload_kg": o.payload, "wrench": list(map(float, o.wrench)),
            "push": {"impulse_Ns": list(map(float, o.push[:2])), "at_s": float(o.push[2])}
            if o.push else None,
            "noise": {"sigma_q": float(o.noise[0]), "sigma_v": float(o.noise[1]),
                      "seed": o.noise_seed} if o.noise else None,
            "capture_m": o.capture, "gains": o.gains.__dict__,
            "mujoco": o.mujoco.__dict__ if o.engine == "mujoco" else None,
            "model_params": params_to_dict(self.model),
            "status": status, "reason": reason,
            "climbed": status == "ok" and all(s["target_reached"] for s in self.steps),
            "wall_time_s": self.wall_time, "simulated_s": self.simulated,
            "real_time_factor": self.real_time_factor, "clearance": clear.as_dict(),
            "mpc": self._mpc_summary()}
        if not self.trajectory.segments:  # the first step diverged: nothing was flown
            return {"command": "track", "params": params_to_dict(self.plant), **extra,
                    "steps": [], "flown": False, "tracking": {
                        "targets_reached": 0, "gripper_rms_m": math.nan,
                        "gripper_max_m": math.nan, "largest_reaction_N": math.nan,
                        "saturated_s": {n: 0.0 for n in EFFORTS},
                        "peak_over_limit": {n: math.nan for n in EFFORTS},
                        "joint_limit_excess": math.nan,
                        "steps_planned": self.series.get("steps_planned", 0)}}
        summary = run_summary(self.trajectory, self.plant, "track", extra)
        for rec, step in zip(summary["steps"], self.steps):
            rec["tracking"] = step
        summary["tracking"] = {
            "gripper_rms_m": _rms_of([s["gripper_rms_m"] for s in self.steps],
                                     [s["t_end"] - s["t_start"] for s in self.steps]),
            "gripper_max_m": max(s["gripper_max_m"] for s in self.steps),
            "largest_reaction_N": max(s["largest_reaction_N"] for s in self.steps),
            "saturated_s": {n: sum(s["saturated_s"][n] for s in self.steps) for n in EFFORTS},
            "peak_over_limit": {n: max(s["peak_abs"][n] / s["limit"][n] for s in self.steps)
                                for n in EFFORTS},
            "targets_reached": sum(s["target_reached"] for s in self.steps),
            "joint_limit_excess": max(s.get("joint_limit_excess", 0.0) for s in self.steps),
            "steps_planned": self.series.get("steps_planned", len(self.steps))}
        return summary

    def write(self, out: Path) -> dict:
        """trajectory.csv, summary.json, tracking.png and report.html into `out` (atomic
        writes)."""
        from climbot.io.plots import plot_tracking
        from climbot.io.report_page import write_report_page
        from climbot.io.reports import write_run
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        summary = self.summary()
        if not self.trajectory.segments:  # only the summary says what happened
            for name in ("trajectory.csv", "actuators.md", "tracking.png"):
                (out / name).unlink(missing_ok=True)
            atomic_write_json(out / "summary.json", summary)
            write_report_page(out)
            return summary
        write_run(out, self.trajectory, summary)
        plot_tracking(self, out / "tracking.png", (summary["status"], summary["reason"]))
        write_report_page(out)
        return summary


def _rms_of(values, weights) -> float:
    w = np.asarray(weights, float)
    return float(np.sqrt(np.sum(w * np.asarray(values) ** 2) / max(w.sum(), 1e-12)))


# ----------------------------------------------------------------------------- the run
FLOWN_GEOMETRY = ("robot.b", "robot.L1", "robot.L2", "truss.W", "truss.h", "truss.H")
"""The values that fix where a trajectory's grippers are: a plant that flies a file keeps
the file's own, or the file's poses would not hold the plant's grasps on its truss."""


def geometry_difference(model: Params, plant: Params) -> tuple[str, float, float] | None:
    """(key, model's value, plant's value) of the first FLOWN_GEOMETRY value in which the
    plant differs from the model (m), or None."""
    for key in FLOWN_GEOMETRY:
        section, name = key.split(".")
        a = getattr(getattr(model, section), name)
        b = getattr(getattr(plant, section), name)
        if abs(a - b) > 1e-12:
            return key, a, b
    return None


def check_reachable_start(traj: Trajectory, plant: Params, model: Params) -> None:
    """The plant must be able to hold the file's grasps: the model's geometry
    (FLOWN_GEOMETRY), or the file's poses are not the plant's.

    Raises:
        InputError: naming the differing parameter.
    """
    differs = geometry_difference(model, plant)
    if differs is not None:
        key, a, b = differs
        raise InputError(f"plant = {key} = {b:g} m differs from the trajectory's {a:g} m: "
                         f"its poses do not hold the plant's grasps; a plant may differ in "
                         f"masses, inertias, gravity and limits only", "plant")


def check_periods(traj: Trajectory, opts: TrackOptions) -> None:
    """The control periods of flying `traj` at opts.dt, within the cap of
    `climbot.runtime.caps` (unless opts.large).

    Raises:
        InputError: naming dt, the file's duration and the count.
    """
    span = traj.segments[-1].t[-1] - traj.segments[0].t[0]
    check_count("track control steps", int(math.ceil(span / opts.dt)), "dt",
                f"{opts.dt:g} s over the file's {span:g} s", opts.large)


def prepare(path, model: Params, opts: TrackOptions) -> None:
    """Build (and compile) the Functions of every step of a trajectory file, e.g. before
    a pool's workers fork, so that they load them instead of building them."""
    from climbot.io.files import read_trajectory
    theta = model.robot.vector()
    for seg in read_trajectory(Path(path)).segments:
        st = structure_for(seg.grasping, seg.passive, seg.q[0], theta)
        if opts.engine == "climbot":
            horizon_functions(st, opts.law, opts.hold, opts.compiled)
        elif opts.compiled:
            from climbot.runtime.compiled import compile_function
            compile_function(control_function(st, opts.law))
        if opts.controller == "mpc":
            from climbot.control.mpc import limb_gap_of, prepare_step
            prepare_step(st, opts.mpc, opts.dt, seg, theta, limb_gap_of(model.collision))


def periods(t: np.ndarray, dt: float) -> int:
    """Control periods of a step sampled at times t: the period is the largest <= dt that
    puts every sample on a period boundary when the samples are evenly spaced (as the
    optimiser's collocation points are), so no RK4 step straddles a knot of the
    reference, where its jerk jumps; otherwise the one nearest dt."""
    gaps = np.diff(t)
    span = float(t[-1] - t[0])
    if len(gaps) and np.ptp(gaps) <= 1e-9 * span:
        return len(gaps) * int(math.ceil(gaps[0] / dt - 1e-9))
    return max(1, int(round(span / dt)))


@dataclass
class _Flown:
    """One step as flown: the periods' states and outputs, and the grippers along them."""

    seg: Segment
    st: StepStructure
    times: np.ndarray
    h: float
    m: int
    X: np.ndarray
    OUT: np.ndarray
    rq: np.ndarray
    moving: str
    li: int
    diverged: bool
    grip_p: np.ndarray | None
    grip_r: np.ndarray
    mpc: "MpcFlight | None" = None


class MpcFlight:
    """One step flown under the MPC: a solve every `periods` control periods from the
    plant's state, and the inner law (`TrackOptions.law`) tracking its prediction in
    between.

    The loop runs in lockstep with the plant: simulated time does not wait for a solve,
    and a solve's result does not depend on its wall time.  A solve slower than the MPC
    period is counted as an overrun; its result is applied all the same (what a computer
    fast enough would do), so the count says how far this machine is from real time.  A
    failed solve stops the step: its status is recorded, never replaced by an older plan.
    """

    def __init__(self, mpc, periods: int, h: float, law: str):
        from climbot.control.mpc import rollout_function
        self.mpc, self.periods, self.h, self.law = mpc, periods, h, law
        rollout_function(mpc.st, 2 * periods + 1, mpc.opts.compiled)  # built before flying
        self.walls: list[float] = []
        self.iterations: list[int] = []
        self.relaxed: list[float] = []
        self.misses: list[float] = []
        self.horizons: list[tuple[np.ndarray, np.ndarray]] = []
        self.failure = ""

    def fly(self, engine, st: StepStructure, c: np.ndarray, ahat: np.ndarray, t0: float,
            n: int, noise: np.ndarray, push=None) -> tuple[np.ndarray, np.ndarray]:
        """n control periods from t0 (s): X (n+1, NX), OUT (n, NOUT), fewer if a solve
        fails (`failure` says why).  noise (n, 18): the reading's error in each period,
        the solves' and the inner law's alike.  push: (k, impulse) applied at period k's
        start, where a solve then starts from the pushed state."""
        xs, outs, k = [], [], 0
        expected = None
        while k < n:
            if push is not None and k == push[0]:
                engine.impulse(push[1])
                if xs:
                    q, qd = engine.state()
                    xs[-1][-1, :2 * NQ] = np.r_[q, qd]
            q, qd = engine.state()
            if expected is not None:
                self.misses.append(float(np.abs(q - expected).max()))
            sol = self.mpc.solve(t0 + k * self.h, np.r_[q, qd] + noise[k])
            self.walls.append(sol.wall)
            self.iterations.append(sol.iterations)
            self.relaxed.append((self.mpc.relaxed, self.mpc.relaxed_grip,
                                 self.mpc.relaxed_sep))
            if sol.status != "ok":
                self.failure = (f"the MPC's solve at t = {t0 + k * self.h:.4f} s failed: "
                                f"{sol.status}")
                break
            chunk = min(self.periods, n - k)
            if push is not None and k < push[0]:
                chunk = min(chunk, push[0] - k)
            expected = sol.X[1, :NQ] if chunk == self.periods else None
            if k in (0, (n // 2) // self.periods * self.periods):
                times = t0 + k * self.h + self.mpc.dt * np.arange(len(sol.X))
                self.horizons.append((times, sol.X[:, :NQ].copy()))
            refs = self.mpc.prediction(sol, chunk, self.periods, self.h)
            X, OUT = engine.run(st, self.law, refs, c, ahat, self.h, noise[k:k + chunk])
            ahat = X[-1, 2 * NQ:]
            xs.append(X if not xs else X[1:])
            outs.append(OUT)
            k += len(OUT)
            if len(OUT) < chunk or not np.all(np.isfinite(X)):
                break
        if not xs:
            q, qd = engine.state()
            return np.concatenate([q, qd, ahat])[None, :], np.zeros((0, NOUT))
        return np.vstack(xs), np.vstack(outs)

    def record(self) -> dict:
        """The step's solves: count, wall times (median, p95, max, ms), iterations,
        overruns of the MPC period, QP retries, the solves whose bounds were relaxed to
        the coasting prediction with the largest relaxation of a state bound (m, rad,
        m/s, N ...), of a grasp reaction's (N) and of a limb separation's (m), the median
        over the solves of how far the plant's q ended from the previous solve's
        prediction one MPC period on (m or rad: the MPC's model error), and the masses it
        planned the step with (kg)."""
        walls = np.asarray(self.walls) * 1e3
        period = self.periods * self.h
        return {"solver": self.mpc.opts.solver, "period_s": period,
                "horizon": self.mpc.n, "solves": len(walls),
                "median_ms": float(np.median(walls)) if len(walls) else math.nan,
                "p95_ms": float(np.percentile(walls, 95)) if len(walls) else math.nan,
                "max_ms": float(walls.max()) if len(walls) else math.nan,
                "iterations_median": float(np.median(self.iterations)) if self.iterations
                else math.nan,
                "iterations_max": int(max(self.iterations)) if self.iterations else 0,
                "overruns": int(np.sum(walls > period * 1e3)),
                "qp_retries": int(getattr(self.mpc, "retries", 0)),
                "prediction_miss_m": float(np.median(self.misses)) if self.misses
                else math.nan,
                "planned_masses": dict(zip(ESTIMATED_MASSES,
                                               self.mpc.theta[MASS_INDEX].tolist())),
                "relaxed_solves": int(sum(max(r) > 0 for r in self.relaxed)),
                "largest_relaxation": float(max((r[0] for r in self.relaxed), default=0.0)),
                "largest_grip_relaxation_N": float(max((r[1] for r in self.relaxed),
                                                       default=0.0)),
                "largest_separation_relaxation_m": float(max(
                    (r[2] for r in self.relaxed), default=0.0)),
                "failure": self.failure, "_walls_ms": walls}


class _Flight:
    """A tracked run's constants (model, plant, limits, engine) and the estimate and
    clocks carried from step to step."""

    def __init__(self, traj: Trajectory, model: Params, plant: Params, opts: TrackOptions):
        self.sym = symbolic_model()
        self.opts = opts
        self.theta_m, self.theta_p = model.robot.vector(), plant.robot.vector()
        self.u_ref = np.array(model.limits.ratings())
        self.model_limits, self.model = model.limits, model
        self.u_max = np.array(plant.limits.effort_limits())
        self.lower, self.upper = (np.asarray(b) for b in joint_bounds(plant.limits, margin=False))
        self.engine = (ClimbotPlant if opts.engine == "climbot" else MujocoPlant)(plant, opts)
        first = traj.segments[0]
        self.engine.start(first.q[0], first.qd[0], first.grasping)
        self.ahat = np.concatenate([[getattr(model.robot, n) for n in ESTIMATED_MASSES],
                                    [0.0] * 3])
        self.wall, self.flown = 0.0, 0.0
        self.pushed = False
        self.rng = np.random.default_rng(opts.noise_seed)
        self.noise_scale = np.repeat(np.asarray(opts.noise, float), NQ) if opts.noise else None

    def _noise(self, n: int) -> np.ndarray:
        """(n, 18) the reading's errors over a step's n periods (zeros without noise)."""
        if self.noise_scale is None:
            return np.zeros((n, 2 * NQ))
        return self.rng.standard_normal((n, 2 * NQ)) * self.noise_scale

    def fly(self, seg: Segment) -> _Flown:
        """Fly one step from the plant's state, at the control period that puts every
        sample of the step on a period boundary."""
        opts, sym, theta_m = self.opts, self.sym, self.theta_m
        ref = Reference.of(seg)
        t0, t1 = float(seg.t[0]), float(seg.t[-1])
        n = periods(seg.t, opts.dt)
        h = (t1 - t0) / n
        times = t0 + h * np.arange(n + 1)
        half = np.hstack(ref.at(t0 + h / 2 * np.arange(2 * n + 1)))
        refs = np.hstack([half[0:-1:2], half[1::2], half[2::2]])
        rq = half[::2, :NQ]
        q_start, _ = self.engine.state()
        st = structure_for(seg.grasping, seg.passive, q_start, theta_m)
        kp, kv, kd, gamma = step_gains(st, rq[0], theta_m, opts.gains)
        sites = np.asarray(sym.grippers(rq[0], theta_m))[:, [LIMBS.index(k)
                                                             for k in seg.grasping]]
        c = pack_constants(theta_m, self.theta_p, self.u_ref, self.u_max, opts.wrench, kp, kv,
                           kd, gamma, opts.gains, h, sites.ravel(order="F"))
        self.engine.prepare(st, opts.law)
        mpc = None
        push = self._push_period(t0, t1, h, n)
        noise = self._noise(n)
        if opts.controller == "mpc":
            mpc = self._step_mpc(seg, st, h)
            start = time.perf_counter()
            X, OUT = mpc.fly(self.engine, st, c, self.ahat, t0, n, noise, push)
        else:
            start = time.perf_counter()
            X, OUT = self._run_laws(st, refs, c, h, noise, push)
        self.wall += time.perf_counter() - start
        m = len(OUT)
        diverged = not np.all(np.isfinite(X[:m + 1, :2 * NQ]))
        if not diverged:
            self.ahat = X[m, 2 * NQ:]
        self.flown += m * h
        moving = seg.moving or next(k for k in LIMBS if k not in seg.grasping)
        grip_p = None if diverged else _grippers_along(sym, X[:m + 1, :NQ], self.theta_p)
        return _Flown(seg, st, times, h, m, X, OUT, rq, moving, LIMBS.index(moving), diverged,
                      grip_p, _grippers_along(sym, rq[:m + 1], theta_m), mpc)

    def _push_period(self, t0: float, t1: float, h: float, n: int):
        """(k, impulse) if the push acts in this step: at the start of period k, the first
        at or after its time (a push after a step's last period starts acts at the next
        step's first), with its generalised impulse (9); else None."""
        push = self.opts.push
        if not push or self.pushed or push[2] >= t1:
            return None
        k = max(0, int(math.ceil((push[2] - t0) / h - 1e-9)))
        if k >= n:  # after this step's last period starts: at the next step's first
            return None
        self.pushed = True
        impulse = np.zeros(NQ)
        impulse[0:2] = push[0:2]
        return k, impulse

    def _run_laws(self, st: StepStructure, refs, c, h: float, noise, push):
        """The step's periods under a law, split at the push if there is one."""
        law, engine = self.opts.controller, self.engine
        if push is None:
            return engine.run(st, law, refs, c, self.ahat, h, noise)
        k, impulse = push
        if k == 0:
            engine.impulse(impulse)
            return engine.run(st, law, refs, c, self.ahat, h, noise)
        X1, O1 = engine.run(st, law, refs[:k], c, self.ahat, h, noise[:k])
        if len(O1) < k or not np.all(np.isfinite(X1)):
            return X1, O1
        engine.impulse(impulse)
        X2, O2 = engine.run(st, law, refs[k:], c, X1[-1, 2 * NQ:], h, noise[k:])
        return np.vstack([X1[:-1], X2]), np.vstack([O1, O2])

    def _grip_limits(self, seg: Segment) -> np.ndarray:
        """(4,) the held grippers' |R_x|, |R_y| that the MPC may predict at their sites
        (N): the model's limits less `MpcOptions.grip_margin` of them."""
        from climbot.model.reactions import site_of
        out = []
        for limb in seg.grasping:
            out.extend(self.model.grippers.limits_xy(*site_of(seg, limb, self.model)))
        return (1 - self.opts.mpc.grip_margin) * np.asarray(out, float)

    def _step_mpc(self, seg: Segment, st: StepStructure, h: float):
        """The step's MPC, built before its first period (its Functions are cached); with
        mpc.estimate it plans with the masses learnt up to now (`MpcOptions.estimate`)."""
        from climbot.control.mpc import MpcStructure, StepMpc, limb_gap_of
        periods = max(1, int(round(1.0 / (self.opts.mpc.rate * h))))
        mpc = StepMpc(MpcStructure(st.pair, st.dependent, st.passive), seg, self.theta_m,
                      self.model_limits, self.opts.mpc, period=periods * h,
                      grip_max=self._grip_limits(seg),
                      limb_gap=limb_gap_of(self.model.collision))
        if self.opts.mpc.estimate:
            mpc.set_masses(self.ahat[:len(ESTIMATED_MASSES)])
        return MpcFlight(mpc, periods, h, self.opts.law)

    def measures(self, f: _Flown) -> dict:
        """A flown step's tracking record: errors, peaks, saturation, reactions, drift,
        the target's miss and the range's excess (m, rad, N, s)."""
        q, m, li = f.X[:f.m + 1, :NQ], f.m, f.li
        err_g = np.hypot(*(f.grip_p[:, :, li] - f.grip_r[:, :, li]).T)
        joints = q[:, 3:] - f.rq[:m + 1, 3:]
        u, u_cmd, lam = f.OUT[:, 0:6], f.OUT[:, 6:12], f.OUT[:, 21:25]
        held = list(f.seg.grasping)
        anchors = f.grip_p[0][:, [LIMBS.index(k) for k in held]]
        drift = max(float(np.max(np.hypot(*(f.grip_p[:, :, LIMBS.index(k)]
                                            - anchors[:, i]).T))) for i, k in enumerate(held))
        miss = float(np.hypot(*(f.grip_p[-1][:, li] - f.grip_r[-1][:, li])))
        over = np.maximum(q[:, 3:] - self.upper[3:], self.lower[3:] - q[:, 3:])
        reactions = {k: float(np.max(np.hypot(lam[:, 2 * i], lam[:, 2 * i + 1])))
                     for i, k in enumerate(held)}
        u_max = self.u_max
        return {
            "joint_rms": {c_: float(np.sqrt(np.mean(joints[:, i] ** 2)))
                          for i, c_ in enumerate(COORDINATES[3:])},
            "joint_max": {c_: float(np.max(np.abs(joints[:, i])))
                          for i, c_ in enumerate(COORDINATES[3:])},
            "gripper_rms_m": float(np.sqrt(np.mean(err_g ** 2))),
            "gripper_max_m": float(err_g.max()),
            "target_miss_m": miss, "target_reached": miss <= self.opts.capture,
            "peak_abs": dict(zip(EFFORTS, np.abs(u).max(axis=0).tolist())),
            "limit": dict(zip(EFFORTS, u_max.tolist())),
            "saturated_s": dict(zip(EFFORTS, (f.h * np.sum(np.abs(u_cmd) > u_max * (1 + 1e-12),
                                                           axis=0)).tolist())),
            "reaction_max_N": reactions,
            "largest_reaction_N": max(reactions.values()),
            "grasp_drift_m": drift,
            "joint_limit_excess": float(max(over.max(), 0.0)),
            "worst_joint": COORDINATES[3 + int(np.argmax(over.max(axis=0)))],
            "estimate_end": dict(zip(ESTIMATED, map(float, self.ahat))),
            "_err_g": err_g,
        }


def track(traj: Trajectory, model: Params, plant: Params, opts: TrackOptions,
          source: str = "", progress=None) -> TrackResult:
    """Fly `traj` (the model's plan) on `plant` (payload already added) with `opts`.

    progress: one line per step, see `climbot.runtime.progress.Progress` (None: silent).
    """
    say = Progress(progress, elapsed=False)
    check_reachable_start(traj, plant, model)
    if not traj.segments:
        raise InputError(f"{source or 'the trajectory'}: no steps to track")
    check_periods(traj, opts)
    last = traj.segments[-1]
    t_last = float(last.t[0]) + (periods(last.t, opts.dt) - 1) * (
        float(last.t[-1] - last.t[0]) / periods(last.t, opts.dt))
    if opts.push and opts.push[2] > t_last + 1e-9:
        raise InputError(f"push = {','.join(f'{v:g}' for v in opts.push)} is invalid: at "
                         f"{opts.push[2]:g} s it comes after the climb's last control period "
                         f"starts ({t_last:.6g} s); give AT <= {t_last:.6g}", "push")
    flight = _Flight(traj, model, plant, opts)
    segments, records, series = [], [], {"t": [], "grip_err": [], "u": [],
                                         "u_max": flight.u_max, "planned": traj,
                                         "steps_planned": len(traj.segments)}
    status, reason = "ok", ""
    for n_step, seg in enumerate(traj.segments):
        f = flight.fly(seg)
        rec = {"step": seg.step, "cycle": seg.cycle, "grasping": seg.grasping,
               "moving": f.moving, "passive": seg.passive, "t_start": float(seg.t[0]),
               "t_end": float(seg.t[0]) + f.m * f.h, "periods": f.m,
               "dependent": f.st.dependent}
        failure = f.mpc.failure if f.mpc is not None else ""
        if f.mpc is not None:
            rec["mpc"] = f.mpc.record()
            series.setdefault("mpc_ms", []).append(rec["mpc"].pop("_walls_ms"))
            series.setdefault("mpc_horizons", []).extend(
                _horizon_errors(flight.sym, f, flight.theta_p, flight.theta_m))
        if f.diverged or (failure and f.m == 0):
            status, reason = ("mpc_failed", f"step {seg.step}: {failure}") if failure else (
                "diverged", f"step {seg.step}: the closed loop diverged (non-finite state) "
                            f"with dt = {opts.dt:g} s")
            records.append({**rec, **_empty_record()})
            break
        rec.update(flight.measures(f))
        if failure:
            rec["target_reached"] = False
        err_g, worst = rec.pop("_err_g"), rec.pop("worst_joint")
        records.append(rec)
        series["t"].append(f.times[:f.m])
        series["grip_err"].append(err_g[:f.m])
        series["u"].append(f.OUT[:, 0:6])
        segments.append(_segment(f, flight.engine, opts))
        say(f"track: step {seg.step} ({seg.grasping} hold, {f.moving} moves): gripper "
            f"RMS {rec['gripper_rms_m']:.2e} m, max {rec['gripper_max_m']:.2e} m, "
            f"target {'reached' if rec['target_reached'] else 'MISSED'} "
            f"({rec['target_miss_m'] * 1e3:.3f} mm)")
        if failure:
            status, reason = "mpc_failed", f"step {seg.step}: {failure}"
            break
        if rec["joint_limit_excess"] > LIMIT_TOLERANCE and status == "ok":
            status = "limits_exceeded"
            reason = (f"step {seg.step}: {worst} leaves the plant's range by "
                      f"{rec['joint_limit_excess']:.4g} (m or rad): it would hit its end "
                      f"stop (the reference leaves the range, or the tracking error "
                      f"carries it past a bound the plan rides)")
        if not rec["target_reached"] and status in ("ok", "limits_exceeded"):
            status = "missed_grasp"
            reason = (f"step {seg.step}: gripper {f.moving} ended "
                      f"{rec['target_miss_m'] * 1e3:.2f} mm from its target, beyond the "
                      f"{opts.capture * 1e3:g} mm capture distance")
            if not opts.continue_on_miss:
                break
        if n_step + 1 < len(traj.segments):
            flight.engine.grasp(traj.segments[n_step + 1].grasping)
    out = Trajectory(tuple(segments), info={"source": source})
    return TrackResult(opts, model, plant, out, records, status, reason, flight.wall,
                       flight.flown, series, source)


def _horizon_errors(sym, f: _Flown, theta_p, theta_m) -> list:
    """(times, distance) of the moving gripper's predicted position from its reference,
    over each recorded MPC horizon of a flown step (s, m)."""
    out = []
    for times, q in f.mpc.horizons:
        q_ref = f.mpc.mpc.ref.at(times)[0]
        pred = _grippers_along(sym, q, theta_p)[:, :, f.li]
        ref = _grippers_along(sym, q_ref, theta_m)[:, :, f.li]
        out.append((times, np.hypot(*(pred - ref).T)))
    return out


def _empty_record() -> dict:
    nan = float("nan")
    return {"gripper_rms_m": nan, "gripper_max_m": nan, "target_miss_m": nan,
            "target_reached": False, "peak_abs": dict.fromkeys(EFFORTS, nan),
            "limit": dict.fromkeys(EFFORTS, nan), "saturated_s": dict.fromkeys(EFFORTS, 0.0),
            "largest_reaction_N": nan}


def _grippers_along(sym, q: np.ndarray, theta) -> np.ndarray:
    """(n, 2, 3) gripper positions of the configurations q (n, 9)."""
    fn = sym.grippers.map(len(q))
    P = np.asarray(fn(q.T, theta))
    return P.reshape(2, 3, len(q), order="F").transpose(2, 0, 1)


def _segment(f: _Flown, engine, opts: TrackOptions) -> Segment:
    """The flown step's samples (every opts.sample_every periods, the last period's start
    and the step's end) as a Segment, with the reference and, under a wrench, the end
    point's columns.  At the end, the state at the grasp, the efforts are the last
    period's, held (the law's zero-order hold)."""
    seg, X, OUT, rq, m, li = f.seg, f.X, f.OUT, f.rq, f.m, f.li
    grip_p, grip_r, times = f.grip_p, f.grip_r, f.times
    idx = np.unique(np.r_[np.arange(0, m, opts.sample_every), m - 1, m])
    q, qd = X[idx, :NQ], X[idx, NQ:2 * NQ]
    u = OUT[np.minimum(idx, m - 1), 0:6]
    if isinstance(engine, MujocoPlant):
        qdd = np.array([engine.rigid_accelerations(seg.grasping, q[i], qd[i], u[i])
                        for i in range(len(idx))])
    else:
        qdd = np.vstack([OUT[idx[:-1], 12:21],
                         engine.rigid_accelerations(seg.grasping, q[-1], qd[-1], u[-1])])
    extra = {f"{c}_ref": rq[idx, i] for i, c in enumerate(COORDINATES)}
    if np.any(opts.wrench):
        nan = np.full(len(idx), np.nan)
        ahat = X[idx, 2 * NQ:]
        adaptive = opts.controller == "adaptive"
        extra.update({
            "ee_x": grip_p[idx, 0, li], "ee_y": grip_p[idx, 1, li], "ee_phi": nan,
            "ee_x_ref": grip_r[idx, 0, li], "ee_y_ref": grip_r[idx, 1, li], "ee_phi_ref": nan,
            "Fx": np.full(len(idx), float(opts.wrench[0])),
            "Fy": np.full(len(idx), float(opts.wrench[1])),
            "Mz": np.full(len(idx), float(opts.wrench[2])),
            "Fx_hat": ahat[:, 3] if adaptive else nan, "Fy_hat": ahat[:, 4] if adaptive else nan,
            "Mz_hat": ahat[:, 5] if adaptive else nan})
    return Segment(seg.step, seg.grasping, seg.moving, seg.passive, times[idx], q, qd, qdd, u,
                   extra=extra, info={"controller": opts.controller}, cycle=seg.cycle)
