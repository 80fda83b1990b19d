"""Kinematics: the home pose of docs/model.md and Jacobians against finite differences."""

import math

import numpy as np
import pytest
from conftest import random_configuration

from climbot import home_pose
from climbot.model.closure import UnreachableError
from climbot.model.dynamics import PAIRS
from climbot.model.params import LIMBS, Limits, Params, Truss

PAPER = Params(limits=Limits(margin=0.0))
"""The paper's robot: no stroke margin, so home has its jacks at d = 0."""


def test_home_pose_matches_model_md(model):
    q = home_pose(PAPER)
    grip = np.asarray(model.grippers(q))
    assert np.allclose(q[:3], [0.2, 0.2 / math.sqrt(3) * 0.5 + 0.1 * math.sqrt(3), 0.0])
    assert np.allclose(np.degrees(q[6:9]), [240.0, 300.0, 90.0])
    assert np.allclose(grip[:, 0], [0.0, 0.0], atol=1e-14)
    assert np.allclose(grip[:, 1], [0.4, 0.0], atol=1e-14)
    assert np.allclose(grip[:, 2], [0.2, 0.5464], atol=1e-4)
    vertex_a = np.asarray(model.bodies(q))[:2, 0] + 0.2 / math.sqrt(3) * np.array(
        [math.cos(math.radians(210)), math.sin(math.radians(210))])
    assert np.allclose(vertex_a, [0.1, 0.1732], atol=1e-4)


@pytest.mark.parametrize("margin", [0.003, 0.02])
def test_home_with_a_margin_keeps_its_grasps_and_shape_with_the_jacks_off_their_stops(
        model, margin):
    params = Params(limits=Limits(margin=margin))
    q = home_pose(params)
    grip = np.asarray(model.grippers(q))
    assert np.allclose(q[3:6], margin, atol=0) and q[2] == 0.0 and q[8] == math.pi / 2
    assert np.allclose(grip[:, 0], [0.0, 0.0], atol=1e-12)
    assert np.allclose(grip[:, 1], [0.4, 0.0], atol=1e-12)
    assert q[6] + q[7] == pytest.approx(3 * math.pi) and q[0] == pytest.approx(0.2)
    # longer limbs lift the chassis: its centroid is higher than the paper's home
    assert q[1] > home_pose(PAPER)[1] + margin / 2


def test_home_pose_on_an_unspannable_truss_names_the_spacing():
    with pytest.raises(UnreachableError, match=r"W = 1\.0000 m is unreachable; W must lie in"):
        home_pose(Params(truss=Truss(W=1.0)))


def _central_jacobian(fun, x, eps=1e-6):
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = eps
        cols.append((fun(x + e) - fun(x - e)) / (2 * eps))
    return np.column_stack(cols)


@pytest.mark.parametrize("pair", PAIRS)
def test_grasp_and_end_effector_jacobians_match_finite_differences(model, pair):
    rng = np.random.default_rng(11)
    grasp = model.grasp(pair)
    moving = next(k for k in LIMBS if k not in pair)
    ee = model.end_effector(moving)
    for _ in range(5):
        q, anchors, _ = random_configuration(model, pair, rng)
        fd = _central_jacobian(lambda x: np.asarray(grasp.constraint(x, anchors)).ravel(), q)
        assert np.allclose(np.asarray(grasp.jacobian(q)), fd, atol=1e-8)
        fd_ee = _central_jacobian(lambda x: np.asarray(ee(x, np.zeros(9))[0]).ravel(), q)
        assert np.allclose(np.asarray(ee(q, np.zeros(9))[1]), fd_ee, atol=1e-8)


@pytest.mark.parametrize("pair", PAIRS)
def test_constraint_drift_is_the_time_derivative_of_the_jacobian(model, pair):
    rng = np.random.default_rng(5)
    grasp = model.grasp(pair)
    q, _, _ = random_configuration(model, pair, rng)
    qd = rng.normal(size=9)
    eps = 1e-6
    adot = (np.asarray(grasp.jacobian(q + eps * qd)) - np.asarray(grasp.jacobian(q - eps * qd))) \
        / (2 * eps)
    assert np.allclose(adot @ qd, np.asarray(grasp.drift(q, qd)).ravel(), atol=1e-7)
