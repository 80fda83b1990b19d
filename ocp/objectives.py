"""What an optimisation minimises, and the bounds it keeps on the other measures.

`Objective(minimise, max_effort, max_energy, max_peak, max_time, step_time)` goes into
`OCPOptions.objective`.  With one, the problem is built with the measures
(`Transcription(measures=True)`): the step durations become decision variables (fixed
by their bounds unless the time is free), the peak gets an epigraph variable z with
|u_j / u_ref_j| <= z at every collocation point, the energy is integrated by Simpson's
rule from `climbot.model.measures.power_function`, and each of effort, energy and total time
has a constraint row.  Weights and bounds are numbers given at solve time, so one build
serves every objective and every point of a Pareto front.

The objectives (weights on effort J, energy E, peak z, time T):
  * "effort": J (the model page's; what a problem without an Objective minimises);
  * "energy": E + 1e-3 J (the same tie-break: without it the motions of equal energy
    are many where the motors idle, and IPOPT wanders among them);
  * "peak":   z + 1e-3 J: the smallest largest effort, and among the motions that reach
    it (a min-max has many) the least effort;
  * "time":   T, the total duration, each step's within `step_time` (s).  Give a bound
    on another measure (max_effort), or the fastest motion is the one the effort limits
    allow.
The time is free whenever it is minimised or bounded (max_time); otherwise every step
keeps its gait's duration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from climbot.model.measures import MEASURES
from climbot.runtime.errors import InputError

PEAK_EFFORT_WEIGHT = 1e-3
"""The effort's weight beside the peak (a tie-break among the min-max's solutions)."""


@dataclass(frozen=True)
class Objective:
    """An optimisation's objective and bounds (see the module doc).

    Attributes:
        minimise: "effort", "energy", "peak" or "time".
        max_effort, max_energy, max_peak, max_time: upper bounds (J's units, J, fraction
            of the rating, s), or None.
        step_time: (shortest, longest) duration of a step when the time is free, s.
    """

    minimise: str = "effort"
    max_effort: float | None = None
    max_energy: float | None = None
    max_peak: float | None = None
    max_time: float | None = None
    step_time: tuple = (0.25, 4.0)

    def __post_init__(self):
        if self.minimise not in MEASURES:
            raise InputError(f"minimise = {self.minimise!r} is invalid: use one of "
                             f"{', '.join(MEASURES)}", "minimise")
        for name in ("max_effort", "max_energy", "max_peak", "max_time"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v)
                                      and v > 0):
                raise InputError(f"{name} = {v!r} is invalid: give a bound > 0", name)
        lo, hi = self.step_time
        if not (0 < lo < hi and math.isfinite(hi)):
            raise InputError(f"step_time = {self.step_time!r} is invalid: give (shortest, "
                             f"longest) seconds with 0 < shortest < longest", "step_time")

    def check_steps(self, n: int) -> None:
        """Raises InputError when max_time cannot be met by `n` steps of at least
        step_time[0] s each (the NLP would be infeasible by arithmetic alone)."""
        if self.max_time is not None and self.max_time < n * self.step_time[0] * (1 - 1e-12):
            raise InputError(f"max_time = {self.max_time:g} s is below the {n} step(s)' "
                             f"shortest time, {n} x step_time {self.step_time[0]:g} s = "
                             f"{n * self.step_time[0]:g} s: raise the bound or lower the "
                             f"shortest step time", ("max_time", "step_time"))

    @property
    def energy_active(self) -> bool:
        """The energy is minimised or bounded (its slacks then matter)."""
        return self.minimise == "energy" or self.max_energy is not None

    @property
    def free_time(self) -> bool:
        return self.minimise == "time" or self.max_time is not None

    def weights(self) -> list[float]:
        """Weights on (effort, energy, peak, time)."""
        if self.minimise == "peak":
            return [PEAK_EFFORT_WEIGHT, 0.0, 1.0, 0.0]
        if self.minimise == "energy":
            return [PEAK_EFFORT_WEIGHT, 1.0, 0.0, 0.0]
        return [1.0 if m == self.minimise else 0.0 for m in MEASURES]

    def bound(self, measure: str) -> float:
        v = getattr(self, f"max_{measure}")
        return math.inf if v is None else float(v)
