"""The partner (a human or another robot sharing the cart): its strategies, as a pure core.

The partner occupies sets of cells of the cart at the station for intervals.  An occupied
cell is *lit* (the light under the cell) and the column above it, up to `COLUMN_HEIGHT`
over the top surface, is unavailable to the arm; its body (a torso standing at the far
side of the cart and a forearm reaching to the cells it works on) is a moving obstacle.

Strategies (`strategy` of the instance's ``partner``):

- ``random``: after an idle pause it lights a random object's cells (or a random free
  cell) for a random stretch.
- ``adversarial``: it goes where the arm is heading: it predicts where the tool tip will be
  `LOOKAHEAD` seconds on, over the cart, and lights the cells of the object there, for as long
  as fairness allows.
- ``helpful``: it processes objects itself: it lights every cell of an object of the lowest
  priority level still on the cart (none while the arm holds an object of a lower level,
  so that it keeps the priority order), works for `WORK_TIME`, then asks the runner to take it
  (``partner/take``) and leaves.

Rules every strategy keeps (the fairness the specification assumes, with stated bounds):

1. no cell stays lit longer than ``max_occupation`` seconds at a stretch;
2. a cell that went dark stays dark for at least ``rest`` seconds (default: ``max_occupation``);
   so every cell is dark at least ``rest`` seconds in any window of ``max_occupation + rest``;
3. the partner never lights a cell whose column the arm is in or near: the node decides that
   (`arm_clear_of`, a clearance query of the arm against the candidate columns), so lighting a
   cell never puts the arm in an infraction at once.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from .clearance import Primitive, box, capsule, sphere

STRATEGIES = ("random", "adversarial", "helpful")
COLUMN_HEIGHT = 0.15  # m above the cart top: the unavailable space over a lit cell (objects, grasp region)
LOOKAHEAD = 1.0  # s: how far ahead the adversary predicts the tool tip
WORK_TIME = 1.5  # s the helpful partner works on an object before it is taken (capped by the fairness bound)
IDLE = (0.5, 2.5)  # s of pause between two occupations (random, helpful)
HAND_SPEED = 1.5  # m/s of the partner's hand
STAND_OFF = 0.35  # m from the cart's far edge (x = rows * cell_size) to the partner's torso axis
SHOULDER = 0.35  # m above the cart top
TORSO_RADIUS, FOREARM_RADIUS, HAND_RADIUS = 0.15, 0.04, 0.05
HAND_HEIGHT = 0.06  # m above the top surface where the hand works

Cell = tuple[int, int]


@dataclass(frozen=True)
class ObjectView:
    """An object on the cart as the partner sees it (ground truth and its perceived priority)."""

    cells: tuple[Cell, ...]
    priority: int


@dataclass(frozen=True)
class PartnerDecision:
    cells: frozenset[Cell]
    take: str | None = None  # helpful: the object to hand over now (its cells are still lit)


@dataclass
class _Stretch:
    cells: frozenset[Cell]
    began: float
    until: float
    object: str | None = None
    take: str | None = None


@dataclass
class PartnerCore:
    """One partner's policy on an R x C grid.  `step` takes every state in order."""

    strategy: str
    rows: int
    cols: int
    cell_size: float
    max_occupation: float
    seed: int
    rest: float | None = None
    _rng: np.random.Generator = field(init=False, repr=False)
    _stretch: _Stretch | None = field(default=None, init=False)
    _dark_since: dict[Cell, float] = field(default_factory=dict, init=False)
    _idle_until: float = field(default=0.0, init=False)
    _tip: tuple[float, np.ndarray] | None = field(default=None, init=False)
    _cart: str = field(default="", init=False)
    _taken: set[str] = field(default_factory=set, init=False)
    hand: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise ValueError(f"unknown partner strategy {self.strategy!r}; known: {', '.join(STRATEGIES)}")
        if not (math.isfinite(self.max_occupation) and self.max_occupation > 0):
            raise ValueError(f"max_occupation must be a positive number of seconds, got {self.max_occupation!r}")
        if self.rest is None:
            self.rest = self.max_occupation
        self._rng = np.random.default_rng(self.seed)
        self.hand = self.shoulder.copy()
        self._idle_until = float(self._rng.uniform(*IDLE)) if self.strategy != "adversarial" else 0.0

    # -- geometry in the cart frame (z = 0 is the top surface) ------------
    @property
    def shoulder(self) -> np.ndarray:
        return np.array([self.rows * self.cell_size + STAND_OFF - 0.1, self.cols * self.cell_size / 2, SHOULDER])

    def cell_centre(self, cell: Cell) -> np.ndarray:
        return np.array([(cell[0] + 0.5) * self.cell_size, (cell[1] + 0.5) * self.cell_size])

    def cell_of(self, xy: Iterable[float]) -> Cell | None:
        x, y = (float(v) for v in xy)
        r, c = math.floor(x / self.cell_size), math.floor(y / self.cell_size)
        return (r, c) if 0 <= r < self.rows and 0 <= c < self.cols else None

    def column(self, cell: Cell) -> Primitive:
        """The unavailable space over a lit cell, in the cart frame."""
        s = self.cell_size
        return box((s, s, COLUMN_HEIGHT), ((cell[0] + 0.5) * s, (cell[1] + 0.5) * s, COLUMN_HEIGHT / 2))

    def body(self) -> list[Primitive]:
        """Torso, forearm (shoulder to hand) and hand, in the cart frame.  While cells are lit the
        forearm is announced reaching all the way to them from the start (the space the partner
        uses), so that nothing moves into where its hand is still going."""
        torso_axis = (self.rows * self.cell_size + STAND_OFF, self.cols * self.cell_size / 2, 0.2)
        hand = self.hand_goal(self._stretch.cells) if self._stretch is not None else self.hand
        return [capsule(TORSO_RADIUS, 1.0, torso_axis), *self._limb(hand)]

    def hand_goal(self, cells: Iterable[Cell]) -> np.ndarray:
        """Where the hand works on `cells`: above their mean centre."""
        centres = np.array([self.cell_centre(c) for c in sorted(cells)])
        return np.array([*centres.mean(axis=0), HAND_HEIGHT])

    def reach(self, cells: Iterable[Cell]) -> list[Primitive]:
        """Forearm and hand once reached out to `cells` (what the node checks against the arm first)."""
        return self._limb(self.hand_goal(cells))

    def _limb(self, hand: np.ndarray) -> list[Primitive]:
        parts = [sphere(HAND_RADIUS, tuple(hand))]
        arm = hand - self.shoulder
        length = float(np.linalg.norm(arm))
        if length > 1e-6:
            parts.append(capsule(FOREARM_RADIUS, length, tuple((hand + self.shoulder) / 2), _z_to(arm / length)))
        return parts

    # -- policy ----------------------------------------------------------
    @property
    def lit(self) -> frozenset[Cell]:
        return self._stretch.cells if self._stretch else frozenset()

    def step(self, t: float, cart: str, objects: Mapping[str, ObjectView], tool_tip: Iterable[float] | None,
             held_priority: int | None, dt: float, arm_clear_of: Callable[[frozenset[Cell]], bool]) -> PartnerDecision:
        """The cells lit for the next period, after the state at time `t` (s).

        `objects`: the objects still on the cart at the station (none: no cart); `tool_tip`: the
        tool tip in the cart frame (x, y, z); `held_priority`: the level of the object the arm
        holds, or None; `dt`: the period; `arm_clear_of(cells)`: whether the arm keeps clear of
        those cells' columns."""
        if cart != self._cart:  # a new cart (or none): start afresh, nothing is lit on it
            self._cart = cart
            self._end(t)
            self._taken.clear()
        tip = None if tool_tip is None else np.asarray(list(tool_tip), dtype=float)
        heading = self._predict(t, tip)
        s = self._stretch
        if s is not None:
            gone = s.object is not None and s.object not in objects
            if s.take is not None and t >= s.until and not gone and s.take not in self._taken:
                # hand the object over while its cells are still lit (the runner checks that)
                self._taken.add(s.take)
                self._move_hand(dt)
                return PartnerDecision(self.lit, s.take)
            if t >= s.until or gone or not cart:
                self._end(t)
        if self._stretch is None and cart and objects and t >= self._idle_until:
            choice = self._choose(t, objects, heading, held_priority)
            if choice is not None:
                cells, until, target, to_take = choice
                cells = frozenset(c for c in cells if self._rested(c, t))
                if to_take is not None and cells != frozenset(objects[to_take].cells):
                    cells = frozenset()  # the helpful partner needs the whole object
                if cells and arm_clear_of(cells):
                    # the cells go dark at the first step at or after `until` (one more with a take),
                    # so a stretch lasts at most max_occupation
                    latest = max(t + dt, t + self.max_occupation - 2 * dt)
                    self._stretch = _Stretch(cells, t, min(until, latest), target, to_take)
        self._move_hand(dt)
        return PartnerDecision(self.lit)

    def _end(self, t: float) -> None:
        if self._stretch is not None:
            for c in self._stretch.cells:
                self._dark_since[c] = t
            self._stretch = None
            self._idle_until = t + (float(self._rng.uniform(*IDLE)) if self.strategy != "adversarial" else 0.0)

    def _rested(self, cell: Cell, t: float) -> bool:
        since = self._dark_since.get(cell)
        return since is None or t - since >= self.rest

    def _predict(self, t: float, tip: np.ndarray | None) -> np.ndarray | None:
        """Where the tool tip will be in `LOOKAHEAD` s (cart frame xy), from its last two positions."""
        if tip is None or not np.all(np.isfinite(tip)):
            self._tip = None
            return None
        before, self._tip = self._tip, (t, tip)
        if before is None or t <= before[0]:
            return None  # no heading from one position
        velocity = (tip - before[1]) / (t - before[0])
        return tip[:2] + velocity[:2] * LOOKAHEAD

    def _choose(self, t: float, objects: Mapping[str, ObjectView], heading: np.ndarray | None,
                held_priority: int | None) -> tuple[frozenset[Cell], float, str | None, str | None] | None:
        """(cells, until, the object they cover or None, the object to take or None), or None: stay idle."""
        rng = self._rng
        ids = sorted(objects)
        if self.strategy == "random":
            until = t + float(rng.uniform(0.3, 1.0)) * self.max_occupation
            if rng.random() < 0.7:
                oid = ids[int(rng.integers(len(ids)))]
                return frozenset(objects[oid].cells), until, oid, None
            return frozenset({(int(rng.integers(self.rows)), int(rng.integers(self.cols)))}), until, None, None
        if self.strategy == "adversarial":
            if heading is None:
                return None
            target = self.cell_of(heading)
            if target is None:
                return None
            for oid in ids:
                if target in objects[oid].cells:
                    return frozenset(objects[oid].cells), t + self.max_occupation, oid, None
            return frozenset({target}), t + self.max_occupation, None, None
        # helpful: an object of the lowest level left, none above the held one's level
        lowest = min(o.priority for o in objects.values())
        if held_priority is not None and held_priority < lowest:
            return None  # the held object goes to its bin first
        fits = [oid for oid in ids if objects[oid].priority == lowest and oid not in self._taken]
        if not fits:
            return None
        if heading is not None:  # leave the arm the object it is heading for
            fits.sort(key=lambda oid: -min(float(np.linalg.norm(self.cell_centre(c) - heading))
                                           for c in objects[oid].cells))
        oid = fits[0]
        return frozenset(objects[oid].cells), t + min(WORK_TIME, 0.8 * self.max_occupation), oid, oid

    def _move_hand(self, dt: float) -> None:
        goal = self.hand_goal(self._stretch.cells) if self._stretch is not None else self.shoulder
        delta = goal - self.hand
        dist = float(np.linalg.norm(delta))
        step = HAND_SPEED * dt
        self.hand = goal.copy() if dist <= step else self.hand + delta * (step / dist)


def _z_to(direction: np.ndarray) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w) turning +z onto the unit vector `direction`."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, direction)
    s = float(np.linalg.norm(axis))
    c = float(np.dot(z, direction))
    if s < 1e-9:
        return (0.0, 0.0, 0.0, 1.0) if c > 0 else (1.0, 0.0, 0.0, 0.0)
    angle = math.atan2(s, c)
    axis = axis / s * math.sin(angle / 2)
    return (float(axis[0]), float(axis[1]), float(axis[2]), math.cos(angle / 2))


def longest_stretches(samples: Iterable[tuple[float, Iterable[Cell]]], end: float) -> dict[Cell, float]:
    """From (time, lit cells) samples in time order, each holding until the next (the last until
    `end`): every cell's longest lit stretch (s).  What the checker judges fairness with."""
    start: dict[Cell, float] = {}
    longest: dict[Cell, float] = {}
    last_t = None
    for t, cells in samples:
        now = set(map(tuple, cells))
        for c in list(start):
            if c not in now:
                longest[c] = max(longest.get(c, 0.0), t - start.pop(c))
        for c in now:
            start.setdefault(c, t)
        last_t = t
    if last_t is not None:
        for c, t0 in start.items():
            longest[c] = max(longest.get(c, 0.0), max(end, last_t) - t0)
    return longest
