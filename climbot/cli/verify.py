"""`climbot verify`: replay trajectory files in MuJoCo and compare."""

from __future__ import annotations

import math
from pathlib import Path

from climbot.cli.common import command
from climbot.io.clearance import clearance_lines
from climbot.model.resolution import resolution_line
from climbot.runtime.errors import InputError


def add_parser(sub) -> None:
    p = command(sub, "verify", "replay trajectory files in MuJoCo and compare")
    p.add_argument("target", help="a trajectory.csv, or a folder searched for them")
    p.add_argument("--tol", type=float, default=1e-6,
                   help="largest accepted relative acceleration difference (default 1e-6)")
    p.set_defaults(run=run)


def _print_report(path, rep) -> None:
    verdict = "PASS" if rep.passed else "FAIL"
    print(f"{verdict} {path}: {rep.samples} samples, max relative difference "
          f"{rep.max_relative:.2e} (tol {rep.tol:g}); "
          + "; ".join(clearance_lines(rep.clearance, enabled=True))
          + (f"; {rep.coverage_gap}" if rep.coverage_gap else ""))
    print("  per joint max |Δq̈|: " + ", ".join(f"{k} {v:.1e}"
                                                for k, v in rep.per_joint.items()))
    print("  " + resolution_line(rep.resolution))
    if rep.grippers:
        worst = min(rep.grippers, key=lambda g: g["slip_margin"])
        bad = [g for g in rep.grippers if not g["holds"]]
        verdict = "every grasp holds" if not bad else f"{len(bad)} grasp(s) SLIP OR BREAK"
        print(f"  grippers: {verdict}; least margin to slip "
              f"{100 * worst['slip_margin']:.0f} % (step {worst['step']}, gripper "
              f"{worst['gripper']}: {worst['along_N']:.1f} N along the {worst['member']} "
              f"of {worst['along_limit_N']:g} N)")


def run(args) -> int:
    from climbot.sim.mujoco_twin import require_mujoco
    from climbot.sim.verify import find_trajectories, verify_file
    require_mujoco("climbot verify")
    if not (math.isfinite(args.tol) and args.tol > 0):
        raise InputError(f"--tol {args.tol} is invalid: give a relative tolerance > 0, e.g. "
                         f"1e-6")
    paths = find_trajectories(Path(args.target))
    failed = 0
    for path in paths:  # every file is checked and reported, whatever the others gave
        try:
            rep = verify_file(path, tol=args.tol)
        except InputError as exc:
            if not Path(args.target).is_dir():  # the one file the user named: bad input
                raise
            print(f"FAIL {path}: {exc}")
            failed += 1
            continue
        _print_report(path, rep)
        failed += not rep.passed
    if len(paths) > 1:
        print(f"verify: {len(paths) - failed} of {len(paths)} files passed")
    from climbot.io.report_page import refresh_verified
    refresh_verified(Path(args.target), paths)  # report.html: the verdicts just written
    return 1 if failed else 0
