"""The file formats of the domain: problem instances and the trials configuration.

The file formats are the Structs below (``InstanceFile``, ``TrialsConfFile``,
``RoadNetworkFile``, ``EAgentFile``, ``CircleFile``/``RectangleFile``; the RND is
``roads.RNDFile``): their fields hold every key, default and constraint, and
docs/configuration.md is generated from them.  The reference's keys: instance
``version``, ``goals``, ``rnd``, ``intersection_radius``; trials configuration
``version``, ``problem_domain``, ``rnd`` (an RND object, or a path to a
``.json`` or ``.rnd`` file relative to the configuration file), ``e-agents``,
``number_trials``, ``duration_bounds``, ``number_goals_bounds``.  fmrc adds
what rules 7.1-7.2 vary (readers default them when absent): ``umax``,
``omega_max``, ``vehicle``, ``sensing_radius``, the e-agents' ``strategy`` and
``params``, the instance's ``spawn`` (set by the trial runner) and
``all_way_stop`` (right of way at intersections: ``right_of_way``), and in trials
configurations ``all_way_stop`` (for every instance), ``intersection_radius``, ``number_e_agents_bounds`` and
``road_network`` (a random network per trial, instead of ``rnd``).  The
Structs are the file layer; the frozen dataclasses built from them
(``ProblemInstance``, ``TrialsConfig``, ``RoadNetworkParams``, ``EAgentSpec``)
are what the rest of the domain uses.  Drawing instances from a configuration
is ``generator``'s.
"""
from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta

from fmrc.config import ConfigError, decode, load_config
from fmrc.domains.dubins_traffic.collision import CarBody
from fmrc.domains.dubins_traffic.roads import RNDFile, RoadNetwork, Vertex, as_number, load_rnd

PROBLEM_DOMAIN = "dubins_traffic"
DEFAULT_UMAX = 0.7
DEFAULT_OMEGA_MAX = math.pi
DEFAULT_VEHICLE = CarBody.circle(0.3)
DEFAULT_SENSING_RADIUS = 3.0
DEFAULT_INTERSECTION_RADIUS = 1.0
DEFAULT_DURATION_BOUNDS = (30, 90)
DEFAULT_NUMBER_GOALS_BOUNDS = (1, 4)
EGO = "ego"

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]*$")

@dataclass(frozen=True)
class RoadNetworkParams:
    """The `road_network` key, read by `RoadNetworkFile` (which holds its defaults):
    sizes of the random network drawn for each trial (``generator.draw_road_network``)."""

    rows_bounds: tuple[int, int]
    cols_bounds: tuple[int, int]
    keep_fraction: tuple[float, float]
    length: float
    transform: tuple[float, float, float] | None
    max_translation: float

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RoadNetworkParams:
        return decode(data, RoadNetworkFile, "road_network").params()

    def to_dict(self) -> dict[str, Any]:
        return {
            "rows_bounds": list(self.rows_bounds),
            "cols_bounds": list(self.cols_bounds),
            "keep_fraction": _bounds_out(self.keep_fraction),
            "length": self.length,
            "transform": None if self.transform is None else list(self.transform),
            "max_translation": self.max_translation,
        }

# -- the file formats (one Struct each; defaults and constraints live here) -----------

Positive = Annotated[float, Meta(gt=0)]
CountBounds = Annotated[tuple[Annotated[int, Meta(ge=0)], Annotated[int, Meta(ge=0)]], Meta(description="[lo, hi]")]
PositiveBounds = Annotated[tuple[Annotated[int, Meta(ge=1)], Annotated[int, Meta(ge=1)]], Meta(description="[lo, hi]")]
Pose = tuple[float, float, float]
Fraction = Annotated[float, Meta(ge=0, le=1)]


def _ordered(struct: msgspec.Struct) -> None:
    """Every ``[lo, hi]`` field of `struct` has lo <= hi."""
    for f in msgspec.structs.fields(struct):
        value = getattr(struct, f.name)
        if isinstance(value, tuple) and len(value) == 2 and value[0] > value[1]:
            raise ConfigError(f"{f.encode_name}: lo {value[0]} is above hi {value[1]}")


def _range(value: float | list[float]) -> tuple[float, float]:
    """A number r means [r, r]."""
    return (float(value[0]), float(value[1])) if isinstance(value, list) else (float(value), float(value))


class CircleFile(msgspec.Struct, tag_field="shape", tag="circle", forbid_unknown_fields=True):
    width: Annotated[Positive, Meta(description="diameter (m)")]


class RectangleFile(msgspec.Struct, tag_field="shape", tag="rectangle", forbid_unknown_fields=True):
    length: Annotated[Positive, Meta(description="length (m), along the heading")]
    width: Annotated[Positive, Meta(description="width (m)")]


VehicleFile = Annotated[CircleFile | RectangleFile, Meta(description=(
    '{"shape": "circle", "width": w} or {"shape": "rectangle", "length": l, "width": w}; '
    "default a 0.3 m circle"))]


def _vehicle(v: CircleFile | RectangleFile) -> CarBody:
    return CarBody.circle(v.width) if isinstance(v, CircleFile) else CarBody.rectangle(v.length, v.width)


def _vehicle_file(body: CarBody) -> CircleFile | RectangleFile:
    return CircleFile(body.width) if body.shape == "circle" else RectangleFile(body.length, body.width)


class EAgentFile(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    name: Annotated[str, Meta(pattern=_NAME.pattern, description=f"namespace of the car (not {EGO!r})")]
    type: Annotated[str, Meta(min_length=1, description='launcher, e.g. "wander/wander"')]
    strategy: Annotated[str, Meta(min_length=1, description=(
        "default: the executable part of type"))] | None = None
    params: Annotated[dict[str, Any], Meta(description="passed to the strategy")] = {}

    def __post_init__(self) -> None:
        if self.name == EGO:
            raise ConfigError(f"e-agent name must not be {EGO!r}")


class RoadNetworkFile(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The ``road_network`` key: sizes of the random network drawn for each trial."""

    rows_bounds: Annotated[PositiveBounds, Meta(description="[lo, hi] grid rows")] = (3, 5)
    cols_bounds: Annotated[PositiveBounds, Meta(description="[lo, hi] grid columns")] = (3, 5)
    # a number or [lo, hi] drawn per trial: fraction of the non-tree grid edges kept
    keep_fraction: Fraction | Annotated[list[Fraction], Meta(min_length=2, max_length=2, description=(
        "fraction (or [lo, hi] drawn per trial) of the non-tree grid edges kept"))] = 0.5
    length: Annotated[Positive, Meta(description="grid edge length (m)")] = 3.0
    transform: Annotated[Pose, Meta(description="[x, y, theta]; null: a random placement")] | None = None
    max_translation: Annotated[float, Meta(ge=0, description="bound of the random translation (m)")] = 10.0

    def __post_init__(self) -> None:
        _ordered(self)
        lo, hi = _range(self.keep_fraction)
        if lo > hi:
            raise ConfigError(f"keep_fraction: lo {lo} is above hi {hi}")
        if self.rows_bounds[0] * self.cols_bounds[0] < 2:
            raise ConfigError("road_network bounds allow a 1 x 1 grid, which has no road")

    def params(self) -> RoadNetworkParams:
        return RoadNetworkParams(self.rows_bounds, self.cols_bounds, _range(self.keep_fraction), self.length,
                                 self.transform, self.max_translation)


EAgents = Annotated[list[EAgentFile], Meta(description="the adversaries: [{name, type, strategy, params}]")]
# a number or [lo, hi] drawn per trial (a list: msgspec 0.23 crashes on `float | tuple[Annotated...]`)
Rate = Positive | Annotated[list[Positive], Meta(min_length=2, max_length=2, description=(
    "a number, or [lo, hi] drawn uniformly per trial"))]


class InstanceFile(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """A problem instance (see the module docstring)."""

    version: Annotated[Literal[0], Meta(description="format version")]
    goals: Annotated[list[tuple[int, int]], Meta(min_length=1, description="[x, y] intersections to visit")]
    rnd: Annotated[RNDFile, Meta(description="the road network, with explicit segments")]
    intersection_radius: Annotated[Positive, Meta(description="labelling radius (m) of an intersection")]
    umax: Annotated[Positive, Meta(description="|u| bound (m/s)")] = DEFAULT_UMAX
    omega_max: Annotated[Positive, Meta(description="|omega| bound (rad/s)")] = DEFAULT_OMEGA_MAX
    vehicle: VehicleFile = msgspec.field(default_factory=lambda: _vehicle_file(DEFAULT_VEHICLE))
    sensing_radius: Annotated[Positive, Meta(description="range (m) within which other cars are known")] = \
        DEFAULT_SENSING_RADIUS
    e_agents: EAgents = msgspec.field(default_factory=list, name="e-agents")
    spawn: Annotated[dict[str, Pose], Meta(description="{car: [x, y, theta]} at the trial start")] | None = None
    all_way_stop: Annotated[bool, Meta(description=(
        "intersections of 3+ roads are all-way stops, first come first served (right_of_way.py)"))] = False

    def __post_init__(self) -> None:
        self.instance()

    def instance(self) -> ProblemInstance:
        try:
            return ProblemInstance(
                goals=tuple(self.goals), rnd=self.rnd.network(), intersection_radius=self.intersection_radius,
                umax=self.umax, omega_max=self.omega_max, vehicle=_vehicle(self.vehicle),
                sensing_radius=self.sensing_radius, e_agents=_e_agents(self.e_agents), spawn=self.spawn,
                all_way_stop=self.all_way_stop)
        except ConfigError:
            raise
        except ValueError as exc:
            raise ConfigError(str(exc)) from None


class TrialsConfFile(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """A trials configuration (see the module docstring); exactly one of rnd and road_network."""

    version: Annotated[Literal[0], Meta(description="format version")]
    problem_domain: Annotated[Literal["dubins_traffic"], Meta(description="the domain")]
    rnd: Annotated[RNDFile | str, Meta(description=(
        "the road network, or the path of a .json/.rnd file relative to this file"))] | None = None
    road_network: Annotated[RoadNetworkFile, Meta(description="a random network per trial, instead of rnd")] | None = \
        None
    e_agents: EAgents = msgspec.field(default_factory=list, name="e-agents")
    number_trials: Annotated[int, Meta(ge=0, description="absent: run until stopped")] | None = None
    duration_bounds: Annotated[PositiveBounds, Meta(description="[lo, hi] trial duration (s), hidden")] = \
        DEFAULT_DURATION_BOUNDS
    number_goals_bounds: Annotated[PositiveBounds, Meta(description=(
        "[lo, hi] goals per trial, clipped to the intersections"))] = DEFAULT_NUMBER_GOALS_BOUNDS
    intersection_radius: Annotated[Positive, Meta(description="labelling radius (m) of an intersection")] = \
        DEFAULT_INTERSECTION_RADIUS
    umax: Annotated[Rate, Meta(description="|u| bound (m/s): a number or [lo, hi] drawn per trial")] = DEFAULT_UMAX
    omega_max: Annotated[Rate, Meta(description="|omega| bound (rad/s): a number or [lo, hi] drawn per trial")] = \
        DEFAULT_OMEGA_MAX
    vehicle: VehicleFile = msgspec.field(default_factory=lambda: _vehicle_file(DEFAULT_VEHICLE))
    sensing_radius: Annotated[Positive, Meta(description="range (m) within which other cars are known")] = \
        DEFAULT_SENSING_RADIUS
    number_e_agents_bounds: Annotated[CountBounds, Meta(description=(
        "[lo, hi]: each trial uses the first k listed e-agents; absent: all"))] | None = None
    all_way_stop: Annotated[bool, Meta(description=(
        "every instance's intersections of 3+ roads are all-way stops (right_of_way.py)"))] = False

    def __post_init__(self) -> None:
        _ordered(self)
        for key in ("umax", "omega_max"):
            lo, hi = _range(getattr(self, key))
            if lo > hi:
                raise ConfigError(f"{key}: lo {lo} is above hi {hi}")
        if (self.rnd is None) == (self.road_network is None):
            raise ConfigError("a trials configuration needs exactly one of 'rnd' and 'road_network'")

    def config(self, base_dir: str | Path | None = None) -> TrialsConfig:
        rnd = self.rnd.network() if isinstance(self.rnd, RNDFile) else None
        if isinstance(self.rnd, str):
            path = Path(self.rnd)
            rnd = load_rnd(path if path.is_absolute() or base_dir is None else Path(base_dir) / path)
        try:
            return TrialsConfig(
                rnd=rnd, road_network=None if self.road_network is None else self.road_network.params(),
                e_agents=_e_agents(self.e_agents), number_trials=self.number_trials,
                duration_bounds=self.duration_bounds, number_goals_bounds=self.number_goals_bounds,
                intersection_radius=self.intersection_radius, umax=_range(self.umax),
                omega_max=_range(self.omega_max), vehicle=_vehicle(self.vehicle), sensing_radius=self.sensing_radius,
                number_e_agents_bounds=self.number_e_agents_bounds, all_way_stop=self.all_way_stop)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None


# -- e-agents, instances, trials configuration --------------------------------------


@dataclass(frozen=True)
class EAgentSpec:
    """One adversary: its namespace `name`, launcher `type`, `strategy` and its parameters."""

    name: str
    type: str
    strategy: str
    params: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EAgentSpec:
        return cls.from_file(decode(data, EAgentFile, "e-agent"))

    @classmethod
    def from_file(cls, f: EAgentFile) -> EAgentSpec:
        return cls(f.name, f.type, f.strategy or f.type.rsplit("/", 1)[-1], dict(f.params))

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "type": self.type, "strategy": self.strategy, "params": dict(self.params)}


def _e_agents(files: Sequence[EAgentFile]) -> tuple[EAgentSpec, ...]:
    agents = tuple(EAgentSpec.from_file(f) for f in files)
    names = [a.name for a in agents]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ConfigError(f"e-agent names must be distinct, repeated: {duplicates}")
    return agents


def _spawn(value: Any) -> dict[str, tuple[float, float, float]]:
    if not isinstance(value, Mapping):
        raise ValueError(f"spawn must be an object {{car: [x, y, theta]}}, got {value!r}")
    out = {}
    for name, pose in value.items():
        if not isinstance(pose, (list, tuple)) or len(pose) != 3:
            raise ValueError(f"spawn pose of {name!r} must be [x, y, theta], got {pose!r}")
        x, y, t = (as_number(v, f"spawn pose of {name!r}") for v in pose)
        out[str(name)] = (x, y, t)
    return out


def _check_fits(network_length: float, vehicle: CarBody) -> None:
    if network_length <= 4 * vehicle.width:
        raise ValueError(
            f"grid length {network_length} m must exceed the road width 4w = {4 * vehicle.width} m "
            f"of the vehicle (width {vehicle.width} m)"
        )


@dataclass(frozen=True)
class ProblemInstance:
    """A problem instance as published to the controller (see the module docstring)."""

    goals: tuple[Vertex, ...]
    rnd: RoadNetwork
    intersection_radius: float = DEFAULT_INTERSECTION_RADIUS
    umax: float = DEFAULT_UMAX
    omega_max: float = DEFAULT_OMEGA_MAX
    vehicle: CarBody = DEFAULT_VEHICLE
    sensing_radius: float = DEFAULT_SENSING_RADIUS
    e_agents: tuple[EAgentSpec, ...] = ()
    version: int = 0
    spawn: Mapping[str, tuple[float, float, float]] | None = None
    all_way_stop: bool = False

    def __post_init__(self) -> None:
        if self.version != 0:
            raise ValueError(f"problem instance version must be 0, got {self.version!r}")
        if self.spawn is not None:
            object.__setattr__(self, "spawn", _spawn(self.spawn))
        if not self.goals:
            raise ValueError("a problem instance needs at least one goal")
        intersections = set(self.rnd.intersections)
        for goal in self.goals:
            if goal not in intersections:
                raise ValueError(f"goal {list(goal)} is not an intersection of the road network")
        if len(set(self.goals)) != len(self.goals):
            raise ValueError(f"goals must be distinct intersections, got {[list(g) for g in self.goals]}")
        for name in ("intersection_radius", "umax", "omega_max", "sensing_radius"):
            if as_number(getattr(self, name), name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        _check_fits(self.rnd.length, self.vehicle)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "problem instance") -> ProblemInstance:
        return decode(data, InstanceFile, source).instance()

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": self.version,
            "goals": [list(g) for g in self.goals],
            "rnd": self.rnd.to_dict(with_segments=True),
            "intersection_radius": self.intersection_radius,
            "umax": self.umax,
            "omega_max": self.omega_max,
            "vehicle": self.vehicle.to_dict(),
            "sensing_radius": self.sensing_radius,
            "e-agents": [a.to_dict() for a in self.e_agents],
            **({"spawn": {k: list(v) for k, v in self.spawn.items()}} if self.spawn is not None else {}),
            **({"all_way_stop": True} if self.all_way_stop else {}),
        }


@dataclass(frozen=True)
class TrialsConfig:
    """A validated trials configuration (see the module docstring); exactly one of
    `rnd` and `road_network` is set."""

    rnd: RoadNetwork | None
    road_network: RoadNetworkParams | None
    e_agents: tuple[EAgentSpec, ...] = ()
    number_trials: int | None = None
    duration_bounds: tuple[int, int] = DEFAULT_DURATION_BOUNDS
    number_goals_bounds: tuple[int, int] = DEFAULT_NUMBER_GOALS_BOUNDS
    intersection_radius: float = DEFAULT_INTERSECTION_RADIUS
    umax: tuple[float, float] = (DEFAULT_UMAX, DEFAULT_UMAX)
    omega_max: tuple[float, float] = (DEFAULT_OMEGA_MAX, DEFAULT_OMEGA_MAX)
    vehicle: CarBody = DEFAULT_VEHICLE
    sensing_radius: float = DEFAULT_SENSING_RADIUS
    number_e_agents_bounds: tuple[int, int] | None = None
    all_way_stop: bool = False
    version: int = 0

    def __post_init__(self) -> None:
        if (self.rnd is None) == (self.road_network is None):
            raise ValueError("a trials configuration needs exactly one of 'rnd' and 'road_network'")
        _check_fits(self.rnd.length if self.rnd is not None else self.road_network.length, self.vehicle)
        if self.number_e_agents_bounds is None:
            object.__setattr__(self, "number_e_agents_bounds", (len(self.e_agents), len(self.e_agents)))
        elif self.number_e_agents_bounds[1] > len(self.e_agents):
            raise ValueError(
                f"number_e_agents_bounds {list(self.number_e_agents_bounds)} exceeds the "
                f"{len(self.e_agents)} e-agents listed"
            )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base_dir: str | Path | None = None,
                  source: str = "trials configuration") -> TrialsConfig:
        """Read a configuration; a string `rnd` is a file path relative to `base_dir`."""
        return decode(data, TrialsConfFile, source).config(base_dir)

    def to_dict(self) -> dict[str, Any]:
        """The configuration with `rnd` inlined, so that a results file is self-contained."""
        out: dict[str, Any] = {"version": self.version, "problem_domain": PROBLEM_DOMAIN}
        if self.rnd is not None:
            out["rnd"] = self.rnd.to_dict()
        else:
            assert self.road_network is not None
            out["road_network"] = self.road_network.to_dict()
        out["e-agents"] = [a.to_dict() for a in self.e_agents]
        if self.number_trials is not None:
            out["number_trials"] = self.number_trials
        out.update(
            duration_bounds=list(self.duration_bounds),
            number_goals_bounds=list(self.number_goals_bounds),
            intersection_radius=self.intersection_radius,
            umax=_bounds_out(self.umax),
            omega_max=_bounds_out(self.omega_max),
            vehicle=self.vehicle.to_dict(),
            sensing_radius=self.sensing_radius,
            number_e_agents_bounds=list(self.number_e_agents_bounds or ()),
        )
        if self.all_way_stop:
            out["all_way_stop"] = True
        return out


def load_trialconf(path: str | Path) -> TrialsConfig:
    """Read a JSON trials configuration; a relative `rnd` path is relative to the file."""
    p = Path(path)
    try:
        return load_config(p, TrialsConfFile).config(base_dir=p.parent)
    except ConfigError as exc:
        raise ConfigError(exc.args[0] if str(exc).startswith(str(p)) else f"{p}: {exc}") from None


@dataclass(frozen=True)
class ListedTrial:
    """One trial of ``--instances``: the instance (its ``spawn`` poses, when it has them for every
    car, are kept) and its hidden duration in s (None: drawn from the trials configuration)."""

    instance: ProblemInstance
    duration: int | None = None


def load_instances(path: str | Path) -> list[ListedTrial]:
    """The trials of ``--instances FILE``: a JSON list of problem instances, or a results file of
    this domain (each trial's instance, spawn poses and duration: the same trials again)."""
    import json

    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"cannot read instances from {path}: {exc}") from None
    if isinstance(data, dict) and "trials" in data:
        if data.get("problem_domain", PROBLEM_DOMAIN) != PROBLEM_DOMAIN:
            raise ConfigError(f"{path}: a results file of {data.get('problem_domain')!r}, not {PROBLEM_DOMAIN}")
        data = [{"instance": t.get("problem_instance"), "duration": t.get("duration")} for t in data["trials"]]
    elif isinstance(data, list):
        data = [{"instance": obj, "duration": None} for obj in data]
    if not isinstance(data, list) or not data:
        raise ConfigError(f"{path}: expected a non-empty JSON list of problem instances or a results file")
    out = []
    for k, item in enumerate(data):
        duration = item["duration"]
        if duration is not None and (isinstance(duration, bool) or not isinstance(duration, int) or duration < 1):
            raise ConfigError(f"{path}: trial {k}: duration must be an integer >= 1 s, got {duration!r}")
        if not isinstance(item["instance"], dict):
            raise ConfigError(f"{path}: instance {k}: expected a problem instance object")
        try:
            out.append(ListedTrial(ProblemInstance.from_dict(item["instance"], f"{path}: instance {k}"), duration))
        except ValueError as exc:
            raise ConfigError(f"{path}: instance {k}: {exc}") from None
    return out


# -- validation helpers --------------------------------------------------------------


def _bounds_out(bounds: tuple[float, float]) -> float | list[float]:
    return bounds[0] if bounds[0] == bounds[1] else list(bounds)
