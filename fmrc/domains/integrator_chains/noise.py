"""Noise signals of rules (5)-(6): ξ added to the input, η added to the published state.

Each trial has one seeded stream per part (process, sensor), drawn from
``SeedSequence([seed, trial, PROCESS_STREAM or SENSOR_STREAM])``; the seeds are recorded in
the trial (``noise_seeds``), so any trial's noise can be replayed.  A value is drawn once per
period and held over it (the zero-order hold of the disturbance).

* bounded, random: uniform in the set (a box directly; a polytope by rejection from its
  bounding box, the set's Chebyshev centre after 64 misses);
* bounded, adversarial: process, the point of the set minimising ξ·u (it opposes the input;
  for a box the vertex -sign(u)·r, a zero component of u drawn at random); sensor, the
  vertex opposing the motion since the last period (the measurement lags), ties at random;
* gaussian: N(0, cov) through the symmetric square root of cov (a semidefinite cov is fine).
"""

from __future__ import annotations

import numpy as np

from .instance import BoundedNoise, GaussianNoise, NoiseFile, NoiseModel, NoNoise

PROCESS_STREAM, SENSOR_STREAM = 2, 3  # the third entry of the trial's SeedSequence
REJECTION_TRIES = 64


def noise_seeds(seed: int, trial: int) -> dict[str, int]:
    """The recorded seeds of trial ``trial``'s two streams in a run with ``seed``."""
    return {name: int(np.random.SeedSequence([seed, trial, stream]).generate_state(1)[0])
            for name, stream in (("process", PROCESS_STREAM), ("sensor", SENSOR_STREAM))}


class Signal:
    """One noise stream of dimension ``dim``; ``draw(direction)`` is the value held over the next
    period (``direction``: the input for process noise, the motion for sensor noise)."""

    def __init__(self, model: NoiseModel, dim: int, seed: int):
        self.model, self.dim = model, dim
        self.rng = np.random.default_rng(seed)
        self._box = self._vertices = self._centre = self._sqrt = None
        if isinstance(model, BoundedNoise):
            poly = model.polytope("noise")
            self._poly = poly
            self._box = poly.box_bounds()
            if self._box is None:
                self._vertices = _support_points(poly)
                self._lo, self._hi = self._vertices.min(axis=0), self._vertices.max(axis=0)
                self._centre = self._vertices.mean(axis=0)
        elif isinstance(model, GaussianNoise):
            w, v = np.linalg.eigh(np.asarray(model.cov, float))
            self._sqrt = v @ np.diag(np.sqrt(np.maximum(w, 0.0))) @ v.T

    @property
    def active(self) -> bool:
        return not isinstance(self.model, NoNoise)

    def draw(self, direction: np.ndarray) -> np.ndarray:
        model = self.model
        if isinstance(model, NoNoise):
            return np.zeros(self.dim)
        if isinstance(model, GaussianNoise):
            return self._sqrt @ self.rng.standard_normal(self.dim)
        if model.signal == "random":
            return self._uniform()
        return self._adversarial(np.asarray(direction, float))

    def _uniform(self) -> np.ndarray:
        if self._box is not None:
            return self.rng.uniform(*self._box)
        for _ in range(REJECTION_TRIES):
            w = self.rng.uniform(self._lo, self._hi)
            if self._poly.contains(w, 0.0):
                return w
        return self._centre.copy()

    def _adversarial(self, d: np.ndarray) -> np.ndarray:
        sign = -np.sign(d)
        ties = sign == 0
        sign[ties] = self.rng.choice((-1.0, 1.0), size=int(ties.sum()))
        if self._box is not None:
            lo, hi = self._box
            return np.where(sign > 0, hi, lo)
        return self._vertices[int(np.argmax(self._vertices @ sign))]  # the support point along -d


def _support_points(poly) -> np.ndarray:
    """Points of the polytope maximising ±e_j and every sign vector (its extreme points in those
    directions): the adversary's choices and the bounding box of a non-box set."""
    from scipy.optimize import linprog  # only for non-box sets: the runner starts without scipy.optimize

    n = poly.dim
    dirs = [s * np.eye(n)[j] for j in range(n) for s in (1.0, -1.0)]
    if n <= 4:
        dirs += [np.array(v) for v in np.array(np.meshgrid(*[[-1.0, 1.0]] * n)).reshape(n, -1).T]
    out = []
    for d in dirs:
        res = linprog(-d, A_ub=poly.H, b_ub=poly.K, bounds=[(None, None)] * n, method="highs")
        if res.status == 0:
            out.append(res.x)
    return np.array(out)


class TrialNoise:
    """The two streams of one trial: ``process(u)`` is ξ to add to the applied input, ``sensor(x)``
    η to add to the true state before it is published."""

    def __init__(self, noise: NoiseFile, n: int, m: int, seeds: dict[str, int]):
        self.noise, self.seeds = noise, dict(seeds)
        self._process = Signal(noise.process, n, seeds["process"])
        self._sensor = Signal(noise.sensor, n * m, seeds["sensor"])
        self._last_x: np.ndarray | None = None

    @property
    def has_process(self) -> bool:
        return self._process.active

    def process(self, u: np.ndarray) -> np.ndarray:
        return self._process.draw(u)

    def sensor(self, x: np.ndarray) -> np.ndarray:
        motion = np.zeros_like(x) if self._last_x is None else x - self._last_x
        self._last_x = np.array(x, float)
        return self._sensor.draw(motion)
