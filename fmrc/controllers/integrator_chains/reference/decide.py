"""Deciding: the decision is the oracle's, never a guess.  Unrealizable (a checkable reason):
declare unrealizable.  Realizable (a re-checked witness): declare realizable only once a plan
along the witness has passed the exact check, else abstain.  Unknown: abstain, i.e. send no
decision at all (see the package's docstring for why that is the only safe choice).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

from fmrc.domains.integrator_chains.instance import ProblemInstance
from fmrc.domains.integrator_chains.oracle import Answer, Realizable, Unrealizable
from fmrc.domains.integrator_chains.oracle import decide as oracle_decide

from .fly import Flight
from .plan import plan_flight, route

log = logging.getLogger("fmrc.controller.reference")


@dataclass
class Decision:
    verdict: bool | None  # True: realizable, False: unrealizable, None: abstain
    answer: Answer  # the oracle's
    flight: Flight | None  # the verified plan, when realizable


def decide(instance: ProblemInstance, speed: float) -> Decision:
    """The oracle's answer turned into a verdict, with the plan to fly when it is True."""
    started = time.perf_counter()
    answer = oracle_decide(instance)
    if isinstance(answer, Unrealizable):
        log.info("declaring unrealizable: %s (%s)", answer.reason.kind, answer.reason.detail)
        return Decision(False, answer, None)
    if not isinstance(answer, Realizable):
        log.info("abstaining: the oracle cannot tell (%s)", answer.why)
        return Decision(None, answer, None)
    flight = plan_flight(instance, route(instance, answer.witness, speed), speed, started)
    if flight is None:
        log.warning("abstaining: realizable, but no plan passed the exact check")
        return Decision(None, answer, None)
    log.info("declaring realizable (%s), %d waypoints", answer.method, len(answer.witness.waypoints))
    return Decision(True, answer, flight)
