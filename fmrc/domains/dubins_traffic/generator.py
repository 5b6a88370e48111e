"""Seeded generation: random road networks, and the instance and hidden duration of each trial.

Everything random draws from a numpy Generator made from an integer seed, so
that a recorded seed reproduces a trial (the reference seeded from the clock).
The formats it fills are ``instance``'s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fmrc.domains.dubins_traffic.instance import ProblemInstance, RoadNetworkParams, TrialsConfig
from fmrc.domains.dubins_traffic.roads import RoadNetwork, grid_segments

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


def draw_road_network(params: RoadNetworkParams, seed: Seed) -> RoadNetwork:
    """The random network of one trial, of the sizes `params` allow."""
    rng = _rng(seed)
    rows = int(rng.integers(params.rows_bounds[0], params.rows_bounds[1] + 1))
    cols = int(rng.integers(params.cols_bounds[0], params.cols_bounds[1] + 1))
    return random_road_network(
        rng,
        rows,
        cols,
        float(rng.uniform(*params.keep_fraction)),
        params.length,
        params.transform,
        params.max_translation,
    )


def random_instance(conf: TrialsConfig, seed: Seed) -> ProblemInstance:
    """Draw a problem instance: network, distinct goals, bounds, and the e-agents taking part."""
    rng = _rng(seed)
    network = conf.rnd if conf.rnd is not None else draw_road_network(conf.road_network, rng)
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
        all_way_stop=conf.all_way_stop,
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
