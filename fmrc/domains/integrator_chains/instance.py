"""Problem instances and trials configurations, in the reference's version-0 format.

State ordering is the reference's interleaved one: index ``i*n + j`` is the i-th
derivative of output axis j, so ``y = x[0:n]`` and input ``u_j`` drives
``x[(m-1)*n + j]``.  n is not a key: it is the number of columns of ``Y.H``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .polytope import Polytope

_INSTANCE_KEYS = {"version", "Xinit", "goals", "obstacles", "Y", "U", "period"}


@dataclass(frozen=True, eq=False)
class Region:
    label: str
    poly: Polytope

    def to_json(self) -> dict:
        return {"label": self.label, **self.poly.to_json()}


@dataclass(eq=False)
class ProblemInstance:
    Xinit: np.ndarray
    goals: list[Region]
    obstacles: list[Region]
    Y: Polytope | None
    U: Polytope | None
    period: float
    extra: dict[str, Any] = field(default_factory=dict)  # keys newer than version 0, kept verbatim

    @property
    def n(self) -> int:
        """Output dimension."""
        for p in (self.Y, self.U, *(r.poly for r in self.goals + self.obstacles)):
            if p is not None:
                return p.dim
        raise ValueError("instance has no Y, U, goal or obstacle from which to read n")

    @property
    def m(self) -> int:
        """Number of integrators (order of the chain)."""
        return self.Xinit.size // self.n

    def output(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x)[: self.n]

    # -- JSON -----------------------------------------------------------
    @classmethod
    def from_json(cls, obj: Any) -> "ProblemInstance":
        if isinstance(obj, (str, bytes)):
            try:
                obj = json.loads(obj)
            except json.JSONDecodeError as exc:
                raise ValueError(f"problem instance is not JSON: {exc}") from None
        if not isinstance(obj, dict):
            raise ValueError("problem instance must be a JSON object")
        missing = [k for k in ("Xinit", "goals", "period") if k not in obj]
        if missing:
            raise ValueError(f"problem instance lacks {', '.join(missing)}")
        if obj.get("version", 0) != 0:
            raise ValueError(f"problem instance version {obj.get('version')!r} is not supported (expected 0)")
        try:
            xinit = np.array(obj["Xinit"], dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ValueError("Xinit must be a flat list of numbers") from None
        if not np.all(np.isfinite(xinit)):
            raise ValueError("Xinit must be finite")
        goals = [_region(g, f"goals[{i}]") for i, g in enumerate(obj.get("goals") or [])]
        obstacles = [_region(o, f"obstacles[{i}]") for i, o in enumerate(obj.get("obstacles") or [])]
        Y = None if obj.get("Y") is None else Polytope.from_json(obj["Y"], "Y")
        U = None if obj.get("U") is None else Polytope.from_json(obj["U"], "U")
        period = obj["period"]
        if not isinstance(period, (int, float)) or not math.isfinite(period) or period <= 0:
            raise ValueError(f"period must be a positive number, got {period!r}")
        extra = {k: v for k, v in obj.items() if k not in _INSTANCE_KEYS}
        inst = cls(xinit, goals, obstacles, Y, U, float(period), extra)
        n = inst.n
        if xinit.size == 0 or xinit.size % n:
            raise ValueError(f"Xinit has {xinit.size} entries, not a positive multiple of n={n}")
        for r in inst.goals + inst.obstacles:
            if r.poly.dim != n:
                raise ValueError(f"{r.label} has dimension {r.poly.dim}, expected n={n}")
        for name, p in (("Y", Y), ("U", U)):
            if p is not None and p.dim != n:
                raise ValueError(f"{name} has dimension {p.dim}, expected n={n}")
        return inst

    def to_json(self) -> dict:
        return {
            "version": 0,
            "Xinit": self.Xinit.tolist(),
            "goals": [g.to_json() for g in self.goals],
            "obstacles": [o.to_json() for o in self.obstacles],
            "Y": None if self.Y is None else self.Y.to_json(),
            "U": None if self.U is None else self.U.to_json(),
            "period": self.period,
            **self.extra,
        }

    def dumps(self) -> str:
        return json.dumps(self.to_json())


def _region(obj: Any, what: str) -> Region:
    if not isinstance(obj, dict) or not isinstance(obj.get("label"), str):
        raise ValueError(f"{what} must be an object with a string label")
    return Region(obj["label"], Polytope.from_json(obj, f"{what} ({obj['label']})"))


# -- trials configuration -------------------------------------------------
_BOUNDS_DEFAULTS: dict[str, tuple[float, float]] = {
    "output_dim_bounds": (1, 3),
    "number_integrators_bounds": (1, 3),
    "number_goals_bounds": (1, 4),
    "number_obstacles_bounds": (0, 4),
    "period_bounds": (0.01, 0.05),
    "duration_bounds": (30, 90),
}
_INTEGER_BOUNDS = {"output_dim_bounds", "number_integrators_bounds", "number_goals_bounds",
                   "number_obstacles_bounds", "duration_bounds"}
_MINIMUM = {"output_dim_bounds": 1, "number_integrators_bounds": 1, "number_goals_bounds": 0,
            "number_obstacles_bounds": 0, "duration_bounds": 1}


@dataclass
class TrialsConfig:
    """The reference's trials configuration; absent keys take the reference's defaults."""

    number_trials: int | None = None  # None: run until stopped
    output_dim_bounds: tuple[int, int] = (1, 3)
    number_integrators_bounds: tuple[int, int] = (1, 3)
    number_goals_bounds: tuple[int, int] = (1, 4)
    number_obstacles_bounds: tuple[int, int] = (0, 4)
    period_bounds: tuple[float, float] = (0.01, 0.05)
    duration_bounds: tuple[int, int] = (30, 90)
    Y: float = 10.0
    U: float = 1.0
    raw: dict[str, Any] = field(default_factory=dict)  # as read, written back into results files

    @classmethod
    def from_json(cls, obj: Any) -> "TrialsConfig":
        if not isinstance(obj, dict):
            raise ValueError("trials configuration must be a JSON object")
        if obj.get("version", 0) != 0:
            raise ValueError(f"trials configuration version {obj.get('version')!r} is not supported (expected 0)")
        domain = obj.get("problem_domain", "integrator_chains")
        if domain != "integrator_chains":
            raise ValueError(f"trials configuration is for problem domain {domain!r}, not integrator_chains")
        kwargs: dict[str, Any] = {}
        nt = obj.get("number_trials")
        if nt is not None:
            if not isinstance(nt, int) or isinstance(nt, bool) or nt < 0:
                raise ValueError(f"number_trials must be a non-negative integer, got {nt!r}")
            kwargs["number_trials"] = nt
        for key in _BOUNDS_DEFAULTS:
            if key in obj:
                kwargs[key] = _bounds(obj[key], key)
        for key in ("Y", "U"):
            if key in obj:
                kwargs[key] = _radius(obj[key], key)
        return cls(**kwargs, raw=dict(obj))

    @classmethod
    def load(cls, path: str | Path) -> "TrialsConfig":
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as exc:
            raise ValueError(f"cannot read trials configuration {path}: {exc.strerror}") from None
        try:
            return cls.from_json(json.loads(text))
        except json.JSONDecodeError as exc:
            raise ValueError(f"trials configuration {path} is not JSON: {exc}") from None

    def to_json(self) -> dict:
        out = {"version": 0, "problem_domain": "integrator_chains"}
        out.update(self.raw)
        if self.number_trials is not None:
            out["number_trials"] = self.number_trials
        for key in _BOUNDS_DEFAULTS:
            out[key] = list(getattr(self, key))
        out["Y"], out["U"] = [self.Y], [self.U]
        return out


def _bounds(value: Any, key: str) -> tuple:
    if not (isinstance(value, list) and len(value) == 2 and all(_is_number(v) for v in value)):
        raise ValueError(f"{key} must be a list [low, high] of two numbers, got {value!r}")
    lo, hi = value
    if key in _INTEGER_BOUNDS:
        if not all(float(v).is_integer() for v in value):
            raise ValueError(f"{key} must hold integers, got {value!r}")
        lo, hi = int(lo), int(hi)
    if lo > hi:
        raise ValueError(f"{key}: low {lo} is above high {hi}")
    if lo < _MINIMUM.get(key, 0) or (key == "period_bounds" and lo <= 0):
        raise ValueError(f"{key}: {lo} is below the smallest meaningful value")
    return (lo, hi)


def _radius(value: Any, key: str) -> float:
    if isinstance(value, list) and len(value) == 1:
        value = value[0]
    if not _is_number(value) or value <= 0:
        raise ValueError(f"{key} must be a positive number r (or [r]) meaning [-r, r] on every axis, got {value!r}")
    return float(value)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
