"""The Python interface: each study from a scenario, as the command line runs it.

A scenario (`load_scenario`) holds the robot, the truss, the gait and the options; each
function here maps it to its study and returns the study's typed result, which carries
its status, measures, solver statistics and trajectory and has written its files.
Like the command line, this module sits above both packages (`climbot` and `ocp`); the
studies themselves stay in `ocp` and `climbot.sim`.

    import climbot
    scenario = climbot.load_scenario("paper")
    result = climbot.optimise(scenario, "results/step1", step=1, schedule=["tau_e"])
    print(result.status, result.J, result.schedule)
"""

from __future__ import annotations

from pathlib import Path

from climbot.gait.boundary import boundary_configurations
from climbot.gait.schedules import check_schedule
from climbot.model.params import TRUSS_GEOMETRY
from climbot.runtime.caps import check_count
from climbot.runtime.errors import InputError
from climbot.scenario import Scenario, load


def load_scenario(source=None) -> Scenario:
    """A scenario: None for the defaults (the paper's robot, truss and cycle), else a TOML
    file or the name of a shipped example (`paper`, `bracket`, `clamp`, ...).

    Raises:
        climbot.scenario.ScenarioError: an unreadable file or an invalid value.
    """
    return Scenario() if source is None else load(source)


def ocp_options(scenario: Scenario, objective=None):
    """The OCP options of a scenario's [options], with its backend resolved here, so that a
    bad CLIMBOT_BACKEND fails before any work."""
    from ocp.problem import OCPOptions
    from ocp.transcription import resolve_backend
    opts = OCPOptions.of(scenario.options, objective=objective)
    resolve_backend(opts.backend)
    return opts


def optimise(scenario: Scenario, out, *, step: int | None = None, schedule=None,
             objective=None, workers: int = 1, policy: str | None = None, progress=True,
             pictures: tuple = ()):
    """The optimised gait (its `options.cycles` cycles as one climb) or one step of it.

    Args:
        out: the folder written (trajectory.csv, summary.json, comparison.md, ...).
        step: a 1-based step alone, or None for the whole climb.
        schedule: the passive effort per step optimised ("none" for all six active), or
            None to search them.
        objective: an `ocp.objectives.Objective`, or None for the effort J.
        pictures: of "efforts.png", "cycle.gif".

    Returns an `ocp.optimisation.OptimiseResult`.

    Raises:
        InputError: a bad step, schedule or unreachable boundary pose (before any solve).
        ocp.optimisation.NoValidSolution: no candidate gave a valid motion.

    Long because: past the scenario and the folder, every argument is a keyword with
    a default, one per flag of the command.
    """
    from ocp.optimisation import optimise as optimise_gait
    opts = ocp_options(scenario, objective)
    gait = scenario.climb()
    span = (step - 1, step - 1) if step else (0, len(gait.steps) - 1)
    fixed = None if schedule is None else check_schedule(gait, span, tuple(schedule),
                                                         opts.design_space)
    boundary_configurations(scenario.params, gait)
    return optimise_gait(scenario.params, gait, opts, Path(out), step=step, schedule=fixed,
                         workers=workers, policy=policy, progress=progress,
                         pictures=tuple(pictures))


def plan_options(scenario: Scenario, to_height: float, unusable: str = "",
                 large: bool = False, start: str = "baseline", **rules):
    """The `ocp.plan.PlanOptions` of a climb to `to_height` m, checked against the
    scenario's truss (`ocp.plan.check_goal`): the scenario's [plan] unusable sites and
    rules, with `unusable` ("POLE:HEIGHT,...") and the `rules` given (max_rise, c_window,
    max_offset; None keeps the scenario's) on top; `start` is the sequence's initial
    guess (`PlanOptions.start`)."""
    from climbot.gait.stance import parse_sites
    from ocp.plan import PlanOptions, check_goal
    h = scenario.params.truss.h
    settings = scenario.plan.with_flags(**rules)
    popts = PlanOptions(to_height, settings.sites(h) | parse_sites(unusable or "", h),
                        settings.rules(), scenario.step_duration, large, start)
    check_goal(popts, scenario.params.truss)
    return popts


def plan_climb(scenario: Scenario, to_height: float, out, *, unusable: str = "",
               cache=None, workers: int = 1, policy: str | None = None, progress=True,
               pictures: tuple = (), large: bool = False, start: str = "baseline"):
    """A climb to `to_height` m planned (which gripper moves where) and optimised.

    Args:
        unusable: sites no gripper may hold, "POLE:HEIGHT,..." (beside the scenario's).
        cache: a folder for the transition costs (None: memory only).
        pictures: of "efforts.png", "truss.png", "climb.gif".
        start: the sequence's initial guess, "baseline" or "edges" (`PlanOptions.start`).

    Returns an `ocp.plan.PlanResult`.

    Long because: past the scenario and the folder, every argument is a keyword with
    a default, one per flag of the command.
    """
    from ocp.plan import plan_climb as plan
    return plan(scenario.params, ocp_options(scenario), plan_options(scenario, to_height,
                                                                     unusable, large, start),
                Path(out), None if cache is None else Path(cache), workers, policy,
                progress, tuple(pictures))


def pareto(scenario: Scenario, x: str, y: str, points: int, out, *, schedule=None,
           workers: int = 1, references: dict | None = None, step_time=(0.1, 4.0),
           progress=True, large: bool = False):
    """The front of min y subject to x <= eps, at `points` eps (measures: effort, energy,
    peak, time).  Returns an `ocp.pareto.ParetoResult`.

    Long because: past the scenario and the folder, every argument is a keyword with
    a default, one per flag of the command.
    """
    from ocp.pareto import check_front, pareto_front
    check_front(x, y, points, large)
    opts = ocp_options(scenario)
    gait = scenario.climb()
    fixed = None if schedule is None else check_schedule(
        gait, (0, len(gait.steps) - 1), tuple(schedule), opts.design_space)
    boundary_configurations(scenario.params, gait)
    return pareto_front(scenario.params, gait, opts, x, y, points, Path(out), fixed, workers,
                        progress, references, tuple(step_time), large)


def sweep(scenario: Scenario, axes: dict, out, *, schedules: str = "search",
          point_time_limit: float = 1800.0, workers: int = 1, scheduler=None,
          progress=True, pictures: bool = True, large: bool = False):
    """The optimisation at every point of a grid over scenario values (`axes`: a key such
    as "robot.m_piston" -> its values).  Returns an `ocp.sweep.SweepResult`.

    Long because: past the scenario and the folder, every argument is a keyword with
    a default, one per flag of the command.
    """
    from ocp.problem import OCPOptions
    from ocp.sweep import SweepOptions, run_sweep
    opts = SweepOptions(OCPOptions(), schedules, point_time_limit)
    return run_sweep(scenario, dict(axes), opts, Path(out), workers, scheduler,
                     progress=progress, pictures=pictures, large=large)


def design_cases(scenario: Scenario, space, trusses: str | None = None,
                 large: bool = False) -> list:
    """(name, params, gait) of each case a design is optimised over, checked (boundary
    poses, the space's bounds, home at both ends): the scenario's truss, or each truss of
    `trusses`, "KEY=AXIS" over W, h or H (e.g. "W=0.36:0.44:5"); more than the design
    cases' cap of `climbot.runtime.caps` only with `large`.

    Raises:
        InputError: a bad `trusses`, too many cases, an unreachable case, or a robot
            outside the space.
    """
    from ocp.problem import check_home_ends
    from ocp.sweep import parse_axis
    keys = TRUSS_GEOMETRY
    if trusses is None:
        cases = [(f"W={scenario.params.truss.W:g}", scenario)]
    else:
        key, sep, axis = trusses.partition("=")
        key = key.strip()
        if not sep or key not in keys:
            raise InputError(f"trusses = {trusses!r} is invalid: write KEY=AXIS with KEY "
                             f"one of {', '.join(keys)}, e.g. W=0.36:0.44:5", "trusses")
        values = parse_axis(f"trusses {key}", axis)
        check_count("design cases", len(values), "trusses", trusses, large)
        cases = [(f"{key}={value:g}", scenario.with_values({f"truss.{key}": value}))
                 for value in values]
    built = []
    for name, sc in cases:
        gait = sc.climb()
        boundary_configurations(sc.params, gait)  # an unreachable case fails here
        space.check_inside(sc.params)
        try:
            check_home_ends(gait, 0, len(gait.steps) - 1)
        except ValueError as exc:
            raise InputError(f"{name}: {exc}") from None
        built.append((name, sc.params, gait))
    return built


def design(scenario: Scenario, free, out, *, bounds: str | None = None,
           masses: str = "follow", stroke_rule: bool = True, over: str = "mean",
           trusses: str | None = None, schedule=None, objective=None, workers: int = 1,
           progress=True, pictures: bool = True, large: bool = False):
    """Co-design of the `free` robot parameters (e.g. ["robot.L2", "limits.d_max"]) with
    the climb on the scenario's truss, or over `trusses` (see `design_cases`).  Returns
    an `ocp.design.CoDesignResult`.

    Long because: past the scenario and the folder, every argument is a keyword with a
    default, one per flag of the command.
    """
    from ocp.design import DesignSpace, run_design
    space = DesignSpace.parse(",".join(free), bounds, masses, stroke_rule)
    opts = ocp_options(scenario, objective)
    cases = design_cases(scenario, space, trusses, large)
    gait = cases[0][2]
    fixed = None if schedule is None else check_schedule(
        gait, (0, len(gait.steps) - 1), tuple(schedule), opts.design_space)
    return run_design(cases, space, opts, Path(out), over, fixed, workers, progress,
                      pictures)


def baseline_measures(params, optimum=None) -> dict:
    """The four measures of the paper's two baselines (literal and consistent) and, given
    a trajectory file `optimum`, of that motion: what a Pareto front is compared with."""
    from climbot.model.measures import run_measures
    from climbot.sim.baseline import BaselineOptions, plan_baseline
    from climbot.sim.verify import flight_input
    given = flight_input(Path(optimum)) if optimum else None  # a bad file fails first
    refs = {}
    for variant in ("literal", "consistent"):
        traj = plan_baseline(params, BaselineOptions(variant=variant))
        refs[f"paper baseline ({variant})"] = run_measures(traj, params)
    if given is not None:
        refs["optimised cycle (fixed time)"] = run_measures(given.trajectory, given.model)
    return refs


def track(trajectory, out, *, robot: Scenario | None = None, plant: Scenario | None = None,
          progress=True, **options):
    """Fly a trajectory file in closed loop on `plant` (default: the model itself) and
    write the tracked run to `out`.  The model is `robot`, the robot the file was planned
    for (default: the summary.json beside the file); the file is checked first
    (`climbot.sim.verify.flight_input`).

    Args:
        options: `climbot.sim.track.TrackOptions` fields: controller ("ctm", "fbl",
            "adaptive"), engine ("climbot", "mujoco"), dt (s), payload (kg), wrench, ...

    Returns a `climbot.sim.track.TrackResult`.
    """
    from climbot.io.files import writable_folder
    from climbot.sim.track import TrackOptions, with_payload
    from climbot.sim.track import track as fly
    from climbot.sim.verify import flight_input
    opts = TrackOptions(**options)
    path = Path(trajectory)
    given = flight_input(path, None if robot is None else robot.params, out=out)
    model = given.model
    body = with_payload(plant.params if plant is not None else model, opts.payload)
    folder = writable_folder(out, "out")
    result = fly(given.trajectory, model, body, opts, source=str(path), progress=progress)
    result.write(folder)
    return result
