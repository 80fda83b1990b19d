"""Benchmark: the step-1 OCP in climbot beside the same problem in rockit, same machine.

    python scripts/bench_ocp.py [--N 40] [--repeat 3] [--json FILE] [--skip-rockit]

The problem (issue 4): step 1, gripper c to the right pole at (W, H) with its
limb at the approach angle (15° on the default truss), motor e passive,
grippers a and b pinned, jacks in [0, 0.1], J = ∫Σ(u/u_ref)² dt, N = 40, from home,
at rest at both ends.

climbot: Hermite-Simpson, implicit dynamics (accelerations and reactions
are decision variables), independent coordinates only in the defects.
rockit (`rockit-meco`, benchmark only), in two forms:
  * explicit: ẋ = (v, forward_dynamics(q, v, u)) from climbot's KKT forward
    dynamics, the grasps holding through the acceleration-level constraint;
  * implicit: the same DAE as climbot's transcription, with accelerations and
    grasp reactions as algebraic states and the inverse-dynamics residual and
    the acceleration-level constraint as algebraic equations.
It uses DirectCollocation(N, degree 4 Radau) and piecewise-linear controls
(order 1), with and without expand.  A rockit solve that fails is reported
with IPOPT's status (error_on_fail is off).  Both start from the consistent baseline, and
both use IPOPT with MUMPS and an exact Hessian.

Each time is the minimum over --repeat solves from the same initial guess
(the problems are built once).
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import casadi as ca
import numpy as np

from climbot.files import atomic_write_json
from climbot.gait import boundary_configurations, paper_gait
from climbot.kinematics import EFFORTS, NQ, motor_index
from climbot.params import CollisionModel, Params
from climbot.kinematics import joint_bounds
from ocp.step import GaitProblem, OCPOptions, approach_angle, baseline_guess


def bench_climbot(params: Params, N: int, repeat: int) -> tuple[dict, object]:
    t0 = time.perf_counter()
    gait = paper_gait(params)
    problem = GaitProblem(gait, 0, 0, OCPOptions(N=N), params.collision)
    build = time.perf_counter() - t0
    best = None
    for _ in range(repeat):
        res = problem.solve(("tau_e",), params, gait)
        if best is None or res.solve_time < best.solve_time:
            best = res
    return {"J": best.cost, "status": best.status, "iterations": best.iterations,
            "solve_s": best.solve_time, "s_per_iteration": best.solve_time / best.iterations,
            "build_s": build, "nlp_size": best.config["nlp_size"], "valid": best.valid}, best


def bench_rockit(params: Params, N: int, repeat: int, expand: bool, max_wall: float,
                 form: str = "explicit", start=None) -> dict:
    """One rockit configuration; `start` (a climbot OCPResult) replaces the baseline guess."""
    from rockit import DirectCollocation, Ocp
    from climbot import model_for
    model = model_for(params)
    gait = paper_gait(params)
    guess = baseline_guess(params, gait, 0, 0, ("tau_e",), N)
    if start is not None:  # climbot's optimum as the initial guess
        seg = start.trajectory.segments[0]
        guess.q[0], guess.v[0], guess.a[0], guess.u[0] = seg.q, seg.qd, seg.qdd, seg.u
        inv = model.inverse_dynamics_function("ab", "tau_e")
        guess.lam[0] = np.array([np.asarray(inv(q, v, a, np.zeros(3))[1]).ravel()
                                 for q, v, a in zip(seg.q, seg.qd, seg.qdd)])
    fd = model.forward_dynamics_function("ab")
    ratings = np.array(params.limits.ratings())
    passive = EFFORTS.index("tau_e")
    active = [j for j in range(6) if j != passive]
    t_build = time.perf_counter()
    ocp = Ocp(T=params.truss and 1.0)
    q = ocp.state(NQ)
    v = ocp.state(NQ)
    w = ocp.control(5, order=1)
    u6 = ca.vertcat(*[w[active.index(j)] * ratings[j] if j != passive else 0 for j in range(6)])
    ocp.set_der(q, v)
    if form == "explicit":
        ocp.set_der(v, fd(q, v, u6, ca.DM.zeros(3))[0])
    else:  # the implicit form, as climbot transcribes it: accelerations and reactions algebraic
        acc = ocp.algebraic(NQ)
        lam = ocp.algebraic(4)
        grasp = model.grasp("ab")
        amat = grasp.jacobian(q)
        ocp.set_der(v, acc)
        ocp.add_alg((model.mass_matrix(q) @ acc + model.bias(q, v) - ca.DM(model.B) @ u6
                     - amat.T @ (100 * lam)) / ca.DM([100, 100, 10, 100, 100, 100, 10, 10, 10]))
        ocp.add_alg(amat @ acc + grasp.drift(q, v))
    ocp.add_objective(ocp.integral(ca.sumsqr(w)))
    lo, hi = joint_bounds(params.limits)
    for i in range(3, NQ):
        ocp.subject_to(lo[i] <= (q[i] <= hi[i]))
    wmax = np.array(params.limits.effort_limits()) / ratings
    for i, j in enumerate(active):
        ocp.subject_to(-wmax[j] <= (w[i] <= wmax[j]))
    q0 = boundary_configurations(params, gait)[0]
    ocp.subject_to(ocp.at_t0(q) == q0)
    ocp.subject_to(ocp.at_t0(v) == 0)
    grip_c = model.grippers(q)[:, 2]
    t = params.truss
    ocp.subject_to(ocp.at_tf(grip_c) == ca.vertcat(t.W, t.H))
    ocp.subject_to(ocp.at_tf(q[2] + q[motor_index("c")]) == approach_angle(params, gait))
    ind = model.independent_indices("tau_e")
    ocp.subject_to(ocp.at_tf(v[ind]) == 0)  # the rest follows from A v = 0
    ocp.solver("ipopt", {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                         "ipopt.tol": 1e-8, "expand": expand,
                         "ipopt.max_wall_time": float(max_wall), "error_on_fail": False})
    ocp.method(DirectCollocation(N=N))
    times = np.linspace(0.0, 1.0, 2 * N + 1)

    def along(values):  # rockit's array initial guesses hit a bug; give functions of t
        fn = ca.interpolant("guess", "linear", [times], values.T.ravel(order="F").tolist())
        return fn(ocp.t)

    ocp.set_initial(q, along(guess.q[0]))
    ocp.set_initial(v, along(guess.v[0]))
    ocp.set_initial(w, along(guess.u[0][:, active] / ratings[active]))
    if form == "implicit":
        ocp.set_initial(acc, along(guess.a[0]))
        ocp.set_initial(lam, along(guess.lam[0] / 100))
    best = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        try:
            sol = ocp.solve()
            stats, J = sol.stats, float(sol.value(ocp.objective))
        except RuntimeError:  # rockit raises on failure; keep IPOPT's status and last J
            opti = ocp._method.opti
            stats, J = opti.stats(), float(opti.debug.value(opti.f))
        wall = time.perf_counter() - t0
        if best is None or wall < best["solve_s"]:
            best = {"J": J, "status": stats["return_status"],
                    "iterations": stats["iter_count"], "solve_s": wall,
                    "s_per_iteration": wall / max(stats["iter_count"], 1)}
    best["build_and_first_solve_s"] = time.perf_counter() - t_build
    best["expand"] = expand
    best["form"] = form
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--skip-rockit", action="store_true")
    ap.add_argument("--rockit-expand", choices=("both", "yes", "no"), default="both",
                    help="rockit with expand=True, False or both")
    ap.add_argument("--rockit-form", choices=("explicit", "implicit", "both"),
                    default="both", help="rockit with the explicit or the implicit form")
    ap.add_argument("--rockit-start", choices=("baseline", "climbot"), default="baseline",
                    help="rockit's initial guess: the consistent baseline (as climbot's) or "
                         "climbot's optimum (checks that both solve the same problem)")
    ap.add_argument("--max-wall", type=float, default=1800.0,
                    help="IPOPT wall-time limit per rockit solve, s (its status says if hit)")
    args = ap.parse_args(argv)
    params = Params(collision=CollisionModel(enabled=False))  # rockit's model has no lines
    climbot_res, optimum = bench_climbot(params, args.N, args.repeat)
    res = {"casadi": ca.__version__, "N": args.N, "climbot": climbot_res,
           "rockit_start": args.rockit_start}
    c = res["climbot"]
    print(f"climbot  J = {c['J']:.6f}  {c['status']}, {c['iterations']} it, solve "
          f"{c['solve_s']:.3f} s (build {c['build_s']:.2f} s), NLP {c['nlp_size']}", flush=True)
    if not args.skip_rockit:
        choice = {"both": (True, False), "yes": (True,), "no": (False,)}[args.rockit_expand]
        forms = ("implicit", "explicit") if args.rockit_form == "both" else (args.rockit_form,)
        for form, expand in itertools.product(forms, choice):
            r = bench_rockit(params, args.N, args.repeat, expand, args.max_wall, form,
                             optimum if args.rockit_start == "climbot" else None)
            res[f"rockit_{form}_expand_{expand}"] = r
            print(f"rockit ({form}, expand={expand})  J = {r['J']:.6f}  {r['status']}, "
                  f"{r['iterations']} it, solve {r['solve_s']:.3f} s "
                  f"({r['s_per_iteration'] * 1e3:.1f} ms/it)   "
                  f"time ratio rockit/climbot = {r['solve_s'] / c['solve_s']:.1f}, "
                  f"J difference {100 * (r['J'] - c['J']) / c['J']:+.2f} %", flush=True)
    if args.json:
        atomic_write_json(args.json, json.loads(json.dumps(res, default=str)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
