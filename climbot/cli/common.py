"""What the commands share: argument groups, a command's scenario, OCP options and
objective, and the printing of the results common to several commands."""

from __future__ import annotations

import argparse
import logging
import os

import numpy as np

from climbot.control.laws import TRACK_CONTROLLERS
from climbot.gait.schedules import DESIGN_SPACES
from climbot.model.closure import home_pose
from climbot.model.dynamics import model_for
from climbot.model.kinematics import COORDINATES, EFFORTS
from climbot.model.measures import MEASURES, UNITS
from climbot.model.params import LIMBS, TRUSS_GEOMETRY, Params, Truss
from climbot.runtime.errors import InputError
from climbot.sim.track import ENGINES
from ocp.search import POLICIES

log = logging.getLogger("climbot.cli")
"""The command line's own status lines (a child of `climbot`, which `main` configures)."""

TRUSS_KEYS = TRUSS_GEOMETRY
"""The truss's values W, h and H, as flags and as `truss.` keys."""

COLLISIONS_HELP = "keep the limbs apart (default on, from the scenario)"


def info(msg: str) -> None:
    """A status line on stderr (what a run is about to do, what it wrote); --quiet hides it."""
    log.info(msg)


def _verbosity_parent() -> argparse.ArgumentParser:
    parent = argparse.ArgumentParser(add_help=False)
    group = parent.add_mutually_exclusive_group()
    group.add_argument("-q", "--quiet", dest="verbosity", action="store_const", const=-1,
                       default=0, help="print warnings only, no progress lines")
    group.add_argument("-v", "--verbose", dest="verbosity", action="store_const", const=1,
                       default=0, help="print debug lines as well as the progress")
    parent.add_argument("--progress", action="store_true",
                        help="draw the live progress bar (phase, count, rate, ETA) even when "
                             "stderr is not a terminal; on a terminal it is drawn anyway, "
                             "and --quiet hides it")
    return parent


_VERBOSITY = _verbosity_parent()


def command(sub, name: str, text: str) -> argparse.ArgumentParser:
    """The subparser of command `name` (help `text`), with --quiet and --verbose."""
    return sub.add_parser(name, help=text, parents=[_VERBOSITY])


def first(default: str, choices: tuple) -> tuple:
    """`choices` with `default` first (the order shown in the help)."""
    return (default, *(c for c in choices if c != default))


# -- argument groups ----------------------------------------------------------------------


def config_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default=None, metavar="FILE",
                        help="scenario TOML file (robot, limits, truss, collision, gait, "
                             "options; `climbot config` prints the defaults); flags override it")


def truss_args(parser: argparse.ArgumentParser) -> None:
    """--config and the truss flags --W, --h, --H."""
    t = Truss()
    config_arg(parser)
    parser.add_argument("--W", type=float, default=None,
                        help=f"pole spacing, m (default {t.W})")
    parser.add_argument("--h", type=float, default=None,
                        help=f"rung spacing, m (default {t.h})")
    parser.add_argument("--H", type=float, default=None,
                        help=f"grasp height of gripper c in step 1, m (default {t.H})")


def large_arg(parser: argparse.ArgumentParser, what: str) -> None:
    """--large: run more of `what` (a key of `climbot.runtime.caps.CAPS`) than its cap."""
    from climbot.runtime.caps import CAPS
    parser.add_argument("--large", action="store_true",
                        help=f"run more than {CAPS[what]:,} {what} (a cap against typos)")


def out_arg(parser: argparse.ArgumentParser, default: str) -> None:
    parser.add_argument("--out", default=default, help="output folder")


def n_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--N", type=int, default=None, help="collocation intervals per step (40)")


def collisions_arg(parser: argparse.ArgumentParser, text: str = COLLISIONS_HELP) -> None:
    parser.add_argument("--collisions", default=None, choices=("on", "off"), help=text)


def workers_arg(parser: argparse.ArgumentParser, text: str, scheduler: bool = False) -> None:
    """--workers, and with `scheduler` --scheduler: the command's solves on a Dask
    cluster (`climbot.runtime.pool.on_dask`, set up by `climbot.cli._run`)."""
    parser.add_argument("--workers", type=int, default=1, help=text)
    if scheduler:
        parser.add_argument("--scheduler", dest="pool_scheduler", default=None,
                            metavar="ADDRESS",
                            help="address of a Dask distributed scheduler (tcp://host:port): "
                                 "the independent solves go to its workers instead of "
                                 "--workers local processes")


def policy_arg(parser: argparse.ArgumentParser, text: str) -> None:
    parser.add_argument("--policy", default=None, choices=POLICIES, help=text)


def design_space_arg(parser: argparse.ArgumentParser, text: str) -> None:
    parser.add_argument("--design-space", default=None, choices=DESIGN_SPACES, help=text)


def step_time_arg(parser: argparse.ArgumentParser, text: str) -> None:
    parser.add_argument("--step-time", default=None, metavar="SHORTEST,LONGEST", help=text)


def controller_arg(parser: argparse.ArgumentParser, text: str) -> None:
    parser.add_argument("--controller", default="adaptive", choices=TRACK_CONTROLLERS, help=text)


def plant_engine_arg(parser: argparse.ArgumentParser, text: str) -> None:
    parser.add_argument("--plant-engine", default="climbot", choices=ENGINES, help=text)


def interpreted_arg(parser: argparse.ArgumentParser, text: str) -> None:
    parser.add_argument("--interpreted", action="store_true", help=text)


def _bound_unit(measure: str) -> str:
    """' J', ' s', ' (of the rating)': the unit of a --max-* bound in its help (none for
    the effort J, whose help has never shown one)."""
    unit = UNITS[measure]
    if measure == "effort":
        return ""
    return f" ({unit})" if " " in unit else f" {unit}"


def objective_args(parser: argparse.ArgumentParser) -> None:
    """--objective, a --max-* bound per measure, and --step-time."""
    parser.add_argument("--objective", default="effort", choices=MEASURES,
                        help="what to minimise: effort J (default), electrical energy (the "
                             "[drives] model), the peak |effort| over its rating, or the time")
    for m in MEASURES:
        parser.add_argument(f"--max-{m}", type=float, default=None, dest=f"max_{m}",
                            help=f"keep the {m} at or below this{_bound_unit(m)}")
    step_time_arg(parser, "bounds of each step's duration when the time is free, s "
                          "(default 0.25,4)")


# -- from flags to the library's inputs ---------------------------------------------------


def scenario_of(args):
    """The scenario of a command: its --config file (or the defaults), flags on top."""
    from climbot.scenario import Scenario, load, override
    config = getattr(args, "config", None)
    scenario = load(config) if config is not None else Scenario()
    collisions = getattr(args, "collisions", None)
    return override(scenario, **{k: getattr(args, k, None) for k in TRUSS_KEYS},
                    N=getattr(args, "N", None),
                    design_space=getattr(args, "design_space", None),
                    cycles=getattr(args, "cycles", None),
                    collisions=None if collisions is None else collisions == "on")


def params_of(args) -> Params:
    return scenario_of(args).params


MAX_WORKERS = max(64, 4 * (os.cpu_count() or 1))
"""Local worker processes, at most: more than this forks processes that only wait."""


def check_workers(workers: int) -> None:
    if not 1 <= workers <= MAX_WORKERS:
        raise InputError(f"--workers {workers} is invalid: use an integer from 1 to "
                         f"{MAX_WORKERS} (this machine has {os.cpu_count()} cores)")


def schedule_of(gait, span: tuple, text: str, design_space: str) -> tuple:
    """The passive schedule of a comma-separated flag, checked against the gait's steps."""
    from climbot.gait.schedules import check_schedule
    return check_schedule(gait, span, tuple(p.strip() for p in text.split(",")), design_space)


def check_boundaries(params: Params, gait) -> None:
    """An unreachable boundary pose fails here, before any problem is built."""
    from climbot.gait.boundary import boundary_configurations
    boundary_configurations(params, gait)


def ocp_options(scenario, objective=None):
    """The OCP options of a scenario (`climbot.api.ocp_options`)."""
    from climbot.api import ocp_options as of_scenario
    return of_scenario(scenario, objective)


def objective_of(args):
    """The Objective of --objective and the --max-* bounds (None: the model page's effort J in
    the problem without the measures, today's main job)."""
    from ocp.objectives import Objective
    bounds = {f"max_{m}": getattr(args, f"max_{m}", None) for m in MEASURES}
    name = getattr(args, "objective", "effort") or "effort"
    step_time = getattr(args, "step_time", None)
    if name == "effort" and all(v is None for v in bounds.values()) and step_time is None:
        return None
    extra = {}
    if step_time is not None:
        try:
            lo, hi = (float(v) for v in step_time.split(","))
        except ValueError:
            raise InputError(f"--step-time {step_time!r} is invalid: give SHORTEST,LONGEST "
                             f"seconds, e.g. 0.25,4") from None
        extra["step_time"] = (lo, hi)
    return Objective(name, **bounds, **extra)


# -- reports and printing -----------------------------------------------------------------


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


def truss_text(params: Params) -> str:
    t = params.truss
    return f"W = {t.W} m, h = {t.h} m, H = {t.H} m"


def print_steps(summary: dict) -> None:
    print("step grasp passive    J       work(J)  " + "".join(f"{n:>8s}" for n in EFFORTS))
    for s in summary["steps"]:
        print(f"{s['step']:4d} {s['grasping']:5s} {s['passive'] or '-':8s}{s['J']:8.3f}"
              f"{s['work']:10.3f}  " + "".join(f"{s['peak_abs'][n]:8.2f}" for n in EFFORTS))
    from climbot.io.reports import solved_kind
    c = summary["cycle"]
    print(f"{solved_kind(summary)} J = {c['J']:.4f}, work = {c['work']:.3f} J")


def print_measures(summary: dict, objective) -> None:
    m = summary["measures"]
    print(f"measures: effort J {m['effort']:.6f}, energy {m['energy']:.3f} J, peak "
          f"{m['peak']:.4f} of the rating, time {m['time']:.4f} s (minimised: "
          f"{objective.minimise if objective else 'effort'})")


def fly_arg(parser: argparse.ArgumentParser, default: bool = False) -> None:
    """--fly, off by default; with `default` True, on unless --no-fly (the main job's
    flight costs 4 s against its 3 min)."""
    text = ("fly the written motion on MuJoCo with the scenario's [fly] mismatch (default "
            "pistons +10 %%, a 1 kg payload) before calling it a result; written to "
            "OUT/flight/, recorded in summary.json's flight; exit 3 when it does not fly")
    if default:
        parser.add_argument("--fly", action=argparse.BooleanOptionalAction, default=True,
                            help=text + " (on by default: --no-fly skips it)")
    else:
        parser.add_argument("--fly", action="store_true", help=text)


def check_fly(args) -> None:
    """Before any work: --fly needs MuJoCo."""
    if getattr(args, "fly", False):
        from climbot.sim.mujoco_twin import require_mujoco
        require_mujoco("--fly")


def fly_written(args, scenario, folder) -> int:
    """With --fly, fly the run just written (`climbot.sim.flight`) and say how it went: 0,
    or 3 when it does not fly."""
    if not getattr(args, "fly", False):
        return 0
    from climbot.io.reports import flight_line
    from climbot.sim.flight import fly_run
    record = fly_run(folder, scenario.fly)
    print(flight_line(record))
    return 0 if record["flies"] else 3
