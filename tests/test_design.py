"""Co-design (`climbot design`, ocp.design) and the density rule.

The physics checks: the multipliers' gradient of the optimal J against finite
differences of re-solved optima; the free-ends problem's home poses against
climbot.model.closure's Newton solution; the design's trajectory against MuJoCo; a design
that its fixed-design solve reproduces and that no neighbouring robot beats.  N is
small and the collision model off to keep them fast; the optima there are not the
physical ones, but they are the NLP's.
"""

import json
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from conftest import assert_picture, assert_tables
from climbot.gait.schedules import PAPER_PASSIVE
from climbot.gait.steps import paper_gait
from climbot.model.density import follow_lengths, robot_values
from climbot.model.dynamics import model_for
from climbot.model.params import ROBOT_FIELDS, Params, RobotParams
from climbot.runtime.progress import Progress
from ocp.design import Case, DesignProblem, DesignSpace, sensitivities, warm_solver
from ocp.problem import OCPOptions, gait_problem
from ocp.solution import solve

FREE = Params(collision=replace(Params().collision, enabled=False))
GAIT = paper_gait(FREE)
OPTS = OCPOptions(N=8, backend="sx")
SPACE = DesignSpace.parse("robot.L2,limits.d_max")


def test_density_rule_scales_rods_and_plate_and_agrees_symbolically():
    ref = RobotParams()
    robot = follow_lengths(ref, replace(ref, L2=0.05, b=0.3))
    assert robot.m_piston == pytest.approx(ref.m_piston / 2)
    assert robot.I_piston == pytest.approx(ref.I_piston / 8)
    assert robot.m_chassis == pytest.approx(ref.m_chassis * 1.5 ** 2)
    assert robot.I_chassis == pytest.approx(ref.I_chassis * 1.5 ** 4)
    assert (robot.m_cylinder, robot.I_cylinder) == (ref.m_cylinder, ref.I_cylinder)
    L2, b = ca.SX.sym("L2"), ca.SX.sym("b")
    expr = robot_values(ref, {"L2": L2, "b": b})
    f = ca.Function("f", [L2, b], [ca.vertcat(*[expr[n] for n in ROBOT_FIELDS])])
    assert np.allclose(np.asarray(f(0.05, 0.3)).ravel(), robot.vector(), rtol=1e-14)
    with pytest.raises(ValueError, match="m_piston is set by the density rule"):
        follow_lengths(ref, replace(ref, L2=0.05, m_piston=3.0))


@pytest.mark.parametrize("margin", [0.0, 0.004])
def test_free_ends_problem_is_the_fixed_one_and_its_home_is_closures(margin):
    """Home held by its definition instead of by numbers: the standard optimum is a
    feasible point of the free-ends problem with the same cost, and the free-ends
    optimum's home poses are home_pose's (so it is feasible for the standard one).  With
    a stroke margin, home's jacks are at d_home (d_min + margin) in both, and the
    motion keeps the margin inside both ends of the strokes."""
    from climbot.model.closure import home_pose
    params = replace(FREE, limits=replace(FREE.limits, margin=margin))
    gait = paper_gait(params)
    std = gait_problem(gait, 0, 4, OPTS, params.collision)
    free = gait_problem(gait, 0, 4, OPTS, params.collision, free_ends=True)
    a = std.solve(PAPER_PASSIVE, params, gait)
    assert a.valid
    prep = free.prepare(PAPER_PASSIVE, params, gait, a.x, signs_from_start=True)
    lbx, ubx, lbg, ubg = prep.bounds
    f, g = (np.asarray(v).ravel() for v in free.transcription.nlp_function(a.x, prep.p))
    assert f[0] == pytest.approx(a.cost, abs=1e-12)
    assert max(np.max(lbg - g), np.max(g - ubg), np.max(lbx - a.x), np.max(a.x - ubx)) < 1e-9
    assert len(g) > len(std.transcription.lbg)  # it does hold home by rows of its own
    b = free.solve(PAPER_PASSIVE, params, gait, a.x)
    assert b.valid
    tr = free.transcription
    assert np.allclose(b.x[tr.node_q[0]], home_pose(params), atol=1e-9)
    assert np.allclose(b.x[tr.node_q[tr.n_state - 1]], home_pose(params, lift=gait.rise),
                       atol=1e-9)
    assert np.allclose(b.x[tr.node_q[0]][3:6], params.limits.d_home, atol=1e-12)
    d = np.concatenate([s.q[:, 3:6] for s in b.trajectory.segments])
    assert d.min() >= params.limits.d_min + margin - 1e-9
    assert d.max() <= params.limits.d_max - margin + 1e-9


def reoptimum(prob, res, solver, space, start, value):
    """J* of `prob` (the paper's cycle and schedule) for the robot `start` with the one
    free parameter of `space` at `value`: a warm re-solve from `res` (its motion and
    multipliers, solved for `start`) that keeps `res`'s singularity margins, as a design
    round does."""
    base = prob.prepare(PAPER_PASSIVE, start, GAIT, res.x, signs_from_start=True)
    here = space.apply(start, np.array([value]))
    prep = prob.prepare(PAPER_PASSIVE, here, GAIT, res.x, signs_from_start=True)
    bounds = (prep.bounds[0], prep.bounds[1], base.bounds[2], base.bounds[3])
    r = solve(prob.transcription, model_for(here), here.limits, prep.p, bounds,
              np.clip(res.x, bounds[0], bounds[1]), prep.times, PAPER_PASSIVE, prep.steps,
              prep.cycles, prep.config, solver=solver, multipliers=(res.lam_x, res.lam_g))
    assert r.valid, r.status
    return r.cost


@pytest.fixture(scope="module")
def free_ends_optimum():
    """The cycle's optimum with free end poses, and a warm solver for its re-solves."""
    prob = gait_problem(GAIT, 0, 4, OPTS, FREE.collision, free_ends=True)
    res = prob.solve(PAPER_PASSIVE, FREE, GAIT)
    assert res.valid, res.status
    return prob, res, warm_solver(prob.transcription)  # (solver, the stop IPOPT calls)


@pytest.mark.parametrize("name, step", [("robot.L2", 1e-4), ("limits.d_max", 1e-5),
                                        ("robot.b", 1e-4), ("robot.L1", 1e-4)])
def test_multiplier_gradient_matches_finite_differences_of_the_optimum(free_ends_optimum,
                                                                        name, step):
    """dJ*/d(name) from one solve's multipliers, against the central difference of warm
    re-solves at ± step (the singularity margins held, as within a design round).  Each
    length moves the masses and inertias through the density rule, so its gradient passes
    through that rule too; the stroke d_max binds."""
    prob, res, (solver, _stop) = free_ends_optimum
    space = DesignSpace.parse(name)
    grad = sensitivities(res, prob, space, FREE, FREE)[name]
    v0 = space.values(FREE)[0]
    fd = (reoptimum(prob, res, solver, space, FREE, v0 + step)
          - reoptimum(prob, res, solver, space, FREE, v0 - step)) / (2 * step)
    assert abs(fd) > 0.5, fd  # J moves with the parameter: the comparison has teeth
    assert grad == pytest.approx(fd, rel=1e-4, abs=1e-6)


def test_worst_case_design_over_two_trusses_bounds_every_case():
    """The worst of two trusses' J, minimised: the objective is the worst J, below the
    starting robot's; each case's motion is its own optimum at the design (the ε·mean
    term: without it the case that is not the worst sat 0.26 above its optimum, just
    under the worst), so its fixed-design solve, warm from the design's multipliers over
    the case's share, reproduces it; the weights are the shares, summing to one."""
    from ocp.design.problem import WORST_REGULARIZATION
    cases = []
    for W in (0.38, 0.42):
        params = replace(FREE, truss=replace(FREE.truss, W=W))
        gait = paper_gait(params)
        res = gait_problem(gait, 0, 4, OPTS, params.collision).solve(PAPER_PASSIVE, params,
                                                                     gait)
        cases.append((Case(f"W={W}", params, gait, PAPER_PASSIVE), res))
    space = DesignSpace.parse("robot.L2", "robot.L2=0.07:0.13")
    problem = DesignProblem([c for c, _ in cases], space, OPTS, over="worst")
    result = problem.solve([r.x for _, r in cases], space.values(FREE))
    assert result.valid, result.status
    assert result.objective == pytest.approx(max(result.J), abs=1e-7)
    assert result.objective < max(r.cost for _, r in cases)
    assert all(p.robot.L2 == pytest.approx(result.design["robot.L2"]) for p in result.params)
    # the design is stated to DESIGN_DECIMALS, and so are the robots solved at it
    design = np.array([result.design[n] for n in space.free])
    assert np.array_equal(space.stated(design), design)
    assert all(p.robot.L2 == result.design["robot.L2"] for p in result.params)
    assert sum(result.weights) == pytest.approx(1.0, abs=1e-9)
    assert min(result.weights) >= WORST_REGULARIZATION / 2 / (1 + WORST_REGULARIZATION) * 0.99
    for i, J in enumerate(result.J):
        fixed = problem.solve_fixed(i, result)
        assert fixed.valid, fixed.status
        assert fixed.cost == pytest.approx(J, rel=1e-3)
        # at an optimum, warm: 8 and 1 iterations measured (17 and 3 with the multipliers
        # not divided by the shares, 187 for a case left under the worst without ε)
        assert fixed.iterations <= 12


def test_designs_a_rounding_apart_key_the_same_records():
    """IPOPT's designs of two rounds differ in their last digits (3e-12 m measured): stated,
    they are one robot, so the searches at the design load each other's candidates."""
    from ocp.search import candidate_key
    design = np.array([0.0912345678912, 0.0987654321])
    keys = {candidate_key(SPACE.apply(FREE, SPACE.stated(design + shift)), GAIT, OPTS,
                          (0, 4), PAPER_PASSIVE) for shift in (0.0, 3e-12, -3e-12)}
    assert len(keys) == 1
    further = SPACE.apply(FREE, SPACE.stated(design + 2e-9))
    assert candidate_key(further, GAIT, OPTS, (0, 4), PAPER_PASSIVE) not in keys


@pytest.mark.slow
def test_design_run_is_reproduced_verified_resumed_and_unbeaten(tmp_path, capsys):
    """The command's whole path at N = 8 with a fixed schedule: a design below the
    starting robot's J, reproduced by its fixed-design solve to 1e-6, each gradient
    zero or pointing out of a bound; its files pass MuJoCo's verify with the design's
    twin; a rerun loads the solve; and no robot of a 3 x 2 grid around it, optimised
    from its own motion, beats it.  (The command runs in this process, as `climbot
    design` would run it, so the reruns and the grid reuse the NLPs it built.)"""
    from climbot.cli import main
    from climbot.sim.verify import verify_file
    command = ["design", "--free", "robot.L2,limits.d_max", "--N", "8",
               "--collisions", "off", "--schedule", ",".join(PAPER_PASSIVE), "--out",
               str(tmp_path)]

    def design(*extra):
        code = main(command + list(extra))
        said = capsys.readouterr()
        return code, said.out, said.err

    code, stdout, stderr = design("--fly")
    summary = json.loads((tmp_path / "design.json").read_text())
    assert summary["status"] == "ok"
    # flown on the mismatched MuJoCo plant: the exit code is the flights' verdict
    flights = summary["flight"]
    assert set(flights) == {c["case"] for c in summary["cases"] if c["written"]} != set()
    assert code == (0 if all(f["flies"] for f in flights.values()) else 3), stderr
    for case_name in flights:
        assert f"design/{case_name}: flown on MuJoCo" in stdout
        assert (tmp_path / "design" / case_name / "flight" / "summary.json").is_file()
    assert "| robot.L2 |" in stdout
    assert_picture(tmp_path / "design.png")
    from conftest import check_in_browser  # the design's page and each case's, indexed
    assert check_in_browser(tmp_path) == 1 + len(list(tmp_path.rglob("summary.json")))
    case = summary["cases"][0]
    assert summary["reproduced"] and summary["difference"] <= 1e-6
    assert case["reproduced"] and case["home_difference_m"] < 1e-9
    assert case["design_J"] < case["start_J"]
    assert summary["gradient_ok"] == {"robot.L2": True, "limits.d_max": True}
    traj = tmp_path / "design" / "W=0.4" / "trajectory.csv"
    written = json.loads(traj.with_name("summary.json").read_text())
    assert written["params"]["robot"]["L2"] == pytest.approx(summary["design"]["robot.L2"])
    report = verify_file(traj, plot=False)  # the dynamics: the collision model is off here
    assert report.max_relative < report.tol and report.samples > 0, report
    assert case["written"] and "`design/W=0.4/`: the design's motion" in stdout
    assert assert_tables(tmp_path) >= 4  # design.md's two; the cases' actuators.md
    # a design solve's arrays cut by a kill: set aside, solved again, the same design.
    # The last round's solve is cut; a rerun loads the rounds before it (with a single
    # round there are none, and a plain rerun first shows the loading)
    solves = sorted((tmp_path / "solves").glob("*.npz"), key=lambda p: p.stat().st_mtime_ns)
    if len(solves) == 1:
        code, _, stderr = design()
        assert code == 0 and "design solve loaded" in stderr, stderr
    cut = solves[-1]
    cut.write_bytes(cut.read_bytes()[:200])
    code, _, stderr = design()
    assert code == 0, stderr
    assert len(solves) == 1 or "design solve loaded" in stderr, stderr
    assert f"design solve record {cut.with_suffix('.json')} could not be read" in stderr
    assert cut.with_name(cut.name + ".corrupt").is_file()
    again = json.loads((tmp_path / "design.json").read_text())
    assert again["design"] == pytest.approx(summary["design"], abs=1e-9)
    assert again["cases"][0]["design_J"] == pytest.approx(case["design_J"], abs=1e-8)
    # a sweep's points around it, each optimised as a sweep does, from its own baseline
    design = np.array([summary["design"][n] for n in SPACE.free])
    schedule = tuple(summary["cases"][0]["schedule"])
    prob = gait_problem(GAIT, 0, 4, OPTS, FREE.collision)
    for dL2 in (0.0, 0.01, 0.02):
        for dd in (0.0, -0.01):
            values = np.clip(design + [dL2, dd], SPACE.lower, SPACE.upper)
            r = prob.solve(schedule, SPACE.apply(FREE, values), GAIT)
            assert r.valid, (values, r.status)
            assert r.cost >= case["design_J"] - 1e-6, (values, r.cost)


@pytest.mark.parametrize("args, message", [
    (["--free", "robot.mass"], "is not a design parameter"),
    (["--free", "robot.L2", "--bounds", "robot.L2=0.2"], "write NAME=LOWER:UPPER"),
    (["--free", "robot.L2", "--bounds", "robot.L2=0.2:0.1"], "0 < LOWER < UPPER"),
    (["--free", "robot.L2", "--bounds", "robot.L1=0.05:0.1"], "is not a free parameter"),
    (["--free", "robot.L2", "--bounds", "robot.L2=0.12:0.2"], "lies outside its bounds"),
    (["--free", "limits.d_max", "--objective", "time"], "frees the durations"),
    (["--free", "robot.L2", "--trusses", "Q=1:2:3"], "KEY one of W, h, H"),
    (["--free", "robot.L2", "--W", "0.9"], "unreachable"),
])
def test_bad_design_input_is_one_line_exit_2(tmp_path, capsys, args, message):
    from climbot.cli import main
    code = main(["design", *args, "--out", str(tmp_path / "d")])
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], err
    assert not (tmp_path / "d").exists()


def test_sweep_masses_follow_the_lengths(tmp_path):
    from climbot.scenario import Scenario
    from ocp.sweep import SweepOptions, run_sweep
    opts = SweepOptions(OCPOptions(N=6), schedules="paper", masses="follow")
    base = Scenario().with_values({"collision.enabled": False})
    records = run_sweep(base, {"robot.L2": [0.08]}, opts, tmp_path, progress=None).records
    assert records[0]["status"] == "ok", records[0]
    written = json.loads((tmp_path / "points" / records[0]["key"] / "summary.json")
                         .read_text())
    assert written["params"]["robot"]["m_piston"] == pytest.approx(2.0 * 0.08 / 0.1)
    assert written["params"]["robot"]["I_piston"] == pytest.approx(0.0016 * 0.8 ** 3)


def test_a_designed_stroke_keeps_the_margin_below_its_stop():
    """limits.d_max free with a 4 mm margin: J falls as the stroke grows, so the jacks ride
    the design's stroke row, which stops them the margin short of the designed d_max
    (not at it)."""
    margin = 0.004
    params = replace(FREE, limits=replace(FREE.limits, margin=margin))
    gait = paper_gait(params)
    res = gait_problem(gait, 0, 4, OPTS, params.collision).solve(PAPER_PASSIVE, params, gait)
    assert res.valid, res.status
    space = DesignSpace.parse("limits.d_max", "limits.d_max=0.09:0.11")
    problem = DesignProblem([Case("margin", params, gait, PAPER_PASSIVE)], space, OPTS)
    result = problem.solve([res.x], space.values(params))
    assert result.valid, result.status
    d_max = result.design["limits.d_max"]
    assert result.params[0].limits.d_max == pytest.approx(d_max)
    d = np.concatenate([s.q[:, 3:6] for s in result.trajectories[0].segments])
    assert d.max() == pytest.approx(d_max - margin, abs=1e-7)
    assert d.min() >= params.limits.d_min + margin - 1e-9


@pytest.mark.parametrize("coarse, resolved, counts", [
    (4.150, 4.168, False),  # cheaper on the coarse mesh, dearer resolved (as measured)
    (4.150, 4.140, True),   # cheaper both ways
    (4.154, None, False),   # not cheaper on the coarse mesh: never resolved
    (4.150, "unresolved", False),
    (4.150, "crossing", False),
])
def test_a_better_motion_counts_only_resolved(monkeypatch, coarse, resolved, counts):
    """The design's check starts another round only from a motion whose *resolved* J is
    below the design's resolved J: a motion cheaper on the coarse mesh that resolution
    makes dearer (round 2 at the default margin: 0.003 below on N = 40, 0.018 above
    resolved) does not count, nor one that does not resolve or whose limbs cross."""
    from ocp.design import study
    calls = []

    class Clear:
        def crossing(self):
            return resolved == "crossing"

    class Motion:
        cost = resolved if isinstance(resolved, float) else coarse

    def resolved_motion(res, here, case, schedule, opts, out, say, clear=None):
        calls.append(schedule)
        return Motion(), {"resolved": resolved != "unresolved"}, Clear(), None

    monkeypatch.setattr(study, "_resolved_motion", resolved_motion)
    other = (coarse, ("tau_d",) * 5, object(), "search")
    said = []
    J, better = study._better_motion(other, 4.1540, 4.154232, Params(), None, OPTS, None,
                                     said.append)  # Params(): the collision model on
    assert better is counts
    assert calls == ([] if resolved is None else [("tau_d",) * 5])
    assert J == (coarse if resolved is None else
                 resolved if isinstance(resolved, float) else float("inf"))


def test_the_design_starts_from_the_searchs_own_solution(tmp_path, monkeypatch):
    """The start phase takes the chosen schedule's decision vector from the search
    (`SearchResult.xs`) instead of solving it again: with the re-solve made to fail, it
    still returns a start whose f is the J of the search's record of that schedule (the
    coarse optimum, which the old re-solve reproduced; the starting J it reports is the
    written motion's, refined)."""
    from ocp.search import run_search
    from climbot.runtime.progress import Progress
    from ocp.design import study

    def no_solve(*args, **kw):
        raise AssertionError("the start phase solved its schedule again")
    monkeypatch.setattr(study, "gait_problem", no_solve)
    cases, starts, start_J = study._starts([("W=0.4", FREE, GAIT)], OPTS, tmp_path,
                                           PAPER_PASSIVE, 1, Progress(None))
    assert cases[0].schedule == PAPER_PASSIVE and np.isfinite(start_J[0])
    monkeypatch.undo()
    found = run_search(FREE, GAIT, OPTS, (0, 4), tmp_path / "start" / "W=0.4" / "candidates",
                       fixed=PAPER_PASSIVE, progress=None)
    assert found.solves == 0 and found.best["valid"]  # loaded: the record the start used
    prob = gait_problem(GAIT, 0, 4, OPTS, FREE.collision)
    f, _ = prob.transcription.nlp_function(starts[0], prob.p(FREE, GAIT))
    assert float(f) == pytest.approx(found.best["J"], rel=1e-12)


@pytest.mark.parametrize("above", [1e-5, -1e-2])
def test_the_check_solves_the_searchs_best_only_when_it_is_cheaper(tmp_path, monkeypatch,
                                                                    above):
    """The check at the design reads the search's best by its J alone unless it is cheaper
    than the fixed-design solve on the coarse mesh by BETTER_TOL: only then is that
    schedule solved (from its own optimum) to be resolved and compared.  IPOPT's restart
    from the design's motion is solved either way."""
    from types import SimpleNamespace
    from ocp.design import study
    res = gait_problem(GAIT, 0, 4, OPTS, FREE.collision).solve(PAPER_PASSIVE, FREE, GAIT)
    space = DesignSpace.parse("robot.L2", "robot.L2=0.07:0.13")
    problem = DesignProblem([Case("W=0.4", FREE, GAIT, PAPER_PASSIVE)], space, OPTS)
    result = problem.solve([res.x], space.values(FREE))
    assert result.valid, result.status
    other = ("tau_d",) + PAPER_PASSIVE[1:]
    assert other != PAPER_PASSIVE
    fixed_J = problem.solve_fixed(0, result).cost
    best = {"J": fixed_J * (1 + above), "schedule": list(other), "valid": True}
    monkeypatch.setattr(study, "run_search", lambda *a, **k: SimpleNamespace(
        best=best, xs={other: result.x[0]}, seed_x=None))
    solved = []

    def gait_problem_spy(*args, **kw):
        real = gait_problem(*args, **kw)

        def solve(schedule, *rest, **kws):
            solved.append(tuple(schedule))
            if tuple(schedule) == PAPER_PASSIVE:
                return real.solve(schedule, *rest, **kws)
            return SimpleNamespace(valid=False)  # a failed solve: nothing to resolve
        return SimpleNamespace(solve=solve)

    monkeypatch.setattr(study, "gait_problem", gait_problem_spy)
    monkeypatch.setattr(study, "_resolved_motion", lambda res, *a: (
        res, {"resolved": True}, a[-1], None))
    monkeypatch.setattr(study, "_write_case", lambda *a, **k: None)
    check, = study._check(problem, result, tmp_path, 1, Progress(None))
    cheaper = above < 0
    assert study._cheaper_coarse(best["J"], fixed_J) is cheaper
    assert solved == ([other] if cheaper else []) + [PAPER_PASSIVE]
    assert check["research_J"] == best["J"]
    assert check["better_motion"] is False
