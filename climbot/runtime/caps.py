"""One rule for work that grows with a number the user types: over a cap, a study runs
only when asked with `large` (the command line's --large).  A typo in an axis or a
count (a million points, a height of 1e6 m) is refused at once, before anything is
built, instead of starting work that would never end.

Each cap is what one study can do in about a day on two cores, from the timings in
docs/performance.md.  Past `HARD`, a count is refused even with `large`: its arrays
alone would not fit in memory.
"""

from __future__ import annotations

from climbot.runtime.errors import InputError

CAPS = {
    "sweep points": 1000,
    "pareto points": 100,
    "design cases": 20,
    "plan rungs": 50,
    "manipulation control steps": 10_000_000,
    "track control steps": 10_000_000,
    "axis values": 100_000_000,
}
"""What needs `large` above how many: one sweep point is one cycle search (about a
minute), one pareto point one solve, one design case a full search per round, one rung
of a plan about 40 stances and their transitions, one control step of `manipulate` a
few hundred bytes of arrays.  The values of one axis (of a sweep, or a design's
trusses) are capped by HARD alone: their grid is capped on its own."""

HARD = 100_000_000
"""No count above this runs, even with `large`."""

MAX_N = 1000
"""Collocation intervals per step, at most: the NLP grows by about 70 variables per
interval and step, and 1,000 is 25 times the default."""
MAX_CYCLES = 100
"""Gait cycles in one optimisation, at most (500 steps in one NLP)."""
MAX_RUNGS_PER_RULE = 20
"""A plan rule (max_rise, c_window, max_offset) spans at most this many rungs: the
robot reaches about 4, and a larger rule only multiplies the transitions tried."""


def check_count(what: str, n: int, option: str | None, given, large: bool = False) -> None:
    """Refuse `n` of `what` (a key of CAPS) over its cap unless `large`, and over HARD.

    Args:
        option: the library's name of the argument that set n, for the message
            (`option = given`), or None when n comes from several (`given` says which).
        given: the argument as the user gave it.

    Raises:
        InputError: naming the option, n, the cap and `large` (--large).
    """
    cap = CAPS[what]
    asked = f"{given} asks for" if option is None else f"{option} = {given} asks for"
    if n > HARD:
        raise InputError(f"{asked} {n:,} {what}, over the {HARD:,} that fit in memory; give "
                         f"a smaller value", option)
    if n > cap and not large:
        raise InputError(f"{asked} {n:,} {what}, over the {cap:,} that run without "
                         f"large = True; check the value, or pass large = True to run it",
                         (option, "large"))
