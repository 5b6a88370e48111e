"""Flying under process and sensor noise: a nominal flight of the TIGHTENED instance, tracked by the
tube's feedback on the measured state (fmrc/domains/integrator_chains/robust.py).

Decision: the oracle's robust answer.  Unrealizable: declare it.  Realizable (bounded noise,
proved): among the tubes that fit U, the one leaving the most input to the nominal plan whose
tightened instance the oracle proves realizable and whose plan passes the exact check; declare
realizable.  Gaussian noise (the oracle cannot prove anything surely): ``stochastic="attempt"``
flies the same construction with ±3σ standing in for the bounds and says that the satisfaction
is NOT guaranteed (``Tracker.guarantee``); ``"abstain"`` sends no decision.  Unknown otherwise:
abstain.

Tracking: at the start of every block of M periods the correction c = K·(x̂ − x_nom) is computed
per axis from the measured state x̂ (the estimate the proof uses: the measurement itself, its
error is η) and held over the block; the input sent is the nominal row plus c.  The nominal rows
are verified by the exact checker on the tightened instance before they are applied, and a
chunk that fails sends the NOMINAL motion into recovery (recover.py, noise-free: the tube keeps
tracking the new nominal).  What the proof does not cover is counted, never hidden: inputs
pulled back into U (only possible when the noise exceeds its model), and block starts where the
measured deviation exceeds what the bounds allow (Ē + r_η): the noise broke its declared bounds,
or an input was late.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from fmrc.domains.integrator_chains.instance import ProblemInstance, noise_of
from fmrc.domains.integrator_chains.oracle import Answer, Realizable, Unrealizable, robust_tubes, tightened
from fmrc.domains.integrator_chains.oracle import decide as oracle_decide
from fmrc.domains.integrator_chains.robust import STOCHASTIC_SIGMAS, Tube, is_stochastic, noise_bounds

from .fly import Flight
from .plan import plan_flight, route
from .recover import recover

log = logging.getLogger("fmrc.controller.reference")

NOISY_SPEED = 0.98  # of the tightened U: the corrections have their own share of U already
MAX_TUBES_TRIED = 6  # bounded decision time


class Tracker:
    """The nominal flight and the tube that tracks it; ``act(x̂)`` is the input to send."""

    def __init__(self, instance: ProblemInstance, tight: ProblemInstance, tube: Tube, flight: Flight,
                 guarantee: str, deviation_bound: np.ndarray):
        self.instance, self.tight, self.tube, self.flight = instance, tight, tube, flight
        self.guarantee = guarantee
        self.K = np.asarray(tube.gain)
        self.bound = deviation_bound  # (m, n): |x̂ − x_nom| allowed at block starts
        self.k = 0  # row of the flight
        self.step = 0  # periods since the decision (blocks start at multiples of M)
        self.c = np.zeros(instance.n)
        self.counts = {"clipped_inputs": 0, "bound_exceeded": 0, "recovered": 0}

    def act(self, x: np.ndarray) -> np.ndarray:
        inst, n, m = self.instance, self.instance.n, self.instance.m
        flight = self.flight
        flight.extend(self.k + 1)
        if flight.verified <= self.k:
            flight.verify(self.k + 1)
        if flight.broken_at is not None and self.k >= flight.broken_at:
            self.counts["recovered"] += 1
            self.flight = flight = recover(self.tight, flight.states[self.k], NOISY_SPEED)
            self.k = 0
        if self.step % self.tube.block == 0:
            dev = (np.asarray(x, float) - flight.states[self.k]).reshape(m, n)
            if np.any(np.abs(dev) > self.bound * (1 + 1e-6) + 1e-12):
                if not self.counts["bound_exceeded"]:
                    log.warning("the measured deviation from the nominal motion exceeds what the noise bounds "
                                "allow: the guarantee no longer holds")
                self.counts["bound_exceeded"] += 1
            self.c = self.K @ dev
        u = flight.inputs[self.k] + self.c
        if inst.U is not None and not inst.U.contains(u):
            self.counts["clipped_inputs"] += 1
            u = inst.U.pull_inside(u)
        self.k += 1
        self.step += 1
        flight.extend(self.k + 64)
        flight.verify(self.k + 64, max_chunks=1)
        return u

    @property
    def report(self) -> dict:
        return {"guarantee": self.guarantee, "block": self.tube.block, "margin": self.tube.margin,
                "correction": self.tube.correction, **self.counts}


def decide_noisy(instance: ProblemInstance, stochastic: str = "attempt") -> tuple[bool | None, Answer, Tracker | None]:
    """(verdict, the oracle's answer, the tracker when the verdict is True)."""
    started = time.perf_counter()
    answer = oracle_decide(instance)
    if isinstance(answer, Unrealizable):
        log.info("declaring unrealizable: %s (%s)", answer.reason.kind, answer.reason.detail)
        return False, answer, None
    noise = noise_of(instance)
    if isinstance(answer, Realizable):
        candidates, sigmas = robust_tubes(instance), None
        guarantee = "robust: every admissible noise keeps the output within the tube's margin"
    elif is_stochastic(noise) and stochastic == "attempt":
        candidates, sigmas = robust_tubes(instance, STOCHASTIC_SIGMAS), STOCHASTIC_SIGMAS
        guarantee = (f"NOT guaranteed: Gaussian noise, a ±{STOCHASTIC_SIGMAS:g}σ tube stands in for bounds it "
                     "exceeds with positive probability")
    else:
        log.info("abstaining: the oracle cannot tell (%s)", getattr(answer, "why", ""))
        return None, answer, None
    r_xi, r_eta = noise_bounds(noise, instance.n, instance.m, sigmas)
    # most input left to the nominal plan first (it reaches the goals sooner), the proved tube last
    order = sorted(candidates, key=lambda t: max(t.correction))[:MAX_TUBES_TRIED]
    if isinstance(answer, Realizable) and answer.tube is not None and answer.tube not in order:
        order.append(answer.tube)
    for t in order:
        tight = tightened(instance, t)
        nominal = oracle_decide(tight) if tight is not None else None
        if not isinstance(nominal, Realizable):
            continue
        flight = plan_flight(tight, route(tight, nominal.witness, NOISY_SPEED), NOISY_SPEED, started)
        if flight is None:
            continue
        bound = np.asarray(t.state_error) + r_eta
        log.info("declaring realizable under noise: tube block %d, margin %s, correction %s; %s",
                 t.block, np.round(t.margin, 6).tolist(), np.round(t.correction, 4).tolist(), guarantee)
        return True, answer, Tracker(instance, tight, t, flight, guarantee, bound)
    log.warning("abstaining: no tube left a tightened instance with a verified plan")
    return None, answer, None
