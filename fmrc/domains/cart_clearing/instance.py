"""Problem instances and trials configurations of factory cart clearing (version 0).

Frames: the world frame has the arm's base at the origin, z up, metres.  The cart top is a
grid of ``rows`` x ``cols`` cells of ``cell_size``: cell (r, c) spans x in [r, r+1] * cell_size
and y in [c, c+1] * cell_size of the cart frame, whose origin is ``cart.origin`` (on the top
surface, world frame) and which is rotated by ``cart.yaw`` about z.  Priority level 0 is processed first:
every object of level k must be in its bin before any object of level k + 1 is picked.

The instance file holds everything (the true objects and their bins, for judging); the
controller is sent ``public()``, which leaves the carts out: it learns a cart's objects from
the perception key and an object's bin from the bin signal (docs/cart_clearing.md).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta

from ...config import ConfigError, decode, dump, load_config

PROBLEM_DOMAIN = "cart_clearing"
ARMS = ("kuka_iiwa", "panda")
ARRIVAL_VARIANTS = ("on_ready", "on_done", "rate")
PARTNER_STRATEGIES = ("none", "random", "adversarial", "helpful")

Pos = Annotated[float, Meta(gt=0)]
NonNeg = Annotated[float, Meta(ge=0)]
Cell = tuple[Annotated[int, Meta(ge=0)], Annotated[int, Meta(ge=0)]]
Ident = Annotated[str, Meta(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]


def connected(cells: Iterable[tuple[int, int]]) -> bool:
    """Whether the cells form one 4-connected polyomino."""
    cells = set(map(tuple, cells))
    if not cells:
        return False
    todo, seen = [next(iter(cells))], set()
    while todo:
        r, c = todo.pop()
        if (r, c) in seen:
            continue
        seen.add((r, c))
        todo += [n for n in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)) if n in cells]
    return seen == cells


class CartGeometry(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    rows: Annotated[int, Meta(ge=1, le=12, description="R, cells along the cart's x axis")] = 5
    cols: Annotated[int, Meta(ge=1, le=12, description="C, cells along the cart's y axis")] = 4
    cell_size: Annotated[float, Meta(ge=0.03, le=0.3, description="edge (m) of a square cell")] = 0.08
    origin: Annotated[tuple[float, float, float], Meta(description=(
        "world position (m) of the corner of cell (0, 0) on the cart's top surface"))] = (0.36, -0.16, 0.25)
    yaw: Annotated[float, Meta(ge=-3.2, le=3.2, description=(
        "rotation (rad) of the cart frame about z; the cart's body is the grid's footprint from the floor up"))] = 0.0


class CartObject(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    id: Annotated[Ident, Meta(description="unique within the instance")]
    cells: Annotated[list[Cell], Meta(min_length=1, description="the footprint: a 4-connected set of [row, col]")]
    height: Annotated[float, Meta(gt=0, le=0.5, description="height (m) above the cart top")]
    mass: Annotated[float, Meta(gt=0, le=20, description="mass (kg)")]
    priority: Annotated[int, Meta(ge=0, le=20, description="priority level: 0 first; levels may be shared")]
    bin: Annotated[Ident, Meta(description="the bin the signal names (hidden from the controller)")]


class Cart(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    id: Ident
    objects: Annotated[list[CartObject], Meta(description="at most one object per cell")]


class Bin(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    id: Ident
    position: Annotated[tuple[float, float], Meta(description="world x, y (m) of the bin's centre")]
    size: Annotated[tuple[Pos, Pos], Meta(description="outer width along x and y (m)")]
    height: Annotated[float, Meta(gt=0, le=2, description="height (m) of the rim above the floor (z = 0)")]
    wall: Annotated[float, Meta(gt=0, le=0.1, description="wall thickness (m)")] = 0.01


class Mount(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    radius: Annotated[float, Meta(gt=0, le=0.3, description="radius (m) of the disc on the wrist")] = 0.06
    thickness: Annotated[float, Meta(gt=0, le=0.1, description="thickness (m) of the disc")] = 0.02
    tool_length: Annotated[float, Meta(gt=0, le=0.3, description=(
        "length (m) of the suction tool from the disc's face to its tip (a cylinder of radius 0.015 m)"))] = 0.06


class Arm(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    model: Annotated[Literal["kuka_iiwa", "panda"], Meta(description="the arm from pybullet_data")] = "kuka_iiwa"
    velocity_scale: Annotated[float, Meta(gt=0, le=1, description=(
        "fraction of the URDF's joint velocity limits that is enforced"))] = 1.0
    max_acceleration: Annotated[float, Meta(gt=0, description=(
        "joint acceleration limit (rad/s^2), absent: none"))] | None = None
    home: Annotated[list[float], Meta(description=(
        "initial joint positions (rad); absent: the domain's default pose of the model"))] | None = None


class Grasp(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    min_gap: Annotated[float, Meta(ge=0, le=0.1, description=(
        "lowest height (m) of the tool tip above the object's top for a grasp"))] = 0.0
    max_gap: Annotated[float, Meta(gt=0, le=0.2, description="highest height (m) of the tool tip above the top")] = 0.03
    inset: Annotated[float, Meta(ge=0, le=0.1, description=(
        "the tip's x, y must lie in one of the object's cells shrunk by this margin (m)"))] = 0.01
    max_tilt: Annotated[float, Meta(gt=0, le=1.6, description=(
        "largest angle (rad) between the tool axis and straight down"))] = 0.35
    failure_probability: Annotated[float, Meta(ge=0, le=0.95, description=(
        "probability that a grasp request in the region fails"))] = 0.3
    max_attempts: Annotated[int, Meta(ge=1, le=20, description=(
        "K: the K-th consecutive request in the region on the same object surely succeeds"))] = 3


class Perception(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    delay: Annotated[float, Meta(ge=0, le=30, description="seconds from a cart's arrival to its bounding boxes")] = 0.5
    noise: Annotated[float, Meta(ge=0, le=0.02, description=(
        "standard deviation (m) of the Gaussian noise on every polygon vertex and height"))] = 0.0


class Arrival(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    variant: Annotated[Literal["on_ready", "on_done", "rate"], Meta(description="section 8.3's variant")] = "on_ready"
    travel_time: Annotated[float, Meta(ge=0, le=60, description=(
        "seconds a cart takes to come in (after ready, after done, or from the queue)"))] = 1.0
    dwell_time: Annotated[float, Meta(gt=0, description=(
        "on_ready and rate: a cart leaves this long after its arrival even if not done; absent: never"))] | None = None
    queue_capacity: Annotated[int, Meta(ge=0, le=100, description=(
        "rate: carts that may wait for the station; one more is turned away"))] = 2
    times: Annotated[list[NonNeg], Meta(description=(
        "rate: the arrival times (s from the trial start) of the carts, in order, one per cart"))] = []


class Partner(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    strategy: Annotated[Literal["none", "random", "adversarial", "helpful"], Meta(description=(
        "the partner's strategy (none: no partner process)"))] = "none"
    max_occupation: Annotated[float, Meta(gt=0, le=60, description=(
        "fairness: the longest time (s) the partner occupies any cell at a stretch"))] = 5.0


class ProblemInstance(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    version: Annotated[Literal[0], Meta(description="format version")] = 0
    period: Annotated[float, Meta(ge=0.005, le=0.2, description="control period (s): one command per step")] = 0.05
    time_limit: Annotated[float, Meta(gt=0, le=3600, description="the trial's duration (s)")] = 120.0
    clearance: Annotated[float, Meta(ge=0, le=0.2, description=(
        "minimum distance (m) between arm, mount, tool or held object and every obstacle"))] = 0.02
    cart: CartGeometry = CartGeometry()
    carts: Annotated[list[Cart], Meta(description="the carts, in the order they come; empty in public()")] = []
    bins: Annotated[list[Bin], Meta(min_length=1, description="the bins")]
    arm: Arm = Arm()
    mount: Mount = Mount()
    grasp: Grasp = Grasp()
    perception: Perception = Perception()
    bin_signal_delay: Annotated[float, Meta(ge=0, le=30, description=(
        "seconds from a successful grasp to the signal naming the object's bin"))] = 0.5
    arrival: Arrival = Arrival()
    partner: Partner = Partner()
    hidden: Annotated[bool, Meta(description="true in public(): the carts were left out")] = False

    def __post_init__(self) -> None:
        g = self.cart
        bins = [b.id for b in self.bins]
        if len(set(bins)) != len(bins):
            raise ConfigError(f"bins: ids are not unique: {bins}")
        if self.grasp.min_gap >= self.grasp.max_gap:
            raise ConfigError("grasp: min_gap must be below max_gap")
        seen_ids: set[str] = set()
        for k, cart in enumerate(self.carts):
            taken: dict[tuple[int, int], str] = {}
            for j, o in enumerate(cart.objects):
                where = f"carts[{k}].objects[{j}] ({o.id})"
                if o.id in seen_ids or o.id == cart.id:
                    raise ConfigError(f"{where}: id is not unique")
                seen_ids.add(o.id)
                for r, c in o.cells:
                    if r >= g.rows or c >= g.cols:
                        raise ConfigError(f"{where}: cell [{r}, {c}] is outside the {g.rows} x {g.cols} grid")
                    if (r, c) in taken:
                        raise ConfigError(f"{where}: cell [{r}, {c}] is also {taken[(r, c)]}'s")
                    taken[(r, c)] = o.id
                if len(set(map(tuple, o.cells))) != len(o.cells) or not connected(o.cells):
                    raise ConfigError(f"{where}: cells must be distinct and 4-connected (a polyomino)")
                if o.bin not in bins:
                    raise ConfigError(f"{where}: bin {o.bin!r} is not one of {bins}")
        if self.arrival.variant == "rate" and not self.hidden:
            t = self.arrival.times
            if len(t) != len(self.carts) or any(a > b for a, b in zip(t, t[1:], strict=False)):
                raise ConfigError(f"arrival.times: the rate variant needs {len(self.carts)} non-decreasing times "
                                  f"(one per cart), got {len(t)}")
        if self.arm.home is not None and len(self.arm.home) != (7 if self.arm.model in ARMS else 0):
            raise ConfigError(f"arm.home: {self.arm.model} has 7 joints, got {len(self.arm.home)} positions")

    def public(self) -> ProblemInstance:
        """What the controller is sent: everything but the carts (and the rate variant's times)."""
        return msgspec.structs.replace(self, carts=[], arrival=msgspec.structs.replace(self.arrival, times=[]),
                                       hidden=True)

    def to_dict(self) -> dict[str, Any]:
        return dump(self)

    @classmethod
    def from_json(cls, obj: Any, source: str = "problem instance") -> ProblemInstance:
        return decode(obj, cls, source)


class InstancesFile(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """``--instances FILE``: the instances every team plays, in order (section 9.3)."""

    version: Annotated[Literal[0], Meta(description="format version")] = 0
    problem_domain: Annotated[Literal["cart_clearing"], Meta(description="the domain")] = PROBLEM_DOMAIN
    instances: Annotated[list[ProblemInstance], Meta(min_length=1, description="played in turn, trial k gets k mod N")]

    @classmethod
    def load(cls, path: str | Path) -> InstancesFile:
        return load_config(path, cls)


# -- trials configuration -------------------------------------------------------------
def _bound(type_: type, description: str, **limits: Any) -> Any:
    item = Annotated[type_, Meta(**limits)]
    return Annotated[tuple[item, item], Meta(description=description)]


class TrialsConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """What the generator draws from: every ``*_bounds`` is [low, high], drawn uniformly."""

    version: Annotated[Literal[0], Meta(description="format version")] = 0
    problem_domain: Annotated[Literal["cart_clearing"], Meta(description="the domain")] = PROBLEM_DOMAIN
    number_trials: Annotated[int, Meta(ge=0, description="absent: run until stopped")] | None = None
    period: Annotated[float, Meta(ge=0.005, le=0.2, description="control period (s)")] = 0.05
    time_limit_bounds: _bound(float, "trial duration (s)", gt=0, le=3600) = (60.0, 120.0)
    carts_bounds: _bound(int, "carts per trial", ge=1, le=50) = (2, 3)
    rows_bounds: _bound(int, "R, grid rows", ge=1, le=12) = (2, 5)
    cols_bounds: _bound(int, "C, grid columns", ge=1, le=12) = (2, 4)
    cell_size_bounds: _bound(float, "cell edge (m)", ge=0.03, le=0.3) = (0.07, 0.08)
    fill_bounds: _bound(float, "fraction of the cells covered by objects (drawn per cart)", ge=0, le=1) = (0.3, 0.6)
    object_cells_bounds: _bound(int, "cells per object (polyomino size)", ge=1, le=8) = (1, 3)
    height_bounds: _bound(float, "object height (m)", gt=0, le=0.5) = (0.03, 0.08)
    mass_bounds: _bound(float, "object mass (kg)", gt=0, le=20) = (0.1, 1.0)
    priority_levels_bounds: _bound(int, "number of priority levels per cart", ge=1, le=20) = (1, 3)
    bins_bounds: _bound(int, "number of bins (placed on a fixed row of slots)", ge=1, le=4) = (2, 3)
    clearance_bounds: _bound(float, "minimum clearance (m)", ge=0, le=0.2) = (0.01, 0.02)
    mount_radius_bounds: _bound(float, "mount disc radius (m)", gt=0, le=0.3) = (0.04, 0.06)
    mount_thickness_bounds: _bound(float, "mount disc thickness (m)", gt=0, le=0.1) = (0.01, 0.02)
    arms: Annotated[list[Literal["kuka_iiwa", "panda"]], Meta(min_length=1, description="drawn uniformly")] = \
        msgspec.field(default_factory=lambda: ["kuka_iiwa"])
    grasp_failure_bounds: _bound(float, "grasp failure probability", ge=0, le=0.95) = (0.0, 0.3)
    grasp_max_attempts_bounds: _bound(int, "K, attempts after which a grasp surely succeeds", ge=1, le=20) = (2, 4)
    perception_delay_bounds: _bound(float, "delay (s) of the bounding boxes", ge=0, le=30) = (0.2, 1.0)
    perception_noise_bounds: _bound(float, "vertex noise std (m)", ge=0, le=0.02) = (0.0, 0.002)
    bin_signal_delay_bounds: _bound(float, "delay (s) of the bin signal", ge=0, le=30) = (0.2, 1.0)
    travel_time_bounds: _bound(float, "cart travel time (s)", ge=0, le=60) = (0.5, 2.0)
    arrival_variants: Annotated[list[Literal["on_ready", "on_done", "rate"]], Meta(
        min_length=1, description="drawn uniformly per trial")] = \
        msgspec.field(default_factory=lambda: ["on_ready", "on_done", "rate"])
    dwell_time_bounds: _bound(float, "on_ready and rate: the longest stay (s) of a cart", gt=0) = (60.0, 90.0)
    queue_capacity_bounds: _bound(int, "rate: waiting places", ge=0, le=100) = (1, 2)
    rate_bounds: _bound(float, "rate: mean arrival rate (carts per minute)", gt=0, le=60) = (1.0, 2.0)
    rate_amplitude_bounds: _bound(float, "rate: relative amplitude of the rate's sinusoid", ge=0, le=1) = (0.0, 0.8)
    rate_period_bounds: _bound(float, "rate: period (s) of the rate's sinusoid", gt=0) = (60.0, 120.0)
    partner_strategies: Annotated[list[Literal["none", "random", "adversarial", "helpful"]], Meta(
        min_length=1, description="drawn uniformly per trial")] = \
        msgspec.field(default_factory=lambda: ["none"])
    partner_max_occupation_bounds: _bound(float, "partner's longest stay (s) on a cell", gt=0, le=60) = (2.0, 5.0)
    object_time: Annotated[float, Meta(ge=0, le=60, description=(
        "s allowed per object: the drawn time limit and dwell time are raised to what a controller "
        "taking this long per object needs to serve every cart (docs/cart_clearing.md); 0: as drawn"))] = 5.0

    def __post_init__(self) -> None:
        for f in msgspec.structs.fields(self):
            value = getattr(self, f.name)
            if f.name.endswith("_bounds") and value[0] > value[1]:
                raise ConfigError(f"{f.name}: low {value[0]} is above high {value[1]}")

    @classmethod
    def load(cls, path: str | Path) -> TrialsConfig:
        return load_config(path, cls)

    @classmethod
    def from_json(cls, obj: Any, source: str = "trials configuration") -> TrialsConfig:
        return decode(obj, cls, source)

    def to_dict(self) -> dict[str, Any]:
        return dump(self)
