"""The `climbot` command line.  Parsing and printing only; the work is done in the library."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from .closure import UnreachableError, home_pose
from .dynamics import SingularActiveSet, model_for
from .kinematics import COORDINATES, EFFORTS
from .params import LIMBS, Params, Truss


def _truss_args(parser: argparse.ArgumentParser) -> None:
    t = Truss()
    parser.add_argument("--W", type=float, default=t.W, help=f"pole spacing, m (default {t.W})")
    parser.add_argument("--h", type=float, default=t.h, help=f"rung spacing, m (default {t.h})")
    parser.add_argument("--H", type=float, default=t.H,
                        help=f"grasp height of gripper c in step 1, m (default {t.H})")


def _params(args) -> Params:
    return Params(truss=Truss(W=args.W, h=args.h, H=args.H))


def home_report(params: Params) -> dict:
    """The home pose and its static efforts for each passive choice (plain data)."""
    model = model_for(params)
    q = home_pose(params)
    zeros = np.zeros(9)
    grippers = np.asarray(model.grippers(q))
    report = {
        "truss": {"W": params.truss.W, "h": params.truss.h, "H": params.truss.H},
        "home": dict(zip(COORDINATES, q.tolist())),
        "grippers": {k: grippers[:, i].tolist() for i, k in enumerate(LIMBS)},
        "static_efforts": {},
    }
    for passive in ("tau_d", "tau_e", ()):
        u, lam, _ = model.inverse_dynamics_function("ab", passive)(q, zeros, zeros, np.zeros(3))
        label = passive or "all_active"
        report["static_efforts"][label] = {
            "efforts": dict(zip(EFFORTS, np.asarray(u).ravel().tolist())),
            "grasp_reactions": np.asarray(lam).ravel().tolist(),
        }
    return report


def _clean(value: float, tol: float = 5e-10) -> float:
    """Round-off to exact zero for display (no '-0.000')."""
    return 0.0 if abs(value) < tol else value


def cmd_model(args) -> int:
    report = home_report(_params(args))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))
    print(f"Home pose on a truss W = {args.W} m (grippers a, b grasp at (0, 0), (W, 0)):")
    for name, value in report["home"].items():
        shown = f"{math.degrees(value):9.3f}°" if name.startswith(("psi", "phi")) \
            else f"{value:9.4f} m"
        print(f"  {name:6s}{shown}")
    for k, (x, y) in report["grippers"].items():
        print(f"  gripper {k} at ({_clean(x):.4f}, {_clean(y):.4f}) m")
    print("Static efforts holding the home pose (F in N, tau in N·m):")
    print("  passive     " + "".join(f"{n:>9s}" for n in EFFORTS))
    for label, entry in report["static_efforts"].items():
        print(f"  {label:12s}" + "".join(f"{_clean(v):9.3f}" for v in entry["efforts"].values()))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="climbot", description="Design, optimal control and simulation of a truss climber.")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("model", help="print the home pose and its static efforts")
    _truss_args(p)
    p.add_argument("--json", help="also write the report to this JSON file")
    p.set_defaults(run=cmd_model)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except (UnreachableError, SingularActiveSet, ValueError) as exc:
        print(f"climbot {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
