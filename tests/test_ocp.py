"""Optimal control: constraints hold, physics is exact at the points, the grid converges."""

import dataclasses

import numpy as np
import pytest

import climbot
from climbot.gait.schedules import check_schedule, schedules_for
from climbot.gait.steps import paper_gait
from climbot.model.dynamics import model_for
from climbot.model.kinematics import EFFORTS
from climbot.model.params import CollisionModel, Params
from climbot.model.trajectory import trajectory_effort
from climbot.sim.baseline import BaselineOptions, plan_baseline
from ocp import transcription as collocation
from ocp.problem import GaitProblem, OCPOptions, approach_angle, gait_problem
from ocp.search import run_search

PARAMS = Params()
GAIT = paper_gait(PARAMS)
OFF = CollisionModel(enabled=False)


def problem_for(steps, opts, collision=PARAMS.collision, gait=GAIT):
    return gait_problem(gait, steps[0] - 1, steps[-1] - 1, opts, collision)


def site(limb, step):
    """Where gripper `limb` is held at the start of (1-based) `step` of the paper's gait."""
    return np.array(dict(GAIT.steps[step - 1].holds)[limb].position(PARAMS.truss))


@pytest.fixture(scope="module")
def step1():
    """Step 1 at N = 40.  (At N <= 20 spurious optima with the chassis flipped appear.)"""
    problem = problem_for((1,), OCPOptions(N=40))
    return problem, problem.solve(("tau_e",), PARAMS, GAIT)


def test_step_solution_is_valid_and_beats_both_baselines(step1):
    _, res = step1
    assert res.valid, res.status
    eff = trajectory_effort(res.trajectory)
    for variant in ("literal", "consistent"):
        base = trajectory_effort(plan_baseline(PARAMS, BaselineOptions(variant)))
        assert eff["J"] < base["steps"][0]["J"]


def test_the_j_reported_is_the_j_minimised_and_the_trapezoid_checks_it(step1):
    """The J that every summary reports is the one the NLP minimises (Simpson's rule with
    the interval midpoints), to round-off.  The trapezoid over the same samples, kept as
    a check, differs from it by its own error on this grid, 1.6e-4 of J as measured at
    N = 40: within 1e-3.  An objective that the NLP scales, drops a term of, or
    integrates wrongly fails here."""
    _, res = step1
    step = trajectory_effort(res.trajectory)["steps"][0]
    assert res.cost == pytest.approx(step["J"], rel=1e-9)
    assert step["J_trapezoid"] == pytest.approx(step["J"], rel=1e-3)
    assert step["J_trapezoid"] != pytest.approx(step["J"], rel=1e-6)  # two rules, not one


def test_step_solution_respects_grasps_target_limits_and_passive(step1):
    problem, res = step1
    model = model_for(PARAMS)
    seg = res.trajectory.segments[0]
    grip = np.array([np.asarray(model.grippers(q)) for q in seg.q])
    assert np.abs(grip[:, :, 0] - [0.0, 0.0]).max() < 1e-9
    assert np.abs(grip[:, :, 1] - [PARAMS.truss.W, 0.0]).max() < 1e-9
    assert np.abs(grip[-1, :, 2] - [PARAMS.truss.W, PARAMS.truss.H]).max() < 1e-9
    assert seg.q[-1, 2] + seg.q[-1, 8] == pytest.approx(approach_angle(PARAMS, GAIT), abs=1e-9)
    assert np.all(seg.qd[0] == 0) and np.all(seg.qd[-1] == 0)
    lim = PARAMS.limits
    assert seg.q[:, 3:6].min() >= lim.d_min - 1e-9 and seg.q[:, 3:6].max() <= lim.d_max + 1e-9
    for i, limb in enumerate("abc"):
        lo, hi = lim.motor_range(limb)
        assert lo - 1e-9 <= seg.q[:, 6 + i].min() and seg.q[:, 6 + i].max() <= hi + 1e-9
    assert np.all(seg.u[:, EFFORTS.index("tau_e")] == 0.0)


def test_a_tighter_effort_limit_and_singularity_margin_bind_and_hold(step1):
    """Step 1's optimum pushes jack b to 115 N and keeps det A[:, (x, y, psi, phi_d)] above
    0.955 of its start value (with the default 3 mm stroke margin).  With the jacks limited
    to 100 N and the margin raised to 0.98, the new optimum presses on both bounds and
    passes neither, at every sample (midpoints included); it costs more than the free
    optimum."""
    from ocp.transcription import chain_dets
    _, free = step1
    seg = free.trajectory.segments[0]
    limit, frac = 100.0, 0.98
    model = model_for(PARAMS)

    def det_ratio(s):
        d = np.abs([np.asarray(chain_dets(model, s.grasping)(q)).ravel() for q in s.q])
        return (d / d[0]).min(axis=0)

    assert np.abs(seg.u[:, :3]).max() > 1.05 * limit and det_ratio(seg)[0] < frac - 0.02
    params = dataclasses.replace(PARAMS, limits=dataclasses.replace(PARAMS.limits,
                                                                    jack_force_max=limit))
    res = problem_for((1,), OCPOptions(N=40, singularity_margin=frac)).solve(
        ("tau_e",), params, GAIT)
    assert res.valid, res.status
    tight = res.trajectory.segments[0]
    peak = np.abs(tight.u[:, :3]).max()
    assert limit - 1e-3 < peak <= limit + 1e-6
    ratio = det_ratio(tight)
    assert ratio.min() >= frac - 1e-7 and ratio[0] < frac + 1e-4
    assert res.cost > free.cost


def test_efforts_are_the_inverse_dynamics_of_the_states(step1):
    _, res = step1
    seg = res.trajectory.segments[0]
    for k in range(0, len(seg.t), 7):
        u = climbot.inverse_dynamics(seg.q[k], seg.qd[k], seg.qdd[k], "ab", "tau_e")
        assert np.allclose(u, seg.u[k], atol=1e-6 * np.abs(seg.u).max())


def _interval_replay_error(problem, seg, N):
    """Integrate each interval from its node with the HS-interpolated efforts (RK4)."""
    fd = model_for(PARAMS).forward_dynamics_function(seg.grasping)
    worst = 0.0
    for i in range(N):
        t0, h = seg.t[2 * i], seg.t[2 * i + 2] - seg.t[2 * i]
        u0, um, u1 = seg.u[2 * i], seg.u[2 * i + 1], seg.u[2 * i + 2]

        def f(x, t):
            s = (t - t0) / h
            u = u0 * (1 - s) * (1 - 2 * s) + um * 4 * s * (1 - s) + u1 * s * (2 * s - 1)
            return np.concatenate([x[9:], np.asarray(fd(x[:9], x[9:], u, np.zeros(3))[0])
                                   .ravel()])

        x, t, n = np.concatenate([seg.q[2 * i], seg.qd[2 * i]]), t0, 20
        for _ in range(n):
            dt = h / n
            k1 = f(x, t)
            k2 = f(x + dt / 2 * k1, t + dt / 2)
            k3 = f(x + dt / 2 * k2, t + dt / 2)
            k4 = f(x + dt * k3, t + dt)
            x, t = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), t + dt
        worst = max(worst, float(np.abs(x[:9] - seg.q[2 * i + 2]).max()))
    return worst


def test_grid_refinement_converges_in_j_and_at_fifth_order_locally(step1):
    """J converges at the scheme's order: from N = 40 to 80 it changes by less than an
    eighth of its change from 20 to 40 (a sixteenth measured, 0.969185, 0.970391,
    0.970463), and by < 1e-4 of itself; the efforts replayed through climbot's forward
    dynamics reproduce each interval, with an error shrinking at HS's fifth order."""
    fine_problem, fine = step1
    coarse_problem = problem_for((1,), OCPOptions(N=20))
    coarse = coarse_problem.solve(("tau_e",), PARAMS, GAIT)
    finer = problem_for((1,), OCPOptions(N=80)).solve(("tau_e",), PARAMS, GAIT)
    assert coarse.valid and finer.valid
    assert abs(finer.cost - fine.cost) < abs(fine.cost - coarse.cost) / 8
    assert abs(finer.cost - fine.cost) / fine.cost < 1e-4
    e20 = _interval_replay_error(coarse_problem, coarse.trajectory.segments[0], 20)
    e40 = _interval_replay_error(fine_problem, fine.trajectory.segments[0], 40)
    assert e40 < 1e-4
    assert e20 / e40 > 16  # order >= 4 in the step size


def test_sx_and_mx_backends_build_the_same_nlp():
    sx = problem_for((1,), OCPOptions(N=20, backend="sx")).solve(("tau_e",), PARAMS, GAIT)
    mx = GaitProblem(GAIT, 0, 0, OCPOptions(N=20, backend="mx"), PARAMS.collision).solve(
        ("tau_e",), PARAMS, GAIT)
    assert sx.valid and mx.valid
    assert mx.cost == pytest.approx(sx.cost, rel=1e-7)
    assert np.allclose(mx.x, sx.x, atol=1e-6)


@pytest.mark.slow
def test_the_compiled_backend_solves_the_same_nlp(monkeypatch, tmp_path):
    """The MX graph's generated C, compiled with gcc, gives the SX backend's solution.
    gcc is run with its collector's memory settings, which the cache key leaves out."""
    monkeypatch.setenv("CLIMBOT_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", "gcc")
    sx = problem_for((1,), OCPOptions(N=10, backend="sx")).solve(("tau_e",), PARAMS, GAIT)
    commands = []
    run = collocation.subprocess.run
    monkeypatch.setattr(collocation.subprocess, "run",
                        lambda cmd, **kw: commands.append(cmd) or run(cmd, **kw))
    compiled = GaitProblem(GAIT, 0, 0, OCPOptions(N=10, backend="compiled"),
                           PARAMS.collision)
    res = compiled.solve(("tau_e",), PARAMS, GAIT)
    monkeypatch.setattr(collocation.subprocess, "run", run)
    assert list((tmp_path / "nlp").glob("nlp_*.so"))  # it really was compiled
    (gcc,) = [cmd for cmd in commands if cmd[0] == "gcc"]
    assert " ".join(collocation.GCC_MEMORY_FLAGS) in " ".join(gcc)
    assert sx.valid and res.valid
    assert res.cost == pytest.approx(sx.cost, rel=1e-7)
    # the same motion; the separating lines of limbs far apart are free within the gap,
    # so the two solves may leave them anywhere there
    for a, b in zip(res.trajectory.segments, sx.trajectory.segments):
        for name in ("q", "qd", "qdd", "u"):
            scale = max(1.0, np.abs(getattr(b, name)).max())
            assert np.abs(getattr(a, name) - getattr(b, name)).max() <= 1e-5 * scale, name
    assert res.solver.backend == "compiled"

    def no_compiling(*args):
        raise AssertionError("the same structure was compiled twice")

    monkeypatch.setattr(collocation, "_compile_nlp", no_compiling)
    again = GaitProblem(GAIT, 0, 0, OCPOptions(N=10, backend="compiled"), PARAMS.collision)
    assert again.transcription.library == compiled.transcription.library
    assert np.array_equal(again.solve(("tau_e",), PARAMS, GAIT).x, res.x)


def test_the_reduced_form_has_half_the_variables_and_the_same_solution():
    """Eliminating the dependent velocities, accelerations and the reactions through the
    grasps, and the midpoints' independent states through the interpolant, is exact."""
    opts = dict(N=10, backend="sx")
    sep = GaitProblem(GAIT, 0, 0, OCPOptions(**opts, form="separated"), PARAMS.collision)
    red = GaitProblem(GAIT, 0, 0, OCPOptions(**opts, form="reduced"), PARAMS.collision)

    def motion_variables(tr):  # all but the separating lines, which both forms share
        rows, cols = tr.blocks.shapes["L"]
        return tr.nx - rows * cols

    assert motion_variables(red.transcription) < 0.6 * motion_variables(sep.transcription)
    a = sep.solve(("tau_e",), PARAMS, GAIT)
    assert a.valid

    def written_in(src, dst, x):  # one form's decision vector in the other's variables
        q, v, acc, w, r = src.transcription.unpack(x, src.p(PARAMS, GAIT))[0]
        out = dst.transcription.pack([q], [v], [acc], [w], [r])
        for s_src, s_dst in zip(src.transcription.lines, dst.transcription.lines):
            out[s_dst] = x[s_src]
        return out

    # the separated optimum, written in the reduced variables, starts the reduced solve
    b = red.solve(("tau_e",), PARAMS, GAIT, x0=written_in(sep, red, a.x))
    assert b.valid
    # From there the reduced solve may settle in a better local optimum (with the speed
    # limits binding at N = 10 it does: 0.906 against 0.917); written back in the
    # separated variables, that one is the separated form's optimum too.
    assert b.cost <= a.cost * (1 + 1e-7)
    c = sep.solve(("tau_e",), PARAMS, GAIT, x0=written_in(red, sep, b.x))
    assert c.valid
    assert c.cost == pytest.approx(b.cost, rel=1e-7)
    sa, sb = c.trajectory.segments[0], b.trajectory.segments[0]
    # The same motion to the solver's tolerance, relative to each quantity's scale. J
    # agrees to 1e-7, but the optimum is flat in some directions, and the re-solve moves
    # along them: by 1.3e-5 of qdd's scale with MUMPS's AMD ordering (ocp.solver), by 6e-8
    # with its automatic one. A wrong elimination moves them by percent.
    for name in ("q", "qd", "qdd", "u"):
        scale = np.abs(getattr(sb, name)).max()
        diff = np.abs(getattr(sa, name) - getattr(sb, name)).max()
        assert diff <= 5e-5 * max(1.0, scale), (name, diff, scale)


def test_the_neighbourhood_starts_from_the_reference_schedule_if_the_relaxation_fails(
        tmp_path, monkeypatch):
    from ocp.search import Search
    solve = Search.solve_relaxation

    def failing(self, need_x):
        record = dict(solve(self, need_x), valid=False, status="Infeasible_Problem_Detected")
        self.relaxation, self.x_relax = record, None
        return record

    monkeypatch.setattr(Search, "solve_relaxation", failing)
    found = run_search(PARAMS, GAIT, OCPOptions(N=10, backend="sx"), (1, 1), tmp_path,
                       progress=None)
    labels = [c["label"] for c in found.candidates]
    assert labels[0] == GAIT.steps[1].passive  # the reference, not a rounding
    assert sorted(labels) == ["tau_e", "tau_f"]
    assert found.best["valid"]
    assert found.best["J"] == min(c["J"] for c in found.candidates if c["valid"])


def test_a_bad_backend_is_one_line_and_exit_2(monkeypatch, tmp_path, capsys):
    from climbot.cli import main
    monkeypatch.setenv("CLIMBOT_BACKEND", "fortran")
    assert main(["optimise", "--step", "1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'fortran' is invalid" in err[0] and "compiled" in err[0]
    assert not list(tmp_path.iterdir())


def test_solver_statistics_are_normalised(step1):
    _, res = step1
    stats = res.stats()["solver"]
    assert stats["solver"] == "ipopt" and stats["linear_solver"] == "mumps"
    assert stats["status"] == res.status and stats["iterations"] == res.iterations
    assert 0.0 < stats["function_time_s"] <= stats["solve_time_s"]
    assert set(stats["versions"]) == {"casadi", "ipopt", "mumps"}
    assert stats["versions"]["ipopt"].count(".") == 2


def test_all_active_is_a_lower_bound_for_each_passive_choice(step1):
    """Each candidate's optimum is feasible for the relaxation, which descends from it.

    (From the baseline guess, this one step with its fixed approach angle is degenerate
    for the relaxation: IPOPT can stall where both grasping jacks reach zero stroke.)"""
    problem, res = step1
    others = [problem.solve((c,), PARAMS, GAIT) for c in ("tau_d", "F_a", "F_b")]
    for r in [res, *others]:
        assert r.valid
        relaxed = problem.solve(("",), PARAMS, GAIT, x0=r.x)
        assert relaxed.valid
        assert relaxed.cost <= r.cost + 1e-7


def test_solves_are_deterministic(step1):
    problem, res = step1
    again = problem.solve(("tau_e",), PARAMS, GAIT)
    assert np.array_equal(again.x, res.x)


def test_a_failed_solve_is_recorded_not_passed_off(tmp_path):
    opts = OCPOptions(N=20, ipopt=(("ipopt.max_iter", 3),))
    found = run_search(PARAMS, GAIT, opts, (0, 0), tmp_path, fixed=("tau_e",), progress=None)
    assert found.best is None and found.best_trajectory is None
    for record in found.candidates:
        assert record["status"] == "Maximum_Iterations_Exceeded"
        assert record["valid"] is False and record["constraint_violation"] > 0


def test_the_rounding_and_its_flips_are_one_batch(tmp_path):
    """The neighbourhood search sends the rounded relaxation and its one-step flips out
    together (round 1 solves them whatever the rounding gives): one batch of both, and
    no later batch of round 1's flips."""
    import io
    stream = io.StringIO()
    found = run_search(PARAMS, GAIT, OCPOptions(N=10, backend="sx"), (1, 1), tmp_path,
                       progress=stream)
    said = stream.getvalue()
    assert len(found.candidates) == 2 and found.solves == 3  # with the relaxation
    assert said.count("(the starting schedule and its one-step flips)") == 2, said
    assert "search round 1: one-step flips" not in said, said


def test_search_resumes_from_its_records(tmp_path):
    opts = OCPOptions(N=40)
    first = run_search(PARAMS, GAIT, opts, (0, 0), tmp_path, fixed=("tau_e",), progress=None)
    assert first.best["valid"] and first.solves == 1
    files = sorted(p.name for p in tmp_path.iterdir())
    assert len(files) == 2  # one record and its trajectory arrays
    second = run_search(PARAMS, GAIT, opts, (0, 0), tmp_path, fixed=("tau_e",), progress=None)
    assert second.solves == 0 and second.loaded == 1
    # the candidate's decision vector comes back, solved or loaded: its own optimum
    x = first.xs[("tau_e",)]
    assert np.array_equal(second.xs[("tau_e",)], x)
    prob = gait_problem(GAIT, 0, 0, opts, PARAMS.collision)
    f, _ = prob.transcription.nlp_function(x, prob.p(PARAMS, GAIT))
    assert float(f) == pytest.approx(first.best["J"], rel=1e-12)
    for suffix, cut in ((".npz", 100), (".json", 40)):  # truncated by a crash or a full disk
        path = next(tmp_path.glob(f"*{suffix}"))
        path.write_bytes(path.read_bytes()[:cut])
        stream = __import__("io").StringIO()
        third = run_search(PARAMS, GAIT, opts, (0, 0), tmp_path, fixed=("tau_e",),
                           progress=stream)
        assert f"record {path.with_suffix('.json')} could not be read" in stream.getvalue()
        assert path.with_name(path.name + ".corrupt").is_file()
        assert third.solves == 1 and third.best["J"] == first.best["J"]
    assert second.best == first.best  # loaded, same solve time and all
    assert np.array_equal(second.best_trajectory.segments[0].u,
                          first.best_trajectory.segments[0].u)


def test_bad_choices_get_clear_errors():
    with pytest.raises(ValueError, match=r"N = 1 is invalid"):
        OCPOptions(N=1)
    with pytest.raises(ValueError, match=r"design_space = 'huge' is invalid"):
        OCPOptions(design_space="huge")
    with pytest.raises(ValueError, match=r"step 1: passive 'tau_f' is not a candidate of the "
                                         r"extended design space for the grasping limbs ab; "
                                         r"choose from tau_d, tau_e, F_a, F_b, none$"):
        check_schedule(GAIT, (0, 0), ("tau_f",), "extended")
    with pytest.raises(ValueError, match=r"step 1: passive 'F_a' is not a candidate of the paper "
                                         r"design space .* choose from tau_d, tau_e "
                                         r"\(--design-space extended adds F_a, F_b, none\)"):
        check_schedule(GAIT, (0, 0), ("F_a",), "paper")
    assert check_schedule(GAIT, (0, 0), ("none",), "extended") == ("",)
    with pytest.raises(ValueError, match=r"has 2 entries: give one per step \(5\)"):
        check_schedule(GAIT, (0, 4), ("tau_e", "tau_f"), "paper")
    problem = problem_for((1,), OCPOptions(N=40))
    with pytest.raises(ValueError, match=r"step 1: passive = 'tau_x' is not an actuator"):
        problem.solve(("tau_x",), PARAMS, GAIT)


def test_schedules_in_the_paper_space_are_the_32_combinations():
    schedules = schedules_for(GAIT, (0, 4), "paper")
    assert len(schedules) == 32 and len(set(schedules)) == 32
    assert ("tau_e", "tau_f", "tau_f", "tau_e", "tau_e") in schedules


def test_cycle_closes_at_the_raised_home_pose_at_rest_between_steps():
    problem = problem_for((1, 2, 3, 4, 5), OCPOptions(N=20))
    res = problem.solve(("tau_e", "tau_f", "tau_f", "tau_e", "tau_e"), PARAMS, GAIT)
    assert res.valid, res.status
    segs = res.trajectory.segments
    model = model_for(PARAMS)
    assert np.array_equal(segs[0].q[0], climbot.home_pose(PARAMS))
    assert np.allclose(segs[-1].q[-1], climbot.home_pose(PARAMS, lift=PARAMS.truss.h),
                       atol=1e-12)
    for before, after in zip(segs, segs[1:]):
        assert np.array_equal(before.q[-1], after.q[0])
        assert np.all(before.qd[-1] == 0) and np.all(after.qd[0] == 0)
    for seg in segs:
        for limb in seg.grasping:
            pos = np.array([np.asarray(model.grippers(q))[:, "abc".index(limb)]
                            for q in seg.q])
            assert np.abs(pos - site(limb, seg.step)).max() < 1e-9, (seg.step, limb)
    literal = trajectory_effort(plan_baseline(PARAMS, BaselineOptions("literal")))
    assert trajectory_effort(res.trajectory)["J"] < 0.6 * literal["J"]


def test_extended_step_search_solves_five_candidates_and_keeps_the_relaxation(tmp_path):
    from ocp.optimisation import optimise
    summary = optimise(PARAMS, GAIT, OCPOptions(N=40, design_space="extended"), tmp_path,
                       step=2, progress=False, pictures=()).summary
    labels = sorted(c["label"] for c in summary["candidates"])
    assert labels == sorted(["tau_e", "tau_f", "F_b", "F_c", "all"])
    assert all(c["valid"] for c in summary["candidates"])
    best = summary["best"]
    # the least J solved, or its motion refined between the samples (ocp.refine).  Not
    # always the all-active relaxation, whose solve may end in a local optimum above a
    # restricted one's (with limits.margin = 0.003, J 1.8356 against tau_f's 1.6822)
    assert best.get("refined_from", best["J"]) == min(c["J"] for c in summary["candidates"])


def test_one_built_nlp_serves_two_robots_and_each_matches_its_own_physics():
    """Piston mass 2 kg and 3 kg through p alone; each solution's efforts are that robot's
    inverse dynamics, and that robot's MuJoCo twin gives the same accelerations."""
    from dataclasses import replace

    from climbot.sim.mujoco_twin import MujocoReplica
    pytest.importorskip("mujoco")
    problem = problem_for((1,), OCPOptions(N=40))
    build = problem.transcription.build_time
    costs = []
    for mass in (2.0, 3.0):
        params = replace(PARAMS, robot=replace(PARAMS.robot, m_piston=mass))
        gait = paper_gait(params)
        assert problem_for((1,), OCPOptions(N=40), gait=gait) is problem  # no rebuild
        res = problem.solve(("tau_e",), params, gait)
        assert res.valid, res.status
        assert problem.transcription.build_time == build
        seg = res.trajectory.segments[0]
        model = model_for(params)
        inv = model.inverse_dynamics_function("ab", "tau_e")
        twin = MujocoReplica(params.robot, "ab")
        for k in range(0, len(seg.t), 9):
            u = np.asarray(inv(seg.q[k], seg.qd[k], seg.qdd[k], np.zeros(3))[0]).ravel()
            assert np.allclose(u, seg.u[k], atol=1e-6 * np.abs(seg.u).max())
            qdd = twin.rigid_accelerations(seg.q[k], seg.qd[k], seg.u[k], None)
            assert np.allclose(qdd, seg.qdd[k], atol=1e-7 * max(1.0, np.abs(seg.qdd).max()))
        costs.append(res.cost)
    assert costs[1] > costs[0] * 1.1  # heavier pistons cost visibly more


def test_separating_lines_keep_the_limbs_apart_at_every_point():
    """Step 2 alone crosses limbs a and b without the constraint (distance 0); with the
    default model it keeps the axes 2 r + clearance apart at every point, at a price."""
    from climbot.model.collision import LIMB_PAIRS, limb_axes, segment_distance
    wide = CollisionModel()
    params = Params(collision=wide)
    model = model_for(params)

    def closest(res):
        seg = res.trajectory.segments[0]
        return min(segment_distance(*limb_axes(model, q)[i], *limb_axes(model, q)[j])[0]
                   for q in seg.q for i, j in LIMB_PAIRS)

    with_lines = problem_for((2,), OCPOptions(N=20), wide).solve(("tau_e",), params, GAIT)
    free = problem_for((2,), OCPOptions(N=20), OFF).solve(
        ("tau_e",), Params(collision=OFF), GAIT)
    assert with_lines.valid and free.valid
    assert closest(with_lines) >= wide.limb_gap - 1e-7
    assert closest(free) < wide.limb_gap - 1e-3
    assert with_lines.cost > free.cost


def test_verify_fails_a_file_whose_limbs_cross(tmp_path, capsys):
    """The collision-free step 2 crosses limbs a and b: its file has exact efforts, so
    only the clearance check can fail it; the constrained solution passes."""
    pytest.importorskip("mujoco")
    from climbot.cli import main
    from climbot.io.reports import run_summary, write_run
    from ocp.refine import refine
    for name, collision in (("free", OFF), ("kept", PARAMS.collision)):
        params = Params(collision=collision)
        res = problem_for((2,), OCPOptions(N=20), collision).solve(("tau_e",), params, GAIT)
        assert res.valid
        traj = res.trajectory
        if name == "kept":  # resolved between its samples: only the clearance may fail
            traj = refine(params, GAIT, OCPOptions(N=20), (1, 1), ("tau_e",), traj).trajectory
        write_run(tmp_path / name, traj, run_summary(traj, params, "test"))
    assert main(["verify", str(tmp_path / "free")]) == 1
    out = capsys.readouterr().out
    assert "FAIL" in out and "capsules overlap" in out and "distance 0.0000 m" in out
    assert "BELOW the gap" in out
    assert main(["verify", str(tmp_path / "kept")]) == 0


@pytest.mark.slow
def test_the_neighbourhood_search_finds_the_enumerations_best_schedule(tmp_path):
    """On steps 1-3 the neighbourhood search moves from the rounded relaxation to the
    schedule that enumerating all 8 finds, with fewer distinct schedules; the records are
    shared, so it solves nothing.  (Measured at N = 30: from tau_e-tau_e-tau_d to
    tau_d-tau_e-tau_d, 0.15 % below the next of the 8, after 6 schedules.  On the whole
    cycle the same holds, tau_d-tau_e-tau_d-tau_d-tau_d after 10 of 32, for six times the
    step-solves (33 of five steps against 9 of three); at N = 20 it stops one flip short
    there, in step 4, where schedules differ by < 0.1 %: a local optimum of the search.)"""
    opts = OCPOptions(N=30)
    full = run_search(PARAMS, GAIT, opts, (0, 2), tmp_path, workers=2, policy="enumerate",
                      progress=None)
    local = run_search(PARAMS, GAIT, opts, (0, 2), tmp_path, workers=2,
                       policy="neighbourhood", progress=None)
    assert full.best["valid"] and local.best["valid"]
    assert local.best["schedule"] == full.best["schedule"]
    assert local.candidates[0]["schedule"] != local.best["schedule"], "the search moved"
    assert local.best["J"] == full.best["J"]
    assert len(local.candidates) < len(full.candidates)
    assert local.solves == 0 and local.loaded == len(local.candidates) + 1
    assert local.relaxation["J"] <= local.best["J"]


@pytest.mark.slow
def test_a_two_cycle_climb_closes_two_rungs_up_and_passes_verify(tmp_path, capsys):
    """Ten steps as one problem: steps count on, the cycle column says which, it ends at
    home + (0, 2h), stays inside the strokes and passes MuJoCo's check."""
    pytest.importorskip("mujoco")
    from climbot.cli import main
    from climbot.io.files import read_trajectory
    best = ("tau_d", "tau_e", "tau_d", "tau_d", "tau_d")
    assert main(["optimise", "--cycles", "2", "--schedule",
                 ",".join(best * 2), "--out", str(tmp_path), "--no-animation"]) == 0
    traj = read_trajectory(tmp_path / "trajectory.csv")
    assert [s.step for s in traj.segments] == list(range(1, 11))
    assert [s.cycle for s in traj.segments] == [1] * 5 + [2] * 5
    end = climbot.home_pose(PARAMS, lift=2 * PARAMS.truss.h)
    assert np.allclose(traj.segments[-1].q[-1], end, atol=1e-9)
    q = np.concatenate([s.q for s in traj.segments])
    assert q[:, 3:6].min() >= PARAMS.limits.d_min - 1e-9
    assert q[:, 3:6].max() <= PARAMS.limits.d_max + 1e-9
    capsys.readouterr()
    assert main(["verify", str(tmp_path / "trajectory.csv")]) == 0


def test_an_obstacle_in_limb_cs_path_is_kept_out_of():
    """scenarios/bracket.toml: step 1's optimum without the obstacle passes limb c through
    it; with it, the axis keeps radius + clearance from it at every point, at a price."""
    from pathlib import Path

    from climbot.model.collision import clearances
    from climbot.scenario import load
    scenario = load(Path(__file__).parent.parent / "scenarios" / "bracket.toml")
    params, gait = scenario.params, scenario.gait()
    col = params.collision
    kept = problem_for((1,), OCPOptions(N=40), col, gait).solve(("tau_e",), params, gait)
    free = problem_for((1,), OCPOptions(N=40), PARAMS.collision).solve(("tau_e",), PARAMS,
                                                                       GAIT)
    assert kept.valid and free.valid
    model = model_for(params)
    assert clearances(model, free.trajectory, col).limb_obstacle == 0.0
    at_points = clearances(model, kept.trajectory, col, per_interval=1)
    assert at_points.limb_obstacle >= col.obstacle_gap - 1e-7
    assert not clearances(model, kept.trajectory, col).crossing()
    assert kept.cost > free.cost
