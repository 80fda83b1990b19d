"""Manipulation phase: controllers on the same closed-chain dynamics, under unknown load."""

import json

import numpy as np
import pytest

from conftest import assert_picture
from climbot.cli import main
from climbot.control.laws import Gains
from climbot.model.params import Params
from climbot.sim.manipulation import DivergedError, ManipulationSetup, check_convergence, simulate

PARAMS = Params()
SHORT = ManipulationSetup(T=1.0)


def test_computed_torque_with_the_known_load_tracks_to_integration_accuracy():
    res = simulate(PARAMS, SHORT, "ctm_known")
    assert res.tracking_error().max() < 1e-9
    assert np.abs(res.x[:, 0:9] - res.x[:, 18:27]).max() < 1e-9


def test_without_the_load_term_fbl_errs_and_the_adaptive_law_removes_it():
    fbl = simulate(PARAMS, SHORT, "fbl")
    ad = simulate(PARAMS, SHORT, "adaptive")
    last = fbl.t > 0.5
    fbl_rms = np.sqrt(np.mean(fbl.tracking_error()[last] ** 2))
    assert fbl_rms > 1e-2
    assert np.sqrt(np.mean(ad.tracking_error()[last] ** 2)) < 0.05 * fbl_rms
    assert np.all(np.isnan(fbl.trajectory().segments[0].extra["Fx_hat"]))


def test_constant_load_lyapunov_function_never_increases_and_estimate_converges():
    scenario = ManipulationSetup(T=2.0, load="constant", constant_load=(5.0, -8.0, 12.0))
    res = simulate(PARAMS, scenario, "adaptive")
    assert res.V[0] > 0
    assert np.max(np.diff(res.V)) < 1e-9 * res.V[0]
    assert res.V[-1] < 1e-6 * res.V[0]
    assert np.allclose(res.F_hat[-1], [5.0, -8.0, 12.0], rtol=1e-3)


def test_lyapunov_derivative_equals_minus_s_kd_s():
    """Eq. 26 under a constant load: dV/dt = −SᵀK_D S.  Both sides are computed
    independently (V by differences along the simulation, the right side from S)."""
    scenario = ManipulationSetup(T=0.25, dt=2.5e-4, load="constant",
                                 constant_load=(5.0, -8.0, 12.0), sample_every=1)
    res = simulate(PARAMS, scenario, "adaptive")
    dv = np.diff(res.V) / scenario.dt
    mid = 0.5 * (res.Vdot[1:] + res.Vdot[:-1])
    assert np.abs(dv - mid).max() < 1e-3 * np.abs(mid).max()


def test_halving_the_step_changes_the_result_by_less_than_1e_6():
    for controller in ("fbl", "adaptive"):
        change = check_convergence(PARAMS, SHORT, controller)
        assert change["q"] < 1e-6 and change["ee"] < 1e-6, (controller, change)
        assert change["qd"] < 1e-5 and change["F_hat"] < 1e-4, (controller, change)


def test_model_mismatch_changes_the_plant_not_the_controller():
    exact = simulate(PARAMS, SHORT, "ctm_known")
    mismatched = ManipulationSetup(T=1.0, mismatch=0.1)
    with pytest.raises(DivergedError, match="ctm_known: the closed loop diverged"):
        simulate(PARAMS, mismatched, "ctm_known")  # no feedback: a 10 % mass error diverges
    assert exact.tracking_error().max() < 1e-9
    fbl = simulate(PARAMS, mismatched, "fbl")
    ad = simulate(PARAMS, mismatched, "adaptive")
    assert ad.tracking_error()[-1] < 0.1 * fbl.tracking_error()[-1]


def test_bad_scenarios_are_refused():
    with pytest.raises(ValueError, match=r"mismatch = -2 is invalid"):
        ManipulationSetup(mismatch=-2)
    with pytest.raises(ValueError, match=r"load = 'gusty' is invalid"):
        ManipulationSetup(load="gusty")
    with pytest.raises(ValueError, match=r"Gains.kd = -1 is invalid"):
        Gains(kd=-1)
    with pytest.raises(ValueError, match=r"dt = 0.0 s is invalid"):
        ManipulationSetup(dt=0.0)


def test_manipulate_writes_files_that_pass_verify(tmp_path, capsys):
    pytest.importorskip("mujoco")
    out = tmp_path / "man"
    assert main(["manipulate", "--T", "1", "--out", str(out), "--interpreted"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["tracking"]["adaptive"]["rms_m"] < summary["tracking"]["fbl"]["rms_m"]
    assert len(summary["paper_claims"]) == 3
    for name in ("path.png", "estimates.png", "inputs.png"):
        assert_picture(out / name)
    for name in ("fbl/trajectory.csv", "adaptive/trajectory.csv"):
        assert (out / name).stat().st_size > 0
    header = (out / "adaptive" / "trajectory.csv").read_text().splitlines()[0]
    assert header.endswith("Fx,Fy,Mz,Fx_hat,Fy_hat,Mz_hat")
    capsys.readouterr()
    assert main(["verify", str(out)]) == 0
    assert capsys.readouterr().out.count("PASS") == 2


def test_a_step_too_large_is_one_line_not_a_traceback(tmp_path, capsys):
    assert main(["manipulate", "--dt", "0.05", "--interpreted", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "error: fbl: the closed loop diverged before t = " in err[-1]
    assert "dt = 0.05 s" in err[-1] and "Traceback" not in "\n".join(err)
