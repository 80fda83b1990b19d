"""The closed chain: closed form (paper Eq. 1-2, generalised) against Newton."""

import dataclasses

import numpy as np
import pytest
from conftest import random_configuration
from hypothesis import given, settings
from hypothesis import strategies as st

from climbot import home_pose
from climbot.model.closure import (UnreachableError, close_chain_closed_form, close_chain_newton,
                                   dependent_indices, home_anchors, paper_coordinates)
from climbot.model.dynamics import PAIRS, SingularActiveSet
from climbot.model.kinematics import jack_index, motor_index
from climbot.model.params import Limits, Params, Truss
from climbot.runtime.errors import InputError

PAPER = Params(limits=Limits(margin=0.0))
"""The paper's robot: no stroke margin, so home has its jacks at d = 0 (Eq. 28)."""


@pytest.mark.parametrize("pair", PAIRS)
def test_closure_residual_and_newton_agreement_over_random_poses(model, pair):
    rng = np.random.default_rng(2024)
    grasp = model.grasp(pair)
    worst = 0.0
    for _ in range(40):
        q, anchors, passive = random_configuration(model, pair, rng)
        residual = np.abs(np.asarray(grasp.constraint(q, anchors))).max()
        worst = max(worst, residual)
        guess = q.copy()
        guess[[0, 1, 2]] += rng.uniform(-0.01, 0.01, 3)
        q_newton = close_chain_newton(model, pair, anchors, guess, passive)
        assert np.allclose(q_newton, q, atol=1e-10)
    assert worst < 1e-10


@pytest.mark.parametrize("pair", PAIRS)
def test_closed_form_keeps_the_active_coordinates(model, pair):
    rng = np.random.default_rng(3)
    q, anchors, passive = random_configuration(model, pair, rng)
    trial = q.copy()
    trial[3:6] += 0.004
    out = close_chain_closed_form(model, pair, anchors, trial, passive)
    active = model.independent_indices(passive)
    assert np.array_equal(out[active], trial[active])


def test_branch_follows_the_reference_configuration(model):
    """The ± branch of Eq. 2 is chosen by continuity: the mirrored pose is not returned."""
    q = home_pose()
    anchors = home_anchors(Truss())
    trial = q.copy()
    trial[3] += 0.01
    out = close_chain_closed_form(model, "ab", anchors, trial, "tau_e")
    assert abs(out[1] - q[1]) < 0.02 and out[1] > 0


def test_unreachable_geometry_names_limbs_and_spacing(model):
    q = home_pose(PAPER)
    far = np.array([0.0, 0.0, 0.9, 0.0])
    with pytest.raises(UnreachableError,
                       match=r"limb b of length 0\.2000 m .* spacing of 0\.9000 m"):
        close_chain_closed_form(model, "ab", far, q, "tau_e")


def test_newton_reports_non_convergence(model):
    q = home_pose()
    with pytest.raises(UnreachableError, match="did not converge"):
        close_chain_newton(model, "ab", np.array([0.0, 0.0, 2.0, 0.0]), q, "tau_e")


def test_closed_form_rejects_a_passive_jack(model):
    with pytest.raises(ValueError, match="use close_chain_newton"):
        close_chain_closed_form(model, "ab", home_anchors(Truss()), home_pose(), "F_a")


def test_the_other_branch_is_returned_for_a_reference_on_its_side(model):
    """With a reference whose chassis lies below the anchors' line, the closed form picks
    Eq. 2's other root: the chassis below, the grasps still exact."""
    q = home_pose()
    anchors = home_anchors(Truss())
    below = q.copy()
    below[1] = -q[1]
    out = close_chain_closed_form(model, "ab", anchors, below, "tau_e")
    assert out[1] < 0
    grip = np.asarray(model.grippers(out))
    assert np.allclose(grip[:, :2].T.ravel(), anchors, atol=1e-12)


def test_coinciding_anchors_are_unreachable(model):
    with pytest.raises(UnreachableError, match="coincide"):
        close_chain_closed_form(model, "ab", np.zeros(4), home_pose(), "tau_e")


def test_the_chain_takes_exactly_one_passive_effort_and_four_unknowns(model):
    with pytest.raises(InputError, match="exactly one passive effort"):
        dependent_indices(())
    with pytest.raises(InputError, match="at most one effort may be passive"):
        dependent_indices(("tau_d", "tau_e"))
    anchors = home_anchors(Truss())
    with pytest.raises(ValueError, match="exactly four coordinates"):
        close_chain_newton(model, "ab", anchors, home_pose(), unknowns=[0, 1, 2, 6, 7])
    off = home_pose()
    off[0] += 0.01  # a residual, so Newton needs its Jacobian: singular in a repeated column
    with pytest.raises(SingularActiveSet, match="singular"):
        close_chain_newton(model, "ab", anchors, off, unknowns=[0, 1, 7, 7])


def test_home_pose_names_the_spacings_it_can_span():
    """Retracted limbs of L1 + L2 = 0.2 m and b = 0.2 m span W in (0, 0.6) m; at home
    with a 3 mm margin they are 0.203 m long and span (0, 0.606) m."""
    with pytest.raises(UnreachableError, match=r"W must lie in \(0\.0000, 0\.6000\) m"):
        home_pose(dataclasses.replace(PAPER, truss=Truss(W=1.0)))
    with pytest.raises(UnreachableError, match=r"W must lie in \(0\.0000, 0\.6060\) m"):
        home_pose(Params(limits=Limits(margin=0.003), truss=Truss(W=1.0)))
    wide = Params(robot=dataclasses.replace(Params().robot, b=0.9), limits=PAPER.limits)
    with pytest.raises(UnreachableError, match=r"W must lie in \(0\.5000, 1\.3000\) m"):
        home_pose(dataclasses.replace(wide, truss=Truss(W=0.4)))


def test_paper_coordinates_are_the_named_joints():
    q = np.arange(1.0, 10.0) / 10
    d1, d2, gamma, theta3, d3 = paper_coordinates(q)
    assert (d1, d2, d3) == (q[jack_index("a")], q[jack_index("b")], q[jack_index("c")])
    assert gamma == pytest.approx(2 * np.pi - q[motor_index("a")])
    assert theta3 == pytest.approx(q[2] + q[motor_index("c")])


def test_paper_coordinates_at_the_initial_state_of_eq_28():
    d1, d2, gamma, theta3, d3 = paper_coordinates(home_pose(PAPER))
    assert (d1, d2, d3) == (0.0, 0.0, 0.0)
    assert np.isclose(gamma, 2 * np.pi / 3) and np.isclose(theta3, np.pi / 2)




@settings(max_examples=40, deadline=None)
@given(d=st.lists(st.floats(0.0, 0.1), min_size=3, max_size=3),
       dphi=st.lists(st.floats(-0.3, 0.3), min_size=2, max_size=2),
       passive=st.sampled_from(["tau_d", "tau_e"]))
def test_closed_form_and_newton_agree_for_any_active_joints_near_home(model, d, dphi, passive):
    """Property: wherever the closed form finds a pose, Newton from it stays there and
    the grasps close to 1e-10; where it finds none, it says so with UnreachableError."""
    anchors = home_anchors(Truss())
    trial = home_pose()
    trial[3:6] = d
    active_motor = 6 if passive == "tau_e" else 7
    trial[active_motor] += dphi[0]
    trial[8] += dphi[1]
    try:
        q = close_chain_closed_form(model, "ab", anchors, trial, passive)
    except UnreachableError:
        return
    assert np.abs(np.asarray(model.grasp("ab").constraint(q, anchors))).max() < 1e-10
    assert np.allclose(close_chain_newton(model, "ab", anchors, q, passive), q, atol=1e-12)
