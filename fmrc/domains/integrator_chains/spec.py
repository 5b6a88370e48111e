"""Task specifications of the integrator-chains domain: forms (7) and (8) of the 2016 rules.

Form (7):  q(0) = init  ∧  □(q ∉ Obs)  ∧  ⋀_i □◇ goal_i
Form (8):  q(0) = init  ∧  □(q ∉ Obs)  ∧  ⋀_i (counter_i ≤ T_i) U goal_i

A version-0 instance carries no spec; it means form (7).  Form (8) lives in an
OPTIONAL instance key so that tools knowing only version 0 still read the
instance (``ProblemInstance`` keeps unknown keys verbatim in ``extra``)::

    "spec": {"form": 8,
             "deadlines": {"goal_0": 12.0, "goal_1": 30.0},   # T_i, in counter ticks
             "counter_init": 0.0,                              # s after the trial start
             "counter_rate": 1.0}                              # ticks per second

Counter semantics (the rules leave them open): every counter_i is 0 until
``counter_init`` seconds after the trial start (the instance's stamp) and then
grows as ``counter_rate · (t − counter_init)``.  We read the discrete clock as
this real-valued ramp, the stricter of the two readings (a floor-valued clock
would allow up to one more tick), so a trajectory passing here passes both.
``(counter_i ≤ T_i) U goal_i`` therefore holds iff goal_i is reached at some
time ≤ ``deadline_time(goal_i) = counter_init + T_i / counter_rate``.  Goals
without a deadline in form (8) are required only to be reached eventually
(``◇ goal_i``).  Time counts from the trial start, so the decision time is part
of the budget, as it is in the 2016 score.

Trials-configuration keys (all optional; absent means form (7) only)::

    "spec_forms": [7, 8]            # forms drawn uniformly per trial; default [7],
                                    # or [8] when "deadline_bounds" is given alone
    "deadline_bounds": [10, 60]     # T_i uniform in [lo, hi] (counter ticks)
    "counter_init_bounds": [0, 0]   # seconds after the trial start
    "counter_rate_bounds": [1, 1]   # ticks per second
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .instance import ProblemInstance, TrialsConfig

SPEC_KEY = "spec"
FORMS = (7, 8)


@dataclass(frozen=True)
class Spec:
    form: int = 7
    deadlines: dict[str, float] = field(default_factory=dict)  # goal label -> T_i (form 8)
    counter_init: float = 0.0
    counter_rate: float = 1.0

    def __post_init__(self) -> None:
        if self.form not in FORMS:
            raise ValueError(f"spec form must be 7 or 8, got {self.form!r}")
        if not (math.isfinite(self.counter_rate) and self.counter_rate > 0):
            raise ValueError(f"counter_rate must be a positive number, got {self.counter_rate!r}")
        if not math.isfinite(self.counter_init) or self.counter_init < 0:
            raise ValueError(f"counter_init must be a non-negative number of seconds, got {self.counter_init!r}")
        for label, T in self.deadlines.items():
            if not (isinstance(T, (int, float)) and math.isfinite(T) and T >= 0):
                raise ValueError(f"deadline of {label} must be a non-negative number, got {T!r}")
        if self.form == 7 and self.deadlines:
            raise ValueError("form 7 has no deadlines")

    def deadline_time(self, label: str) -> float | None:
        """Latest time (s after the trial start) at which ``label`` may first be reached, or None."""
        T = self.deadlines.get(label)
        if self.form != 8 or T is None:
            return None
        return self.counter_init + T / self.counter_rate

    def to_json(self) -> dict:
        if self.form == 7:
            return {"form": 7}
        return {"form": 8, "deadlines": dict(self.deadlines),
                "counter_init": self.counter_init, "counter_rate": self.counter_rate}

    @classmethod
    def from_json(cls, obj: Any) -> Spec:
        if obj is None:
            return cls()
        if not isinstance(obj, Mapping):
            raise ValueError("spec must be an object")
        unknown = set(obj) - {"form", "deadlines", "counter_init", "counter_rate"}
        if unknown:
            raise ValueError(f"spec has unknown keys {sorted(unknown)}")
        form = obj.get("form", 7)
        deadlines = obj.get("deadlines") or {}
        if not isinstance(deadlines, Mapping):
            raise ValueError("spec deadlines must be an object {goal label: T}")
        return cls(int(form), {str(k): float(v) for k, v in deadlines.items()},
                   float(obj.get("counter_init", 0.0)), float(obj.get("counter_rate", 1.0)))


def spec_of(instance: ProblemInstance) -> Spec:
    """The instance's spec; no ``spec`` key (every version-0 file) means form (7)."""
    spec = Spec.from_json(instance.extra.get(SPEC_KEY))
    goals = {g.label for g in instance.goals}
    stray = set(spec.deadlines) - goals
    if stray:
        raise ValueError(f"spec has deadlines for unknown goals {sorted(stray)}")
    return spec


def with_spec(instance: ProblemInstance, spec: Spec) -> ProblemInstance:
    """A copy of ``instance`` carrying ``spec`` (form 7 writes no key: plain version 0)."""
    extra = {k: v for k, v in instance.extra.items() if k != SPEC_KEY}
    if spec.form != 7:
        extra[SPEC_KEY] = spec.to_json()
    return replace(instance, extra=extra)


def to_formula(instance: ProblemInstance, spec: Spec | None = None) -> str:
    """The SPIN LTL text of the spec, e.g. ``[] !obstacle_0 && []<> goal_0``.

    Region labels are the atomic propositions (the labels the runner publishes).
    The counters of form (8) appear as Promela expressions ``(counter_i <= T)``,
    which Spin 6 accepts inside ``ltl { }``.  ``q(0) = init`` is the instance's
    Xinit and is not a proposition.
    """
    spec = spec or spec_of(instance)
    parts = [f"[] !{o.label}" for o in instance.obstacles]
    for i, g in enumerate(instance.goals):
        if spec.form == 7:
            parts.append(f"[]<> {g.label}")
        elif g.label in spec.deadlines:
            parts.append(f"((counter_{i} <= {_num(spec.deadlines[g.label])}) U {g.label})")
        else:
            parts.append(f"<> {g.label}")
    return " && ".join(parts) if parts else "true"


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))


# -- trials configuration --------------------------------------------------
@dataclass(frozen=True)
class SpecConfig:
    forms: tuple[int, ...] = (7,)
    deadline_bounds: tuple[float, float] = (10.0, 60.0)
    counter_init_bounds: tuple[float, float] = (0.0, 0.0)
    counter_rate_bounds: tuple[float, float] = (1.0, 1.0)

    @classmethod
    def from_trialconf(cls, conf: TrialsConfig | Mapping[str, Any]) -> SpecConfig:
        """The spec keys of a trials configuration (a ``TrialsConfig`` or its ``raw`` dict),
        whose field declarations check them; absent keys take these defaults."""
        if not isinstance(conf, TrialsConfig):
            conf = TrialsConfig.from_json(dict(conf))
        forms = conf.spec_forms or ([8] if conf.deadline_bounds is not None else list(cls.forms))
        given = {key: tuple(float(v) for v in getattr(conf, key))
                 for key in ("deadline_bounds", "counter_init_bounds", "counter_rate_bounds")
                 if getattr(conf, key) is not None}
        return cls(forms=tuple(int(f) for f in forms), **given)


def draw_spec(conf: SpecConfig, instance: ProblemInstance, rng: np.random.Generator) -> Spec:
    """A spec for one trial: form uniform in ``conf.forms``; for form 8 one deadline per goal."""
    form = int(conf.forms[int(rng.integers(len(conf.forms)))])
    if form == 7:
        return Spec()
    deadlines = {g.label: float(rng.uniform(*conf.deadline_bounds)) for g in instance.goals}
    return Spec(8, deadlines, float(rng.uniform(*conf.counter_init_bounds)),
                float(rng.uniform(*conf.counter_rate_bounds)))

