"""`climbot track`: fly a trajectory file in closed loop on a plant robot."""

from __future__ import annotations

import math
from pathlib import Path

from climbot.cli.common import (command, controller_arg, info, interpreted_arg, large_arg,
                                out_arg, plant_engine_arg)
from climbot.io.files import writable_folder
from climbot.runtime.errors import InputError


def add_parser(sub) -> None:
    p = command(sub, "track", "fly a trajectory file in closed loop (CTM, FBL or the adaptive "
                              "controller) on a plant robot, climbot's or MuJoCo's")
    p.add_argument("trajectory", help="a docs/model.md trajectory.csv (its summary.json beside it "
                                      "gives the model's parameters)")
    controller_arg(p, "computed torque with PD, feedback linearisation, the adaptive "
                      "controller estimating the load (default), or model-predictive control "
                      "re-planning each step from the measured state (mpc)")
    p.add_argument("--robot", default=None, metavar="SCENARIO",
                   help="scenario of the robot the file was planned for (the controller's "
                        "model); default: the summary.json beside the file")
    p.add_argument("--plant", default=None, metavar="SCENARIO",
                   help="scenario TOML of the robot flown (masses, inertias, limits); "
                        "default: the model itself")
    p.add_argument("--payload", type=float, default=0.0,
                   help="point mass at the chassis centroid, unknown to the controller, kg")
    p.add_argument("--wrench", default=None, metavar="FX,FY,MZ",
                   help="constant wrench the moving gripper exerts, N, N, N·m")
    plant_engine_arg(p, "climbot's rigid-grasp model (RK4, compiled) or MuJoCo with its "
                        "grasps switched by eq_active")
    p.add_argument("--dt", type=float, default=1e-3,
                   help="control period, s (default 1e-3: a 1 kHz loop)")
    p.add_argument("--push", default=None, metavar="J,AT",
                   help="an impulse of J N·s along +x (or JX,JY,AT: any direction) at the "
                        "chassis centroid at time AT s, the grasps holding; the same for "
                        "every controller")
    p.add_argument("--noise", default=None, metavar="SQ,SV",
                   help="white Gaussian measurement errors of standard deviation SQ on every "
                        "coordinate the controller reads (m or rad) and SV on every rate "
                        "(m/s or rad/s), drawn anew each control period; the same for every "
                        "controller")
    p.add_argument("--noise-seed", type=int, default=0, metavar="N",
                   help="seed of the measurement noise (default 0): the same seed, the same "
                        "noise")
    mpc_args(p)
    large_arg(p, "track control steps")
    p.add_argument("--continue-on-miss", action="store_true",
                   help="after a missed grasp target, close the gripper where it is and fly "
                        "on (the run still counts as failed)")
    out_arg(p, "results/track")
    interpreted_arg(p, "do not compile the loop (no C compiler needed; about 8 times slower)")
    p.set_defaults(run=run)


def mpc_args(p) -> None:
    """--mpc-rate, --mpc-horizon, --mpc-solver, --mpc-inner, --estimate, --mpc-free-rates,
    --mpc-grip-margin (`climbot.control.mpc.MpcOptions`)."""
    from climbot.control.mpc import MPC_INNER, MPC_SOLVERS, MpcOptions
    d = MpcOptions()
    p.add_argument("--mpc-rate", type=float, default=d.rate, metavar="HZ",
                   help=f"with --controller mpc: solves per second (default {d.rate:g}); "
                        f"its prediction is tracked at --dt between")
    p.add_argument("--mpc-horizon", type=int, default=d.horizon, metavar="N",
                   help=f"with --controller mpc: stages of the prediction, each 1/rate s "
                        f"(default {d.horizon})")
    p.add_argument("--mpc-solver", default=d.solver, choices=MPC_SOLVERS,
                   help="with --controller mpc: rti, one HPIPM QP per solve (default), or "
                        "ipopt, re-solved to convergence (the reference, slow)")
    p.add_argument("--mpc-inner", default=d.inner, choices=MPC_INNER,
                   help="with --controller mpc: the 1 kHz law that tracks the prediction: "
                        "adaptive (default; it learns the masses the model lacks) or ctm "
                        "(computed torque of the model)")
    p.add_argument("--estimate", action="store_true",
                   help="with --controller mpc: each step's MPC plans with the masses the "
                        "adaptive inner law has learnt by the step's start")
    p.add_argument("--mpc-free-rates", action="store_true",
                   help="with --controller mpc: let the efforts change faster than the "
                        "actuators' rate limits (as the laws do; neither plant enforces them)")
    p.add_argument("--mpc-grip-margin", type=float, default=d.grip_margin, metavar="F",
                   help=f"with --controller mpc: the fraction of each gripper's hold kept "
                        f"in reserve for what the prediction misses (default "
                        f"{d.grip_margin:g})")


def mpc_options(args):
    """The MpcOptions of parsed arguments (compiled unless --interpreted)."""
    from climbot.control.mpc import MpcOptions
    return MpcOptions(rate=args.mpc_rate, horizon=args.mpc_horizon, solver=args.mpc_solver,
                      rate_limits=not args.mpc_free_rates, inner=args.mpc_inner,
                      estimate=args.estimate, grip_margin=args.mpc_grip_margin,
                      compiled=not getattr(args, "interpreted", False))


def _floats(text: str) -> tuple:
    """The comma-separated numbers of a flag's value, or () if one is not a number."""
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        return ()


def _push(text: str | None) -> tuple:
    if text is None:
        return ()
    values = _floats(text)
    if len(values) == 2:
        values = (values[0], 0.0, values[1])
    if len(values) != 3 or not all(math.isfinite(v) for v in values) or values[2] < 0:
        raise InputError(f"--push {text!r} is invalid: give J,AT or JX,JY,AT (N·s and s, "
                         f"AT >= 0), e.g. 2,0.5")
    return values


def _noise(text: str | None) -> tuple:
    if text is None:
        return ()
    values = _floats(text)
    if len(values) != 2 or not all(math.isfinite(v) and v >= 0 for v in values):
        raise InputError(f"--noise {text!r} is invalid: give SQ,SV, the standard deviations "
                         f"of the reading in m or rad and in m/s or rad/s, each >= 0, e.g. "
                         f"1e-4,1e-3")
    return values


def _wrench(text: str | None) -> tuple:
    if text is None:
        return (0.0, 0.0, 0.0)
    values = _floats(text)
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise InputError(f"--wrench {text!r} is invalid: give FX,FY,MZ in N, N and N·m, "
                         f"e.g. 0,-10,0")
    return values


def run(args) -> int:
    from climbot.scenario import load
    from climbot.sim.track import TrackOptions, check_periods, track, with_payload
    from climbot.sim.verify import flight_input
    opts = TrackOptions(controller=args.controller, engine=args.plant_engine, dt=args.dt,
                        payload=args.payload, wrench=_wrench(args.wrench),
                        continue_on_miss=args.continue_on_miss,
                        compiled=not args.interpreted, large=args.large,
                        push=_push(args.push), noise=_noise(args.noise),
                        noise_seed=args.noise_seed, mpc=mpc_options(args))
    robot = load(args.robot, "robot").params if args.robot else None
    given = flight_input(Path(args.trajectory), robot, out=args.out)
    traj, model = given.trajectory, given.model
    check_periods(traj, opts)
    plant = load(args.plant, "plant").params if args.plant else model
    plant = with_payload(plant, opts.payload)
    out = writable_folder(args.out)
    info(f"climbot track: {args.controller} on the {args.plant_engine} plant, payload "
         f"{args.payload:g} kg, {len(traj.segments)} steps of {args.trajectory} ...")
    result = track(traj, model, plant, opts, source=str(args.trajectory), progress=True)
    summary = result.write(out)
    _report(summary, result, opts.capture)
    print(f"wrote trajectory.csv, summary.json, tracking.png to {out}" if summary.get(
        "flown", True) else f"wrote summary.json to {out} (the first step diverged: nothing "
                            f"was flown)")
    return 0 if summary["climbed"] else 1


def _report(summary: dict, result, capture: float) -> None:
    t = summary["tracking"]
    print(f"{summary['status']}: {t['targets_reached']} of {t['steps_planned']} grasp targets "
          f"reached within {capture * 1e3:g} mm; moving gripper error RMS "
          f"{t['gripper_rms_m']:.3e} m, max {t['gripper_max_m']:.3e} m")
    print("peak |effort| / limit: " + ", ".join(f"{n} {v:.2f}"
                                                 for n, v in t["peak_over_limit"].items()))
    saturated = {n: v for n, v in t["saturated_s"].items() if v > 0}
    print("saturated: " + (", ".join(f"{n} {v:.3f} s" for n, v in saturated.items())
                           if saturated else "never"))
    mpc = summary.get("mpc")
    if mpc:
        print(f"MPC ({mpc['solver']}, {1 / mpc['period_s']:.0f} Hz, {mpc['horizon']} stages): "
              f"{mpc['solves']} solves, median {mpc['median_ms']:.2f} ms, p95 "
              f"{mpc['p95_ms']:.2f} ms, max {mpc['max_ms']:.2f} ms; {mpc['overruns']} "
              f"overran the period")
    print(f"largest grasp reaction {t['largest_reaction_N']:.1f} N; "
          f"{result.simulated:.2f} s flown in {result.wall_time:.3f} s "
          f"({result.real_time_factor:.0f} x real time)")
    if summary["reason"]:
        print(f"failed: {summary['reason']}")
