"""The controller's side of the protocol, for controllers written with fmrc.

A controller supplies a policy (decide once per trial, then one input per
state); ``ChainsClient`` does the rest: READY/START, receiving the instance,
answering every state with an input stamped like that state (which lockstep
mode needs), and noticing the end of each trial (an empty state).

The policy acts on its own thread, always on the newest state: a policy slower
than the period answers the latest state instead of working through a backlog of
stale ones, and the end of a trial is seen the moment it arrives (under lockstep
only one state is ever outstanding, so nothing is skipped there).
"""

from __future__ import annotations

import logging
import threading
from typing import Protocol

import numpy as np

from ...bus import Bus
from ...client import Newest, RunnerClient, act_on_newest, ask_start
from ...msgs import Header, ProblemInstanceJSON
from .instance import ProblemInstance
from .messages import Vector, VectorStamped
from .protocol import INPUT, INSTANCE, MODE, STATE
from .runner import Mode

log = logging.getLogger("fmrc.controller")


class Policy(Protocol):
    def decide(self, instance: ProblemInstance) -> bool | None:
        """True: realizable (inputs follow); False: declare unrealizable; None: abstain (no
        decision is sent, no input is asked for; the trial runs out its duration)."""

    def act(self, x: np.ndarray) -> np.ndarray:
        """The input to hold over the next period, given the state just published."""


class ChainsClient(RunnerClient):
    def __init__(self, bus: Bus, policy: Policy, give_up_after: float = 5.0):
        super().__init__(bus, MODE, give_up_after)
        self.policy = policy
        self._instance: ProblemInstanceJSON | None = None
        self._got_instance = threading.Event()
        self._lock = threading.Lock()
        self._deciding = True
        self._decided_ns = -1  # the stamp the decision answered (the initial state's): never answered again
        self._input = bus.publisher(INPUT)
        self._states: Newest[VectorStamped] = Newest()  # the newest state not yet acted on
        act_on_newest(self._states, self._act_on_state, "policy")
        # one thread per key (Zenoh's own handoff): a policy that holds the GIL for a while never stalls
        # Zenoh's network thread (its link would be dropped after the 1 s lease); no order across the
        # two keys is needed: the instance comes only after START, which follows the previous end
        bus.subscribe(INSTANCE, ProblemInstanceJSON, self._on_instance)
        bus.subscribe(STATE, VectorStamped, self._on_state)

    def _on_instance(self, msg: ProblemInstanceJSON) -> None:
        self._instance = msg
        self._got_instance.set()

    def _on_state(self, msg: VectorStamped) -> None:
        if not msg.v.point:  # the trial is over (possibly before we decided)
            self._states.clear()
            with self._lock:  # waits for an act on this trial's last state to end
                self._deciding = True
            # only then: the next trial's decide() must never run beside an act of this one
            # (a slow act's recovery could replace the plan decide() just made)
            self._trial_over.set()
            return
        self._states.put(msg)

    def _act_on_state(self, msg: VectorStamped) -> None:
        with self._lock:
            if self._deciding or self._trial_over.is_set() or msg.header.stamp.to_ns() <= self._decided_ns:
                # the initial state (the decision answers it, even when the state itself comes only
                # after the decision, as it can on a loaded bus), or a state of an ended trial
                return
            u = self.policy.act(np.asarray(msg.v.point))
            self._input.put(VectorStamped(Header(msg.header.stamp), Vector(np.asarray(u, dtype=float).tolist())))

    def run(self, max_trials: int | None = None) -> int:
        """Play trials until the runner stops answering; returns the number played."""
        while max_trials is None or self.trials_done < max_trials:
            if not self._wait_ready():
                break
            self._got_instance.clear()
            self._trial_over.clear()
            if not ask_start(lambda: self._mode(Mode.START), self._got_instance):  # the instance: it began
                continue
            if not self._got_instance.wait(5.0):
                latched = self.bus.get_latched(INSTANCE, ProblemInstanceJSON)
                if latched is None:
                    log.warning("START accepted but no problem instance arrived")
                    continue
                self._instance = latched
            instance = ProblemInstance.from_json(self._instance.problemjson)
            stamp = self._instance.stamp
            realizable = self.policy.decide(instance)
            with self._lock:
                if realizable:
                    u = self.policy.act(instance.Xinit.copy())
                    self._decided_ns = stamp.to_ns()
                    self._deciding = False
                    self._input.put(VectorStamped(Header(stamp), Vector(np.asarray(u, dtype=float).tolist())))
                elif realizable is not None:
                    self._input.put(VectorStamped(Header(stamp), Vector([])))
            # after "unrealizable" too: the runner ends the trial at once, and its end (an empty state)
            # must be taken before the next START; one arriving after it would end the next trial
            if not self._wait_trial_over():
                break
            self.trials_done += 1
        return self.trials_done
