"""Closed-loop tracking of a climb: invariants, the plant equal to the model, and MuJoCo.

The optimised cycle is the main job's best schedule at N = 20 (one solve).  (The paper's
schedule at N = 20 is not flyable: its step 2 asks for 2000 rad/s² between collocation
points, and even a plant equal to the model saturates there.)  Every run here is
interpreted (no gcc): a 5 s cycle at 1 kHz takes about a second.
"""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

from conftest import assert_picture
from climbot.cli import main
from climbot.control.reference import Reference
from climbot.gait.steps import paper_gait
from climbot.io.files import read_trajectory
from climbot.model.dynamics import model_for
from climbot.model.params import Params
from climbot.model.trajectory import Segment, Trajectory
from climbot.sim.track import LIMIT_TOLERANCE, TrackOptions, track, with_payload
from climbot.sim.verify import verify_file

PARAMS = Params()
SCHEDULE = ("tau_d", "tau_e", "tau_d", "tau_d", "tau_d")
"""`climbot optimise`'s best schedule at N = 40 with collisions on."""
HEAVIER = Params(robot=PARAMS.robot.__class__(**{**PARAMS.robot.__dict__, "m_piston": 2.2}))
"""The issue's plant: pistons 10 % heavier than the model's."""


@pytest.fixture(scope="module")
def cycle(tmp_path_factory) -> Trajectory:
    from ocp.optimisation import optimise
    from ocp.problem import OCPOptions
    out = tmp_path_factory.mktemp("cycle")
    optimise(PARAMS, paper_gait(PARAMS), OCPOptions(N=20), out, schedule=SCHEDULE,
             progress=False, pictures=("efforts.png",))
    return out / "trajectory.csv"


def test_the_cycles_page_opens_in_a_browser(cycle):
    """The main job's report.html, as `optimise` wrote it: its efforts figure shown, its
    reports' tables whole, its verdicts those of its summary."""
    from conftest import check_in_browser
    assert check_in_browser(cycle.parent) == 1


def _fast(**kw) -> TrackOptions:
    return TrackOptions(compiled=False, **kw)


def test_the_reference_reproduces_a_quintic_exactly_and_passes_through_every_sample():
    rng = np.random.default_rng(3)
    coeffs = rng.normal(size=(6, 9))
    t = np.sort(np.r_[0.0, rng.uniform(0, 1, 5), 1.0])
    powers = lambda tt, d: np.array([[np.prod(range(k - d + 1, k + 1)) * x ** (k - d)  # noqa: E731
                                      if k >= d else 0.0 for k in range(6)] for x in tt])
    q, qd, qdd = (powers(t, d) @ coeffs for d in (0, 1, 2))
    seg = Segment(1, "ab", "c", "tau_e", t, q, qd, qdd, np.zeros((len(t), 6)))
    ref = Reference.of(seg)
    probe = rng.uniform(0, 1, 50)
    got = ref.at(probe)
    for d in range(3):
        assert np.allclose(got[d], powers(probe, d) @ coeffs, atol=1e-9)
    at_samples = ref.at(t)
    assert np.allclose(at_samples[0], q) and np.allclose(at_samples[2], qdd)


@pytest.mark.parametrize("controller", ["fbl", "ctm", "adaptive"])
def test_the_plant_equal_to_the_model_reproduces_the_optimised_cycle(cycle, controller):
    """No mismatch, no payload, the law evaluated at every RK4 stage: the flown climb is
    the plan to 1e-6 m at every sample of the file, and its efforts are the optimiser's
    to 1e-6 of each rating.  The difference is RK4's: it falls 16-fold per halved step
    (at 1 ms: 7e-8 m, and 1.4e-6 (FBL) to 9.5e-5 (CTM, adaptive: their velocity
    feedback is stiffer) of the ratings; at 0.25 ms, used here, 3e-7 at most)."""
    plan = read_trajectory(cycle)
    res = track(plan, PARAMS, PARAMS, _fast(controller=controller, hold="continuous",
                                            dt=2.5e-4, sample_every=1))
    assert res.status == "ok" and all(s["target_reached"] for s in res.steps)
    ratings = np.array(PARAMS.limits.ratings())
    worst_q = worst_u = 0.0
    matched = 0
    for flown, planned in zip(res.trajectory.segments, plan.segments):
        for k, t in enumerate(planned.t[:-1]):
            j = int(np.argmin(np.abs(flown.t - t)))
            assert abs(flown.t[j] - t) < 1e-9  # the periods land on every sample
            worst_q = max(worst_q, np.abs(flown.q[j] - planned.q[k]).max())
            worst_u = max(worst_u, (np.abs(flown.u[j] - planned.u[k]) / ratings).max())
            matched += 1
    assert matched == sum(len(s.t) - 1 for s in plan.segments)
    assert worst_q < 1e-6
    assert worst_u < 1e-6
    # between samples the reference gripper comes from the interpolated configuration,
    # whose dependent coordinates leave the grasps by ~1e-6 m: a floor of the measure
    assert max(s["gripper_max_m"] for s in res.steps) < 1e-5


def test_an_unknown_payload_defeats_fixed_model_laws_but_not_the_adaptive_one(cycle):
    """10 % heavier pistons and 1 kg on the chassis: FBL's error is the unmodelled gravity
    over its gains and misses a grasp target by more than 1 mm; the adaptive law learns
    the masses and reaches every target, with a ten times smaller gripper error."""
    plan = read_trajectory(cycle)
    plant = with_payload(HEAVIER, 1.0)
    fbl = track(plan, PARAMS, plant, _fast(controller="fbl", payload=1.0,
                                           continue_on_miss=True))
    ada = track(plan, PARAMS, plant, _fast(controller="adaptive", payload=1.0))
    assert fbl.status == "missed_grasp" and len(fbl.steps) == len(plan.segments)
    assert not all(s["target_reached"] for s in fbl.steps)
    assert ada.status == "ok" and all(s["target_reached"] for s in ada.steps)
    rms = lambda r: max(s["gripper_rms_m"] for s in r.steps)  # noqa: E731
    assert rms(ada) < rms(fbl) / 10
    # what it learnt: the chassis estimate moved towards the payload's side
    assert ada.steps[-1]["estimate_end"]["m_chassis"] > PARAMS.robot.m_chassis


def test_mujocos_plant_flies_the_same_climb_as_climbots(cycle):
    """The same controller on MuJoCo's integration (grasps by eq_active) and on climbot's
    rigid model: the states agree to well under the capture distance, and so do the
    grasp reactions; MuJoCo's soft grasps hold to 1e-8 m."""
    pytest.importorskip("mujoco")
    plan = read_trajectory(cycle)
    plant = with_payload(HEAVIER, 1.0)
    runs = {e: track(plan, PARAMS, plant, _fast(engine=e, payload=1.0)) for e in
            ("climbot", "mujoco")}
    a, b = runs["climbot"], runs["mujoco"]
    assert a.status == b.status == "ok"
    for sa, sb in zip(a.trajectory.segments, b.trajectory.segments):
        assert np.array_equal(sa.t, sb.t)
        assert np.abs(sa.q - sb.q).max() < 1e-5
    for ra, rb in zip(a.steps, b.steps):
        assert rb["grasp_drift_m"] < 1e-8
        assert abs(ra["largest_reaction_N"] - rb["largest_reaction_N"]) < 0.5


def test_track_writes_files_that_pass_verify_against_the_plant(cycle, tmp_path, capsys):
    plant = tmp_path / "heavier.toml"
    plant.write_text("[robot]\nm_piston = 2.2\n")
    for engine in ("climbot", "mujoco"):
        out = tmp_path / engine
        assert main(["track", str(cycle), "--plant", str(plant), "--payload", "1",
                     "--plant-engine", engine, "--interpreted", "--out", str(out)]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["params"]["robot"]["m_chassis"] == pytest.approx(5.0)
        assert summary["params"]["robot"]["m_piston"] == pytest.approx(2.2)
        assert summary["model_params"]["robot"]["m_piston"] == pytest.approx(2.0)
        assert summary["climbed"] and summary["tracking"]["targets_reached"] == 5
        for step in summary["steps"]:
            assert step["tracking"]["target_miss_m"] < 1e-3
            assert set(step["tracking"]["saturated_s"]) == set(step["peak_abs"])
        header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
        assert "phi_c_ref" in header and "x_ref" in header
        assert_picture(out / "tracking.png")
        # the sizing report: the same samples as the per-step peaks, nothing over a limit
        act = summary["actuators"]["actuators"]
        for name, a in act.items():
            assert a["peak"] == pytest.approx(max(s["peak_abs"][name]
                                                  for s in summary["steps"]))
            assert not a["over_limit"]
        assert "Every actuator stays within its limit." in (out / "actuators.md").read_text()
        rep = verify_file(out / "trajectory.csv", plot=False)
        assert rep.passed, (engine, rep.max_relative, rep.coverage_gap)
        # each flown step's file ends at its planned end, with the state at the grasp
        planned = read_trajectory(cycle).segments
        flown = read_trajectory(out / "trajectory.csv").segments
        assert len(flown) == len(planned)
        for f, p in zip(flown, planned):
            assert f.t[-1] == pytest.approx(p.t[-1], abs=1e-9)
            assert np.abs(f.q[-1] - p.q[-1]).max() < 1e-3
    capsys.readouterr()


def test_saturation_is_applied_and_timed(cycle):
    """With the jacks limited to 60 N the commands exceed the limit: the applied efforts
    never do, and the time above the limit is counted."""
    from dataclasses import replace
    plan = read_trajectory(cycle)
    weak = replace(PARAMS, limits=replace(PARAMS.limits, jack_force_max=60.0))
    res = track(Trajectory(plan.segments[:1]), PARAMS, weak,
                _fast(controller="fbl", continue_on_miss=True))
    step = res.steps[0]
    assert step["peak_abs"]["F_a"] <= 60.0 + 1e-9
    assert step["saturated_s"]["F_a"] + step["saturated_s"]["F_b"] > 0.01


def test_a_missed_target_stops_the_climb_with_the_step_named(cycle):
    plan = read_trajectory(cycle)
    res = track(plan, PARAMS, PARAMS, _fast(capture=1e-12))
    assert res.status == "missed_grasp" and len(res.steps) == 1
    assert res.reason.startswith("step 1: gripper c ended")
    assert not res.summary()["climbed"]


@pytest.mark.parametrize("argv, words", [
    (["--controller", "pid"], "invalid choice: 'pid'"),
    (["--payload", "-1"], "--payload -1.0 kg is invalid"),
    (["--wrench", "1,2"], "--wrench '1,2' is invalid"),
    (["--dt", "0.5"], "--dt 0.5 s is invalid"),
    (["--plant", "LONG"], "--plant robot.L2 = 0.12 m differs from the trajectory's 0.1 m"),
    (["--out", "FILE"], "is a file; give a folder"),
])
def test_bad_track_input_exits_2_in_one_line(cycle, tmp_path, capsys, argv, words):
    long = tmp_path / "long.toml"
    long.write_text("[robot]\nL2 = 0.12\n")
    afile = tmp_path / "afile"
    afile.write_text("")
    argv = [str(long) if a == "LONG" else str(afile) if a == "FILE" else a for a in argv]
    with pytest.raises(SystemExit) if "choice" in words else _no_raise():
        out = [] if "--out" in argv else ["--out", str(tmp_path / "o")]
        code = main(["track", str(cycle), "--interpreted", *out, *argv])
        assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert words in err[-1]
    assert not (tmp_path / "o" / "summary.json").exists()


class _no_raise:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_the_mujoco_twin_connect_anchor_moves_with_eq_data():
    """The MuJoCo plant moves a grasp by eq_data[3:6]: the constraint then holds at the
    new point (efc_pos is zero there) and not at the old one."""
    mujoco = pytest.importorskip("mujoco")
    from climbot.model.closure import home_pose
    from climbot.sim.mujoco_twin import mjcf
    m = mujoco.MjModel.from_xml_string(mjcf(PARAMS.robot, "abc"))
    d = mujoco.MjData(m)
    perm = [m.jnt_dofadr[m.joint(n).id] for n in
            ("x", "y", "psi", "d_a", "d_b", "d_c", "phi_a", "phi_b", "phi_c")]
    q = home_pose(PARAMS)
    d.qpos[perm] = q
    mujoco.mj_forward(m, d)
    grips = np.asarray(model_for(PARAMS).grippers(q))
    m.eq_data[2, 3:6] = [*grips[:, 2], 0.0]
    mujoco.mj_forward(m, d)
    rows = d.efc_id[:d.nefc] == 2
    assert np.abs(d.efc_pos[:d.nefc][rows]).max() < 1e-12
    m.eq_data[2, 3:6] = [grips[0, 2] + 0.01, grips[1, 2], 0.0]
    mujoco.mj_forward(m, d)
    assert np.abs(d.efc_pos[:d.nefc][d.efc_id[:d.nefc] == 2]).max() > 0.009


def test_a_tracking_sweep_maps_failure_and_resumes(cycle, tmp_path, capsys):
    """Pistons 2 and 2.4 kg times payloads 0 and 3 kg under FBL: each record is what a
    direct run gives, a rerun loads all four, and --vary track.payload needs --track."""
    argv = ["sweep", "--track", str(cycle), "--controller", "fbl", "--interpreted",
            "--vary", "robot.m_piston=2,2.4", "--vary", "track.payload=0,3",
            "--out", str(tmp_path / "sw")]
    assert main(argv) == 0
    first = (tmp_path / "sw" / "sweep.csv").read_text()
    rows = list(csv.DictReader(io.StringIO(first)))
    assert [(r["robot.m_piston"], r["track.payload"]) for r in rows] == [
        ("2.0", "0.0"), ("2.0", "3.0"), ("2.4", "0.0"), ("2.4", "3.0")]
    assert rows[0]["status"] == "climbed"
    plan = read_trajectory(cycle)
    heavy = with_payload(Params(robot=PARAMS.robot.__class__(
        **{**PARAMS.robot.__dict__, "m_piston": 2.4})), 3.0)
    direct = track(plan, PARAMS, heavy, _fast(controller="fbl", payload=3.0))
    verdict = direct.summary()
    assert rows[3]["status"] == ("climbed" if verdict["climbed"] else verdict["status"])
    assert rows[3]["reason"] == verdict["reason"]
    assert float(rows[3]["gripper_rms_m"]) == pytest.approx(direct.summary()["tracking"][
        "gripper_rms_m"], rel=1e-12)
    assert_picture(tmp_path / "sw" / "maps.png")
    capsys.readouterr()
    assert main(argv) == 0
    assert "4 of 4 points loaded" in capsys.readouterr().err
    assert (tmp_path / "sw" / "sweep.csv").read_text() == first
    assert main(["sweep", "--vary", "track.payload=0,1", "--out", str(tmp_path / "x")]) == 2
    assert "add --track TRAJECTORY" in capsys.readouterr().err


def test_a_controller_axis_flies_each_controller_on_the_same_grid(cycle, tmp_path, capsys):
    """--vary track.controller=fbl,adaptive beside a payload axis: each record is what a
    direct run of its controller gives, maps.png has both side by side, and a bad spec or
    a --controller beside the axis is refused (exit 2) before any flight."""
    out = tmp_path / "sw"
    argv = ["sweep", "--track", str(cycle), "--interpreted", "--vary",
            "track.controller=fbl,adaptive", "--vary", "track.payload=0,3", "--out", str(out)]
    assert main(argv) == 0
    rows = list(csv.DictReader(io.StringIO((out / "sweep.csv").read_text())))
    assert [(r["track.controller"], r["track.payload"]) for r in rows] == [
        ("fbl", "0.0"), ("fbl", "3.0"), ("adaptive", "0.0"), ("adaptive", "3.0")]
    plan = read_trajectory(cycle)
    for row in rows[1::2]:
        direct = track(plan, PARAMS, with_payload(PARAMS, 3.0),
                       _fast(controller=row["track.controller"], payload=3.0)).summary()
        assert row["status"] == ("climbed" if direct["climbed"] else direct["status"])
        assert float(row["gripper_rms_m"]) == pytest.approx(
            direct["tracking"]["gripper_rms_m"], rel=1e-12)
    assert rows[1]["gripper_rms_m"] != rows[3]["gripper_rms_m"]
    assert_picture(out / "maps.png")
    capsys.readouterr()
    bad = ["sweep", "--track", str(cycle), "--out", str(tmp_path / "bad"), "--vary"]
    assert main(bad + ["track.controller=adaptive,mpc+fast"]) == 2
    err = capsys.readouterr().err
    assert "'mpc+fast'" in err and "+estimate" in err and len(err.strip().splitlines()) == 1
    assert main(bad + ["track.controller=adaptive,adaptive"]) == 2
    assert "twice" in capsys.readouterr().err
    assert main(bad + ["track.controller=adaptive,mpc", "--controller", "fbl"]) == 2
    assert "--controller" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


def test_a_controller_spec_says_every_mpc_choice():
    """with_controller: the modifiers after mpc set its options, what a spec leaves out
    is the default (whatever the base options said), and a modifier on a law is refused."""
    from climbot.control.mpc import MpcOptions
    from climbot.runtime.errors import InputError
    from climbot.sim.track import with_controller
    base = TrackOptions(mpc=MpcOptions(estimate=True, rate_limits=False, rate=50.0))
    full = with_controller(base, "mpc+estimate+free-rates")
    assert full.controller == "mpc" and full.mpc.estimate and not full.mpc.rate_limits
    plain = with_controller(base, "mpc")
    assert not plain.mpc.estimate and plain.mpc.rate_limits and plain.mpc.rate == 50.0
    assert with_controller(base, "mpc+ctm").law == "ctm"
    assert with_controller(base, "fbl").law == "fbl"
    for bad in ("adaptive+estimate", "mpc+estimate+estimate", "mpc+ctm+estimate", "pid"):
        with pytest.raises(InputError):
            with_controller(base, bad)


@pytest.mark.slow
def test_the_compiled_loop_flies_what_the_interpreted_one_does(cycle):
    """The compiled horizon (gcc, what `climbot track` uses) against the interpreted SX:
    the same states and efforts to rounding, on one step."""
    plan = Trajectory(read_trajectory(cycle).segments[:1])
    plant = with_payload(HEAVIER, 1.0)
    a = track(plan, PARAMS, plant, TrackOptions(payload=1.0))
    b = track(plan, PARAMS, plant, _fast(payload=1.0))
    sa, sb = a.trajectory.segments[0], b.trajectory.segments[0]
    assert np.abs(sa.q - sb.q).max() < 1e-12 and np.abs(sa.u - sb.u).max() < 1e-8


def test_the_literal_baseline_leaves_the_strokes_and_track_says_so(tmp_path, capsys):
    """The paper's literal baseline asks jack c for more than its 0.1 m stroke in step 1:
    the flown run reaches its targets, but it is reported as limits_exceeded (exit 1),
    never as a climb; the consistent baseline stays inside and climbs."""
    for variant, code in (("literal", 1), ("consistent", 0)):
        base = tmp_path / variant
        assert main(["baseline", "--variant", variant, "--out", str(base)]) == 0
        out = tmp_path / f"track-{variant}"
        assert main(["track", str(base / "trajectory.csv"), "--interpreted",
                     "--out", str(out)]) == code
        summary = json.loads((out / "summary.json").read_text())
        assert summary["climbed"] == (code == 0)
        if code:
            assert summary["status"] == "limits_exceeded"
            assert summary["reason"].startswith("step 1: d_c leaves the plant's range by")
            assert summary["tracking"]["joint_limit_excess"] > 0.01
        else:
            assert summary["tracking"]["joint_limit_excess"] <= LIMIT_TOLERANCE
    capsys.readouterr()


def test_fly_flies_the_written_cycle_on_mujoco_and_records_it(cycle, tmp_path):
    """--fly's check (climbot.sim.flight) on the optimised cycle at N = 20, refined where it
    missed: pistons +10 % and 1 kg unknown to the adaptive law, on MuJoCo.  It flies; a
    plant far heavier does not, and the record says why."""
    pytest.importorskip("mujoco")
    import shutil

    from climbot.scenario import FlySettings
    from climbot.sim.flight import fly_run
    run = tmp_path / "run"
    shutil.copytree(cycle.parent, run)
    record = fly_run(run, FlySettings())
    assert record["flies"], record
    assert record["targets_reached"] == record["steps"] == 5
    assert record["largest_target_miss_m"] < 1e-3 and record["saturated_s"] == 0.0
    assert json.loads((run / "summary.json").read_text())["flight"] == record
    flown = json.loads((run / "flight" / "summary.json").read_text())
    assert flown["params"]["robot"]["m_piston"] == pytest.approx(2.2)
    from conftest import check_report_page  # the page's verdicts are the summary's
    page = (run / "report.html").read_text()  # its verdict, and a link to the flight's page
    assert "flies: 5 of 5 targets" in page and 'href="flight/report.html"' in page
    check_report_page(run / "report.html")
    heavy = fly_run(run, FlySettings(piston_factor=2.5, payload=12.0))
    assert not heavy["flies"] and heavy["reason"]
    page = (run / "report.html").read_text()
    assert "DOES NOT FLY" in page and "PASSED" not in page
    check_report_page(run / "report.html")


@pytest.mark.parametrize("past", [2e-4, -2e-4])
def test_a_stop_passed_by_a_fraction_of_a_millimetre_fails_the_flight(cycle, past):
    """Step 1 of the optimised cycle flown on a plant whose stroke ends `past` m short of
    the plan's deepest jack (plant = model otherwise): 0.2 mm past the stop is
    limits_exceeded, as the hardware would hit it (the 1 mm once allowed would have
    called it a climb); 0.2 mm inside it flies."""
    from dataclasses import replace
    plan = Trajectory(read_trajectory(cycle).segments[:1])
    deepest = float(plan.segments[0].q[:, 3:6].max())
    plant = replace(PARAMS, limits=replace(PARAMS.limits, d_max=deepest - past))
    result = track(plan, PARAMS, plant, _fast())
    excess = result.steps[0]["joint_limit_excess"]
    if past > 0:
        assert result.status == "limits_exceeded", result.reason
        assert LIMIT_TOLERANCE < excess < 1e-3, excess
    else:
        assert result.status == "ok", result.reason
        assert excess <= LIMIT_TOLERANCE
