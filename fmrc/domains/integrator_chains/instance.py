"""Problem instances and trials configurations, in the reference's version-0 format.

State ordering is the reference's interleaved one: index ``i*n + j`` is the i-th
derivative of output axis j, so ``y = x[0:n]`` and input ``u_j`` drives
``x[(m-1)*n + j]``.  n is not a key: it is the number of columns of ``Y.H``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
import numpy as np
from msgspec import Meta

from ...config import ConfigError, decode, dump, load_config
from .polytope import Polytope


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
    extra: dict[str, Any] = field(default_factory=dict)  # fmrc's optional keys ("spec", "noise")

    @cached_property
    def n(self) -> int:
        """Output dimension (asked at every step: computed once)."""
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
    def from_json(cls, obj: Any, source: str = "problem instance") -> ProblemInstance:
        return decode(obj, InstanceFile, source).instance()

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


class PolytopeFile(msgspec.Struct, forbid_unknown_fields=True):
    """{y : H y <= K}."""

    H: Annotated[list[list[float]], Meta(description="matrix, one row per inequality")]
    K: Annotated[list[float], Meta(description="one bound per row of H")]

    def polytope(self, what: str) -> Polytope:
        if len({len(r) for r in self.H}) > 1:
            raise ConfigError(f"{what}: rows of H have different lengths")
        try:
            return Polytope(np.array(self.H, dtype=float).reshape(len(self.H), -1), np.array(self.K, dtype=float))
        except ValueError as exc:
            raise ConfigError(f"{what}: {exc}") from None


class RegionFile(PolytopeFile, forbid_unknown_fields=True):
    label: Annotated[str, Meta(description="the atomic proposition published while the output is inside")]


# -- noise (rules (5)-(6)): optional, version-0 readers ignore the key ---------------------
class NoNoise(msgspec.Struct, forbid_unknown_fields=True, frozen=True, tag="none", tag_field="kind"):
    """No disturbance (the same as leaving the key out)."""


class BoundedNoise(PolytopeFile, forbid_unknown_fields=True, tag="bounded", tag_field="kind"):
    """A disturbance in the polytope {w : H w <= K} (a box or any polytope), held over each period."""

    signal: Annotated[Literal["random", "adversarial"], Meta(description=(
        "random: uniform within the set (seeded); adversarial: the vertex opposing the input "
        "(process) or the motion (sensor), ties broken by the seeded stream"))] = "random"


class GaussianNoise(msgspec.Struct, forbid_unknown_fields=True, tag="gaussian", tag_field="kind"):
    """A zero-mean Gaussian disturbance with covariance ``cov`` (seeded), drawn anew and held each period."""

    cov: Annotated[list[list[float]], Meta(description="covariance matrix (symmetric, positive semidefinite)")]


NoiseModel = NoNoise | BoundedNoise | GaussianNoise


class NoiseFile(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """ξ on the input (dimension n) and η on the published state (dimension n·m: every component of
    the ``state`` key, so the output x[0:n] carries y + η[0:n]).  Seeds are not part of the
    instance (the controller must not predict the noise): the runner records them per trial."""

    process: Annotated[NoiseModel, Meta(description=(
        "ξ (n components), added to the input: the plant is driven by u + ξ; one of "
        '{"kind": "none"}, {"kind": "bounded", "H", "K", "signal": "random" or "adversarial"}, '
        '{"kind": "gaussian", "cov"}'))] = NoNoise()
    sensor: Annotated[NoiseModel, Meta(description=(
        "η (n·m components, the state's interleaved order), added to every component of the published "
        "state; the same three kinds"))] = NoNoise()

    def check(self, n: int, m: int) -> None:
        for name, model, dim in (("process", self.process, n), ("sensor", self.sensor, n * m)):
            where = f"noise.{name}"
            if isinstance(model, BoundedNoise):
                poly = model.polytope(where)
                if poly.dim != dim:
                    raise ConfigError(f"{where}: H has {poly.dim} columns, expected {dim}")
                if not (np.all(np.isfinite(poly.H)) and np.all(np.isfinite(poly.K)) and _bounded(poly)):
                    raise ConfigError(f"{where}: the set must be a bounded polytope of finite numbers")
            elif isinstance(model, GaussianNoise):
                cov = np.asarray(model.cov, dtype=float) if model.cov and len({len(r) for r in model.cov}) == 1 else None
                if cov is None or cov.shape != (dim, dim) or not np.all(np.isfinite(cov)):
                    raise ConfigError(f"{where}.cov: expected a {dim}x{dim} matrix of finite numbers")
                if not np.allclose(cov, cov.T) or np.min(np.linalg.eigvalsh(cov)) < -1e-12 * max(1.0, np.abs(cov).max()):
                    raise ConfigError(f"{where}.cov: expected a symmetric positive semidefinite matrix")

    @property
    def active(self) -> bool:
        return not (isinstance(self.process, NoNoise) and isinstance(self.sensor, NoNoise))


def _bounded(poly: Polytope) -> bool:
    """Nonempty and bounded (a box by its bounds, any other polytope by 2·dim LPs)."""
    from scipy.optimize import linprog

    box = poly.box_bounds()
    if box is not None:
        return bool(np.all(np.isfinite(box[0])) and np.all(np.isfinite(box[1])) and np.all(box[0] <= box[1]))

    for j in range(poly.dim):
        for sign in (1.0, -1.0):
            c = np.zeros(poly.dim)
            c[j] = sign
            res = linprog(c, A_ub=poly.H, b_ub=poly.K, bounds=[(None, None)] * poly.dim, method="highs")
            if res.status != 0:
                return False
    return True


def noise_of(instance: ProblemInstance) -> NoiseFile | None:
    """The instance's noise, or None when it has none (key absent, or both parts ``none``)."""
    raw = instance.extra.get(NOISE_KEY)
    if raw is None:
        return None
    noise = decode(raw, NoiseFile, "noise")
    return noise if noise.active else None


NOISE_KEY = "noise"


class InstanceFile(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """A version-0 problem instance; ``spec`` (spec.py) and ``noise`` are fmrc's optional keys
    that version-0 readers ignore."""

    version: Annotated[Literal[0], Meta(description="format version")] = 0
    Xinit: Annotated[list[float], Meta(min_length=1, description=(
        "initial state, interleaved: entry i*n + j is the i-th derivative of output axis j"))]
    goals: Annotated[list[RegionFile], Meta(description="goal regions (labelled polytopes of dimension n)")]
    obstacles: Annotated[list[RegionFile], Meta(description="obstacle regions")] = []
    Y: Annotated[PolytopeFile | None, Meta(description="the output space; its columns give n")] = None
    U: Annotated[PolytopeFile | None, Meta(description="the input space")] = None
    period: Annotated[float, Meta(gt=0, description="period (s) of the input")]
    spec: Annotated[dict[str, Any] | None, Meta(description="task form (8) and its deadlines; absent: form (7)")] = None
    noise: Annotated[NoiseFile | None, Meta(description="process and sensor noise (rules (5)-(6)); absent: none")] = None

    def __post_init__(self) -> None:
        self.instance()  # dimensions agree

    def instance(self) -> ProblemInstance:
        goals = [Region(g.label, g.polytope(f"goals[{i}] ({g.label})")) for i, g in enumerate(self.goals)]
        obstacles = [Region(o.label, o.polytope(f"obstacles[{i}] ({o.label})")) for i, o in enumerate(self.obstacles)]
        Y = None if self.Y is None else self.Y.polytope("Y")
        U = None if self.U is None else self.U.polytope("U")
        xinit = np.array(self.Xinit, dtype=float)
        extra = {} if self.spec is None else {"spec": self.spec}
        if self.noise is not None:
            extra[NOISE_KEY] = dump(self.noise)
        inst = ProblemInstance(xinit, goals, obstacles, Y, U, float(self.period), extra)
        try:
            n = inst.n
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        if xinit.size % n:
            raise ConfigError(f"Xinit has {xinit.size} entries, not a positive multiple of n={n}")
        for r in inst.goals + inst.obstacles:
            if r.poly.dim != n:
                raise ConfigError(f"{r.label} has dimension {r.poly.dim}, expected n={n}")
        for name, p in (("Y", Y), ("U", U)):
            if p is not None and p.dim != n:
                raise ConfigError(f"{name} has dimension {p.dim}, expected n={n}")
        if self.noise is not None:
            self.noise.check(n, inst.m)
        return inst


# -- trials configuration -------------------------------------------------
def _bound(type_: type, description: str, **limits: Any) -> Any:
    item = Annotated[type_, Meta(**limits)]
    return Annotated[tuple[item, item], Meta(description=description)]


Ratio = Annotated[float, Meta(ge=0, le=1)]
Radius = Annotated[float, Meta(gt=0)]


class BoundedNoiseBounds(msgspec.Struct, forbid_unknown_fields=True, tag="bounded", tag_field="kind"):
    """A box [-r, r] on every component, r uniform in ``radius_bounds`` per trial."""

    radius_bounds: _bound(float, "[low, high] of the box's half-width r", ge=0)
    signal: Annotated[Literal["random", "adversarial"], Meta(description="as in the instance's noise")] = "random"


class GaussianNoiseBounds(msgspec.Struct, forbid_unknown_fields=True, tag="gaussian", tag_field="kind"):
    """Independent components of standard deviation σ, σ uniform in ``std_bounds`` per trial."""

    std_bounds: _bound(float, "[low, high] of the standard deviation σ", ge=0)


NoiseBounds = NoNoise | BoundedNoiseBounds | GaussianNoiseBounds


class TrialsConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The reference's version-0 trials configuration plus fmrc's optional keys (which
    version-0 readers ignore); absent keys take these defaults."""

    version: Annotated[Literal[0], Meta(description="format version")] = 0
    problem_domain: Annotated[Literal["integrator_chains"], Meta(description="the domain")] = "integrator_chains"
    number_trials: Annotated[int, Meta(ge=0, description="absent: run until stopped")] | None = None
    output_dim_bounds: _bound(int, "[low, high] of n, the output dimension", ge=1) = (1, 3)
    number_integrators_bounds: _bound(int, "[low, high] of m, the chain's order", ge=1) = (1, 3)
    number_goals_bounds: _bound(int, "[low, high] of the number of goals", ge=0) = (1, 4)
    number_obstacles_bounds: _bound(int, "[low, high] of the number of obstacles", ge=0) = (0, 4)
    period_bounds: _bound(float, "[low, high] of the period (s) of the input, uniform", gt=0) = (0.01, 0.05)
    duration_bounds: _bound(int, "[low, high] of the trial duration (s), hidden from the controller", ge=1) = (30, 90)
    Y: Annotated[Radius | Annotated[list[Radius], Meta(min_length=1, max_length=1)],
                 Meta(description="r (or [r]): Y is the box [-r, r] on every output axis")] = 10.0
    U: Annotated[Radius | Annotated[list[Radius], Meta(min_length=1, max_length=1)],
                 Meta(description="r (or [r]): U is the box [-r, r] on every input axis")] = 1.0
    # fmrc's keys (see spec.py, hardcases.py, runner.py)
    spec_forms: Annotated[list[Literal[7, 8]], Meta(min_length=1, description=(
        "task forms drawn uniformly per trial; absent: [7], or [8] when deadline_bounds is given"))] | None = None
    deadline_bounds: _bound(float, "[low, high] of the form (8) deadlines T_i (counter ticks); absent: [10, 60]",
                            ge=0) | None = None
    counter_init_bounds: _bound(float, "[low, high] of counter_init (s); absent: [0, 0]", ge=0) | None = None
    counter_rate_bounds: _bound(float, "[low, high] of counter_rate (ticks/s); absent: [1, 1]", gt=0) | None = None
    unrealizable_ratio: Annotated[Ratio, Meta(description=(
        "fraction of instances built unrealizable by construction, of known realizability; "
        "absent: plain random instances"))] | None = None
    hard_realizable_fraction: Annotated[Ratio, Meta(description=(
        "with unrealizable_ratio: fraction of the realizable ones built hard"))] = 0.5
    max_execution_time: Annotated[float, Meta(gt=0, description=(
        "cap (s) on the minimum execution time a controller may declare; absent: the runner's default, 3600 s"))] | None = None
    process_noise: Annotated[NoiseBounds, Meta(description=(
        "ξ on the input, drawn per trial into the instance's noise.process: "
        '{"kind": "bounded", "radius_bounds": [lo, hi], "signal": "random" or "adversarial"} (a box ±r, r uniform), '
        '{"kind": "gaussian", "std_bounds": [lo, hi]} (independent components, σ uniform) or {"kind": "none"}; '
        "absent: none"))] | None = None
    sensor_noise: Annotated[NoiseBounds, Meta(description=(
        "η on every component of the published state, drawn per trial into noise.sensor; "
        "the same forms as process_noise; absent: none"))] | None = None

    def __post_init__(self) -> None:
        for f in msgspec.structs.fields(self):
            value = getattr(self, f.name)
            if f.name.endswith("_bounds") and value is not None and value[0] > value[1]:
                raise ConfigError(f"{f.name}: low {value[0]} is above high {value[1]}")
        for name in ("process_noise", "sensor_noise"):
            b = getattr(self, name)
            for key in ("radius_bounds", "std_bounds"):
                value = getattr(b, key, None)
                if value is not None and value[0] > value[1]:
                    raise ConfigError(f"{name}.{key}: low {value[0]} is above high {value[1]}")
        # the reference writes Y and U as [r]; the numeric attribute is r
        self.Y, self.U = (v[0] if isinstance(v, list) else float(v) for v in (self.Y, self.U))

    @property
    def raw(self) -> dict[str, Any]:
        """The keys given (fmrc's optional keys only when set), as builtins."""
        return {k: v for k, v in dump(self).items() if v is not None}

    @classmethod
    def from_json(cls, obj: Any, source: str = "trials configuration") -> TrialsConfig:
        return decode(obj, cls, source)

    @classmethod
    def load(cls, path: str | Path) -> TrialsConfig:
        return load_config(path, cls)

    def to_json(self) -> dict:
        out = self.raw
        out["Y"], out["U"] = [self.Y], [self.U]  # the reference's form
        return out
