"""The peer: climbot's step-1 and cycle problems in rockit, as a user of rockit would write them.

    python scripts/rockit_peer.py step [--N 40]
    python scripts/rockit_peer.py cycle [--N 40] [--schedule tau_d,tau_e,tau_d,tau_d,tau_d]

Prints one JSON line: J, IPOPT's status, iterations, the solve's wall time
and the whole process's time so far.  `scripts/bench_ocp.py` runs it beside
`climbot optimise` in alternating subprocesses.

The formulation (rockit 0.6.7, `rockit-meco`, benchmark only): multiple
shooting with one RK4 step per interval; states q and v (9 each);
piecewise-constant controls: the accelerations a (9, with q̇ = v, v̇ = a),
the active efforts over their ratings (5) and the grasp reactions over
100 N (4).  At every node: the inverse-dynamics residual
M a + h − B u − Aᵀ lam = 0 (climbot's virtual-work force, the same
expression the optimiser uses), the grasps' pins (after the first node),
the strokes, motor ranges and effort limits, and the singularity margin of
both grasping motors.  The first pose is fixed and at rest, the last at rest
on the step's target (step 1 also at the approach angle).  A cycle is five
rockit stages whose switch poses are free and shared.  J = ∫Σ w² dt.
Piecewise-linear controls (rockit's order=1) did not converge in the
earlier benchmark; piecewise-constant ones do.

It uses climbot only for the robot's numbers, the sites, the baseline
initial guess (as climbot's own solver does) and the model's SX Functions.
"""

from __future__ import annotations

import argparse
import json
import time

START = time.perf_counter()

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402

from climbot.gait.boundary import boundary_configurations  # noqa: E402
from climbot.gait.steps import paper_gait  # noqa: E402
from climbot.model.dynamics import model_for  # noqa: E402
from climbot.model.kinematics import EFFORTS, NQ, joint_bounds, motor_index  # noqa: E402
from climbot.model.params import LIMBS, CollisionModel, Params  # noqa: E402
from ocp.problem import OCPOptions, approach_angle, baseline_guess  # noqa: E402
from ocp.transcription import DYNAMICS_SCALE, REACTION_SCALE, chain_dets  # noqa: E402

BEST_SCHEDULE = ("tau_d", "tau_e", "tau_d", "tau_d", "tau_d")


def add_stage(ocp, stage, params, gait, k, passive, N, guess, margin_frac):
    """One gait step as a rockit stage; returns its (q, v) states."""
    from rockit import MultipleShooting
    model = model_for(params)
    st = gait.steps[k]
    ratings = np.array(params.limits.ratings())
    active = [j for j in range(6) if EFFORTS[j] != passive]
    q, v = stage.state(NQ), stage.state(NQ)
    a, w, lam = stage.control(NQ), stage.control(len(active)), stage.control(4)
    stage.set_der(q, v)
    stage.set_der(v, a)
    u = ca.vertcat(*[w[active.index(j)] * ratings[j] if j in active else 0 for j in range(6)])
    grasp = model.grasp(st.grasping)
    resid = (model.bound(model.symbolic.generalised_force)(q, v, a) - ca.DM(model.B) @ u
             - grasp.jacobian(q).T @ (REACTION_SCALE * lam)) / ca.DM(DYNAMICS_SCALE)
    stage.subject_to(resid == 0)
    grip = model.grippers(q)
    for limb, site in st.holds:
        stage.subject_to(grip[:, LIMBS.index(limb)] == ca.DM(site.position(params.truss)),
                         include_first=False)
    lo, hi = joint_bounds(params.limits)
    for i in range(3, NQ):
        stage.subject_to(lo[i] <= (q[i] <= hi[i]), include_first=False)
    wmax = np.array(params.limits.effort_limits()) / ratings
    for i, j in enumerate(active):
        stage.subject_to(-wmax[j] <= (w[i] <= wmax[j]))
    configs = boundary_configurations(params, gait)
    dets0 = np.asarray(chain_dets(model, st.grasping)(configs[k])).ravel()
    dets = chain_dets(model, st.grasping)(q)
    along = np.asarray(chain_dets(model, st.grasping).map(2 * N + 1)(guess.q[0].T))
    for i in range(2):
        sign = 1.0 if np.median(along[i]) > 0 else -1.0
        stage.subject_to(sign * dets[i] >= margin_frac * abs(dets0[i]), include_first=False)
    stage.add_objective(stage.integral(ca.sumsqr(w)))
    stage.method(MultipleShooting(N=N, M=1, intg="rk"))
    times = np.linspace(0.0, st.duration, 2 * N + 1)

    def along_t(values):
        fn = ca.interpolant(f"guess{k}", "linear", [times], values.T.ravel(order="F").tolist())
        return fn(stage.t)

    stage.set_initial(q, along_t(guess.q[0]))
    stage.set_initial(v, along_t(guess.v[0]))
    stage.set_initial(a, along_t(guess.a[0]))
    stage.set_initial(w, along_t(guess.u[0][:, active] / ratings[active]))
    stage.set_initial(lam, along_t(guess.lam[0] / REACTION_SCALE))
    return q, v, model


def solve(problem: str, N: int, schedule: tuple, mumps: str = "automatic") -> dict:
    from rockit import Ocp
    params = Params(collision=CollisionModel(enabled=False))
    gait = paper_gait(params)
    margin = OCPOptions().singularity_margin
    configs = boundary_configurations(params, gait)
    steps = [0] if problem == "step" else list(range(len(gait.steps)))
    ocp = Ocp()
    states = []
    for k in steps:
        st = gait.steps[k]
        stage = ocp.stage(t0=float(gait.start_times()[k]), T=st.duration)
        guess = baseline_guess(params, gait, k, k, (schedule[k],), N)
        states.append((stage, *add_stage(ocp, stage, params, gait, k, schedule[k], N, guess,
                                         margin)))
    first, last = states[0], states[-1]
    ocp.subject_to(first[0].at_t0(first[1]) == configs[0])
    ocp.subject_to(first[0].at_t0(first[2]) == 0)
    for (s0, q0, v0, _), (s1, q1, v1, _) in zip(states, states[1:]):
        ocp.subject_to(s0.at_tf(q0) == s1.at_t0(q1))
        ocp.subject_to(s0.at_tf(v0) == 0)
        ocp.subject_to(s1.at_t0(v1) == 0)
    for (stage, q, _, model), k in zip(states, steps):
        st = gait.steps[k]
        if st.target is not None:
            grip = model.grippers(stage.at_tf(q))[:, LIMBS.index(st.moving)]
            ocp.subject_to(grip == ca.DM(st.target.position(params.truss)))
    stage, q, v, model = last
    ocp.subject_to(stage.at_tf(v) == 0)
    if problem == "step":
        ocp.subject_to(stage.at_tf(q[2] + q[motor_index(gait.steps[0].moving)])
                       == approach_angle(params, gait))
    else:
        ocp.subject_to(stage.at_tf(q) == configs[len(gait.steps)])
    from ocp.solver import MUMPS_OPTIONS
    ocp.solver("ipopt", {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                         "ipopt.tol": 1e-8, "ipopt.linear_solver": "mumps", "expand": True,
                         "error_on_fail": False,
                         **(MUMPS_OPTIONS if mumps == "climbot" else {})})
    t0 = time.perf_counter()
    sol = ocp.solve()
    solve_s = time.perf_counter() - t0
    stats = sol.stats
    J = float(sum(sol.value(s.objective) for s, *_ in states))
    return {"tool": "rockit", "problem": problem, "N": N,
            "schedule": [schedule[k] for k in steps],
            "J": J, "status": stats["return_status"], "success": bool(stats["success"]),
            "iterations": int(stats["iter_count"]), "solve_s": solve_s,
            "variables": int(ocp._method.opti.nx) if hasattr(ocp._method, "opti") else None,
            "process_s": time.perf_counter() - START}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problem", choices=("step", "cycle"))
    ap.add_argument("--N", type=int, default=40)
    ap.add_argument("--schedule", default=",".join(BEST_SCHEDULE))
    ap.add_argument("--mumps", choices=("automatic", "climbot"), default="automatic",
                    help="MUMPS's own ordering and scalings (IPOPT's defaults), or climbot's "
                         "(ocp.solver.MUMPS_OPTIONS)")
    args = ap.parse_args(argv)
    schedule = tuple(s.strip() for s in args.schedule.split(","))
    if args.problem == "step":
        schedule = ("tau_e",) + schedule[1:]
    print(json.dumps(solve(args.problem, args.N, schedule, args.mumps)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
