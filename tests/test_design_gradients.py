"""The co-design's gradients of the optimal J in the chassis side b and the cylinder
length L1, against central differences of re-solved optima (tests/test_design.py does
L2 and d_max the same way).  Each length moves the masses and inertias through the
density rule, so the gradient passes through it too."""

from dataclasses import replace

import numpy as np
import pytest

from climbot.gait.schedules import PAPER_PASSIVE
from climbot.gait.steps import paper_gait
from climbot.model.dynamics import model_for
from climbot.model.params import Params
from ocp.design import DesignSpace, sensitivities, warm_solver
from ocp.problem import OCPOptions, gait_problem
from ocp.solution import solve

FREE = Params(collision=replace(Params().collision, enabled=False))
GAIT = paper_gait(FREE)
OPTS = OCPOptions(N=8, backend="sx")


@pytest.fixture(scope="module")
def optimum():
    prob = gait_problem(GAIT, 0, 4, OPTS, FREE.collision, free_ends=True)
    res = prob.solve(PAPER_PASSIVE, FREE, GAIT)
    assert res.valid, res.status
    return prob, res, warm_solver(prob.transcription)


@pytest.mark.parametrize("name, step", [("robot.b", 1e-4), ("robot.L1", 1e-4)])
def test_the_gradient_in_a_length_is_the_finite_difference_of_the_optimum(optimum, name,
                                                                           step):
    prob, res, (solver, _stop) = optimum
    space = DesignSpace.parse(name)
    grad = sensitivities(res, prob, space, FREE, FREE)[name]
    base = prob.prepare(PAPER_PASSIVE, FREE, GAIT, res.x, signs_from_start=True)

    def cost(value):
        here = space.apply(FREE, np.array([value]))
        prep = prob.prepare(PAPER_PASSIVE, here, GAIT, res.x, signs_from_start=True)
        bounds = (prep.bounds[0], prep.bounds[1], base.bounds[2], base.bounds[3])
        r = solve(prob.transcription, model_for(here), here.limits, prep.p, bounds,
                  np.clip(res.x, bounds[0], bounds[1]), prep.times, PAPER_PASSIVE,
                  prep.steps, prep.cycles, prep.config, solver=solver,
                  multipliers=(res.lam_x, res.lam_g))
        assert r.valid, r.status
        return r.cost

    v0 = space.values(FREE)[0]
    fd = (cost(v0 + step) - cost(v0 - step)) / (2 * step)
    assert abs(fd) > 0.5  # J moves with the length: the comparison has teeth
    assert grad == pytest.approx(fd, rel=1e-4, abs=1e-6)
