"""Parameters of the robot, the truss and the effort measure (docs/model.md, Table I).

Every number the physics depends on lives here, in frozen dataclasses that
validate themselves on construction.  SI units throughout: m, kg, kg·m², s,
N, N·m, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from climbot.runtime.errors import InputError

LIMBS = ("a", "b", "c")
"""Limb names, in the order of the canonical coordinates."""

VERTEX_ANGLES = {"a": math.radians(210.0), "b": math.radians(330.0), "c": math.radians(90.0)}
"""Direction of each chassis vertex from the centroid, in the chassis frame (rad)."""


def _check_positive(obj, name: str) -> None:
    value = getattr(obj, name)
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise InputError(
            f"{type(obj).__name__}.{name} = {value!r} is invalid: it must be a finite number > 0"
        )


def _check_nonnegative(obj, name: str) -> None:
    value = getattr(obj, name)
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
        raise InputError(
            f"{type(obj).__name__}.{name} = {value!r} is invalid: it must be a finite number >= 0"
        )


@dataclass(frozen=True)
class RobotParams:
    """Geometry and inertia of the robot (Table I and docs/model.md).

    Attributes:
        b: side of the equilateral chassis triangle, m.
        L1: cylinder length, m; the cylinder's CM is L1/2 from the vertex.
        L2: piston length, m; the piston's CM is L1 + d + L2/2 from the vertex.
        m_chassis, I_chassis: chassis mass (kg) and inertia about its centroid (kg·m²).
        m_cylinder, I_cylinder: each cylinder's mass (kg) and inertia about its CM (kg·m²).
        m_piston, I_piston: each piston's mass (kg) and inertia about its CM (kg·m²).
        gravity: magnitude of gravity, m/s², acting along world -y.
    """

    b: float = 0.2
    L1: float = 0.1
    L2: float = 0.1
    m_chassis: float = 4.0
    I_chassis: float = 0.003
    m_cylinder: float = 2.0
    I_cylinder: float = 0.0016
    m_piston: float = 2.0
    I_piston: float = 0.0016
    gravity: float = 9.81

    def __post_init__(self) -> None:
        for name in ("b", "L1", "L2", "m_chassis", "I_chassis", "m_cylinder",
                     "I_cylinder", "m_piston", "I_piston"):
            _check_positive(self, name)
        _check_nonnegative(self, "gravity")

    @property
    def vertex_radius(self) -> float:
        """Distance from the centroid to each vertex, b/√3 (m)."""
        return self.b / math.sqrt(3.0)

    @property
    def weight(self) -> float:
        """The whole robot's weight: chassis, three cylinders and three pistons (N)."""
        return (self.m_chassis + 3 * (self.m_cylinder + self.m_piston)) * self.gravity

    @property
    def base_length(self) -> float:
        """Limb length with the jack retracted, L1 + L2 (m)."""
        return self.L1 + self.L2

    def vector(self) -> list[float]:
        """The parameters in the order of ROBOT_FIELDS: the symbolic model's theta."""
        return [float(getattr(self, name)) for name in ROBOT_FIELDS]

    def scaled_masses(self, factor: float) -> "RobotParams":
        """A copy with every mass and inertia multiplied by `factor` (model mismatch)."""
        if not (math.isfinite(factor) and factor > 0):
            raise InputError(f"mass scale factor = {factor!r} is invalid: it must be > 0")
        changes = {f.name: getattr(self, f.name) * factor for f in fields(self)
                   if f.name.startswith(("m_", "I_"))}
        return RobotParams(**{**self.__dict__, **changes})


ROBOT_FIELDS = tuple(f.name for f in fields(RobotParams))
"""Order of the robot's parameters in the symbolic models' parameter vector theta."""


@dataclass(frozen=True)
class Limits:
    """Joint ranges and effort ratings.

    Attributes:
        d_min, d_max: jack stroke, m (0 <= d_min < d_max).
        motor_half_range: half-width of each motor's range about its vertex's
            outward radial direction, rad (default 150°; must lie in (0, π]).
            150° is also the condition that a limb does not pass through the
            chassis, whose interior angle at a vertex is 60°.
        jack_rating: reference force for the effort measure J, N.
        motor_rating: reference torque for the effort measure J, N·m.
        jack_force_max: largest |F| a jack can exert, N (the optimiser's bound).
        motor_torque_max: largest |tau| a motor can exert, N·m (the optimiser's bound).
        jack_speed_max: largest |ḋ| of a jack, m/s.
        motor_speed_max: largest |φ̇| of a motor relative to the chassis, rad/s.
        jack_force_rate_max: largest |dF/dt| of a jack, N/s (its force bandwidth).
        motor_torque_rate_max: largest |dτ/dt| of a motor, N·m/s.
        margin: how far every planned motion stays inside each stroke (m) and motor
            range (rad); the flown robot passes a planned pose by its tracking error, so
            a plan at a stop drives the hardware into it.  Home has its jacks at
            `d_home` = d_min + margin.  Default 0.003 (3 mm, 3 mrad, some twenty times
            the adaptive controller's worst joint error on the mismatched MuJoCo plant,
            0.14 mm), which keeps the main job's flight off every stop; 0 is the paper's
            robot, home on the stops (docs/model.md).

    The speeds and rates are constraints of every OCP, the rates along the efforts'
    interpolant between the samples (`ocp.transcription`).  Their defaults are those of a
    geared motor of this torque class (10 rad/s is about 95 rpm at the output) and a
    ball-screw jack of this force class (0.5 m/s); a rate of the peak effort in 0.1 s.
    They are order-of-magnitude engineering values, not one product's datasheet:
    a user sizing real actuators sets their own.  `inf` lifts a limit.
    """

    d_min: float = 0.0
    d_max: float = 0.1
    motor_half_range: float = math.radians(150.0)
    jack_rating: float = 100.0
    motor_rating: float = 10.0
    jack_force_max: float = 300.0
    motor_torque_max: float = 30.0
    jack_speed_max: float = 0.5
    motor_speed_max: float = 10.0
    jack_force_rate_max: float = 3000.0
    motor_torque_rate_max: float = 300.0
    margin: float = 0.003

    def __post_init__(self) -> None:
        _check_nonnegative(self, "d_min")
        _check_positive(self, "d_max")
        if self.d_min >= self.d_max:
            raise InputError(
                f"Limits.d_min = {self.d_min!r} must be below Limits.d_max = {self.d_max!r}"
            )
        _check_positive(self, "motor_half_range")
        if self.motor_half_range > math.pi:
            raise InputError(
                f"Limits.motor_half_range = {self.motor_half_range!r} rad is invalid: "
                f"it must lie in (0, π]"
            )
        for name in ("jack_rating", "motor_rating", "jack_force_max", "motor_torque_max"):
            _check_positive(self, name)
        for name in ("jack_speed_max", "motor_speed_max", "jack_force_rate_max",
                     "motor_torque_rate_max"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool)
                    and value > 0 and not math.isnan(value)):
                raise InputError(f"Limits.{name} = {value!r} is invalid: it must be a number "
                                 f"> 0 (inf lifts the limit)")
        _check_nonnegative(self, "margin")
        widest = min((self.d_max - self.d_min) / 2, self.motor_half_range)
        if not self.margin < widest:
            raise InputError(
                f"Limits.margin = {self.margin!r} leaves no room: it must lie in [0, "
                f"{widest:.6g}), below half the stroke d_max - d_min and the motor half-range")

    @property
    def d_home(self) -> float:
        """Every jack's extension at home, m: d_min + margin."""
        return self.d_min + self.margin

    def motor_range(self, limb: str, *, margin: bool = False) -> tuple[float, float]:
        """(lower, upper) bound of motor angle phi_limb, rad: the hardware's stops, or with
        `margin` the planned motion's range inside them."""
        centre = VERTEX_ANGLES[limb]
        half = self.motor_half_range - (self.margin if margin else 0.0)
        return centre - half, centre + half

    def stroke(self, *, margin: bool = False) -> tuple[float, float]:
        """(lower, upper) bound of every jack's d, m: the hardware's stops, or with
        `margin` the planned motion's stroke inside them."""
        m = self.margin if margin else 0.0
        return self.d_min + m, self.d_max - m

    def effort_limits(self) -> tuple[float, ...]:
        """Largest |effort| of each of the six actuators (N, N·m)."""
        return (self.jack_force_max,) * 3 + (self.motor_torque_max,) * 3

    def speed_limits(self) -> np.ndarray:
        """Largest |q̇| (9, in q's order x, y, psi, d_a..d_c, phi_a..phi_c): the jacks' (m/s)
        and the motors' (rad/s); x, y, psi free."""
        out = np.full(9, np.inf)
        out[3:6], out[6:9] = self.jack_speed_max, self.motor_speed_max
        return out

    def rate_limits(self) -> tuple[float, ...]:
        """Largest |du/dt| of each of the six efforts (N/s, N·m/s)."""
        return (self.jack_force_rate_max,) * 3 + (self.motor_torque_rate_max,) * 3

    def ratings(self) -> tuple[float, ...]:
        """Rating of each of the six efforts (F_a, F_b, F_c, tau_d, tau_e, tau_f)."""
        return (self.jack_rating,) * 3 + (self.motor_rating,) * 3


@dataclass(frozen=True)
class Truss:
    """The truss the robot climbs: two vertical poles, grasp sites every h.

    Attributes:
        W: pole spacing, m (poles at x = 0 and x = W).
        h: rung spacing, m; one gait cycle raises the robot by h.
        H: height on the right pole where gripper c grasps in step 1, m.
        top: height of the truss's highest grasp sites, m: a plan holds no site above
            it, and climbs no higher.
    """

    W: float = 0.4
    h: float = 0.1
    H: float = 0.4
    top: float = 2.0

    def __post_init__(self) -> None:
        for name in ("W", "h", "H", "top"):
            _check_positive(self, name)
        if self.top < self.H:
            raise InputError(f"Truss.top = {self.top!r} is invalid: it is below H = {self.H!r} "
                             f"m, the first site gripper c grasps; give a top >= H")


TRUSS_GEOMETRY = ("W", "h", "H")
"""The truss values that a climb's motion depends on (the top only bounds a plan)."""


@dataclass(frozen=True)
class Obstacle:
    """A convex polygon in the robot's plane that no limb may enter.

    Attributes:
        name: for messages and plots, e.g. "clamp".
        vertices: ((x, y), ...) world frame, m; at least three, convex, any order
            of winding.
    """

    name: str
    vertices: tuple

    def __post_init__(self):
        try:
            pts = tuple((float(x), float(y)) for x, y in self.vertices)
        except (TypeError, ValueError):
            raise InputError(f"obstacle {self.name!r}: vertices = {self.vertices!r} is invalid: "
                             f"give a list of [x, y] pairs in m") from None
        if len(pts) < 3 or not all(math.isfinite(v) for p in pts for v in p):
            raise InputError(f"obstacle {self.name!r}: give at least three finite [x, y] "
                             f"vertices (m), got {len(pts)}")
        object.__setattr__(self, "vertices", pts)


@dataclass(frozen=True)
class CollisionModel:
    """How the limbs are kept apart (docs/model.md, "Collisions").

    Each limb is a capsule about its axis (chassis vertex to gripper).

    Attributes:
        enabled: impose the constraints in the OCPs (off reproduces the
            collision-free optimum of earlier releases).
        limb_radius: capsule radius, m.
        clearance: extra gap between two capsules, or a capsule and an obstacle, m.
        planar: the three limbs share one plane, so no limb may pass another.
        obstacles: convex polygons no limb may enter.
    """

    enabled: bool = True
    limb_radius: float = 0.02
    clearance: float = 0.01
    planar: bool = True
    obstacles: tuple = ()

    def __post_init__(self):
        for name in ("enabled", "planar"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"CollisionModel.{name} = {getattr(self, name)!r} is invalid: "
                                 f"use true or false")
        _check_nonnegative(self, "limb_radius")
        _check_nonnegative(self, "clearance")
        obstacles = tuple(o if isinstance(o, Obstacle) else Obstacle(**o)
                          for o in self.obstacles)
        object.__setattr__(self, "obstacles", obstacles)

    @property
    def limbs_kept_apart(self) -> bool:
        """Whether the OCPs (and the MPC) keep the limb pairs apart: collisions on and the
        limbs in one plane."""
        return self.enabled and self.planar

    @property
    def limb_gap(self) -> float:
        """Smallest distance between two limb axes, m: 2 radius + clearance."""
        return 2 * self.limb_radius + self.clearance

    @property
    def obstacle_gap(self) -> float:
        """Smallest distance between a limb axis and an obstacle, m: radius + clearance."""
        return self.limb_radius + self.clearance


@dataclass(frozen=True)
class Grippers:
    """What a grasping gripper holds before it slips or breaks (docs/model.md, Grippers).

    A gripper clamps the member its site is on: a pole (vertical) or a rung
    (horizontal).  Along the member it holds friction times its clamp force; across it,
    its structural rating.  The reaction is the force the truss exerts on the gripper,
    in the world frame, resolved along and across the member.

    Attributes:
        clamp_force: the gripper's clamping force, N.
        friction: the pads' friction coefficient on the member (> 0).
        across_rating: the largest force across the member, N.
        rungs: the sites (`"POLE:HEIGHT"`, in m) whose gripper clamps the rung, not the
            pole (the default for every other site).

    The defaults are those of a screw-driven gripper for a 16 kg robot: 600 N of clamp
    force on rubber pads (friction 0.5 on painted steel) holds 300 N along a pole, about
    twice the robot's weight; 800 N across.  They are orders of magnitude, not one
    product's datasheet.  `inf` lifts a limit.
    """

    clamp_force: float = 600.0
    friction: float = 0.5
    across_rating: float = 800.0
    rungs: tuple = ()

    def __post_init__(self) -> None:
        for name in ("clamp_force", "friction", "across_rating"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool)
                    and value > 0 and not math.isnan(value)):
                raise InputError(f"Grippers.{name} = {value!r} is invalid: it must be a "
                                 f"number > 0 (inf lifts the limit)")
        sites = []
        for text in self.rungs:
            pole, _, height = str(text).partition(":")
            try:
                site = (int(pole), round(float(height), 12))
            except ValueError:
                site = None
            if site is None or site[0] not in (0, 1) or not math.isfinite(site[1]):
                raise InputError(f"Grippers.rungs: {text!r} is invalid: give sites as "
                                 f"POLE:HEIGHT with pole 0 or 1 and the height in m, e.g. "
                                 f"\"0:0.1\"")
            sites.append(site)
        object.__setattr__(self, "rungs", tuple(f"{p}:{h:g}" for p, h in sites))

    @property
    def along_limit(self) -> float:
        """The largest force along the member before the gripper slips, N."""
        return self.friction * self.clamp_force

    def on_rung(self, pole: int, height: float) -> bool:
        """Whether the gripper at that site clamps the rung."""
        return f"{pole}:{round(float(height), 12):g}" in self.rungs

    def limits_xy(self, pole: int, height: float) -> tuple[float, float]:
        """The largest |R_x| and |R_y| (N, world frame) of a gripper at that site: a pole
        is vertical (along = y), a rung horizontal (along = x)."""
        if self.on_rung(pole, height):
            return self.along_limit, self.across_rating
        return self.across_rating, self.along_limit


@dataclass(frozen=True)
class Drives:
    """The DC motor and gear behind each actuator, seen at its joint (for the energy).

    An actuator's current is i = u / K with u its effort (N or N·m) and K its constant;
    its electrical power is R i² + u q̇ (copper loss and mechanical power).

    Attributes:
        jack_constant: force per ampere at a jack, N/A (motor constant × gear and screw).
        jack_resistance: a jack motor's winding resistance, Ω.
        motor_constant: torque per ampere at a revolute joint, N·m/A (with its gear).
        motor_resistance: a revolute motor's winding resistance, Ω.
        regeneration: negative electrical power is recovered (default False: it is not,
            and the energy counts max(P, 0) per actuator and instant).
    """

    jack_constant: float = 50.0
    jack_resistance: float = 1.0
    motor_constant: float = 2.0
    motor_resistance: float = 1.0
    regeneration: bool = False

    def __post_init__(self) -> None:
        for name in ("jack_constant", "jack_resistance", "motor_constant",
                     "motor_resistance"):
            _check_positive(self, name)
        if not isinstance(self.regeneration, bool):
            raise InputError(f"Drives.regeneration = {self.regeneration!r} must be true or "
                             f"false")

    def vector(self) -> list[float]:
        """K (6) and R (6) of the actuators in EFFORTS order, then regeneration (0 or 1)."""
        ks = [self.jack_constant] * 3 + [self.motor_constant] * 3
        rs = [self.jack_resistance] * 3 + [self.motor_resistance] * 3
        return [*ks, *rs, float(self.regeneration)]


@dataclass(frozen=True)
class Params:
    """Everything the model needs, in one immutable object."""

    robot: RobotParams = field(default_factory=RobotParams)
    limits: Limits = field(default_factory=Limits)
    truss: Truss = field(default_factory=Truss)
    collision: CollisionModel = field(default_factory=CollisionModel)
    drives: Drives = field(default_factory=Drives)
    grippers: Grippers = field(default_factory=Grippers)


SECTIONS = {"robot": RobotParams, "limits": Limits, "truss": Truss, "collision": CollisionModel,
            "drives": Drives, "grippers": Grippers}
"""The parameter sections, by the names that files and the Python API share."""


def params_to_dict(params: Params) -> dict:
    """Plain-data form of a parameter set (for summaries and cache keys)."""
    out = {key: dict(getattr(params, key).__dict__) for key in SECTIONS}
    out["collision"]["obstacles"] = [{"name": o.name, "vertices": [list(v) for v in o.vertices]}
                                     for o in params.collision.obstacles]
    return out


def params_from_dict(data: dict) -> Params:
    """Inverse of params_to_dict; unknown keys raise a ValueError naming them."""
    parts = {}
    for key, cls in SECTIONS.items():
        values = dict(data.get(key, {}))
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise InputError(f"params.{key}: unknown fields {', '.join(unknown)}; "
                             f"valid fields are {', '.join(sorted(known))}")
        parts[key] = cls(**values)
    return Params(**parts)
