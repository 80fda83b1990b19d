"""An independent engine: the same mechanism in MuJoCo, rigid pins from its own pieces."""

import numpy as np
import pytest
from conftest import random_state

from climbot.model.dynamics import PAIRS
from climbot.model.params import RobotParams

mujoco = pytest.importorskip("mujoco")
from climbot.sim.mujoco_twin import MujocoReplica  # noqa: E402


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


def test_a_workless_coriolis_error_passes_the_energy_check_but_not_mujoco(model):
    """A bias off by the workless term w = Ṁq̇ − 2∂T/∂q (q̇ᵀw = 0) conserves energy, so
    the energy and skew checks cannot see it; the MuJoCo comparison does."""
    import casadi as ca

    from climbot.model.dynamics import symbolic_model
    sym = symbolic_model()
    q_s, qd_s = ca.SX.sym("q", 9), ca.SX.sym("qd", 9)
    theta = RobotParams().vector()
    mass = sym.mass_matrix(q_s, theta)
    kinetic = 0.5 * qd_s.T @ mass @ qd_s
    workless = ca.Function("w", [q_s, qd_s], [ca.jtimes(mass, q_s, qd_s) @ qd_s
                                              - 2 * ca.gradient(kinetic, q_s)])
    replica = MujocoReplica(RobotParams(), "ab")
    grasp = model.grasp("ab")
    rng = np.random.default_rng(33)
    caught = 0
    for _ in range(5):
        q, qd, _, _, _ = random_state(model, "ab", rng)
        u = rng.normal(size=6) * 40
        w = np.asarray(workless(q, qd)).ravel()
        assert abs(qd @ w) <= 1e-9 * max(1.0, np.abs(w).max() * np.abs(qd).max())
        a = np.asarray(grasp.jacobian(q))
        m = np.asarray(model.mass_matrix(q))
        h_bad = np.asarray(model.bias(q, qd)).ravel() + w
        kkt = np.block([[m, -a.T], [a, np.zeros((4, 4))]])
        rhs = np.concatenate([model.B @ u - h_bad, -np.asarray(grasp.drift(q, qd)).ravel()])
        bad = np.linalg.solve(kkt, rhs)[:9]
        theirs = replica.rigid_accelerations(q, qd, u)
        caught += np.abs(bad - theirs).max() > 1e-6 * np.abs(theirs).max()
    assert caught == 5


def test_the_ocps_grasp_reactions_are_mujocos_pin_forces():
    """Step 1 optimised at N = 10: at every point, the reactions the NLP decided (lam,
    world x and y per grasped gripper, N) are the forces MuJoCo's rigid pins exert under
    the solution's state and efforts, solved from MuJoCo's own pieces."""
    from climbot.gait.steps import paper_gait
    from climbot.model.params import CollisionModel, Params
    from ocp.problem import OCPOptions, gait_problem
    params = Params(collision=CollisionModel(enabled=False))
    gait = paper_gait(params)
    problem = gait_problem(gait, 0, 0, OCPOptions(N=10), params.collision)
    res = problem.solve(("tau_e",), params, gait)
    assert res.valid, res.status
    tr = problem.transcription
    (q, v, _, w, lam), = tr.unpack(res.x, problem.p(params, gait))
    u = w * np.array(params.limits.ratings())
    replica = MujocoReplica(params.robot, tr.phases[0].pair)
    worst, scale = 0.0, np.abs(lam).max()
    for j in range(len(q)):
        _, forces = replica.rigid_solution(q[j], v[j], u[j])
        worst = max(worst, np.abs(forces - lam[j]).max())
    assert scale > 50.0  # the grippers carry the robot's weight
    assert worst <= 1e-6 * scale
