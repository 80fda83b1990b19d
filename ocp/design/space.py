"""The design space of `climbot design`: which robot parameters are free, and their bounds.

`DESIGN_PARAMETERS` names the parameters a design may free (lengths in m) with their
default bounds; `DesignSpace` holds a choice of them, validated, with the density rule
(`masses`) and the stroke rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from climbot.model.density import LENGTHS, robot_values
from climbot.model.params import ROBOT_FIELDS, Params
from climbot.runtime.errors import InputError

DESIGN_PARAMETERS = {"robot.b": (0.1, 0.4), "robot.L1": (0.05, 0.2),
                     "robot.L2": (0.05, 0.2), "limits.d_max": (0.05, 0.2)}
"""What may be free, with the default bounds, m."""
OVER = ("mean", "worst")
MASSES = ("follow", "fixed")
DESIGN_DECIMALS = 9
"""A solved design's parameters are rounded to this many decimals (1e-9 m, kg) before
anything is solved or stored at it (`DesignSpace.stated`).  Two rounds whose designs
differ by much less (IPOPT's iterates differ in their last digits: 3e-12 m was measured)
then key the same records, unless a value straddles a rounding boundary (for 3e-12
apart, about 3e-3 of the time per parameter), so the searches at the design load their
candidates instead of solving them again; J moves by about |dJ/dθ|·5e-10, a thousandth
of the fixed-design solve's REPRODUCE_TOL."""

@dataclass(frozen=True)
class DesignSpace:
    """The free parameters and their bounds.

    Attributes:
        free: names from DESIGN_PARAMETERS, e.g. ("robot.L2", "limits.d_max").
        lower, upper: bounds per free parameter, m.
        masses: "follow" (the density rule of `climbot.model.density`) or "fixed".
        stroke_rule: the stroke fits in the cylinder, d_max <= L1 (a linear actuator's
            body is at least as long as its stroke; the paper's robot has d_max = L1),
            a row of the NLP when either is free.
    """

    free: tuple
    lower: tuple
    upper: tuple
    masses: str = "follow"
    stroke_rule: bool = True

    def __post_init__(self):
        if not self.free:
            raise InputError("free = '' names no parameter: give one or more, e.g. "
                             "robot.L2,limits.d_max", "free")
        for name in self.free:
            if name not in DESIGN_PARAMETERS:
                raise InputError(f"free = {name!r} is not a design parameter; choose from "
                                 f"{', '.join(DESIGN_PARAMETERS)}", "free")
        if len(set(self.free)) != len(self.free):
            raise InputError(f"free = {','.join(self.free)} names a parameter twice", "free")
        if not len(self.lower) == len(self.upper) == len(self.free):
            raise InputError("give one lower and one upper bound per free parameter")
        for name, lo, hi in zip(self.free, self.lower, self.upper):
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
                raise InputError(f"bounds = {name}={lo:g}:{hi:g} is invalid: give "
                                 f"0 < LOWER < UPPER, in m", "bounds")
        if self.masses not in MASSES:
            raise InputError(f"masses = {self.masses!r} is invalid: use follow or fixed",
                             "masses")

    @classmethod
    def parse(cls, free: str, bounds: str | None = None, masses: str = "follow",
              stroke_rule: bool = True) -> "DesignSpace":
        """From --free NAME,NAME and --bounds NAME=LO:HI,NAME=LO:HI (defaults:
        DESIGN_PARAMETERS)."""
        names = tuple(n.strip() for n in free.split(",") if n.strip())
        given = {}
        for item in (bounds or "").split(","):
            if not item.strip():
                continue
            name, sep, span = item.partition("=")
            try:
                lo, hi = (float(v) for v in span.split(":"))
            except ValueError:
                raise InputError(f"bounds = {item!r} is invalid: write NAME=LOWER:UPPER, "
                                 f"e.g. robot.L2=0.05:0.2", "bounds") from None
            if not sep or name.strip() not in names:
                raise InputError(f"bounds = {item!r}: {name.strip()!r} is not a free "
                                 f"parameter (free: {','.join(names)})", "bounds")
            given[name.strip()] = (lo, hi)
        spans = [given.get(n, DESIGN_PARAMETERS.get(n, (1.0, 2.0))) for n in names]
        return cls(names, tuple(s[0] for s in spans), tuple(s[1] for s in spans), masses,
                   stroke_rule)

    def stated(self, values) -> np.ndarray:
        """A solved design's values rounded to DESIGN_DECIMALS: the design that is then
        solved, checked and stored (m, kg)."""
        return np.round(np.asarray(values, float), DESIGN_DECIMALS)

    def values(self, params: Params) -> np.ndarray:
        """The free parameters' values in `params`, m."""
        return np.array([value_of(params, n) for n in self.free])

    def check_inside(self, params: Params) -> None:
        """Raise InputError when the starting robot lies outside the bounds."""
        for name, value, lo, hi in zip(self.free, self.values(params), self.lower,
                                       self.upper):
            if not lo <= value <= hi:
                raise InputError(f"the starting {name} = {value:g} m lies outside its bounds "
                                 f"[{lo:g}, {hi:g}]: widen --bounds or start elsewhere")
        d_max, L1 = params.limits.d_max, params.robot.L1
        if self.stroke_rule and d_max > L1 + 1e-12:
            raise InputError(f"the starting stroke d_max = {d_max:g} m is longer than the "
                             f"cylinder L1 = {L1:g} m: the stroke rule needs d_max <= L1 "
                             f"(--stroke-rule off drops it)")

    def at_bound(self, params: Params) -> dict:
        """Per free parameter: "lower", "upper" or "" (inside), the stroke rule counting
        as d_max's upper and L1's lower bound."""
        out = {}
        rule = self.stroke_rule and abs(params.limits.d_max - params.robot.L1) <= 1e-7
        for name, value, lo, hi in zip(self.free, self.values(params), self.lower,
                                       self.upper):
            tol = 1e-6 * (hi - lo)
            out[name] = ("lower" if value <= lo + tol or (rule and name == "robot.L1")
                         else "upper" if value >= hi - tol or (rule and name == "limits.d_max")
                         else "")
        return out

    def binds(self, params: Params) -> dict:
        """Per free parameter, what holds it where it is (`what_binds`): "" (nothing),
        its bound, or the stroke rule."""
        side = self.at_bound(params)
        return {name: what_binds(name, side[name], value, lo, hi, self.stroke_rule)
                for name, value, lo, hi in zip(self.free, self.values(params), self.lower,
                                               self.upper)}

    def apply(self, reference: Params, values) -> Params:
        """`reference` with the free parameters set to `values` (the rule applied)."""
        values = dict(zip(self.free, (float(v) for v in values)))
        lengths = {n.split(".")[1]: v for n, v in values.items() if n.split(".")[1] in LENGTHS}
        robot = robot_values(reference.robot, lengths, self.masses == "follow")
        limits = reference.limits
        if "limits.d_max" in values:
            limits = replace(limits, d_max=values["limits.d_max"])
        return replace(reference, robot=type(reference.robot)(**robot), limits=limits)

    def theta(self, reference: Params, design) -> ca.SX:
        """theta (ROBOT_FIELDS order) as an expression of the design vector `design`."""
        lengths = {n.split(".")[1]: design[i] for i, n in enumerate(self.free)
                   if n.split(".")[1] in LENGTHS}
        vals = robot_values(reference.robot, lengths, self.masses == "follow")
        return ca.vertcat(*[vals[n] for n in ROBOT_FIELDS])


def value_of(params: Params, name: str) -> float:
    section, key = name.split(".")
    return float(getattr(getattr(params, section), key))


def what_binds(name: str, side: str, value: float, lo: float, hi: float,
               stroke_rule: bool) -> str:
    """What holds the free parameter `name` at `value`, given `side` ("lower", "upper"
    or "" from `DesignSpace.at_bound`) and its bounds [lo, hi]: "" (nothing), "its upper
    bound 0.2 m", "its lower bound 0.05 m", or "the stroke rule d_max <= L1" (a d_max
    at L1 below its own bound, or an L1 at d_max above its own)."""
    if not side:
        return ""
    bound = hi if side == "upper" else lo
    if abs(value - bound) <= 1e-6 * (hi - lo):
        return f"its {side} bound {bound:g} m"
    if stroke_rule and name in ("limits.d_max", "robot.L1"):
        return "the stroke rule d_max <= L1"
    return f"its {side} bound {bound:g} m"
