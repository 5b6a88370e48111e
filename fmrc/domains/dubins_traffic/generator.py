"""Random road networks, problem instances, and the trials configuration.

Everything random draws from a numpy Generator made from an integer seed, so
that a recorded seed reproduces a trial (the reference seeded from the clock).

Problem instance (JSON object).  Keys of the reference:

- ``version``: 0.
- ``goals``: ``[[x, y], ...]``, distinct intersections of the network.
- ``rnd``: the road network, always written with ``shape`` and explicit ``segments``.
- ``intersection_radius``: world distance (m) from an intersection within which
  a car is labelled ``<car>_t_x_y``.

Keys added by fmrc for what rules 7.1-7.2 vary (readers default them when absent):

- ``umax`` (m/s) and ``omega_max`` (rad/s): bounds |u| <= umax, |omega| <= omega_max
  of every car; defaults 0.7 and pi, the Kobuki's limits.
- ``vehicle``: the body of every car, ``{"shape": "rectangle", "length": l, "width": w}``
  or ``{"shape": "circle", "width": w}`` (w = diameter); default a 0.3 m circle, the
  width for which the reference's 1.2 m road is 4w.
- ``sensing_radius`` (m): other cars are known to the ego controller only within it;
  default 3.
- ``e-agents``: the adversaries of this trial, ``[{"name", "type", "strategy",
  "params"}, ...]``; ``strategy`` defaults to the executable part of ``type``
  ("wander/wander" -> "wander"), ``params`` (an object, default {}) is passed to it.
- ``spawn``: ``{"<car>": [x, y, theta], ...}``, the world pose of every car at the
  start of the trial (the ego car is ``ego``); set by the trial runner, optional.

Trials configuration (JSON object).  Keys of the reference: ``version`` (0),
``problem_domain`` ("dubins_traffic"), ``rnd`` (an RND object, or a path to a
``.json`` or ``.rnd`` file relative to the configuration file), ``e-agents``
(``[{"type", "name"}, ...]``, optionally with ``strategy`` and ``params`` as
above; default []), ``number_trials`` (absent: run forever),
``duration_bounds`` [30, 90] (integer seconds, hidden from the controller),
``number_goals_bounds`` [1, 4] (clipped to the number of intersections).
Added keys: ``intersection_radius`` (default 1), ``umax``, ``omega_max`` (a
number or [lo, hi] drawn uniformly per trial), ``vehicle``,
``sensing_radius``, ``number_e_agents_bounds`` ([lo, hi]: each trial uses the
first k listed e-agents, k uniform; default all of them), and
``road_network`` instead of ``rnd`` for a random network per trial:
``{"rows_bounds": [3, 5], "cols_bounds": [3, 5], "keep_fraction": 0.5
(number or [lo, hi]), "length": 3, "transform": [x, y, theta] or null
(random), "max_translation": 10}``.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fmrc.domains.dubins_traffic.collision import CarBody
from fmrc.domains.dubins_traffic.roads import RoadNetwork, Vertex, as_int, as_number, grid_segments, load_rnd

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

Seed = int | np.random.Generator


def _rng(seed: Seed) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be an integer or a numpy Generator, got {seed!r}")
    return np.random.default_rng(int(seed))


# -- random road networks --------------------------------------------------------


def random_road_network(
    seed: Seed,
    rows: int,
    cols: int,
    keep_fraction: float = 0.5,
    length: float = 3.0,
    transform: Sequence[float] | None = None,
    max_translation: float = 10.0,
) -> RoadNetwork:
    """A random connected subgraph of the rows x cols grid spanning all its points.

    A random spanning tree (Kruskal over shuffled grid edges) keeps it
    connected; `keep_fraction` of the remaining grid edges are added back, so
    0 gives a tree and 1 the full grid.  Subgraphs of a grid are planar with
    degree <= 4.  Each segment gets a random direction.  With `transform`
    None, the network is placed by a random rigid transform: translation
    uniform in [-max_translation, max_translation]^2, rotation uniform in [-pi, pi).
    """
    if rows < 1 or cols < 1 or rows * cols < 2:
        raise ValueError(f"a road network needs at least 2 intersections, got a {rows} x {cols} grid")
    if not 0.0 <= keep_fraction <= 1.0:
        raise ValueError(f"keep_fraction must be in [0, 1], got {keep_fraction!r}")
    if not math.isfinite(max_translation) or max_translation < 0:
        raise ValueError(f"max_translation must be finite and >= 0, got {max_translation!r}")
    rng = _rng(seed)
    edges = grid_segments(rows, cols)
    parent = list(range(rows * cols))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    tree: list[int] = []
    others: list[int] = []
    for k in rng.permutation(len(edges)):
        x0, y0, x1, y1 = edges[k]
        a, b = root(y0 * cols + x0), root(y1 * cols + x1)
        if a != b:
            parent[a] = b
            tree.append(int(k))
        else:
            others.append(int(k))
    kept = sorted(tree + others[: round(keep_fraction * len(others))])
    flips = rng.random(len(kept)) < 0.5
    segments = [
        (edges[k][2], edges[k][3], edges[k][0], edges[k][1]) if flip else edges[k]
        for k, flip in zip(kept, flips, strict=True)
    ]
    if transform is None:
        tx, ty = rng.uniform(-max_translation, max_translation, size=2)
        transform = (float(tx), float(ty), float(rng.uniform(-math.pi, math.pi)))
    return RoadNetwork.from_segments(segments, length, transform)


@dataclass(frozen=True)
class RoadNetworkParams:
    """The `road_network` key: sizes of the random network drawn for each trial."""

    rows_bounds: tuple[int, int] = (3, 5)
    cols_bounds: tuple[int, int] = (3, 5)
    keep_fraction: tuple[float, float] = (0.5, 0.5)
    length: float = 3.0
    transform: tuple[float, float, float] | None = None
    max_translation: float = 10.0

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RoadNetworkParams:
        _check_keys(data, {f.name for f in cls.__dataclass_fields__.values()}, "road_network")
        defaults = cls()
        rows = _int_bounds(data.get("rows_bounds", defaults.rows_bounds), "road_network rows_bounds", 1)
        cols = _int_bounds(data.get("cols_bounds", defaults.cols_bounds), "road_network cols_bounds", 1)
        if rows[0] * cols[0] < 2:
            raise ValueError("road_network bounds allow a 1 x 1 grid, which has no road")
        keep = _number_bounds(
            data.get("keep_fraction", defaults.keep_fraction), "road_network keep_fraction", 0.0
        )
        if keep[1] > 1:
            raise ValueError(f"road_network keep_fraction must be in [0, 1], got {list(keep)}")
        length = as_number(data.get("length", defaults.length), "road_network length")
        if length <= 0:
            raise ValueError(f"road_network length must be > 0, got {length}")
        transform = data.get("transform")
        if transform is not None:
            if not isinstance(transform, (list, tuple)) or len(transform) != 3:
                raise ValueError(f"road_network transform must be [x, y, theta] or null, got {transform!r}")
            transform = tuple(as_number(v, "road_network transform") for v in transform)
        max_translation = as_number(
            data.get("max_translation", defaults.max_translation), "road_network max_translation"
        )
        if max_translation < 0:
            raise ValueError(f"road_network max_translation must be >= 0, got {max_translation}")
        return cls(rows, cols, keep, length, transform, max_translation)

    def to_dict(self) -> dict[str, Any]:
        return {
            "rows_bounds": list(self.rows_bounds),
            "cols_bounds": list(self.cols_bounds),
            "keep_fraction": _bounds_out(self.keep_fraction),
            "length": self.length,
            "transform": None if self.transform is None else list(self.transform),
            "max_translation": self.max_translation,
        }

    def draw(self, seed: Seed) -> RoadNetwork:
        rng = _rng(seed)
        rows = int(rng.integers(self.rows_bounds[0], self.rows_bounds[1] + 1))
        cols = int(rng.integers(self.cols_bounds[0], self.cols_bounds[1] + 1))
        return random_road_network(
            rng,
            rows,
            cols,
            float(rng.uniform(*self.keep_fraction)),
            self.length,
            self.transform,
            self.max_translation,
        )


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
        if not isinstance(data, Mapping):
            raise ValueError(f"an e-agent must be an object {{'type', 'name'}}, got {data!r}")
        _check_keys(data, {"name", "type", "strategy", "params"}, "e-agent")
        for key in ("type", "name"):
            if not isinstance(data.get(key), str) or not data[key]:
                raise ValueError(f"e-agent {key!r} must be a non-empty string, got {data.get(key)!r}")
        name, type_ = data["name"], data["type"]
        if not _NAME.match(name) or name == EGO:
            raise ValueError(
                f"e-agent name {name!r} must start with a letter, use only letters, digits, '_' and '-', "
                f"and not be {EGO!r}"
            )
        strategy = data.get("strategy", type_.rsplit("/", 1)[-1])
        if not isinstance(strategy, str) or not strategy:
            raise ValueError(f"e-agent {name!r} strategy must be a non-empty string, got {strategy!r}")
        params = data.get("params", {})
        if not isinstance(params, Mapping):
            raise ValueError(f"e-agent {name!r} params must be an object, got {params!r}")
        return cls(name, type_, strategy, dict(params))

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "type": self.type, "strategy": self.strategy, "params": dict(self.params)}


def _e_agents(value: Any) -> tuple[EAgentSpec, ...]:
    if not isinstance(value, (list, tuple)):
        raise ValueError(f"e-agents must be a list of {{'type', 'name'}} objects, got {value!r}")
    agents = tuple(EAgentSpec.from_dict(a) for a in value)
    names = [a.name for a in agents]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ValueError(f"e-agent names must be distinct, repeated: {duplicates}")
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
    def from_dict(cls, data: Mapping[str, Any]) -> ProblemInstance:
        if not isinstance(data, Mapping):
            raise ValueError(f"a problem instance must be an object, got {type(data).__name__}")
        _check_keys(
            data,
            {
                "version",
                "goals",
                "rnd",
                "intersection_radius",
                "umax",
                "omega_max",
                "vehicle",
                "sensing_radius",
                "e-agents",
                "spawn",
            },
            "problem instance",
        )
        for key in ("version", "goals", "rnd", "intersection_radius"):
            if key not in data:
                raise ValueError(f"problem instance is missing the key '{key}'")
        goals = data["goals"]
        if not isinstance(goals, (list, tuple)):
            raise ValueError(f"goals must be a list of [x, y], got {goals!r}")
        parsed_goals = []
        for g in goals:
            if not isinstance(g, (list, tuple)) or len(g) != 2:
                raise ValueError(f"a goal must be [x, y], got {g!r}")
            parsed_goals.append((as_int(g[0], "goal x"), as_int(g[1], "goal y")))
        return cls(
            goals=tuple(parsed_goals),
            rnd=RoadNetwork.from_dict(data["rnd"]),
            intersection_radius=as_number(data["intersection_radius"], "intersection_radius"),
            umax=as_number(data.get("umax", DEFAULT_UMAX), "umax"),
            omega_max=as_number(data.get("omega_max", DEFAULT_OMEGA_MAX), "omega_max"),
            vehicle=CarBody.from_dict(data["vehicle"]) if "vehicle" in data else DEFAULT_VEHICLE,
            sensing_radius=as_number(data.get("sensing_radius", DEFAULT_SENSING_RADIUS), "sensing_radius"),
            e_agents=_e_agents(data.get("e-agents", [])),
            version=as_int(data["version"], "problem instance version"),
            spawn=data.get("spawn"),
        )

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
        }


_TRIALCONF_KEYS = {
    "version", "problem_domain", "rnd", "road_network", "e-agents", "number_trials", "duration_bounds",
    "number_goals_bounds", "intersection_radius", "umax", "omega_max", "vehicle", "sensing_radius",
    "number_e_agents_bounds",
}  # fmt: skip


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
    def from_dict(cls, data: Mapping[str, Any], base_dir: str | Path | None = None) -> TrialsConfig:
        """Read a configuration; a string `rnd` is a file path relative to `base_dir`."""
        if not isinstance(data, Mapping):
            raise ValueError(f"a trials configuration must be an object, got {type(data).__name__}")
        _check_keys(data, _TRIALCONF_KEYS, "trials configuration")
        if "version" not in data:
            raise ValueError("trials configuration is missing the key 'version'")
        version = as_int(data["version"], "trials configuration version")
        if version != 0:
            raise ValueError(f"trials configuration version must be 0, got {version}")
        if data.get("problem_domain") != PROBLEM_DOMAIN:
            raise ValueError(f"problem_domain must be {PROBLEM_DOMAIN!r}, got {data.get('problem_domain')!r}")
        rnd = None
        if "rnd" in data:
            raw = data["rnd"]
            if isinstance(raw, str):
                path = Path(raw)
                rnd = load_rnd(path if path.is_absolute() or base_dir is None else Path(base_dir) / path)
            else:
                rnd = RoadNetwork.from_dict(raw)
        road_network = RoadNetworkParams.from_dict(data["road_network"]) if "road_network" in data else None
        number_trials = data.get("number_trials")
        if number_trials is not None:
            number_trials = as_int(number_trials, "number_trials")
            if number_trials < 0:
                raise ValueError(f"number_trials must be >= 0, got {number_trials}")
        return cls(
            rnd=rnd,
            road_network=road_network,
            e_agents=_e_agents(data.get("e-agents", [])),
            number_trials=number_trials,
            duration_bounds=_int_bounds(
                data.get("duration_bounds", DEFAULT_DURATION_BOUNDS), "duration_bounds", 1
            ),
            number_goals_bounds=_int_bounds(
                data.get("number_goals_bounds", DEFAULT_NUMBER_GOALS_BOUNDS), "number_goals_bounds", 1
            ),
            intersection_radius=_positive(
                data.get("intersection_radius", DEFAULT_INTERSECTION_RADIUS), "intersection_radius"
            ),
            umax=_number_bounds(data.get("umax", DEFAULT_UMAX), "umax", 0.0, strict=True),
            omega_max=_number_bounds(data.get("omega_max", DEFAULT_OMEGA_MAX), "omega_max", 0.0, strict=True),
            vehicle=CarBody.from_dict(data["vehicle"]) if "vehicle" in data else DEFAULT_VEHICLE,
            sensing_radius=_positive(data.get("sensing_radius", DEFAULT_SENSING_RADIUS), "sensing_radius"),
            number_e_agents_bounds=(
                _int_bounds(data["number_e_agents_bounds"], "number_e_agents_bounds", 0)
                if "number_e_agents_bounds" in data
                else None
            ),
            version=version,
        )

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
        return out


def load_trialconf(path: str | Path) -> TrialsConfig:
    """Read a JSON trials configuration; a relative `rnd` path is relative to the file."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
        return TrialsConfig.from_dict(data, base_dir=p.parent)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from exc


def random_instance(conf: TrialsConfig, seed: Seed) -> ProblemInstance:
    """Draw a problem instance: network, distinct goals, bounds, and the e-agents taking part."""
    rng = _rng(seed)
    network = conf.rnd if conf.rnd is not None else conf.road_network.draw(rng)  # type: ignore[union-attr]
    vertices = network.intersections
    lo, hi = (min(b, len(vertices)) for b in conf.number_goals_bounds)
    picks = rng.choice(len(vertices), size=int(rng.integers(lo, hi + 1)), replace=False)
    assert conf.number_e_agents_bounds is not None
    n_agents = int(rng.integers(conf.number_e_agents_bounds[0], conf.number_e_agents_bounds[1] + 1))
    return ProblemInstance(
        goals=tuple(vertices[k] for k in picks),
        rnd=network,
        intersection_radius=conf.intersection_radius,
        umax=float(rng.uniform(*conf.umax)),
        omega_max=float(rng.uniform(*conf.omega_max)),
        vehicle=conf.vehicle,
        sensing_radius=conf.sensing_radius,
        e_agents=conf.e_agents[:n_agents],
    )


@dataclass(frozen=True)
class TrialDraw:
    """What one integer seed fixes for a trial: the instance and its hidden duration (s)."""

    seed: int
    instance: ProblemInstance
    duration: int


def draw_trial(conf: TrialsConfig, seed: int) -> TrialDraw:
    rng = _rng(seed)
    instance = random_instance(conf, rng)
    duration = int(rng.integers(conf.duration_bounds[0], conf.duration_bounds[1] + 1))
    return TrialDraw(seed, instance, duration)


# -- validation helpers --------------------------------------------------------------


def _check_keys(data: Mapping[str, Any], allowed: set[str], what: str) -> None:
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ValueError(f"{what} has unknown keys {unknown}; known keys are {sorted(allowed)}")


def _positive(value: Any, what: str) -> float:
    number = as_number(value, what)
    if number <= 0:
        raise ValueError(f"{what} must be > 0, got {value!r}")
    return number


def _pair(value: Any, what: str) -> Sequence[Any]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ValueError(f"{what} must be [lo, hi], got {value!r}")
    return value


def _int_bounds(value: Any, what: str, minimum: int) -> tuple[int, int]:
    lo, hi = (as_int(v, what) for v in _pair(value, what))
    if lo < minimum or lo > hi:
        raise ValueError(f"{what} must be [lo, hi] with {minimum} <= lo <= hi, got {list(value)}")
    return (lo, hi)


def _number_bounds(value: Any, what: str, minimum: float, strict: bool = False) -> tuple[float, float]:
    """A number r (meaning [r, r]) or [lo, hi], with lo >= minimum (> when strict)."""
    if isinstance(value, (list, tuple)):
        lo, hi = (as_number(v, what) for v in _pair(value, what))
    else:
        lo = hi = as_number(value, what)
    if lo < minimum or (strict and lo == minimum) or lo > hi:
        bound = ">" if strict else ">="
        raise ValueError(
            f"{what} must be a number or [lo, hi] with lo <= hi and lo {bound} {minimum}, got {value!r}"
        )
    return (lo, hi)


def _bounds_out(bounds: tuple[float, float]) -> float | list[float]:
    return bounds[0] if bounds[0] == bounds[1] else list(bounds)
