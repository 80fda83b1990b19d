"""Dynamics invariants, each of which fails if the model is wrong."""

import dataclasses
import re

import casadi as ca
import numpy as np
import pytest
from conftest import PASSIVE_CHOICES, random_configuration, random_state

import climbot
from climbot import SingularActiveSet, forward_dynamics, home_pose, inverse_dynamics
from climbot.model.closure import close_chain_newton
from climbot.model.dynamics import (PAIRS, moving_limb, normalise_pair, normalise_passive,
                                    symbolic_model)
from climbot.model.kinematics import EFFORTS
from climbot.model.params import Params, RobotParams
from climbot.runtime.errors import InputError


def test_mass_matrix_is_symmetric_positive_definite(model):
    rng = np.random.default_rng(0)
    for pair in PAIRS:
        for _ in range(10):
            q, _, _ = random_configuration(model, pair, rng)
            m = np.asarray(model.mass_matrix(q))
            assert np.allclose(m, m.T, atol=1e-14)
            assert np.linalg.eigvalsh(m).min() > 1e-4


def test_total_mass_appears_in_the_translational_block(model):
    m = np.asarray(model.mass_matrix(home_pose()))
    r = RobotParams()
    total = r.m_chassis + 3 * (r.m_cylinder + r.m_piston)
    assert np.allclose(m[:2, :2], total * np.eye(2))


def test_virtual_work_force_is_m_qdd_plus_h_for_any_robot():
    """The optimiser's generalised force (virtual work over the bodies) equals the
    Lagrangian model's M qdd + h, for robots other than the paper's too."""
    sym = climbot.model.dynamics.symbolic_model()
    rng = np.random.default_rng(7)
    for scale in (1.0, 1.3, 0.7):
        theta = np.array(RobotParams().vector()) * scale
        for _ in range(5):
            q, qd, qdd = rng.normal(size=9), rng.normal(size=9), rng.normal(size=9)
            lagrange = (np.asarray(sym.mass_matrix(q, theta)) @ qdd
                        + np.asarray(sym.bias(q, qd, theta)).ravel())
            work = np.asarray(sym.generalised_force(q, qd, qdd, theta)).ravel()
            assert np.allclose(work, lagrange, rtol=1e-12, atol=1e-10)


def test_full_coriolis_makes_mdot_minus_2c_skew(model):
    rng = np.random.default_rng(1)
    q, qd = rng.normal(size=9), rng.normal(size=9)
    eps = 1e-6
    mdot = (np.asarray(model.mass_matrix(q + eps * qd)) -
            np.asarray(model.mass_matrix(q - eps * qd))) / (2 * eps)
    n = mdot - 2 * np.asarray(model.coriolis(q, qd))
    assert np.allclose(n, -n.T, atol=1e-7)


@pytest.mark.parametrize("pair", PAIRS)
def test_reduced_ddot_minus_2c_is_skew_symmetric(model, pair):
    """Ḋ by central differences of D along a closed-chain path; C from the model."""
    rng = np.random.default_rng(7)
    for passive in PASSIVE_CHOICES[pair]:
        q, qd, _, anchors, _ = random_state(model, pair, rng)
        red = model.reduced_function(pair, passive)
        ind = model.independent_indices(passive)
        eps = 1e-5

        def d_at(t):
            guess = q + t * qd
            qt = close_chain_newton(model, pair, anchors, guess, passive)
            return np.asarray(red(qt, np.zeros(9))[0])

        ddot = (d_at(eps) - d_at(-eps)) / (2 * eps)
        c = np.asarray(red(q, qd)[1])
        n = ddot - 2 * c
        scale = np.abs(ddot).max() + np.abs(c).max()
        assert np.abs(n + n.T).max() < 1e-6 * scale
        assert np.abs(n).max() > 1e-3 * scale  # not trivially zero
        assert np.allclose(np.asarray(red(q, qd)[3])[ind], np.eye(5))


@pytest.mark.parametrize("pair", PAIRS)
def test_reduced_and_constrained_formulations_give_the_same_efforts(model, pair):
    rng = np.random.default_rng(8)
    for passive in PASSIVE_CHOICES[pair]:
        for _ in range(5):
            q, qd, qdd, _, _ = random_state(model, pair, rng)
            force = rng.normal(size=3) * [10, 10, 3]
            red = model.reduced_function(pair, passive)
            d, c, g, gmat, jac, gdot_qdn = (np.asarray(v) for v in red(q, qd))
            ind = model.independent_indices(passive)
            qdn, qddn = qd[ind], qdd[ind]
            assert np.allclose(gmat @ qdn, qd, atol=1e-10)
            assert np.allclose(gmat @ qddn + gdot_qdn.ravel(), qdd, atol=1e-8)
            u_reduced = d @ qddn + c @ qdn + g.ravel() + jac.T @ force
            u, _, _ = model.inverse_dynamics_function(pair, passive)(q, qd, qdd, force)
            u = np.asarray(u).ravel()
            active = [i for i, n in enumerate(EFFORTS) if n != passive]
            assert np.abs(u[active] - u_reduced).max() < 1e-9 * max(1.0, np.abs(u).max())
            assert u[EFFORTS.index(passive)] == 0.0


@pytest.mark.parametrize("pair", PAIRS)
def test_forward_dynamics_inverts_inverse_dynamics(model, pair):
    rng = np.random.default_rng(9)
    for passive in PASSIVE_CHOICES[pair] + ((),):
        q, qd, qdd, _, _ = random_state(model, pair, rng)
        force = rng.normal(size=3)
        u, _, _ = model.inverse_dynamics_function(pair, passive)(q, qd, qdd, force)
        qdd_back = np.asarray(model.forward_dynamics_function(pair)(q, qd, u, force)[0]).ravel()
        assert np.allclose(qdd_back, qdd, atol=1e-8)


def test_all_active_efforts_minimise_the_rated_effort(model):
    rng = np.random.default_rng(10)
    q, qd, qdd, _, _ = random_state(model, "ab", rng)
    ratings = np.array(Params().limits.ratings())
    u_all = np.asarray(model.inverse_dynamics_function("ab", ())(q, qd, qdd, np.zeros(3))[0])
    cost_all = np.sum((u_all.ravel() / ratings) ** 2)
    for passive in PASSIVE_CHOICES["ab"] + ("F_a", "F_b"):
        u = np.asarray(model.inverse_dynamics_function("ab", passive)(q, qd, qdd, np.zeros(3))[0])
        assert cost_all <= np.sum((u.ravel() / ratings) ** 2) + 1e-12


def test_all_active_efforts_are_stationary_on_the_line_of_efforts_that_move_the_robot(model):
    """Six efforts for five degrees of freedom: the efforts that produce one motion form
    a line, and every one-passive solution lies on it.  The all-active efforts are the
    minimum of sum((u/u_ref)^2) on that line: its gradient u / u_ref^2 is orthogonal to
    the line's direction (measured: 2e-9 of the product of their norms at most)."""
    rng = np.random.default_rng(11)
    ratings = np.array(Params().limits.ratings())
    for pair in PAIRS:
        q, qd, qdd, _, _ = random_state(model, pair, rng)
        u_all = np.asarray(model.inverse_dynamics_function(pair, ())(q, qd, qdd,
                                                                     np.zeros(3))[0]).ravel()
        for passive in PASSIVE_CHOICES[pair]:
            u = np.asarray(model.inverse_dynamics_function(pair, passive)(
                q, qd, qdd, np.zeros(3))[0]).ravel()
            along = u - u_all
            assert np.linalg.norm(along / ratings) > 1e-3  # a distinct point of the line
            slope = (u_all / ratings ** 2) @ along
            assert abs(slope) < 1e-6 * np.linalg.norm(u_all / ratings ** 2) * np.linalg.norm(
                along), (pair, passive, slope)


def test_the_forward_kkt_reactions_are_the_inverse_dynamics_reactions(model):
    """Forward dynamics with both grasps rigid returns the grasp reactions; the inverse
    dynamics of its own acceleration needs the same reactions (in sign too)."""
    rng = np.random.default_rng(12)
    for pair in PAIRS:
        q, qd, _, _, passive = random_state(model, pair, rng)
        u = rng.normal(size=6) * np.array(Params().limits.ratings()) * 0.1
        u[EFFORTS.index(passive)] = 0.0
        force = rng.normal(size=3)
        qdd, lam = (np.asarray(v).ravel() for v in model.forward_dynamics_function(pair)(
            q, qd, u, force))
        u_back, lam_back, _ = (np.asarray(v).ravel() for v in
                               model.inverse_dynamics_function(pair, passive)(q, qd, qdd,
                                                                              force))
        assert np.abs(lam).max() > 1.0  # the grasps carry load
        np.testing.assert_allclose(lam_back, lam, rtol=1e-8, atol=1e-8)
        np.testing.assert_allclose(u_back, u, rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize("call, words", [
    (lambda: normalise_pair("a"), "grasping = 'a' is invalid"),
    (lambda: normalise_pair("abc"), "grasping = 'abc' is invalid"),
    (lambda: normalise_pair("aa"), "grasping = 'aa' is invalid"),
    (lambda: normalise_passive(("tau_d", "tau_d")), "names a joint twice"),
    (lambda: symbolic_model().end_effector("d"), "limb = 'd' is invalid"),
    (lambda: symbolic_model().reduced_function("ab", ()), "exactly one passive effort"),
    (lambda: symbolic_model().forward_dynamics_function("ab", ()), "exactly one passive"),
])
def test_bad_names_are_refused_naming_them(call, words):
    with pytest.raises(InputError, match=re.escape(words)):
        call()


def test_grasp_functions_cannot_be_changed(model):
    grasp = model.grasp("ab")
    with pytest.raises(dataclasses.FrozenInstanceError):
        grasp.pair = "bc"


def _energy_drift(model, pair, q0, qd0):
    fd = model.forward_dynamics_function(pair)
    x = ca.SX.sym("x", 18)
    qdd, _ = fd(x[:9], x[9:], ca.DM.zeros(6), ca.DM.zeros(3))
    sim = ca.integrator("swing", "cvodes", {"x": x, "ode": ca.vertcat(x[9:], qdd)}, 0.0,
                        np.linspace(0.0, 1.0, 21),
                        {"abstol": 1e-13, "reltol": 1e-13, "max_num_steps": 200000})
    traj = np.asarray(sim(x0=np.concatenate([q0, qd0]))["xf"])
    energies = np.array([[float(v) for v in model.energy(traj[:9, k], traj[9:, k])]
                         for k in range(traj.shape[1])])
    total = energies.sum(axis=1)
    scale = max(abs(total[0]), energies[:, 0].max())
    return np.abs(total - total[0]).max() / scale, energies[:, 0].max()


@pytest.mark.parametrize("pair", PAIRS)
def test_zero_effort_swing_conserves_energy(model, pair):
    rng = np.random.default_rng(12)
    q, qd, _, _, _ = random_state(model, pair, rng)
    drift, peak_kinetic = _energy_drift(model, pair, q, 0.3 * qd)
    assert peak_kinetic > 1.0  # the robot really moved
    assert drift < 1e-8


def test_energy_check_detects_a_wrong_model(model):
    """The same check on a forward model with a 1 % error in gravity fails."""
    wrong = climbot.RobotModel(RobotParams(gravity=9.81 * 1.01))
    rng = np.random.default_rng(12)
    q, qd, _, _, _ = random_state(model, "ab", rng)

    class Mixed:  # wrong forward dynamics, true energy
        forward_dynamics_function = staticmethod(wrong.forward_dynamics_function)
        energy = model.energy

    drift, _ = _energy_drift(Mixed, "ab", q, 0.3 * qd)
    assert drift > 1e-4


def test_static_efforts_at_home_are_symmetric_and_carry_the_weight(model):
    q = home_pose()
    u = inverse_dynamics(q, np.zeros(9), np.zeros(9), "ab", "tau_e")
    assert u[0] == pytest.approx(u[1], rel=1e-12)
    assert abs(u[3]) < 1e-12 and u[4] == 0.0
    r = RobotParams()
    assert u[2] == pytest.approx(r.m_piston * r.gravity, rel=1e-12)  # jack c holds its piston
    _, lam, _ = model.inverse_dynamics_function("ab", "tau_e")(q, np.zeros(9), np.zeros(9),
                                                                np.zeros(3))
    lam = np.asarray(lam).ravel()
    total = r.m_chassis + 3 * (r.m_cylinder + r.m_piston)
    assert lam[1] + lam[3] == pytest.approx(total * r.gravity, rel=1e-12)
    assert lam[0] + lam[2] == pytest.approx(0.0, abs=1e-10)


def test_task_wrench_adds_j_transpose_f(model):
    rng = np.random.default_rng(13)
    q, qd, qdd, _, passive = random_state(model, "ab", rng)
    force = np.array([10.0, 20.0, 30.0])
    free = inverse_dynamics(q, qd, qdd, "ab", passive)
    loaded = inverse_dynamics(q, qd, qdd, "ab", passive, F=force)
    jac = np.asarray(model.reduced_function("ab", passive)(q, qd)[4])
    active = [i for i, n in enumerate(EFFORTS) if n != passive]
    assert np.allclose(loaded[active] - free[active], jac.T @ force, atol=1e-9)


# ----------------------------------------------------------------- the public API
def test_inverse_dynamics_rejects_an_unknown_joint():
    q = home_pose()
    with pytest.raises(ValueError, match=r"unknown joint 'tau_x'"):
        inverse_dynamics(q, np.zeros(9), np.zeros(9), "ab", "tau_x")


def test_inverse_dynamics_rejects_an_unknown_pair():
    q = home_pose()
    with pytest.raises(ValueError, match=r"grasping = 'ad' is invalid"):
        inverse_dynamics(q, np.zeros(9), np.zeros(9), "ad", "tau_e")


def test_inverse_dynamics_rejects_a_state_that_breaks_the_grasp():
    q = home_pose()
    qd = np.zeros(9)
    qd[0] = 0.1  # chassis slides with both grippers pinned
    with pytest.raises(ValueError, match=r"qd violates the grasps of ab"):
        inverse_dynamics(q, qd, np.zeros(9), "ab", "tau_e")
    with pytest.raises(ValueError, match=r"q violates the grasps of ab"):
        inverse_dynamics(q, np.zeros(9), np.zeros(9), "ab", "tau_e",
                         anchors=[0.0, 0.0, 0.5, 0.0])


def test_inverse_dynamics_rejects_a_singular_active_set():
    """With a and b grasping, motor f drives only limb c: passive it leaves the chain over-actuated
    and limb c's swing unactuated."""
    q = home_pose()
    with pytest.raises(SingularActiveSet, match=r"with tau_f passive is singular"):
        inverse_dynamics(q, np.zeros(9), np.zeros(9), "ab", "tau_f")


def test_inverse_dynamics_rejects_non_finite_and_misshapen_input():
    q = home_pose()
    bad = q.copy()
    bad[4] = np.nan
    with pytest.raises(ValueError, match=r"q is not finite in d_b"):
        inverse_dynamics(bad, np.zeros(9), np.zeros(9))
    with pytest.raises(ValueError, match=r"qd has shape \(8,\); expected \(9,\)"):
        inverse_dynamics(q, np.zeros(8), np.zeros(9))
    with pytest.raises(ValueError, match="at most one effort may be passive"):
        inverse_dynamics(q, np.zeros(9), np.zeros(9), "ab", ("tau_d", "tau_e"))


def test_forward_dynamics_at_rest_under_static_efforts_stays_at_rest():
    q = home_pose()
    u = inverse_dynamics(q, np.zeros(9), np.zeros(9), "ab", "tau_e")
    assert np.abs(forward_dynamics(q, np.zeros(9), u, "ab")).max() < 1e-10


def test_model_is_cached_per_parameter_set():
    assert climbot.model_for() is climbot.model_for(Params())
    assert climbot.model_for(Params(robot=RobotParams(m_chassis=5.0))) is not climbot.model_for()
    model = climbot.model_for()
    assert model.inverse_dynamics_function("ba", "tau_e") is \
        model.inverse_dynamics_function("ab", ("tau_e",))


def test_moving_limb_of_each_pair():
    assert [moving_limb(p) for p in PAIRS] == ["c", "a", "b"]


@pytest.mark.parametrize("pair", PAIRS)
def test_partitioned_forward_dynamics_agrees_with_the_kkt_form(model, pair):
    rng = np.random.default_rng(14)
    kkt = model.forward_dynamics_function(pair)
    for passive in PASSIVE_CHOICES[pair]:
        fast = model.forward_dynamics_function(pair, passive)
        q, qd, _, _, _ = random_state(model, pair, rng)
        u, force = rng.normal(size=6) * 20, rng.normal(size=3)
        assert np.allclose(np.asarray(fast(q, qd, u, force)).ravel(),
                           np.asarray(kkt(q, qd, u, force)[0]).ravel(), rtol=1e-9, atol=1e-9)
