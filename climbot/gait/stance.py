"""Stances and transitions of a climb, as plain data, and which of them the robot can reach.

A `Stance` is what the three grippers hold: a `Site` or nothing, per gripper,
with the chassis pose free.  A `Transition` moves one gripper from its site
(or from nowhere) to another site while the other two hold.  The truss is
periodic in height, so a transition is characterised by its geometry relative
to its lowest held site (`Transition.relative`); the planner caches costs by it.

`PlanRules` say which transitions the planner considers:
  * gripper a stays on pole 0 and gripper b on pole 1.  Under the planar
    collision model their limbs would have to cross to swap poles.  Gripper c
    may take either pole;
  * a and b only move up, by one to `max_rise` rungs;
  * c's target lies between the lowest held rung and `c_window` rungs above it;
  * the two poles' held sites differ by at most `max_offset` rungs.
No transition releases a gripper without a new grasp, and none moves the body
alone.  With the chassis pose free in a stance, a body move changes no stance:
the switch poses of the sequence OCP absorb it.

`Reach` decides with IPOPT (`climbot.gait.steps`'s nearest-pose problem) whether a
stance has a pose within the strokes and motor ranges, and, under a planar collision
model, whether in every pose it finds two limbs cross.  It caches poses by relative
stance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from climbot.gait.boundary import _nearest_pose_solver
from climbot.gait.steps import GaitError, Site, StepSpec
from climbot.model.closure import home_pose
from climbot.model.collision import LIMB_PAIRS, limb_axes, segment_distance
from climbot.model.dynamics import model_for
from climbot.model.kinematics import joint_bounds, motor_index
from climbot.model.params import LIMBS, Params
from climbot.runtime.caps import MAX_RUNGS_PER_RULE
from climbot.runtime.errors import InputError

POLES = {"a": (0,), "b": (1,), "c": (0, 1)}
"""The poles each gripper may hold (PlanRules)."""
POSE_SCALE = np.array([1, 1, 1, 1, 1, 1, 0.2, 0.2, 0.2])
"""Weights of the joint-space distance between poses: 1 m per rad of chassis turn, 0.2 m
per rad of motor turn (as climbot.gait.steps's nearest-pose problem)."""
_ROUND = 9


@dataclass(frozen=True, order=True)
class Stance:
    """The sites the grippers a, b and c hold (None: that gripper holds nothing)."""

    a: Site | None
    b: Site | None
    c: Site | None

    def site(self, limb: str) -> Site | None:
        return getattr(self, limb)

    def held(self) -> dict:
        """{limb: site} of the grippers that hold a site."""
        return {k: self.site(k) for k in LIMBS if self.site(k) is not None}

    @property
    def base(self) -> float:
        """Height of the lowest held site, m."""
        return min(s.height for s in self.held().values())

    def raised(self, dy: float) -> "Stance":
        return Stance(*[None if s is None else Site(s.pole, round(s.height + dy, _ROUND))
                        for s in (self.a, self.b, self.c)])

    def relative(self) -> tuple["Stance", float]:
        """(this stance lowered so that its lowest held site is at height 0, that height)."""
        base = self.base
        return self.raised(-base), base

    def reaches(self, height: float) -> bool:
        """Every held site is at `height` or above (1 nm tolerance)."""
        return all(s.height >= height - 1e-9 for s in self.held().values())

    def __str__(self) -> str:
        return ", ".join(f"{k} {self.site(k)}" if self.site(k) else f"{k} free" for k in LIMBS)


HOME = Stance(Site(0, 0.0), Site(1, 0.0), None)
"""The home stance: a at 0:0, b at 1:0, c free."""


@dataclass(frozen=True, order=True)
class Transition:
    """Gripper `limb` lets go of its site (if any) in `start` and grasps `target`."""

    start: Stance
    limb: str
    target: Site

    @property
    def end(self) -> Stance:
        return replace(self.start, **{self.limb: self.target})

    @property
    def grasping(self) -> str:
        return "".join(k for k in LIMBS if k != self.limb)

    @property
    def release(self) -> Site | None:
        return self.start.site(self.limb)

    def relative(self) -> tuple["Transition", float]:
        """(this transition lowered to its start's lowest held site, that height)."""
        start, base = self.start.relative()
        return Transition(start, self.limb, self.target.raised(-base)), base

    def spec(self, duration: float) -> StepSpec:
        frm = f"from {self.release}" if self.release else "(it held nothing)"
        return StepSpec(self.grasping, self.target, duration,
                        description=f"gripper {self.limb} moves {frm} to {self.target}")

    def __str__(self) -> str:
        return f"{self.limb}: {self.release or 'free'} -> {self.target}"


@dataclass(frozen=True)
class PlanRules:
    """Which transitions the planner considers (see the module doc).

    Attributes:
        max_rise: rungs that gripper a or b may rise in one step (>= 1).
        c_window: rungs above the lowest held rung that c's target may reach (>= 1).
        max_offset: largest difference of the held rungs of poles 0 and 1 (>= 0)
            among a and b.
    """

    max_rise: int = 2
    c_window: int = 4
    max_offset: int = 1

    def __post_init__(self):
        for name, low in (("max_rise", 1), ("c_window", 1), ("max_offset", 0)):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool)
                    and low <= value <= MAX_RUNGS_PER_RULE):
                raise InputError(f"{name} = {value!r} is invalid: use an integer from {low} "
                                 f"to {MAX_RUNGS_PER_RULE} (rungs)", name)


def rung_of(site: Site, h: float) -> int:
    """The rung index of a site (its height is a whole number of rung spacings)."""
    return int(round(site.height / h))


def parse_sites(text: str, h: float) -> frozenset:
    """`POLE:HEIGHT,POLE:HEIGHT,...` as a set of Sites on rungs (multiples of h).

    Raises:
        InputError: naming the bad entry and the form expected.
    """
    out = set()
    parts = [p.strip() for p in text.split(",")] if text.strip() else []
    for part in parts:
        if not part:
            raise GaitError(f"sites {text!r} have an empty item: give POLE:HEIGHT sites "
                            f"separated by single commas, e.g. 1:0.1,0:0.3")
        site = Site.parse(part, h)
        k = site.height / h
        if site.height < 0 or abs(k - round(k)) > 1e-9:
            raise GaitError(f"site {part!r} is not a grasp site of the truss: its height must "
                            f"be a whole number of rungs (h = {h:g} m) >= 0, e.g. "
                            f"{site.pole}:{max(0, round(k)) * h:g}")
        out.add(Site(site.pole, round(round(k) * h, _ROUND)))
    return frozenset(out)


def transitions(stance: Stance, rules: PlanRules, h: float, usable=lambda site: True
                ) -> list[Transition]:
    """The transitions from `stance` that the rules allow, onto usable, unheld sites, in
    a fixed order (gripper, then pole, then height).  Geometry only: `Reach` says which
    the robot can make."""
    held = stance.held()
    out = []
    movers = [k for k in LIMBS if k not in held] if len(held) == 2 else list(LIMBS)
    base = min(rung_of(s, h) for s in held.values())
    for limb in movers:
        others = {k: s for k, s in held.items() if k != limb}
        if len(others) != 2:
            continue
        if limb == "c":
            rungs = range(base, base + rules.c_window + 1)
        else:
            now = rung_of(held[limb], h)
            rungs = range(now + 1, now + rules.max_rise + 1)
        for pole in POLES[limb]:
            for r in rungs:
                site = Site(pole, round(r * h, _ROUND))
                if site in others.values() or site == held.get(limb) or not usable(site):
                    continue
                t = Transition(stance, limb, site)
                end = t.end.held()
                if "a" in end and "b" in end and abs(rung_of(end["a"], h)
                                                     - rung_of(end["b"], h)) > rules.max_offset:
                    continue
                out.append(t)
    return out


CROSSED = 1e-9
"""m: limb axes closer than this meet (`Reach.crossed`)."""


class Reach:
    """Which stances have a pose, and that pose: one per relative stance, cached.

    The pose of a stance with all three grippers on sites holds them within the
    strokes and motor ranges (`climbot.gait.steps`'s nearest-pose problem, a weighted
    joint-space norm).  It is sought from the home pose raised to the lower of a's
    and b's sites, to their mean, and to the mean of all three, each as it is and
    with every limb turned towards its site.  Of the poses found, those whose limbs
    keep the collision model's gap come first, and among them the one nearest the
    upright home pose at a's and b's lower site: from one seed alone, the nearest
    pose can hang the chassis below its grippers.
    A stance with c free must have a and b at one height: it is home raised.

    A stance is *crossed* when, in every pose found, two limbs' axes meet (their
    distance is below `CROSSED`, 1 nm).  Under a planar collision model no limb may
    pass another, so no OCP reaches or leaves such a stance, and `feasible` drops its
    transitions before any is solved (`pruned`).  The test is that of the poses found
    from the seeds, not a proof over every pose; on the default robot and truss it
    drops 16 of the 18 transitions whose OCPs fail, and none that succeeds.
    """

    def __init__(self, params: Params):
        self.params = params
        self._poses: dict = {}
        self._solver = None
        self.calls = 0
        self.pruned: set = set()  # the relative transitions dropped as crossed

    def pose(self, stance: Stance) -> np.ndarray | None:
        """The stance's pose (9,), or None when none lies within the limits."""
        rel, base = stance.relative()
        q = self._entry(rel)[0]
        if q is None:
            return None
        q = q.copy()
        q[1] += base
        return q

    def crossed(self, stance: Stance) -> bool:
        """Two limbs' axes meet in every pose found for the stance (see the class doc)."""
        return self._entry(stance.relative()[0])[1]

    def _entry(self, rel: Stance) -> tuple:
        if rel not in self._poses:
            self._poses[rel] = self._solve(rel)
        return self._poses[rel]

    def _solve(self, rel: Stance) -> tuple[np.ndarray | None, bool]:
        """(the chosen pose or None, whether the stance is crossed)."""
        held = rel.held()
        if "c" not in held:
            if held["a"].height != held["b"].height:
                return None, False
            return home_pose(self.params, lift=held["a"].height), False
        if self._solver is None:
            self._solver = _nearest_pose_solver(self.params)
            self._model = model_for(self.params)
        truss = self.params.truss
        lo, hi = joint_bounds(self.params.limits)
        sites = np.concatenate([held[k].position(truss) for k in LIMBS])
        heights = [held[k].height for k in LIMBS]
        found = []
        upright = home_pose(self.params, lift=min(heights[:2]))
        gap = self.params.collision.limb_gap
        for lift in sorted({round(x, _ROUND) for x in (min(heights[:2]), sum(heights[:2]) / 2,
                                                         sum(heights) / 3)}):
            seed = home_pose(self.params, lift=lift)
            for k, pointed in enumerate((False, True)):
                x0 = self._pointed(seed, held, lo, hi) if pointed else seed
                self.calls += 1
                sol = self._solver(x0=x0, p=np.concatenate([x0, sites]), lbx=lo, ubx=hi,
                                   lbg=0, ubg=0)
                viol = float(np.abs(np.asarray(sol["g"])).max())
                if self._solver.stats()["success"] and viol < 1e-9:
                    q = np.asarray(sol["x"]).ravel()
                    far = float(np.sum(((q - upright) * POSE_SCALE) ** 2))
                    clear = self._clearance(q)
                    found.append((clear < gap, round(far, 9), lift, k, q, clear))
        if not found:
            return None, False
        return (min(found, key=lambda f: f[:4])[4],
                all(f[5] < CROSSED for f in found))

    def _pointed(self, seed: np.ndarray, held: dict, lo, hi) -> np.ndarray:
        """The seed with every limb turned from its vertex towards its site."""
        q = seed.copy()
        verts = np.asarray(self._model.vertices(seed))
        for i, k in enumerate(LIMBS):
            x, y = held[k].position(self.params.truss)
            j = motor_index(k)
            angle = math.atan2(y - verts[1, i], x - verts[0, i]) - seed[2]
            mid = (lo[j] + hi[j]) / 2
            angle = mid + (angle - mid + math.pi) % (2 * math.pi) - math.pi
            q[j] = min(max(angle, lo[j]), hi[j])
        return q

    def _clearance(self, q: np.ndarray) -> float:
        """Smallest distance between two limbs' axes at q, m."""
        axes = limb_axes(self._model, q)
        return min(segment_distance(*axes[i], *axes[j])[0] for i, j in LIMB_PAIRS)

    def feasible(self, t: Transition) -> bool:
        """Both stances have a pose within the limits and, under a planar collision model,
        neither is crossed (a transition dropped for that is added to `pruned`)."""
        if self.pose(t.start) is None or self.pose(t.end) is None:
            return False
        col = self.params.collision
        if col.limbs_kept_apart and (self.crossed(t.start) or self.crossed(t.end)):
            self.pruned.add(t.relative()[0])
            return False
        return True


def highest(stances) -> Stance:
    """The highest of some stances: greatest lowest site, then greatest sum of heights,
    then the text (so that ties resolve the same way in every run)."""
    return max(stances, key=lambda s: (round(s.base, _ROUND),
                                       round(sum(x.height for x in s.held().values()), _ROUND),
                                       str(s)))


def blocking_site(stance: Stance, unusable) -> Site | None:
    """The lowest unusable site above the stance's lowest held site (None if none)."""
    above = [s for s in unusable if s.height > stance.base + 1e-9]
    return min(above, key=lambda s: (s.height, s.pole)) if above else None


def check_unusable(sites) -> frozenset:
    """The unusable sites, checked: the home stance's sites must stay usable.

    Raises:
        InputError: naming the home site and why.
    """
    sites = frozenset(sites)
    home = sorted(s for s in sites if s in HOME.held().values())
    if home:
        raise InputError(f"unusable site {home[0]} is held at home (the robot starts on 0:0 "
                         f"and 1:0): those sites must be usable")
    return sites


__all__ = ["Stance", "Transition", "PlanRules", "Reach", "HOME", "POLES", "transitions",
           "parse_sites", "rung_of", "highest", "blocking_site", "check_unusable"]
