"""The controller's side of the cart-clearing protocol, for controllers written with fmrc.

A controller supplies a policy per trial (``make_policy(instance)``, see ``CartPolicy``);
``CartClient`` does the rest: the instance (latched for a controller that joins late), START (a
lost reply: the trial's first state tells, else START again), one command per ``joint_states``
message (what lockstep needs), with what came since the previous state handed to the policy
first (the newest perception, cart status and partner cells, every bin signal), the station's
services (a refused or unanswered call is a failed one), the trial's end (an empty instance), and
a runner that died (the client returns instead of waiting for ever).

Each key is handled on a thread of its own (Zenoh's handoff: a policy that holds the GIL for long
never stalls Zenoh's network thread, whose link would then be dropped after its 1 s lease), so
the order across keys is not the runner's: stamps tell the trials apart instead.  The empty
instance that ends a trial carries the stamp of its last state, and every later trial's messages
are stamped after it; a state or a station message stamped no later than that belongs to an
ended trial and never reaches the next trial's policy.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ...bus import Bus, BusError
from ...client import FIRST_CONTACT_S, RunnerClient
from ...msgs import Mode, ProblemInstanceJSON
from . import protocol as P
from .instance import ProblemInstance
from .messages import BinSignal, CartObjects, CartStatus, CellOccupancy, Empty, Float64MultiArray, JointState, TriggerReply

log = logging.getLogger("fmrc.controller")

SERVICES = {"grasp": P.GRASP, "release": P.RELEASE, "ready": P.READY, "done": P.DONE}
SERVICE_TIMEOUT_S = 5.0
START_RETRY_S = 5.0  # START's reply lost and no state for this long: the trial did not begin, ask again
IDLE_PING_S = 1.0  # nothing from the runner for this long: ask it READY (side-effect free) to see it lives


@dataclass
class Observation:
    """What came since the previous state: the newest of each kind, and every bin signal."""

    objects: CartObjects | None = None  # the newest perception of this trial (None: none yet)
    new_objects: bool = False  # ``objects`` came since the previous state
    status: CartStatus | None = None
    cells: CellOccupancy | None = None  # the partner's latest lit cells and body
    signals: list[BinSignal] = field(default_factory=list)

    def bins(self) -> dict[str, str]:
        """The signalled bin of each object signalled since the previous state."""
        return {s.object: s.bin for s in self.signals}


class Perception:
    """The newest perception, status and partner cells and the bin signals not yet taken, filled
    from subscription callbacks (any thread), taken once per state."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._objects: CartObjects | None = None
        self._taken_objects: CartObjects | None = None
        self._status: CartStatus | None = None
        self._cells: CellOccupancy | None = None
        self._signals: list[BinSignal] = []

    def on_objects(self, msg: CartObjects) -> None:
        with self._lock:
            self._objects = msg

    def on_status(self, msg: CartStatus) -> None:
        with self._lock:
            self._status = msg

    def on_cells(self, msg: CellOccupancy) -> None:
        with self._lock:
            self._cells = msg

    def on_signal(self, msg: BinSignal) -> None:
        with self._lock:
            self._signals.append(msg)

    def clear(self) -> None:
        """A new trial: nothing of the previous one is kept."""
        with self._lock:
            self._objects = self._taken_objects = self._status = self._cells = None
            self._signals = []

    def take(self) -> Observation:
        with self._lock:
            obs = Observation(self._objects, self._objects is not self._taken_objects, self._status, self._cells,
                              self._signals)
            self._taken_objects, self._signals = self._objects, []
            return obs


class CartPolicy(Protocol):
    """A trial's policy (``make_policy(instance)`` makes one per trial)."""

    def observe(self, obs: Observation) -> None:
        """What came since the previous state (called before each ``act``)."""

    def act(self, q: np.ndarray) -> tuple[np.ndarray, str | None]:
        """The joint target answering the state ``q``, and the service to call (grasp, release,
        ready, done) or None."""

    def replied(self, service: str, reply: TriggerReply, q: np.ndarray) -> np.ndarray | None:
        """The service's reply (a refused or unanswered call: success False); a revised target for
        this state, or None to keep the one ``act`` gave."""

    def close(self) -> None:
        """The trial is over."""


def answer_state(policy: CartPolicy, q: np.ndarray, obs: Observation,
                 call: Callable[[str], TriggerReply]) -> np.ndarray:
    """One state's answer: the policy observes, acts, has its service called and may revise."""
    policy.observe(obs)
    target, service = policy.act(q)
    if service is not None:
        revised = policy.replied(service, call(service), q)
        if revised is not None:
            target = revised
    return target


class CartClient(RunnerClient):
    def __init__(self, bus: Bus, make_policy: Callable[[ProblemInstance], CartPolicy], give_up_after: float = 5.0):
        super().__init__(bus, P.MODE, give_up_after)
        self.make_policy = make_policy
        self.perception = Perception()
        self._inbox: queue.Queue[tuple[str, object]] = queue.Queue()
        self._commands = bus.publisher(P.COMMANDS)
        self._ended_ns = -1  # the last state's stamp of the latest ended trial
        p = self.perception
        bus.subscribe(P.INSTANCE, ProblemInstanceJSON, lambda m: self._inbox.put(("instance", m)))
        bus.subscribe(P.JOINT_STATES, JointState, lambda m: self._inbox.put(("state", m)))
        for key, type_, keep in ((P.OBJECTS, CartObjects, p.on_objects), (P.STATUS, CartStatus, p.on_status),
                                 (P.CELLS, CellOccupancy, p.on_cells), (P.BIN_SIGNAL, BinSignal, p.on_signal)):
            bus.subscribe(key, type_, self._of_a_live_trial(keep))

    def _of_a_live_trial(self, keep: Callable) -> Callable:
        def on(msg) -> None:
            if msg.header.stamp.to_ns() > self._ended_ns:
                keep(msg)
        return on

    def call(self, service: str) -> TriggerReply:
        """A station service; a refused or unanswered call is a failed one (its reason the message)."""
        try:
            return self.bus.call(SERVICES[service], Empty(), TriggerReply, timeout=SERVICE_TIMEOUT_S)
        except Exception as exc:  # noqa: BLE001 - no answer, a refusal or an undecodable reply: it failed
            return TriggerReply(False, str(exc))

    def _ask_start(self, stamp: object) -> None:
        try:
            self._mode(Mode.START, timeout=SERVICE_TIMEOUT_S)
        except BusError as exc:
            # lost or late (a loaded machine): the trial began if a state comes; else ask again
            log.warning("START got no answer (%s); waiting for the trial's first state", exc)
            threading.Timer(START_RETRY_S, self._inbox.put, (("check_start", stamp),)).start()

    def _runner_answers(self) -> bool:
        try:
            self._mode(Mode.READY)  # side-effect free: the answer itself says the runner lives
            return True
        except BusError:
            return False

    def run(self, max_trials: int | None = None) -> int:
        """Play trials until ``max_trials`` have ended or the runner stops answering; returns the
        number played to their end."""
        latched = self.bus.get_latched(P.INSTANCE, ProblemInstanceJSON, timeout=2.0)
        if latched is not None:
            self._inbox.put(("instance", latched))
        policy: CartPolicy | None = None
        stamp, began = None, False
        heard, ever_heard = time.monotonic(), latched is not None
        while max_trials is None or self.trials_done < max_trials:
            try:
                kind, msg = self._inbox.get(timeout=IDLE_PING_S)
            except queue.Empty:
                if self._runner_answers():
                    heard, ever_heard = time.monotonic(), True
                elif time.monotonic() - heard > (self.give_up_after if ever_heard else FIRST_CONTACT_S):
                    log.info("the runner is gone; stopping")
                    break
                continue
            if kind == "check_start":  # our own timer, not a sign of the runner's life
                if policy is not None and msg == stamp and not began:
                    log.warning("no state came: asking START again")
                    self._ask_start(stamp)
                continue
            heard, ever_heard = time.monotonic(), True
            if kind == "instance":
                assert isinstance(msg, ProblemInstanceJSON)
                if not msg.problemjson:  # the trial is over; its last state is stamped msg.stamp
                    self._ended_ns = max(self._ended_ns, msg.stamp.to_ns())
                    if policy is not None:
                        policy.close()
                        policy, self.trials_done = None, self.trials_done + 1
                    continue
                if msg.stamp == stamp:  # the latched copy and the published one
                    continue
                if policy is not None:  # a trial we never saw end (a restart by the organiser)
                    policy.close()
                stamp, began = msg.stamp, False
                self.perception.clear()  # before START: nothing of this trial can have come yet
                policy = self.make_policy(ProblemInstance.from_json(json.loads(msg.problemjson)))
                self._ask_start(stamp)
                continue
            if policy is None:
                continue  # between trials
            assert isinstance(msg, JointState)
            if msg.header.stamp.to_ns() <= self._ended_ns:
                continue  # a state of an ended trial, handled after the trial's end
            began = True  # a state came: START was taken
            q = np.array(msg.position)
            target = answer_state(policy, q, self.perception.take(), self.call)
            self._commands.put(Float64MultiArray([float(v) for v in target]))
        if policy is not None:
            policy.close()
        return self.trials_done
