"""Redraw the README's picture, docs/images/cycle.png, from a run of the main job.

    climbot optimise --workers 2                      # writes results/optimised/
    python scripts/readme_images.py [results/optimised]

It draws `climbot.io.plots.plot_filmstrip` of the run's trajectory.csv with the
parameters of its summary.json, so the picture is the figures' own style, not a
hand-made one.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from climbot.io.files import read_trajectory
from climbot.io.plots import plot_filmstrip
from climbot.model.params import params_from_dict

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", nargs="?", type=Path, default=ROOT / "results" / "optimised")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "images" / "cycle.png")
    args = ap.parse_args(argv)
    summary = json.loads((args.run / "summary.json").read_text())
    traj = read_trajectory(args.run / "trajectory.csv")
    J = summary["cycle"]["J"]
    plot_filmstrip(traj, params_from_dict(summary["params"]), args.out,
                   f"The optimised cycle on the paper's truss: J = {J:.4f}, passive "
                   + "-".join(s["passive"] or "none" for s in summary["steps"]))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
