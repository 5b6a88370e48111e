"""The policy the controller SDK drives (``ChainsClient``): ``decide`` once per trial (the
verdict of ``decide.py``; None abstains), then ``act`` once per state received: follow the
verified flight, resynchronise when the received state is not the planned one (find it, else
rejoin, else recover), and never apply a row that has not passed the exact check.  An instance
with noise is flown by ``noisy.Tracker`` (a nominal flight tracked on the measured state).
"""

from __future__ import annotations

import numpy as np

from fmrc.domains.integrator_chains.instance import ProblemInstance, noise_of
from fmrc.domains.integrator_chains.oracle import Answer

from .decide import decide
from .fly import LOOKAHEAD, Flight
from .noisy import Tracker, decide_noisy
from .plan import SPEED
from .recover import recover


class ReferencePolicy:
    """``decide(instance) -> True | False | None`` (None: abstain), then ``act(x) -> u``."""

    def __init__(self, speed: float = SPEED, stochastic: str = "attempt"):
        self.speed = speed
        self.stochastic = stochastic  # Gaussian noise: "attempt" (unguaranteed, reported) or "abstain"
        self.tracker: Tracker | None = None
        self.instance: ProblemInstance | None = None
        self.answer: Answer | None = None
        self.flight: Flight | None = None
        self.k = 0
        self.resyncs = {"found": 0, "rejoined": 0, "recovered": 0}

    def decide(self, instance: ProblemInstance) -> bool | None:
        self.instance, self.k, self.flight = instance, 0, None
        self.resyncs = {"found": 0, "rejoined": 0, "recovered": 0}
        self.tracker = None
        if noise_of(instance) is not None:
            verdict, self.answer, self.tracker = decide_noisy(instance, self.stochastic)
            return verdict
        decision = decide(instance, self.speed)
        self.answer, self.flight = decision.answer, decision.flight
        return decision.verdict

    def act(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, float)
        if self.tracker is not None:
            return self.tracker.act(x)
        flight = self.flight
        if flight is None:
            return np.zeros(self.instance.n)
        k = self.k
        flight.extend(k + 1)
        if not flight.matches(x, k):
            k = self._resync(x, k)
            flight = self.flight
        if flight.broken_at is not None and k >= flight.broken_at:
            k = self._recover(x)
            flight = self.flight
        if flight.verified <= k:  # never apply an unverified row
            flight.verify(k + 1)
            if flight.broken_at is not None and k >= flight.broken_at:
                k = self._recover(x)
                flight = self.flight
        u = flight.inputs[k]
        self.k = k + 1
        flight.extend(self.k + LOOKAHEAD)
        flight.verify(self.k + LOOKAHEAD, max_chunks=1)
        return u

    def _resync(self, x: np.ndarray, k: int) -> int:
        flight = self.flight
        j = flight.find(x, k)
        if j is not None:
            self.resyncs["found"] += 1
            return j
        if flight.rejoin(x, k):
            self.resyncs["rejoined"] += 1
            return k
        return self._recover(x)

    def _recover(self, x: np.ndarray) -> int:
        """Brake to rest, then fly a new witness from the rest point (or hold there): row 0 of a new flight."""
        self.resyncs["recovered"] += 1
        self.flight = recover(self.instance, x, self.speed)
        return 0
