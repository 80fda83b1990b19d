"""Scenarios as data: the robot, its limits, the truss, the collision model, the gait
and the options, from one TOML file.

The file's tables and keys are the fields of `climbot.model.params` and of the
options, so the file and the Python API share their names:

    [robot]      b, L1, L2, m_chassis, I_chassis, ..., gravity   (RobotParams)
    [limits]     d_min, d_max, motor_half_range, ratings, ...     (Limits)
    [truss]      W, h, H                                          (Truss)
    [collision]  enabled, limb_radius, clearance, planar          (CollisionModel)
    [[collision.obstacles]]  name, vertices = [[x, y], ...]
    [gait]       step_duration (for the paper's gait), and optionally
    [[gait.steps]]  grasping = "ab", target = "1:0.4" (or "1:r4"; omit for none),
                    duration = 1.0, passive = "tau_e", candidates = ["tau_d", "tau_e"]
    [options]    N, design_space, singularity_margin, cycles
    [plan]       unusable = ["1:0.1", ...] (sites no gripper may hold), max_rise,
                 c_window, max_offset (climbot.gait.stance.PlanRules)

Every key is optional; a missing one takes its default, and without
[[gait.steps]] the gait is the paper's cycle on the file's truss.  `load`
checks everything before any expensive work and raises ScenarioError with
one line naming the key, its value and what would be valid.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path

import numpy as np

from climbot.gait.steps import Gait, Site, StepSpec, build_gait, paper_gait, paper_specs
from climbot.model.collision import inside_polygon
from climbot.model.params import SECTIONS, Params
from climbot.runtime.caps import MAX_CYCLES, MAX_N
from climbot.runtime.errors import InputError
from climbot.runtime.reading import read_text_file

STEP_FIELDS = {"grasping": str, "target": str, "duration": float, "passive": str,
               "candidates": list, "description": str}


class ScenarioError(InputError):
    """A scenario file or value is invalid; the message names the key and what is valid."""


@dataclass(frozen=True)
class ScenarioOptions:
    """Options a scenario file may set (the command line overrides them).  The defaults
    of the optimal control (`ocp.problem.OCPOptions`) are these; `OCPOptions.of` maps
    a scenario's options to its OCP's.

    Attributes:
        N: collocation intervals per step.
        design_space: "paper" or "extended" (ocp.problem.OCPOptions).
        singularity_margin: fraction of the start pose's chain determinant.
        cycles: how many repeats of the gait's cycle one optimisation covers.
    """

    N: int = 40
    design_space: str = "paper"
    singularity_margin: float = 0.15
    cycles: int = 1


@dataclass(frozen=True)
class PlanSettings:
    """What a scenario says to `climbot plan` (the command line adds to it).

    Attributes:
        unusable: grasp sites no gripper may hold, as POLE:HEIGHT texts.
        max_rise, c_window, max_offset: climbot.gait.stance.PlanRules, in rungs.
    """

    unusable: tuple = ()
    max_rise: int = 2
    c_window: int = 4
    max_offset: int = 1

    def rules(self):
        from climbot.gait.stance import PlanRules
        return PlanRules(self.max_rise, self.c_window, self.max_offset)

    def sites(self, h: float) -> frozenset:
        from climbot.gait.stance import parse_sites
        return parse_sites(",".join(self.unusable), h)

    def with_flags(self, **values) -> "PlanSettings":
        """A copy with the rules given (not None) replaced, as the command line sets them."""
        return replace(self, **{k: v for k, v in values.items() if v is not None})


@dataclass(frozen=True)
class FlySettings:
    """The plant that `--fly` flies a written motion on (`climbot.sim.flight`).

    Attributes:
        piston_factor: the plant's pistons' mass over the model's (default 1.1: +10 %).
        payload: kg at the chassis centroid, unknown to the controller (default 1).
    """

    piston_factor: float = 1.1
    payload: float = 1.0

    def __post_init__(self):
        for name, low in (("piston_factor", 0.0), ("payload", None)):
            value = getattr(self, name)
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) \
                and math.isfinite(value) and (value > low if low is not None else value >= 0)
            if not ok:
                raise InputError(f"FlySettings.{name} = {value!r} is invalid: it must be a "
                                 f"finite number {'> 0' if low is not None else '>= 0'}")


@dataclass(frozen=True)
class Scenario:
    """A robot on a truss with a gait: everything a command needs, validated and frozen.

    Attributes:
        params: robot, limits, truss, collision model.
        steps: the gait's step specifications, or None for the paper's cycle.
        step_duration: seconds per step of the paper's cycle.
        options: ScenarioOptions.
        source: the file it came from ("" for the defaults).
        plan: PlanSettings.
        fly: FlySettings (`--fly`).
    """

    params: Params = field(default_factory=Params)
    steps: tuple | None = None
    step_duration: float = 1.0
    options: ScenarioOptions = field(default_factory=ScenarioOptions)
    source: str = ""
    plan: PlanSettings = field(default_factory=PlanSettings)
    fly: FlySettings = field(default_factory=FlySettings)

    def gait(self) -> Gait:
        """The one-cycle gait on the scenario's truss."""
        if self.steps is None:
            return paper_gait(self.params, self.step_duration)
        return build_gait(self.params.truss, self.steps)

    def climb(self) -> Gait:
        """The gait repeated options.cycles times."""
        return self.gait().repeat(self.options.cycles)

    def with_values(self, overrides: dict, reach: bool = True) -> "Scenario":
        """A copy with `section.key` values replaced, checked like a file's (with
        `reach=False`, keys, types and ranges only: not the gait's reach, see `check`)."""
        data = scenario_to_dict(self)
        for dotted, value in overrides.items():
            section, _, key = dotted.partition(".")
            if section not in data or not isinstance(data[section], dict):
                raise ScenarioError(f"{dotted}: unknown table [{section}]; valid tables are "
                                    f"{', '.join(sorted(set(SECTIONS) | {'options'}))}")
            data[section][key] = value
        return from_dict(data, self.source, reach)


def _type_name(kind) -> str:
    return {int: "an integer", float: "a number", str: "a string", bool: "true or false",
            list: "a list", tuple: "a list"}.get(kind, kind.__name__)


def _check_type(where: str, value, kind):
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if kind is tuple and isinstance(value, list):
        return tuple(value)
    ok = isinstance(value, kind) and not (kind in (int, float) and isinstance(value, bool))
    if not ok:
        raise ScenarioError(f"{where} = {value!r} is invalid: it must be {_type_name(kind)}")
    if kind is float and not math.isfinite(value):
        raise ScenarioError(f"{where} = {value!r} is invalid: it must be a finite number")
    return value


def _section(data: dict, name: str, cls, source: str):
    values = data.get(name, {})
    if not isinstance(values, dict):
        raise ScenarioError(f"{source}[{name}] must be a table, got {values!r}")
    known = {f.name: f for f in fields(cls)}
    out = {}
    for key, value in values.items():
        if key not in known:
            raise ScenarioError(f"{source}{name}.{key}: unknown key; valid keys in [{name}] "
                                f"are {', '.join(known)}")
        default = getattr(cls(), key)
        kind = type(default) if not isinstance(default, tuple) else tuple
        out[key] = _check_type(f"{source}{name}.{key}", value, kind)
    if name == "collision" and "obstacles" in out:
        obs = []
        for i, ob in enumerate(out["obstacles"]):
            if not isinstance(ob, dict) or set(ob) - {"name", "vertices"}:
                raise ScenarioError(f"{source}collision.obstacles[{i}] = {ob!r} is invalid: "
                                    f"give name and vertices = [[x, y], ...]")
            obs.append({"name": ob.get("name", f"obstacle {i + 1}"),
                        "vertices": ob.get("vertices", [])})
        out["obstacles"] = tuple(obs)
    try:
        return cls(**out)
    except (ValueError, TypeError) as exc:
        raise ScenarioError(f"{source}[{name}]: {exc}") from None


def from_dict(data: dict, source: str = "", reach: bool = True) -> Scenario:
    """A Scenario from the plain data of a TOML file (see the module doc).

    Raises:
        ScenarioError: one line naming the key, its value and what would be valid.
    """
    where = f"{source}: " if source else ""
    allowed = set(SECTIONS) | {"gait", "options", "plan", "fly"}
    for key in data:
        if key not in allowed:
            raise ScenarioError(f"{where}[{key}]: unknown table; valid tables are "
                                f"{', '.join(sorted(allowed))}")
    parts = {name: _section(data, name, cls, where) for name, cls in SECTIONS.items()}
    params = Params(**parts)
    options = _section(data, "options", ScenarioOptions, where)
    for key, (low, high) in OPTION_RANGES.items():
        _check_range(key, getattr(options, key), low, high, f"{where}options.")
    if options.design_space not in ("paper", "extended"):
        raise ScenarioError(f"{where}options.design_space = {options.design_space!r} is "
                            f"invalid: use paper or extended")
    if not 0 <= options.singularity_margin < 1:
        raise ScenarioError(f"{where}options.singularity_margin = "
                            f"{options.singularity_margin!r} is invalid: use a fraction in "
                            f"[0, 1)")
    gait = data.get("gait", {})
    if not isinstance(gait, dict):
        raise ScenarioError(f"{where}[gait] must be a table")
    for key in gait:
        if key not in ("step_duration", "steps"):
            raise ScenarioError(f"{where}gait.{key}: unknown key; valid keys in [gait] are "
                                f"step_duration, steps")
    duration = _check_type(f"{where}gait.step_duration", gait.get("step_duration", 1.0), float)
    if duration <= 0:
        raise ScenarioError(f"{where}gait.step_duration = {duration!r} is invalid: it must be "
                            f"> 0 s")
    steps = None
    if "steps" in gait:
        steps = tuple(_step_spec(i, s, params, where) for i, s in enumerate(gait["steps"], 1))
    plan = _section(data, "plan", PlanSettings, where)
    from climbot.gait.stance import check_unusable
    for i, text in enumerate(plan.unusable):
        if not isinstance(text, str):
            raise ScenarioError(f"{where}plan.unusable[{i}] = {text!r} is invalid: give sites "
                                f"as POLE:HEIGHT strings, e.g. \"1:0.1\"")
    try:
        check_unusable(plan.sites(params.truss.h))
        plan.rules()
    except InputError as exc:
        raise ScenarioError(f"{where}plan: {exc}") from None
    fly = _section(data, "fly", FlySettings, where)
    scenario = Scenario(params, steps, duration, options, source, plan, fly)
    if reach:
        check(scenario)
    return scenario


def _step_spec(i: int, raw, params: Params, where: str) -> StepSpec:
    name = f"{where}gait.steps[{i}]"
    if not isinstance(raw, dict):
        raise ScenarioError(f"{name} must be a table")
    for key, value in raw.items():
        if key not in STEP_FIELDS:
            raise ScenarioError(f"{name}.{key}: unknown key; valid keys are "
                                f"{', '.join(STEP_FIELDS)}")
        _check_type(f"{name}.{key}", value, STEP_FIELDS[key])
    if "grasping" not in raw:
        raise ScenarioError(f"{name}: grasping is missing; give the pair that holds the truss "
                            f"(ab, bc or ac)")
    try:
        target = Site.parse(raw["target"], params.truss.h) if "target" in raw else None
        return StepSpec(raw["grasping"], target, float(raw.get("duration", 1.0)),
                        raw.get("passive", ""), tuple(raw.get("candidates", ())),
                        raw.get("description", ""))
    except ValueError as exc:
        raise ScenarioError(f"{name}: {exc}") from None


def check(scenario: Scenario) -> None:
    """Cheap checks of a whole scenario: the gait's grasps, each target within reach, the
    home pose.  Raises ScenarioError naming the step or key."""
    from climbot.model.closure import UnreachableError, home_pose
    where = f"{scenario.source}: " if scenario.source else ""
    try:
        gait = scenario.gait()
    except InputError as exc:  # GaitError, or a pair or joint name that is not one
        raise ScenarioError(f"{where}gait: {exc}") from None
    try:
        home_pose(scenario.params)
    except UnreachableError as exc:
        raise ScenarioError(f"{where}truss.W = {scenario.params.truss.W}: {exc}") from None
    from climbot.model.reactions import holding_weight
    weight, held = holding_weight(scenario.params)
    if held < weight:
        grip = scenario.params.grippers
        raise ScenarioError(
            f"{where}grippers: at home grippers a and b hold {held:.1f} N up between them "
            f"(friction {grip.friction:g} × clamp_force {grip.clamp_force:g} N each on a "
            f"pole) against the robot's weight of {weight:.1f} N; give a clamp_force of at "
            f"least {weight / (2 * grip.friction):.1f} N")
    robot, lim, truss = scenario.params.robot, scenario.params.limits, scenario.params.truss
    span = 2 * (robot.base_length + lim.d_max) + robot.b
    for st in gait.steps:
        if st.target is None:
            continue
        goal = np.array(st.target.position(truss))
        for limb, site in st.holds:
            dist = float(np.linalg.norm(goal - np.array(site.position(truss))))
            if dist > span:
                raise ScenarioError(
                    f"{where}gait step {st.index}: target {st.target} is {dist:.3f} m from "
                    f"the site {site} that gripper {limb} holds, {dist - span:.3f} m beyond "
                    f"the robot's largest gripper spacing 2 (L1 + L2 + d_max) + b = "
                    f"{span:.3f} m")
    for ob in scenario.params.collision.obstacles:
        for limb, site in sorted({(k, s) for st in gait.steps for k, s in st.holds}):
            if inside_polygon(np.array(site.position(truss)), np.asarray(ob.vertices)):
                raise ScenarioError(f"{where}collision.obstacles {ob.name!r} covers the grasp "
                                    f"site {site} that gripper {limb} holds")


SHIPPED = "climbot.scenarios"
"""The package that holds the example scenarios (the repository's scenarios/ folder)."""


def shipped_scenarios() -> dict:
    """The example scenarios that ship with climbot: name (file stem) -> resource."""
    try:
        folder = resources.files(SHIPPED)
    except ModuleNotFoundError:
        return {}
    return {f.name[:-5]: f for f in folder.iterdir() if f.name.endswith(".toml")}


def _scenario_text(path, option: str) -> tuple[str, str]:
    """(text, source) of a scenario: a file, or the name of a shipped one."""
    given = Path(path)
    shipped = shipped_scenarios()
    if not given.exists() and given.suffix == "" and len(given.parts) == 1 and \
            str(given) in shipped:
        resource = shipped[str(given)]
        return resource.read_text(encoding="utf-8"), f"{given} (shipped with climbot)"
    names = ", ".join(sorted(shipped)) or "none"
    try:
        return read_text_file(given, f"a TOML scenario file (see `climbot config`) or the "
                                     f"name of a shipped one: {names}", option), str(given)
    except InputError as exc:
        raise ScenarioError(str(exc), option) from None


def load(path, option: str = "config") -> Scenario:
    """Read and check a scenario: a TOML file, or the name of a shipped example
    (`paper`, `bracket`, ...; see `shipped_scenarios`).  `option` names the argument that
    gave it, for the messages.

    Raises:
        ScenarioError: unreadable file, bad TOML, or an invalid value (one line).
    """
    if not str(path).strip():
        raise ScenarioError(f"{option} = '' is empty: give a TOML scenario file (see "
                            f"`climbot config`) or the name of a shipped one", option)
    text, source = _scenario_text(path, option)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML ({exc})") from None
    return from_dict(data, source)


def scenario_to_dict(scenario: Scenario) -> dict:
    """Plain data of a scenario, in the file's layout."""
    from climbot.model.params import params_to_dict
    data = params_to_dict(scenario.params)
    data["gait"] = {"step_duration": scenario.step_duration}
    if scenario.steps is not None:
        data["gait"]["steps"] = [_spec_to_dict(s) for s in scenario.steps]
    data["options"] = dict(scenario.options.__dict__)
    data["plan"] = {**scenario.plan.__dict__, "unusable": list(scenario.plan.unusable)}
    data["fly"] = dict(scenario.fly.__dict__)
    return data


def _spec_to_dict(spec: StepSpec) -> dict:
    out = {"grasping": spec.grasping, "duration": spec.duration}
    if spec.target is not None:
        out["target"] = str(spec.target)
    if spec.passive:
        out["passive"] = spec.passive
    if spec.candidates:
        out["candidates"] = list(spec.candidates)
    if spec.description:
        out["description"] = spec.description
    return out


def to_toml(scenario: Scenario, explicit_gait: bool = True) -> str:
    """A scenario as a TOML file that `load` reads back to the same scenario.

    With `explicit_gait`, the paper's gait is written out as [[gait.steps]].
    """
    data = scenario_to_dict(scenario)
    if explicit_gait and scenario.steps is None:
        data["gait"]["steps"] = [_spec_to_dict(s) for s in
                                 paper_specs(scenario.params.truss, scenario.step_duration)]
    lines = ["# climbot scenario: robot, limits, truss, collision model, gait and options.",
             "# SI units (m, kg, s, N, N·m, rad). Every key is optional."]
    for section in (*SECTIONS, "options", "plan", "fly"):
        lines += ["", f"[{section}]"]
        for key, value in data[section].items():
            if key == "obstacles":
                continue
            lines.append(f"{key} = {_toml_value(value)}")
    for ob in data["collision"].get("obstacles", []):
        lines += ["", "[[collision.obstacles]]", f"name = {_toml_value(ob['name'])}",
                  f"vertices = {_toml_value(ob['vertices'])}"]
    lines += ["", "[gait]", f"step_duration = {_toml_value(data['gait']['step_duration'])}"]
    for st in data["gait"].get("steps", []):
        lines += ["", "[[gait.steps]]"] + [f"{k} = {_toml_value(v)}" for k, v in st.items()]
    return "\n".join(lines) + "\n"


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} to TOML")


OPTION_RANGES = {"N": (2, MAX_N), "cycles": (1, MAX_CYCLES)}
"""The integer options and their bounds (climbot.runtime.caps)."""


def _check_range(key: str, value, low: int, high: int, prefix: str = "") -> None:
    """Raises ScenarioError unless value is an integer in [low, high]; a message without
    a prefix names the option `key` (the command line shows its flag)."""
    if not (isinstance(value, int) and not isinstance(value, bool) and low <= value <= high):
        raise ScenarioError(f"{prefix}{key} = {value} is invalid: use an integer from {low} "
                            f"to {high}", None if prefix else key)


def override(scenario: Scenario, **values) -> Scenario:
    """A copy with command-line values set where given (None leaves the file's value).

    Keys: W, h, H (truss), N, design_space, cycles (options), collisions (bool).
    """
    data = {}
    for key, (low, high) in OPTION_RANGES.items():  # named as the flags, not options.KEY
        if values.get(key) is not None:
            _check_range(key, values[key], low, high)
    for key in ("W", "h", "H"):
        value = values.get(key)
        if value is not None:
            if not (math.isfinite(value) and value > 0):
                raise ScenarioError(f"{key} = {value} m is invalid: give a length > 0", key)
            data[f"truss.{key}"] = value
    for key in ("N", "design_space", "cycles", "singularity_margin"):
        if values.get(key) is not None:
            data[f"options.{key}"] = values[key]
    if values.get("collisions") is not None:
        data["collision.enabled"] = values["collisions"]
    return scenario.with_values(data) if data else scenario


__all__ = ["Scenario", "ScenarioOptions", "PlanSettings", "ScenarioError", "load", "from_dict",
           "to_toml", "override", "check", "scenario_to_dict"]
