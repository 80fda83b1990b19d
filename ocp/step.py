"""The step OCP and the cycle OCP: the paper's gait as collocation phases.

`GaitProblem(params, steps, N)` builds one Transcription for a run of
consecutive gait steps: one step (`--step K`) or the whole cycle.  It is
solved once per passive candidate by changing bounds only.

Boundary conditions:
  * the first configuration is fixed: home for step 1, otherwise the boundary
    pose C_{K-1} (`climbot.gait.boundary_configurations`);
  * steps 1-3 end with the moving gripper on its grasp site at rest.  Step 1
    solved alone (the benchmark problem) also fixes limb c at the paper's
    approach angle (atan2 from the home vertex of c to the site: 15° on the
    default truss, as Eq. 10).  In the cycle that angle is free, like every
    intermediate configuration;
  * step 5 ends at home + (0, h), fixed.  When step 4 is solved alone it ends
    at C4 (it has no grasp target); inside the cycle its end is free;
  * every step switch is at rest; configurations at the switches are free.

Initial guesses are the consistent baseline sampled at the collocation
points, with efforts and reactions recomputed for each candidate's passive
set (`climbot` inverse dynamics).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from climbot.baseline import joint_quintic_segment
from climbot.dynamics import model_for
from climbot.gait import boundary_configurations, grippers_after, paper_gait
from climbot.kinematics import EFFORTS, JACK_OF, MOTOR_OF
from climbot.params import Params

from .collocation import PhaseDef, Transcription, chain_dets
from .solution import (Guess, OCPResult, bounds_for, collocation_times, det_signs,
                       pack_guess, solve)

DESIGN_SPACES = ("paper", "extended")
SITE_AFTER = {1: ("c", "c1"), 2: ("a", "a1"), 3: ("b", "b1")}
SITES_BEFORE = {1: {"a": "a0", "b": "b0"}, 2: {"b": "b0", "c": "c1"},
                3: {"a": "a1", "c": "c1"}, 4: {"a": "a1", "b": "b1"},
                5: {"a": "a1", "b": "b1"}}


@dataclass(frozen=True)
class OCPOptions:
    """Options of the optimal control problems.

    Attributes:
        N: collocation intervals per step (>= 2).
        design_space: "paper" (one of the grasping limbs' two motors passive) or
            "extended" (any one of the grasping limbs' four actuators passive,
            or all six active).
        singularity_margin: minimum |det A[:, (x, y, psi, phi_c)]| for both
            grasping motors c, as a fraction of its value at home (0 disables).
        backend: "sx", "mx" or "compiled" (see ocp.collocation.Transcription).
        ipopt: extra IPOPT options, as (name, value) pairs.
    """

    N: int = 40
    design_space: str = "paper"
    singularity_margin: float = 0.15
    backend: str = "sx"
    ipopt: tuple = ()

    def __post_init__(self):
        if not (isinstance(self.N, int) and self.N >= 2):
            raise ValueError(f"N = {self.N!r} is invalid: use an integer >= 2")
        if self.design_space not in DESIGN_SPACES:
            raise ValueError(f"design_space = {self.design_space!r} is invalid: use one of "
                             f"{', '.join(DESIGN_SPACES)}")
        if not (0.0 <= self.singularity_margin < 1.0):
            raise ValueError(f"singularity_margin = {self.singularity_margin!r} is invalid: "
                             f"use a fraction in [0, 1)")


def candidates(grasping: str, design_space: str) -> list[str]:
    """Passive choices of one step: "" means all six active."""
    motors = [MOTOR_OF[k] for k in grasping]
    if design_space == "paper":
        return motors
    return motors + [JACK_OF[k] for k in grasping] + [""]


def approach_angle(params: Params) -> float:
    """Absolute angle of limb c at its step-1 grasp: from c's home vertex to (W, H), rad."""
    model = model_for(params)
    q0 = boundary_configurations(params)[0]
    vertex = np.asarray(model.bodies(q0))[:2, 0] + np.array([0.0, params.robot.vertex_radius])
    t = params.truss
    return math.atan2(t.H - vertex[1], t.W - vertex[0])


class GaitProblem:
    """Collocation problem of consecutive gait steps, built once.

    Args:
        params: parameters; the truss only sets default values of p.
        steps: the 1-based step numbers, consecutive (e.g. (1,) or (1, 2, 3, 4, 5)).
        opts: OCPOptions (N and the margin are structural; the design space is not).
    """

    def __init__(self, params: Params, steps: tuple[int, ...], opts: OCPOptions):
        if not steps or list(steps) != list(range(steps[0], steps[0] + len(steps))) \
                or steps[0] < 1 or steps[-1] > 5:
            raise ValueError(f"steps = {steps!r} is invalid: give consecutive steps within 1..5")
        self.params, self.steps, self.opts = params, tuple(steps), opts
        self.model = model_for(params)
        self.gait = paper_gait(params)
        phases = []
        for k in steps:
            st = self.gait.steps[k - 1]
            end_sites = (SITE_AFTER[k],) if k in SITE_AFTER else ()
            phases.append(PhaseDef(st.grasping, tuple(SITES_BEFORE[k].items()), end_sites,
                                   end_angle=(k == 1 and len(steps) == 1),
                                   partition=st.passive))
        n_state = len(phases) * 2 * opts.N + 1
        fixed = [0]
        if steps[-1] in (4, 5):
            fixed.append(n_state - 1)
        self.transcription = Transcription(self.model, params.limits, phases, opts.N,
                                           tuple(fixed), dict(opts.ipopt), opts.backend)
        self.fixed = tuple(fixed)

    # -------------------------------------------------------------- pieces
    def _p(self, params: Params) -> np.ndarray:
        t = params.truss
        return np.array([t.W, t.h, t.H] + [self.gait.steps[k - 1].duration for k in self.steps])

    def _fixed_q(self, params: Params) -> dict:
        configs = boundary_configurations(params)
        tr = self.transcription
        out = {0: configs[self.steps[0] - 1]}
        if len(self.fixed) > 1:
            out[tr.n_state - 1] = configs[self.steps[-1]]
        return out

    def guess(self, params: Params, passive: tuple) -> Guess:
        """The consistent baseline at the collocation points, efforts for `passive`."""
        return baseline_guess(params, self.steps, passive, self.opts.N)

    def margins(self, params: Params) -> dict:
        """Minimum |det| per phase and grasping motor: a fraction of its value at the
        phase's start pose (the boundary pose before the step)."""
        frac = self.opts.singularity_margin
        configs = boundary_configurations(params)
        out = {}
        for k, ph in enumerate(self.transcription.phases):
            dets = np.asarray(chain_dets(self.model, ph.pair)(configs[self.steps[k] - 1])).ravel()
            out[k] = {MOTOR_OF[limb]: frac * abs(float(dets[i])) for i, limb in enumerate(ph.pair)}
        return out

    # --------------------------------------------------------------- solve
    def solve(self, passive: tuple, params: Params | None = None,
              x0: np.ndarray | None = None) -> OCPResult:
        """Solve for one passive schedule (one name or "" per step).

        Args:
            passive: per step, the passive effort or "" (all six active).
            params: a parameter set with the same robot and limits (the truss may differ).
            x0: a warm start (a previous result's x); default: the consistent baseline.
        """
        params = params or self.params
        if params.robot != self.params.robot or params.limits != self.params.limits:
            raise ValueError("this problem was built for other robot parameters or limits; "
                             "build a new GaitProblem")
        if len(passive) != len(self.steps):
            raise ValueError(f"passive = {passive!r}: give one entry per step {self.steps}")
        for k, name in zip(self.steps, passive):
            st = self.gait.steps[k - 1]
            allowed = candidates(st.grasping, "extended")
            if name and name not in allowed:
                raise ValueError(f"step {k}: passive = {name!r} is not an actuator of the "
                                 f"grasping limbs {st.grasping} (choose from "
                                 f"{', '.join(c or 'none' for c in allowed)})")
        tr = self.transcription
        guess = self.guess(params, passive)
        end_angle = {0: approach_angle(params)} if self.steps == (1,) else {}
        bounds = bounds_for(tr, tuple(passive), self._fixed_q(params), end_angle,
                            self.margins(params), det_signs(tr, guess))
        start = pack_guess(tr, guess) if x0 is None else np.clip(x0, bounds[0], bounds[1])
        times = collocation_times(self.opts.N, [self.gait.steps[k - 1].duration
                                                for k in self.steps],
                                  self.gait.start_times()[self.steps[0] - 1])
        config = {"steps": list(self.steps), "N": self.opts.N,
                  "singularity_margin": self.opts.singularity_margin,
                  "nlp_size": list(tr.nlp_size)}
        return solve(tr, self._p(params), bounds, start, times, tuple(passive), self.steps,
                     config)


def gait_problem(params: Params, steps: tuple[int, ...], opts: OCPOptions) -> GaitProblem:
    """Cached GaitProblem, built once per robot, limits, steps and options.

    The truss is not part of the key: it enters the NLP through p, so pass the
    parameters with their truss to `solve`.
    """
    return _gait_problem(params.robot, params.limits, tuple(steps), opts)


def baseline_guess(params: Params, steps: tuple[int, ...], passive: tuple, N: int) -> Guess:
    """The consistent baseline of `steps` sampled at the 2N+1 collocation points per step,
    with efforts and reactions from inverse dynamics for each step's passive choice
    (shared out over all six where that choice is singular along the baseline)."""
    model = model_for(params)
    gait = paper_gait(params)
    configs = boundary_configurations(params)
    samples = 2 * N + 1
    zeros = np.zeros((3, samples))
    g = Guess([], [], [], [], [])
    for k, name in zip(steps, passive):
        st = gait.steps[k - 1]
        anchors = st.anchors(grippers_after(params, k - 1))
        ind = model.independent_indices(st.passive)
        seg = joint_quintic_segment(params, st, anchors, configs[k - 1], configs[k][ind],
                                    0.0, samples)
        states = (seg.q.T, seg.qd.T, seg.qdd.T, zeros)
        u, lam, cond = model.inverse_dynamics_function(st.grasping, name or ()).map(samples)(
            *states)
        if np.min(np.asarray(cond)) < 1e-9:
            u, lam, _ = model.inverse_dynamics_function(st.grasping, ()).map(samples)(*states)
            u = np.asarray(u)
            if name:
                u[EFFORTS.index(name)] = 0.0
        g.q.append(seg.q)
        g.v.append(seg.qd)
        g.a.append(seg.qdd)
        g.u.append(np.asarray(u).T)
        g.lam.append(np.asarray(lam).T)
    return g


@lru_cache(maxsize=8)
def _gait_problem(robot, limits, steps, opts) -> GaitProblem:
    return GaitProblem(Params(robot=robot, limits=limits), steps, opts)
