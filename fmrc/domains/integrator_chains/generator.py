"""Random problem instances with the reference's distributions, reproducible from a seed.

Trial k of a run with seed s draws from ``SeedSequence([s, k])``: any trial can
be regenerated alone from (trials configuration, seed, k).
"""

from __future__ import annotations

import numpy as np

from .instance import ProblemInstance, Region, TrialsConfig
from .polytope import Polytope


def trial_rng(seed: int, trial: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, trial]))


def random_box(rng: np.random.Generator, lower: np.ndarray, upper: np.ndarray) -> Polytope:
    """Per axis, two uniform draws in [lower, upper], sorted (the reference's rule)."""
    draws = np.sort(rng.uniform(lower, upper, size=(2, lower.size)), axis=0)
    return Polytope.box(draws[0], draws[1])


def generate_instance(conf: TrialsConfig, rng: np.random.Generator) -> ProblemInstance:
    n = int(rng.integers(conf.output_dim_bounds[0], conf.output_dim_bounds[1], endpoint=True))
    m = int(rng.integers(conf.number_integrators_bounds[0], conf.number_integrators_bounds[1], endpoint=True))
    n_goals = int(rng.integers(conf.number_goals_bounds[0], conf.number_goals_bounds[1], endpoint=True))
    n_obstacles = int(rng.integers(conf.number_obstacles_bounds[0], conf.number_obstacles_bounds[1], endpoint=True))
    ylo, yhi = np.full(n, -conf.Y), np.full(n, conf.Y)
    Y = Polytope.box(ylo, yhi)
    U = Polytope.box(np.full(n, -conf.U), np.full(n, conf.U))
    goals = [Region(f"goal_{i}", random_box(rng, ylo, yhi)) for i in range(n_goals)]
    obstacles = [Region(f"obstacle_{i}", random_box(rng, ylo, yhi)) for i in range(n_obstacles)]
    period = float(rng.uniform(*conf.period_bounds))
    xinit = np.zeros(n * m)
    xinit[:n] = rng.uniform(ylo, yhi)
    return ProblemInstance(xinit, goals, obstacles, Y, U, period)


def draw_duration(conf: TrialsConfig, rng: np.random.Generator) -> int:
    """Hidden trial duration in whole seconds, uniform in duration_bounds."""
    return int(rng.integers(conf.duration_bounds[0], conf.duration_bounds[1], endpoint=True))


def draw_noise(conf: TrialsConfig, n: int, m: int, rng: np.random.Generator) -> dict | None:
    """The instance's ``noise`` key drawn from the trials configuration's ``process_noise`` and
    ``sensor_noise`` (a box of half-width r, or independent components of deviation σ, per trial);
    None when neither is given."""
    if conf.process_noise is None and conf.sensor_noise is None:
        return None
    out = {}
    for name, bounds, dim in (("process", conf.process_noise, n), ("sensor", conf.sensor_noise, n * m)):
        kind = getattr(bounds, "radius_bounds", None), getattr(bounds, "std_bounds", None)
        if kind[0] is not None:
            r = float(rng.uniform(*kind[0]))
            box = Polytope.box(np.full(dim, -r), np.full(dim, r)).to_json()
            out[name] = {"kind": "bounded", **box, "signal": bounds.signal}
        elif kind[1] is not None:
            sigma = float(rng.uniform(*kind[1]))
            out[name] = {"kind": "gaussian", "cov": (sigma**2 * np.eye(dim)).tolist()}
        else:
            out[name] = {"kind": "none"}
    return out
