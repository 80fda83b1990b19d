"""An independent engine: the same mechanism in MuJoCo, rigid pins from its own pieces."""

import numpy as np
import pytest

from climbot.dynamics import PAIRS
from climbot.params import RobotParams

from conftest import random_state

mujoco = pytest.importorskip("mujoco")
from climbot.mujoco_model import MujocoReplica  # noqa: E402


@pytest.mark.parametrize("pair", PAIRS)
def test_forward_accelerations_agree_with_mujoco(model, pair):
    replica = MujocoReplica(RobotParams(), pair)
    rng = np.random.default_rng(31)
    fd = model.forward_dynamics_function(pair)
    for _ in range(20):
        q, qd, _, _, _ = random_state(model, pair, rng)
        u = rng.normal(size=6) * [40, 40, 40, 4, 4, 4]
        force = rng.normal(size=3) * [10, 10, 3]
        ours = np.asarray(fd(q, qd, u, force)[0]).ravel()
        theirs = replica.rigid_accelerations(q, qd, u, force)
        assert np.abs(ours - theirs).max() <= 1e-6 * np.abs(theirs).max()


def test_mujoco_grippers_sit_where_ours_do(model):
    replica = MujocoReplica(RobotParams(), "ab")
    rng = np.random.default_rng(4)
    for _ in range(5):
        q = rng.normal(size=9)
        assert np.allclose(replica.gripper_positions(q), np.asarray(model.grippers(q)), atol=1e-12)


def test_mujoco_check_detects_a_mass_error(model):
    replica = MujocoReplica(RobotParams(m_piston=2.02), "ab")
    rng = np.random.default_rng(32)
    q, qd, _, _, _ = random_state(model, "ab", rng)
    u = rng.normal(size=6) * 40
    ours = np.asarray(model.forward_dynamics_function("ab")(q, qd, u, np.zeros(3))[0]).ravel()
    theirs = replica.rigid_accelerations(q, qd, u)
    assert np.abs(ours - theirs).max() > 1e-6 * np.abs(theirs).max()
