"""`climbot config`: the default scenario (or a file's, checked) as a TOML file."""

from __future__ import annotations

import sys
from pathlib import Path

from climbot.cli.common import command, config_arg, info
from climbot.io.files import writable_file

GAIT_HINT = ("\n# No [[gait.steps]]: the paper's five-step cycle on this truss. To write "
             "a gait,\n# give one table per step, e.g. (see scenarios/paper.toml):\n"
             "# [[gait.steps]]\n# grasping = \"ab\"\n# target = \"1:0.4\"\n"
             "# duration = 1.0\n# passive = \"tau_e\"\n")


def add_parser(sub) -> None:
    p = command(sub, "config", "print the default scenario (or --config FILE's, checked) as a "
                               "TOML file")
    config_arg(p)
    p.add_argument("--out", default=None, help="write it to this file instead of stdout")
    p.set_defaults(run=run)


def run(args) -> int:
    from climbot.runtime.store import atomic_write_text
    from climbot.scenario import Scenario, load, to_toml
    scenario = load(args.config) if args.config is not None else Scenario()
    if args.out:
        writable_file(args.out, "--out")
    text = to_toml(scenario, explicit_gait=False)
    if scenario.steps is None:
        text += GAIT_HINT
    if args.out:
        atomic_write_text(Path(args.out), text)
        info(f"wrote {args.out}")
    else:
        sys.stdout.write(text)
    return 0
