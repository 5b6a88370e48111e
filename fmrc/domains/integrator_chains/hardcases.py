"""Instances of KNOWN realizability, hard ones included, at a chosen ratio.

Why: a controller's (or the oracle's) "unrealizable" is only worth scoring if
the test set has ground truth, and random boxes rarely produce the cases that
break a sloppy decision procedure.  The constructions below are unrealizable
(or realizable) by construction, independently of the oracle:

* ``wall``: a slab across all of Y between the start and a goal, built from
  pieces that touch exactly (closed boxes: touching blocks).
* ``enclosure``: a goal boxed in by 2n walls that touch the goal and each
  other at their faces and edges.
* ``start_inside`` / ``start_on_boundary``: the start strictly inside, or
  exactly on a face of, a closed obstacle.
* ``goal_covered``: a goal covered by two obstacles that meet exactly inside it.
* ``gapped_wall`` (realizable): the same wall with a slit of width 1e-3..5e-2
  between two pieces; start and goals off the wall.

Unrealizable constructions get extra random obstacles and goals (adding
obstacles cannot make them realizable; adding goals cannot either); the
realizable one gets none.  ``generate_known`` also draws ordinary random
instances for the realizable side, keeping only those the oracle proves
realizable (with a witness it re-checked).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .generator import random_box
from .instance import ProblemInstance, Region, TrialsConfig
from .oracle import Realizable, decide
from .polytope import Polytope

UNREALIZABLE_KINDS = ("wall", "enclosure", "start_inside", "start_on_boundary", "goal_covered")
REALIZABLE_KINDS = ("gapped_wall", "random")


@dataclass(frozen=True)
class KnownInstance:
    instance: ProblemInstance
    realizable: bool
    kind: str


def _draw_sizes(conf: TrialsConfig, rng: np.random.Generator) -> tuple[int, int, float]:
    n = int(rng.integers(conf.output_dim_bounds[0], conf.output_dim_bounds[1], endpoint=True))
    m = int(rng.integers(conf.number_integrators_bounds[0], conf.number_integrators_bounds[1], endpoint=True))
    return n, m, float(rng.uniform(*conf.period_bounds))


def _assemble(conf: TrialsConfig, n: int, m: int, period: float, y0: np.ndarray,
              goals: list[Polytope], obstacles: list[Polytope]) -> ProblemInstance:
    R = conf.Y
    xinit = np.zeros(n * m)
    xinit[:n] = y0
    return ProblemInstance(xinit, [Region(f"goal_{i}", g) for i, g in enumerate(goals)],
                           [Region(f"obstacle_{i}", o) for i, o in enumerate(obstacles)],
                           Polytope.box(np.full(n, -R), np.full(n, R)),
                           Polytope.box(np.full(n, -conf.U), np.full(n, conf.U)), period)


def _extras(conf: TrialsConfig, rng: np.random.Generator, n: int, goals: list[Polytope],
            obstacles: list[Polytope]) -> None:
    lo, hi = np.full(n, -conf.Y), np.full(n, conf.Y)
    n_goals = int(rng.integers(conf.number_goals_bounds[0], conf.number_goals_bounds[1], endpoint=True))
    n_obs = int(rng.integers(conf.number_obstacles_bounds[0], conf.number_obstacles_bounds[1], endpoint=True))
    goals.extend(random_box(rng, lo, hi) for _ in range(max(0, n_goals - len(goals))))
    obstacles.extend(random_box(rng, lo, hi) for _ in range(max(0, n_obs - len(obstacles))))
    order = rng.permutation(len(goals))
    goals[:] = [goals[i] for i in order]


def _wall(conf: TrialsConfig, rng: np.random.Generator, gap: float | None):
    """(start, far goal, wall pieces): a slab normal to axis j, split along axis k."""
    n, m, period = _draw_sizes(conf, rng)
    R = conf.Y
    j = int(rng.integers(n))
    w = float(rng.uniform(-R / 2, R / 2))
    t = float(rng.uniform(0.01, 0.5))
    y0 = rng.uniform(-R, R, n)
    y0[j] = rng.uniform(-R, w - 0.1)
    lo_g = rng.uniform(-R, R, n)
    hi_g = np.minimum(lo_g + rng.uniform(0.1, 3.0, n), R)
    lo_g[j] = rng.uniform(w + t + 0.05, R - 0.05)
    hi_g[j] = rng.uniform(lo_g[j], R)
    lo_w = np.full(n, -R - 1.0)  # reaching past Y on the other axes: clipped by Y, still blocks
    hi_w = np.full(n, R + 1.0)
    lo_w[j], hi_w[j] = w, w + t
    pieces = [(lo_w, hi_w)]
    if n >= 2:
        k = int(rng.choice([a for a in range(n) if a != j]))
        s = float(rng.uniform(-R / 2, R / 2))
        a_hi = hi_w.copy()
        a_hi[k] = s
        b_lo = lo_w.copy()
        b_lo[k] = s if gap is None else s + gap
        pieces = [(lo_w, a_hi), (b_lo, hi_w)]
    elif gap is not None:
        pieces = []  # in 1-D a slit through a wall is no wall at all
    return n, m, period, y0, Polytope.box(lo_g, hi_g), [Polytope.box(a, b) for a, b in pieces], j, w, t


def hard_case(kind: str, conf: TrialsConfig, rng: np.random.Generator) -> KnownInstance:
    """One instance of the given construction (see the module docstring); needs Y >= 4."""
    R = conf.Y
    if R < 4:
        raise ValueError("hard cases are laid out for Y >= 4 (the reference's default is 10)")
    if kind in ("wall", "gapped_wall"):
        gap = None if kind == "wall" else float(rng.uniform(1e-3, 5e-2))
        n, m, period, y0, far, pieces, j, w, t = _wall(conf, rng, gap)
        goals, obstacles = [far], list(pieces)
        if kind == "wall":
            _extras(conf, rng, n, goals, obstacles)
            return KnownInstance(_assemble(conf, n, m, period, y0, goals, obstacles), False, kind)
        # realizable: further goals strictly on the start's side, clear of the wall
        for _ in range(int(rng.integers(0, 3))):
            lo = rng.uniform(-R, R, n)
            hi = np.minimum(lo + rng.uniform(0.1, 2.0, n), R)
            lo[j] = rng.uniform(-R, w - 0.2)
            hi[j] = rng.uniform(lo[j], w - 0.1)
            goals.append(Polytope.box(lo, hi))
        return KnownInstance(_assemble(conf, n, m, period, y0, goals, obstacles), True, kind)

    n, m, period = _draw_sizes(conf, rng)
    if kind == "enclosure":
        a = rng.uniform(0.2, 1.0, n)
        th = float(rng.uniform(0.01, 0.3))
        c = rng.uniform(-R / 2, R / 2, n)
        glo, ghi = c - a, c + a
        walls = []
        for j in range(n):
            for side in (-1, 1):
                lo, hi = glo - th, ghi + th
                if side < 0:
                    lo[j], hi[j] = glo[j] - th, glo[j]
                else:
                    lo[j], hi[j] = ghi[j], ghi[j] + th
                walls.append(Polytope.box(lo, hi))
        # the start outside the shell: push one coordinate beyond it
        y0 = rng.uniform(-R, R, n)
        j = int(rng.integers(n))
        y0[j] = rng.uniform(ghi[j] + th + 0.05, R) if rng.random() < 0.5 else rng.uniform(-R, glo[j] - th - 0.05)
        goals, obstacles = [Polytope.box(glo, ghi)], walls
    elif kind in ("start_inside", "start_on_boundary"):
        y0 = rng.uniform(-R / 2, R / 2, n)
        lo = y0 - rng.uniform(0.1, 2.0, n)
        hi = y0 + rng.uniform(0.1, 2.0, n)
        if kind == "start_on_boundary":
            j = int(rng.integers(n))
            if rng.random() < 0.5:
                lo[j] = y0[j]
            else:
                hi[j] = y0[j]
        goals, obstacles = [], [Polytope.box(lo, hi)]
    elif kind == "goal_covered":
        lo = rng.uniform(-R / 2, R / 2 - 1, n)
        hi = lo + rng.uniform(0.2, 1.0, n)
        j = int(rng.integers(n))
        s = float(rng.uniform(lo[j], hi[j]))
        a_hi, b_lo = hi + 0.1, lo - 0.1
        a_hi[j], b_lo[j] = s, s
        a_lo, b_hi = lo - 0.1, hi + 0.1
        y0 = rng.uniform(-R, R, n)
        y0[j] = rng.uniform(hi[j] + 0.2, R)
        goals, obstacles = [Polytope.box(lo, hi)], [Polytope.box(a_lo, a_hi), Polytope.box(b_lo, b_hi)]
    else:
        raise ValueError(f"unknown hard case {kind!r}; choose from {UNREALIZABLE_KINDS + ('gapped_wall',)}")
    _extras(conf, rng, n, goals, obstacles)
    return KnownInstance(_assemble(conf, n, m, period, y0, goals, obstacles), False, kind)


def generate_known(conf: TrialsConfig, rng: np.random.Generator, unrealizable_ratio: float = 0.5,
                   hard_realizable_fraction: float = 0.5, max_tries: int = 200) -> KnownInstance:
    """An instance whose realizability is known: unrealizable with probability
    ``unrealizable_ratio`` (a hard construction, kind uniform), else realizable:
    a gapped wall with probability ``hard_realizable_fraction``, otherwise a
    random instance of ``conf`` that the oracle proves realizable."""
    if not 0.0 <= unrealizable_ratio <= 1.0:
        raise ValueError("unrealizable_ratio must be in [0, 1]")
    if rng.random() < unrealizable_ratio:
        return hard_case(str(rng.choice(UNREALIZABLE_KINDS)), conf, rng)
    if rng.random() < hard_realizable_fraction:
        return hard_case("gapped_wall", conf, rng)
    from .generator import generate_instance

    for _ in range(max_tries):
        inst = generate_instance(conf, rng)
        if isinstance(decide(inst), Realizable):
            return KnownInstance(inst, True, "random")
    return hard_case("gapped_wall", conf, rng)
