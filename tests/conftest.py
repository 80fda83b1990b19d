"""Shared helpers: random states of the grasped robot that satisfy the grasps exactly."""

from __future__ import annotations

import os

import numpy as np
import pytest

from climbot import home_pose, model_for
from climbot.model.closure import (UnreachableError, close_chain_closed_form, close_chain_newton,
                                   dependent_indices)
from climbot.model.dynamics import PAIRS
from climbot.model.kinematics import MOTOR_OF
from climbot.model.params import Params

# The suite builds many small NLPs of different structures.  Compiling each (the "auto"
# backend's choice where gcc exists) would cost more than interpreting it, so the suite
# interprets them, commands run in subprocesses included; the compiled backend has tests
# of its own, which name it.
os.environ.setdefault("CLIMBOT_BACKEND", "sx")

PASSIVE_CHOICES = {pair: tuple(MOTOR_OF[k] for k in pair) for pair in PAIRS}
"""The paper's design space: one of the two grasping motors is passive."""


@pytest.fixture(scope="session")
def model():
    return model_for()


@pytest.fixture(scope="session")
def paper_baselines():
    """{variant: the paper's baseline cycle} for the default robot, truss and options
    (201 samples per step), planned once for every module that compares with it.  The
    trajectories are shared: copy an array before changing it."""
    from climbot.sim.baseline import BaselineOptions, plan_baseline
    return {v: plan_baseline(Params(), BaselineOptions(variant=v))
            for v in ("literal", "consistent")}


@pytest.fixture(scope="session")
def baseline_command_files(tmp_path_factory):
    """The folder that `climbot baseline --samples 41` writes, made once for the modules
    that read its files.  Leave it as it is: a module that writes beside the files (or
    changes them) works on a copy (`shutil.copytree`)."""
    from climbot.cli import main
    out = tmp_path_factory.mktemp("baseline-command") / "base"
    assert main(["baseline", "--out", str(out), "--samples", "41", "-q"]) == 0
    return out


def random_configuration(model, pair: str, rng: np.random.Generator):
    """A random reachable configuration of `pair` and its anchors.

    A random pose near home (any chassis angle, jacks within stroke) fixes the
    anchors; the active coordinates are then perturbed and the chain closed
    again, so the returned q is a closure solution, not the sample itself.
    """
    passive = PASSIVE_CHOICES[pair][int(rng.integers(2))]
    while True:
        q = home_pose()
        q[0:2] += rng.uniform(-0.3, 0.3, 2)
        q[2] = rng.uniform(-np.pi, np.pi)
        q[3:6] = rng.uniform(0.0, 0.1, 3)
        q[6:9] += rng.uniform(-0.6, 0.6, 3)
        anchors = np.asarray(model.grippers(q))[:, ["abc".index(k) for k in pair]].T.ravel()
        trial = q.copy()
        for i in (3, 4, 5, 6, 7, 8):
            trial[i] += rng.uniform(-0.01, 0.01)
        try:
            q = close_chain_closed_form(model, pair, anchors, trial, passive)
        except UnreachableError:
            continue
        a_dep = np.asarray(model.grasp(pair).jacobian(q))[:, dependent_indices(passive)]
        if np.linalg.svd(a_dep, compute_uv=False).min() > 0.03:  # clear of singular poses
            return q, anchors, passive


def random_state(model, pair: str, rng: np.random.Generator):
    """(q, qd, qdd, anchors, passive) with q, qd and qdd all consistent with the grasps."""
    q, anchors, passive = random_configuration(model, pair, rng)
    grasp = model.grasp(pair)
    a = np.asarray(grasp.jacobian(q))
    null = np.linalg.svd(a)[2][4:].T
    qd = null @ rng.normal(size=5)
    drift = np.asarray(grasp.drift(q, qd)).ravel()
    qdd = -np.linalg.pinv(a) @ drift + null @ rng.normal(size=5)
    return q, qd, qdd, anchors, passive


def newton_close(model, pair, anchors, q, passive):
    return close_chain_newton(model, pair, anchors, q, passive)


def assert_picture(path, min_px: int = 300) -> None:
    """`path` is a PNG that decodes to at least `min_px` pixels a side with data drawn on
    it: at least 1 % of its pixels differ from the corner's colour, and at least 100 are in
    colour (channels 40 of 255 apart).  A file that is not a PNG, a blank canvas, or axes
    with their frames, ticks and labels but no curve (all grey) fail; climbot's figures
    have 400 (a sweep of one point: five dots) to 70 000 pixels in colour."""
    import matplotlib.image as mpimg
    img = mpimg.imread(path)
    assert img.ndim == 3 and min(img.shape[:2]) >= min_px, (path, img.shape)
    rgb = np.round(img[..., :3] * 255).astype(np.int16).reshape(-1, 3)
    drawn = np.any(rgb != rgb[0], axis=1).mean()
    coloured = int(np.count_nonzero(np.ptp(rgb, axis=1) > 40))
    assert drawn > 0.01 and coloured >= 100, (path, drawn, coloured)


def rk4_misses(seg, params, substeps=40):
    """Per interval of a collocated segment: the largest |q| and |q̇| miss at the next
    node, and the held grippers' largest drift from the next node's (m), by fixed-step
    RK4 (`substeps` per interval) on the bound forward dynamics from each node, with
    Hermite-Simpson's quadratic effort interpolant: the independent replay that
    climbot.model.resolution's CVODES estimate is checked against."""
    model = model_for(params)
    fd = model.forward_dynamics_function(seg.grasping)
    held = ["abc".index(k) for k in seg.grasping]
    out = []
    for i in range((len(seg.t) - 1) // 2):
        t0, h = seg.t[2 * i], seg.t[2 * i + 2] - seg.t[2 * i]
        u0, um, u1 = seg.u[2 * i], seg.u[2 * i + 1], seg.u[2 * i + 2]

        def f(x, t):
            s = (t - t0) / h
            u = u0 * (1 - s) * (1 - 2 * s) + um * 4 * s * (1 - s) + u1 * s * (2 * s - 1)
            qdd = np.asarray(fd(x[:9], x[9:], u, np.zeros(3))[0]).ravel()
            return np.concatenate([x[9:], qdd])

        x, t, dt = np.concatenate([seg.q[2 * i], seg.qd[2 * i]]), t0, h / substeps
        for _ in range(substeps):
            k1 = f(x, t)
            k2 = f(x + dt / 2 * k1, t + dt / 2)
            k3 = f(x + dt / 2 * k2, t + dt / 2)
            k4 = f(x + dt * k3, t + dt)
            x, t = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), t + dt
        end = seg.q[2 * i + 2]
        drift = (np.asarray(model.grippers(x[:9])) - np.asarray(model.grippers(end)))[:, held]
        out.append((np.abs(x[:9] - end).max(), np.abs(x[9:] - seg.qd[2 * i + 2]).max(),
                    np.linalg.norm(drift, axis=0).max()))
    return np.array(out)
