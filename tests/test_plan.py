"""The climb planner: stances and transitions as data, reach, the graph search, the plan."""

import json

import numpy as np
import pytest

from conftest import assert_picture, assert_tables, rk4_misses
from climbot.gait.stance import (HOME, PlanRules, Reach, Stance, Transition, blocking_site,
                                 parse_sites, transitions)
from climbot.gait.steps import Site
from climbot.io.files import read_trajectory
from climbot.model.closure import home_pose
from climbot.model.params import Params
from climbot.runtime.errors import InputError
from ocp.plan import PlanOptions, TransitionCache, UnreachableHeight, reachable_graph, search_graph
from ocp.problem import OCPOptions

PARAMS = Params()
H = PARAMS.truss.h


def s(text):
    return Site.parse(text, H)


def test_stance_relative_geometry_is_translation_invariant():
    st = Stance(s("0:0.3"), s("1:0.4"), s("1:0.6"))
    rel, base = st.relative()
    assert base == pytest.approx(0.3)
    assert rel == Stance(s("0:0"), s("1:0.1"), s("1:0.3"))
    assert rel.raised(base) == st
    t = Transition(st, "a", s("0:0.5"))
    rel_t, base_t = t.relative()
    assert base_t == pytest.approx(0.3)
    assert rel_t.end == t.end.raised(-0.3)
    assert t.grasping == "bc" and t.release == s("0:0.3")


def test_transitions_follow_the_rules_and_skip_unusable_and_held_sites():
    rules = PlanRules(max_rise=2, c_window=4, max_offset=1)
    st = Stance(s("0:0.1"), s("1:0"), s("1:0.4"))
    bad = {s("0:0.2"), s("1:0.2")}
    moves = transitions(st, rules, H, lambda site: site not in bad)
    assert moves, "a stance with three grasps has transitions"
    for t in moves:
        end = t.end
        assert t.target not in bad
        assert t.target not in st.held().values()
        assert end.a.pole == 0 and end.b.pole == 1
        assert abs(end.a.height - end.b.height) <= rules.max_offset * H + 1e-9
        if t.limb in "ab":
            rise = t.target.height - t.release.height
            assert H - 1e-9 <= rise <= rules.max_rise * H + 1e-9
        else:
            assert st.base - 1e-9 <= t.target.height <= st.base + rules.c_window * H + 1e-9
    # a cannot move: 0:0.2 is unusable, and from 0:0.3 b (at 1:0) would be 3 rungs away
    assert [t.target for t in moves if t.limb == "a"] == []
    # from home only c can move
    assert {t.limb for t in transitions(HOME, rules, H)} == {"c"}


def test_sites_parse_strictly():
    assert parse_sites("1:0.1, 0:r3", H) == {Site(1, 0.1), Site(0, 0.3)}
    for bad in ("2:0.1", "1:0.15", "1:-0.1", "x", "1:abc"):
        with pytest.raises(InputError) as err:
            parse_sites(bad, H)
        assert str(err.value)


def test_reach_gives_home_for_home_and_poses_that_hold_the_sites():
    reach = Reach(PARAMS)
    np.testing.assert_allclose(reach.pose(HOME), home_pose(PARAMS), atol=1e-12)
    st = Stance(s("0:0.1"), s("1:0"), s("1:0.4"))
    q = reach.pose(st)
    from climbot.model.dynamics import model_for
    grips = np.asarray(model_for(PARAMS).grippers(q))
    for k, limb in enumerate("abc"):
        np.testing.assert_allclose(grips[:, k], st.site(limb).position(PARAMS.truss), atol=1e-8)
    # the same relative stance one rung up is the same pose, raised
    q_up = reach.pose(st.raised(0.1))
    np.testing.assert_allclose(q_up - q, [0, 0.1, 0, 0, 0, 0, 0, 0, 0], atol=1e-12)
    # c cannot hold a site 0.9 m above a and b: 0.3 m of limb on 0.3 m of limb and 0.2 of chassis
    assert reach.pose(Stance(s("0:0"), s("1:0"), s("1:0.9"))) is None


@pytest.mark.parametrize("pole", [0, 1])
def test_a_blocked_pole_is_unreachable_before_any_ocp(pole):
    unusable = parse_sites(",".join(f"{pole}:0.{k}" for k in (1, 2, 3, 4)), H)
    popts = PlanOptions(0.5, unusable)
    with pytest.raises(UnreachableHeight) as err:
        reachable_graph(PARAMS, popts, Reach(PARAMS))
    msg = str(err.value)
    assert "0.5 m cannot be reached" in msg and "highest stance" in msg
    assert f"unusable site {pole}:0.1 blocks it" in msg
    # without the unusable sites the same height is reachable
    graph = reachable_graph(PARAMS, PlanOptions(0.5), Reach(PARAMS))
    assert any(st.reaches(0.5) for st in graph)
    top = Stance(s("0:0.1"), s("1:0"), None)
    assert blocking_site(top, parse_sites("1:0.1,1:0.2", H)) == Site(1, 0.1)


def test_plan_command_reports_unreachable_height_in_one_line(tmp_path, capsys):
    from climbot.cli import main
    code = main(["plan", "--to-height", "0.5", "--unusable", "1:0.1,1:0.2,1:0.3,1:0.4",
                 "--out", str(tmp_path), "--cache", "none"])
    stderr = capsys.readouterr().err
    assert code == 2, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("climbot plan: error")
    assert "cannot be reached" in lines[0] and "1:0.1" in lines[0]
    assert not (tmp_path / "trajectory.csv").exists()


@pytest.mark.parametrize("argv, words", [
    (["--to-height", "-1"], "height -1"),
    (["--to-height", "nan"], "height nan"),
    (["--to-height", "0.3", "--unusable", "1:0.15"], "1:0.15"),
    (["--to-height", "0.3", "--unusable", "0:0"], "0:0"),
    (["--to-height", "0.3", "--max-rise", "0"], "--max-rise 0 is invalid"),
])
def test_plan_command_rejects_bad_input(tmp_path, capsys, argv, words):
    from climbot.cli import main
    code = main(["plan", *argv, "--out", str(tmp_path), "--cache", "none"])
    stderr = capsys.readouterr().err
    assert code == 2, stderr
    err = stderr.strip().splitlines()
    assert len(err) == 1 and words in err[0], stderr


def test_optimise_skips_a_schedule_whose_limbs_cross_between_points(tmp_path, monkeypatch,
                                                                    paper_baselines):
    """The cheaper of two valid schedules passes limb a through limb b between its points:
    optimise writes the other one and lists the first as rejected."""
    from dataclasses import replace as dc_replace

    from climbot.gait.steps import paper_gait
    from climbot.model.trajectory import Trajectory
    from ocp import optimisation as run
    gait = paper_gait(PARAMS)
    clean = paper_baselines["consistent"]  # the baseline of this gait: PARAMS are the default
    seg = clean.segments[0]
    q = seg.q.copy()
    q[len(q) // 2, 6] = 2 * np.pi - 0.3  # limb a swung into limb b at one sample
    q[len(q) // 2, 3] = 0.1
    crossing = Trajectory((dc_replace(seg, q=q), *clean.segments[1:]), clean.info)
    cheap, dear = ("tau_d",) * 5, ("tau_e",) * 5

    def record(schedule, J):
        return {"schedule": list(schedule), "label": "-".join(schedule), "valid": True,
                "J": J, "status": "Solve_Succeeded", "iterations": 1, "solve_time_s": 0.0,
                "build_time_s": 0.0}

    from ocp.search import SearchResult
    found = SearchResult(candidates=[record(cheap, 1.0), record(dear, 2.0)], relaxation=None,
                         best=record(cheap, 1.0), best_trajectory=crossing,
                         trajectories={cheap: crossing, dear: clean}, policy="neighbourhood",
                         solves=2, loaded=0)
    monkeypatch.setattr(run, "run_search", lambda *a, **k: found)
    summary = run.optimise(PARAMS, gait, OCPOptions(N=10), tmp_path, pictures=()).summary
    assert summary["best"]["schedule"] == list(dear)
    assert [r["label"] for r in summary["rejected_crossing"]] == ["-".join(cheap)]
    assert not summary["clearance"]["capsules_overlap"]


# N = 40, the default.  At N = 14 (these tests' N before issue 21) the one-rung plan's
# sequence chatters (its step 3 misses its next sample by 8.4e-2) and no refinement of it
# converges, so the plan is rightly refused; at N = 20 the same (3.6e-2).  With casadi 3.8
# every schedule of the paper's cycle at N = 10 or 12 also passes two limbs through each
# other between the samples.
FAST = OCPOptions(N=40)
"""The collocation of the planner's slow tests: every comparison is made at one N."""
RULES = PlanRules(c_window=3)
"""The planner's slow tests let gripper c reach three rungs above the lowest held site, not
the default four.  Both plans under the default rules lie inside these (to 0.1 m: c to
1:0.2, b, a; past 1:0.1 to 0.2 m: c to 1:0.2, a, c to 1:0.3, b to 1:0.2, a), so both
searches find the default rules' plans, edge costs and sequences, and the cold catalogue
takes 105 transition OCPs instead of 182 (17 stances expanded instead of 22; measured at
N = 14).  c_window = 2 finds the same one-rung plan but another, crossing, plan to 0.2 m."""


@pytest.fixture(scope="module")
def catalogue(tmp_path_factory):
    """One cold plan to one rung at N = 14 under RULES: its summary, its transition cache
    (shared by the planner's slow tests, which then solve only what the first plan did
    not) and the number of records the cold run left there."""
    from ocp.plan import plan_climb
    root = tmp_path_factory.mktemp("catalogue")
    cache = root / "cache"
    plan = plan_climb(PARAMS, FAST, PlanOptions(0.1, rules=RULES), root / "plan", cache,
                      workers=2, progress=False, pictures=()).summary
    return plan, cache, len(list(cache.glob("*.json")))


@pytest.mark.slow
def test_plan_to_one_rung_costs_no_more_than_the_cycle_and_a_warm_cache_solves_nothing(
        tmp_path, catalogue):
    """The paper's cycle also reaches 0.1 m (after its step 3): the planner may not do
    worse, and it need not pay the cycle's steps 4 and 5, which return c and pull the
    chassis up.  Then the same search on the warm cache solves no transition again and
    gives the same plan; a corrupt record is set aside and solved again, not trusted."""
    from climbot.gait.steps import paper_gait
    from ocp.optimisation import optimise
    plan, cache, records = catalogue
    cycle = optimise(PARAMS, paper_gait(PARAMS), FAST, tmp_path / "cycle", workers=2,
                     progress=False, pictures=()).summary
    assert plan["best"]["valid"] and not plan["clearance"]["capsules_overlap"]
    assert plan["cycle"]["J"] <= cycle["cycle"]["J"] + 1e-3
    # the sequence OCP is no cheaper than its lower bound, the sum of its edges
    assert plan["cycle"]["J"] >= plan["plan"]["cost_lower_bound"] - 1e-6
    first = plan["plan"]
    assert first["transitions_solved"] > 0 and first["cache_hits"] == 0
    assert records == first["transitions_solved"]
    warm = search_graph(PARAMS, FAST, PlanOptions(0.1, rules=RULES), TransitionCache(cache),
                        workers=1, progress=False)
    assert warm.solved == 0 and warm.cache_hits == first["transitions_solved"]
    assert warm.as_dict()["transitions"] == first["transitions"]
    assert warm.goal.reaches(0.1) and warm.cost == pytest.approx(sum(warm.costs))
    victim = sorted(cache.glob("*.json"))[0]
    victim.write_text("{not json")
    third = search_graph(PARAMS, FAST, PlanOptions(0.1, rules=RULES), TransitionCache(cache),
                         workers=1, progress=False)
    assert third.solved == 1 and third.transitions == warm.transitions
    assert victim.with_name(victim.name + ".corrupt").exists()


@pytest.mark.slow
def test_a_plan_past_an_unusable_site_holds_no_unusable_site_and_verifies(tmp_path,
                                                                          catalogue):
    """With 1:0.1 unusable, b must step from 1:0 straight to 1:0.2.  The plan to 0.2 m
    reuses the one-rung plan's transition costs (it solves only the new ones)."""
    from climbot.model.dynamics import model_for
    from climbot.sim.verify import verify_file
    from ocp.plan import plan_climb
    _, cache, _ = catalogue
    unusable = parse_sites("1:0.1", H)
    # the passive search is "rounding": this test is about the sites held, not the schedule
    summary = plan_climb(PARAMS, FAST, PlanOptions(0.2, unusable, rules=RULES), tmp_path,
                         cache, workers=2, policy="rounding", progress=False,
                         pictures=("truss.png",)).summary
    from conftest import check_in_browser  # its report.html, before verify writes beside it
    assert check_in_browser(tmp_path) == 1
    steps = summary["gait"]["steps"]
    held = {site for st in steps for site in [*st["holds"].values(), st["target"]]}
    assert "1:0.1" not in held and "1:0.2" in held
    assert summary["plan"]["cache_hits"] > summary["plan"]["transitions_solved"]
    assert all(Site.parse(v, H).height >= 0.2 - 1e-9
               for v in summary["plan"]["goal"].replace(",", "").split()
               if ":" in v)
    traj = read_trajectory(tmp_path / "trajectory.csv")
    model = model_for(PARAMS)
    bad = np.array(next(iter(unusable)).position(PARAMS.truss))
    for seg in traj.segments:  # no grasping gripper is ever at the unusable site
        grips = np.asarray(model.grippers.map(len(seg.t))(seg.q.T)).reshape(2, 3, -1,
                                                                            order="F")
        for limb in seg.grasping:
            d = np.linalg.norm(grips[:, "abc".index(limb), :].T - bad, axis=1)
            assert d.min() > 0.05
    rep = verify_file(tmp_path / "trajectory.csv")
    assert rep.passed, rep.max_relative
    # between the samples: every step's misses in the summary are an RK4 replay's of
    # the written file
    record = json.loads((tmp_path / "summary.json").read_text())["resolution"]
    assert [s["step"] for s in record["steps"]] == [seg.step for seg in traj.segments]
    for seg, est in zip(traj.segments, record["steps"]):
        replay = rk4_misses(seg, PARAMS)
        assert est["intervals"] == len(replay)
        assert est["q_miss"] == pytest.approx(replay[:, 0].max(), rel=1e-3, abs=1e-9)
        assert est["qd_miss"] == pytest.approx(replay[:, 1].max(), rel=1e-3, abs=1e-8)
        assert est["grasp_drift_m"] < 1e-8 and replay[:, 2].max() < 1e-6
    assert (tmp_path / "plan.md").read_text().count("\n| ") == len(steps) + 1
    assert assert_tables(tmp_path) == 4  # plan.md; actuators.md's three
    assert (tmp_path / "actuators.md").read_text().startswith("# Actuators: plan to 0.2 m")
    assert_picture(tmp_path / "truss.png")
    data = json.loads((tmp_path / "summary.json").read_text())
    assert {"states_expanded", "transitions_solved", "cache_hits"} <= set(data["plan"])


@pytest.mark.parametrize("table, words", [
    ({"unusable": ["1:0.15"]}, "1:0.15"),
    ({"unusable": [3]}, "plan.unusable[0]"),
    ({"unusable": ["0:0"]}, "held at home"),
    ({"max_rise": 0}, "max_rise"),
    ({"c_window": 1.5}, "c_window"),
    ({"reach": 3}, "plan.reach: unknown key"),
])
def test_a_scenario_plan_table_is_checked(table, words):
    from climbot.scenario import ScenarioError, from_dict
    with pytest.raises(ScenarioError) as err:
        from_dict({"plan": table}, "s.toml")
    assert words in str(err.value) and "\n" not in str(err.value)


def test_the_damaged_truss_scenario_names_its_unusable_site():
    from pathlib import Path

    from climbot.scenario import load
    scenario = load(Path(__file__).parent.parent / "scenarios" / "damaged-truss.toml")
    assert scenario.plan.sites(H) == {Site(1, 0.1)}
    assert scenario.plan.rules() == PlanRules()


def test_sites_inside_an_obstacle_are_not_held():
    from climbot.model.params import CollisionModel, Obstacle
    box = Obstacle("clamp", ((0.37, 0.07), (0.43, 0.07), (0.43, 0.13), (0.37, 0.13)))
    params = Params(collision=CollisionModel(obstacles=(box,)))
    graph = reachable_graph(params, PlanOptions(0.3), Reach(params))
    held = {site for st in graph for site in st.held().values()}
    assert Site(1, 0.1) not in held and Site(1, 0.2) in held
    assert Site(1, 0.1) in {site for st in reachable_graph(PARAMS, PlanOptions(0.3),
                                                           Reach(PARAMS))
                            for site in st.held().values()}


def test_transition_costs_are_keyed_by_relative_geometry():
    from ocp.plan import transition_key
    opts = OCPOptions()
    t = Transition(Stance(s("0:0"), s("1:0"), s("1:0.4")), "a", s("0:0.1"))
    up = Transition(t.start.raised(0.3), "a", s("0:0.4"))
    key = lambda tr, d=1.0: transition_key(PARAMS, opts, tr.relative()[0], d)  # noqa: E731
    assert key(t) == key(up)
    assert key(t) != key(t, 1.5)
    assert key(t) != key(Transition(t.start, "a", s("0:0.2")))
    assert key(t) != transition_key(PARAMS, OCPOptions(N=20), t.relative()[0], 1.0)


def test_candidate_records_of_gaits_with_other_poses_do_not_collide():
    from dataclasses import replace as dc_replace

    from climbot.gait.steps import paper_gait
    from ocp.search import candidate_key
    gait = paper_gait(PARAMS)
    from climbot.gait.boundary import boundary_configurations
    poses = tuple(tuple(q.tolist()) for q in boundary_configurations(PARAMS, gait))
    moved = poses[:2] + (tuple(np.add(poses[2], 0.01).tolist()),) + poses[3:]
    keys = {candidate_key(PARAMS, g, OCPOptions(), (0, 4), ("tau_e",) * 5)
            for g in (gait, dc_replace(gait, poses=poses), dc_replace(gait, poses=moved))}
    assert len(keys) == 3


def test_the_rounding_policy_solves_the_relaxation_and_its_rounding_only():
    from climbot.gait.steps import paper_gait
    from ocp.search import run_search
    found = run_search(PARAMS, paper_gait(PARAMS), OCPOptions(N=10), (0, 1), None,
                       policy="rounding", progress=False)
    assert found.solves == 2 and found.policy == "rounding"
    assert len(found.candidates) == 1 and found.best["valid"]
    assert found.best["J"] >= found.relaxation["J"] - 1e-9


def test_the_sequence_starts_from_its_edges_motions_raised_to_their_rungs():
    """`stitched_start` puts each path edge's motion, lowered to its own rung in the
    catalogue, back at its height on the sequence's points: the sequence's first guess
    is then each edge's optimum, not the baseline.  The path rises (its later edges are
    stored lowered by a rung or more), and one edge was resolved on 2N: it is resampled
    onto the N of the others."""
    from dataclasses import fields

    from ocp.plan import (EDGE_MOTION, GraphPlan, plan_gait, stitched_start, transition_gait,
                          transition_key)
    from ocp.problem import baseline_guess, gait_problem
    from ocp.solution import Guess
    from climbot.sim.baseline import PlanningError
    opts, popts, reach = OCPOptions(N=6), PlanOptions(0.2), Reach(PARAMS)
    graph = reachable_graph(PARAMS, PlanOptions(0.2), reach)
    path, stance = [], HOME  # up the graph, always to the stance whose lowest site is highest
    while not stance.reaches(0.2):
        t = max(graph[stance], key=lambda t: (t.end.base, sum(s.height for s in
                                                              t.end.held().values()), str(t)))
        path.append(t)
        stance = t.end
    bases = [t.relative()[1] for t in path]
    assert max(bases) >= H - 1e-9
    cache, motions = TransitionCache(None), []
    for k, t in enumerate(path):
        rel, _ = t.relative()
        n = 2 * opts.N if k == 1 else opts.N
        for ref in (1, 0):
            try:
                g = baseline_guess(PARAMS, transition_gait(PARAMS, reach, rel, 1.0, ref), 0,
                                   0, ("",), n)
                break
            except PlanningError:
                continue
        motion = {name: getattr(g, name)[0] for name in EDGE_MOTION}
        motions.append(motion)
        cache.put(transition_key(PARAMS, opts, rel, 1.0), {"J": 1.0, "valid": True,
                                                         "resolved": True, "N": n}, motion)
    plan = GraphPlan(path, [1.0] * len(path), float(len(path)), stance, 0, len(graph), 0, 0)
    gait = plan_gait(PARAMS, plan, 1.0)
    seed = stitched_start(PARAMS, opts, popts, plan, cache, gait)
    got = gait_problem(gait, 0, len(path) - 1, opts, PARAMS.collision).values(seed, PARAMS, gait)
    assert {f.name for f in fields(Guess)} == set(EDGE_MOTION)
    for k, (t, motion) in enumerate(zip(path, motions)):
        stride = len(motion["q"]) // (2 * opts.N)
        last = len(path) - 1
        points = slice(0, None if k == last else -1)  # a switch point is the next edge's
        for name in EDGE_MOTION:
            want = np.array(motion[name][::stride])
            if name == "q":
                want[:, 1] += bases[k]
            np.testing.assert_allclose(getattr(got, name)[k][points], want[points],
                                       atol=1e-9, err_msg=f"edge {k + 1} ({t}): {name}")


def test_a_valid_edge_record_without_its_motion_is_set_aside_not_trusted(tmp_path):
    """The sequence starts from its edges' motions, so a valid transition record is whole
    only with its motion at its 2N+1 points; one without (or on other points) is set
    aside and solved again.  A failed edge needs none.  The sequence's candidates started
    from the edges are keyed apart from those started from the baseline."""
    from ocp.plan import EDGE_MOTION
    from ocp.search import candidate_key
    from climbot.gait.steps import paper_gait
    warned = []
    cache = TransitionCache(tmp_path, warned.append)
    good = {name: np.zeros((13, cols)) for name, cols in zip(EDGE_MOTION, (9, 9, 9, 6, 4))}
    record = {"J": 1.0, "valid": True, "resolved": True, "N": 6}
    cache.put("whole", record, good)
    cache.put("bare", record)
    cache.put("short", record, {**good, "u": np.zeros((12, 6))})
    cache.put("failed", {**record, "valid": False})
    fresh = TransitionCache(tmp_path, warned.append)
    assert fresh.get("whole") == record and fresh.motion("whole")["lam"].shape == (13, 4)
    assert fresh.get("failed") is not None and fresh.motion("failed") is None
    assert fresh.get("bare") is None and fresh.get("short") is None
    assert len(warned) == 2 and all("set aside" in w for w in warned)
    gait = paper_gait(PARAMS)
    keys = {candidate_key(PARAMS, gait, OCPOptions(), (0, 4), ("",) * 5, start)
            for start in (None, "edges")}
    assert len(keys) == 2


def _poses_within_limits(params, stance, step=0.01, turn_deg=2.0):
    """Every chassis pose (x, y, psi) of a grid that holds the stance's three sites within
    the strokes and motor ranges, with each limb's axis (vertex, gripper): the limbs are
    straight, so the chassis pose fixes them.  Geometry of its own (docs/model.md), not
    climbot's model functions."""
    from climbot.model.params import VERTEX_ANGLES
    rob, lim = params.robot, params.limits
    W = params.truss.W
    x, y, psi = np.meshgrid(np.arange(-0.3, W + 0.3, step), np.arange(-0.4, 0.6, step),
                            np.arange(-np.pi, np.pi, np.radians(turn_deg)), indexing="ij")
    x, y, psi = x.ravel(), y.ravel(), psi.ravel()
    ok = np.ones(x.shape, bool)
    axes = {}
    for k in "abc":
        alpha = VERTEX_ANGLES[k]
        r = rob.b / np.sqrt(3.0)
        vx, vy = x + r * np.cos(psi + alpha), y + r * np.sin(psi + alpha)
        gx, gy = stance.site(k).position(params.truss)
        length = np.hypot(gx - vx, gy - vy)
        d_lo, d_hi = lim.stroke(margin=True)
        d = length - rob.L1 - rob.L2
        lo, hi = lim.motor_range(k, margin=True)
        phi = np.arctan2(gy - vy, gx - vx) - psi
        phi = lo + np.mod(phi - lo, 2 * np.pi)  # the turn in [lo, lo + 2 pi)
        ok &= (d >= d_lo) & (d <= d_hi) & (phi <= hi)
        axes[k] = (np.stack([vx, vy], 1), np.array([gx, gy]))
    return ok, axes


def _cross(p1, p2, q1, q2):
    """Segments p1-p2 and q1-q2 meet (per row; p2, q2 may be one point)."""
    def side(a, b, c):
        return np.sign((b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1])
                       - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0]))
    p2, q2 = np.broadcast_to(p2, p1.shape), np.broadcast_to(q2, q1.shape)
    return ((side(p1, p2, q1) != side(p1, p2, q2)) & (side(q1, q2, p1) != side(q1, q2, p2)))


def test_a_stance_whose_limbs_must_cross_is_dropped_before_any_ocp(monkeypatch):
    """c below b on b's own pole, with a on the other pole: in every chassis pose that holds
    the three sites within the limits, c's limb crosses a's or b's (a grid of 1 cm and 2
    degrees over the poses, independent of `Reach`).  Under the planar collision model no
    OCP can reach it, so `Reach` calls it crossed and the graph drops the transitions into
    it; with collisions off they stay.  A stance with limbs apart in some pose is kept:
    the grid finds one whose limbs keep the collision gap."""
    from dataclasses import replace as dc_replace

    from climbot.model.collision import segment_distance
    crossed = Stance(s("0:0"), s("1:0.1"), s("1:0"))
    apart = Stance(s("0:0"), s("1:0.1"), s("0:0.2"))
    for stance, must_cross in ((crossed, True), (apart, False)):
        ok, axes = _poses_within_limits(PARAMS, stance)
        assert ok.sum() > 100, stance  # the grid holds the stance in many poses
        meets = np.zeros(ok.shape, bool)
        for i, j in (("a", "b"), ("a", "c"), ("b", "c")):
            meets |= _cross(axes[i][0], axes[i][1], axes[j][0], axes[j][1])
        if must_cross:
            assert not np.any(ok & ~meets)
        else:
            free = np.flatnonzero(ok & ~meets)
            gaps = [min(segment_distance(axes[i][0][n], axes[i][1], axes[j][0][n],
                                         axes[j][1])[0]
                        for i, j in (("a", "b"), ("a", "c"), ("b", "c"))) for n in free]
            assert max(gaps) >= PARAMS.collision.limb_gap
        assert Reach(PARAMS).crossed(stance) == must_cross
    into = Transition(Stance(s("0:0"), s("1:0.1"), s("0:0.1")), "c", s("1:0"))
    assert into.end == crossed
    reach = Reach(PARAMS)
    assert not reach.feasible(into) and reach.pruned == {into.relative()[0]}
    assert not reach.feasible(Transition(crossed, "c", s("0:0.1")))
    loose = Params(collision=dc_replace(PARAMS.collision, enabled=False))
    assert Reach(loose).feasible(into)
    graph = reachable_graph(PARAMS, PlanOptions(0.2), Reach(PARAMS))
    assert crossed not in graph and all(not Reach(PARAMS).crossed(st) for st in graph)
    assert into.start in graph and into not in graph[into.start]
    # crossed means crossed in every pose found: one pose with the limbs apart keeps it
    calls = iter(range(100))
    monkeypatch.setattr(Reach, "_clearance", lambda self, q: 0.0 if next(calls) else 0.1)
    assert not Reach(PARAMS).crossed(apart)
    monkeypatch.setattr(Reach, "_clearance", lambda self, q: 0.0)
    assert Reach(PARAMS).crossed(apart)


@pytest.mark.parametrize("steps, given, searched", [(7, None, "rounding"), (6, None, None),
                                                    (7, "neighbourhood", "neighbourhood")])
def test_a_long_climb_searches_its_passive_joints_by_rounding(monkeypatch, tmp_path, steps,
                                                             given, searched):
    """Above LONG_CLIMB steps, a plan given no policy takes the fast one; a given policy
    is kept."""
    import ocp.optimisation
    import ocp.plan as plan
    graph = reachable_graph(PARAMS, PlanOptions(0.5), Reach(PARAMS))
    path, stance = [], HOME
    while len(path) < steps:  # any chain of the graph's edges from home
        t = min(graph[stance], key=lambda t: (-t.end.base, str(t)))
        path.append(t)
        stance = t.end
    assert plan.LONG_CLIMB == 6
    monkeypatch.setattr(plan, "search_graph", lambda *args, **kw: plan.GraphPlan(
        path, [1.0] * steps, float(steps), stance, 0, len(graph), 0, 0))
    seen = []

    def optimise(params, gait, opts, out, **kw):
        seen.append((len(gait.steps), kw["policy"]))
        raise RuntimeError("stop here")
    monkeypatch.setattr(ocp.optimisation, "optimise", optimise)
    with pytest.raises(RuntimeError, match="stop here"):
        plan.plan_climb(PARAMS, OCPOptions(N=4), PlanOptions(0.5, start="baseline"), tmp_path,
                        None, policy=given, progress=False)
    assert seen == [(steps, searched)]
