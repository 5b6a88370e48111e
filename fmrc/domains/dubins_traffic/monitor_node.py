"""The monitor's node: `MonitorCore` (``monitor``) on the bus, one core per trial.

It also watches the organiser-only ground truth keys that no organiser node subscribes to (every
e-agent's ``<car>/odom``): when a subscriber comes to match one during a trial, the report's
``ground_truth_subscribers`` says which key, when (the trial's simulated time, s after its first
state) and which non-organiser nodes were alive then.  Zenoh tells whether a subscriber matches, not
whose it is, so those nodes are the suspects, not a proof.  ``gazebo/model_states`` is watched too
when the maestro runs the monitor, the tracker and the e-agents itself (`fmrc run`'s defaults: no
organiser node subscribes to it then); otherwise they subscribe to it themselves, a controller
reading it cannot be told apart and is not recorded (access control is what keeps it out).
"""

from __future__ import annotations

import json
import logging
import threading
import time

import msgspec
import numpy as np

from ...bus import Bus, Speaker, SubscriberWatch
from ...msgs import LabelStamped, ProblemInstanceJSON, Time
from .instance import ProblemInstance
from .messages import ModelStates
from .monitor import MonitorCore
from .protocol import INFRACTIONS, LABELS, MODEL_STATES, REPORT, follow_trials, ground_truth_keys

# node names of the organiser's own nodes (fmrc_* are the command line's probes)
ORGANISER_NODES = ("dubins_traffic_", "dubins_eagent", "fmrc_")

log = logging.getLogger("fmrc.dubins_traffic.monitor")

FINISH_WAIT = 2.0  # s to wait for a trial's last state after its end was announced


class _Finishing:
    """A trial whose end was announced (its last state is stamped ``end_ns``), not yet reported."""

    def __init__(self, core: MonitorCore, stamp: Time | None, end_ns: int, ground_truth: list[dict]) -> None:
        self.core, self.stamp, self.end_ns, self.ground_truth = core, stamp, end_ns, ground_truth
        self.deadline = time.monotonic() + FINISH_WAIT


class MonitorNode:
    """Labels every state on `loutput`, streams infractions, and reports each trial when it ends."""

    def __init__(self, bus: Bus, speaker: Speaker | None = None, watch_states: bool = False) -> None:
        """``speaker``: the monitor hosted by the maestro (``--monitor maestro``), which publishes as
        the monitor's identity (`speaker`, with its liveliness token) and hands it every instance and
        state it publishes itself (`_on_instance`, `_on_states`, in its order); None: its own node,
        following the trials on the bus.  ``watch_states``: watch ``gazebo/model_states`` as well
        (the maestro says so when no organiser node subscribes to it: every helper in its process)."""
        self.bus = bus
        self._lock = threading.Lock()
        self._core: MonitorCore | None = None
        self._stamp: Time | None = None
        self._finishing: list[_Finishing] = []  # ended trials whose last state has not been seen yet
        self.reports = 0
        out = speaker if speaker is not None else bus
        self._labels = out.publisher(LABELS, latched=True)
        self._infractions = out.publisher(INFRACTIONS)
        self._report = out.publisher(REPORT)
        self._watches: dict[str, SubscriberWatch] = {}
        self._alive: set[str] = set()
        self._ground_truth: list[dict] = []  # of the trial in play
        self._watch_states = watch_states
        bus.watch_nodes(self._on_node)
        if speaker is None:
            follow_trials(bus, self._on_instance, self._on_states)

    def _on_node(self, node: str, alive: bool) -> None:
        with self._lock:
            (self._alive.add if alive else self._alive.discard)(node)

    def _watch_ground_truth(self, cars: list[str]) -> None:
        """Watch every e-agent's odometry key of this trial, and the state when no organiser node reads it."""
        keys = [k for k in ground_truth_keys(cars) if k != MODEL_STATES or self._watch_states]
        for key in keys:
            if key not in self._watches:
                self._watches[key] = self.bus.watch_subscribers(key, lambda on, key=key: self._on_match(key, on))
        for key in keys:
            if self._watches[key].matching:  # subscribed before this trial began
                self._on_match(key, True)

    def _on_match(self, key: str, matching: bool) -> None:
        if matching:
            with self._lock:
                self._note_subscriber(key)

    def _note_subscriber(self, key: str) -> None:
        core = self._core
        if core is None or any(g["key"] == key for g in self._ground_truth):
            return
        at = 0.0 if core._first_ns is None or core._last_ns is None else (core._last_ns - core._first_ns) / 1e9
        suspects = sorted(n for n in self._alive if not n.startswith(tuple(self.bus.key(p) for p in ORGANISER_NODES)))
        self._ground_truth.append({"key": key, "time_s": at, "non_organiser_nodes_alive": suspects})
        log.warning("a subscriber reads the organiser-only key %s (non-organiser nodes alive: %s)",
                    key, ", ".join(suspects) or "none")

    def _on_instance(self, msg: ProblemInstanceJSON) -> None:
        with self._lock:
            if not msg.problemjson:
                if self._core is not None:
                    # the trial ends with the state stamped like this message; it may still be on its
                    # way, behind states of this trial (a monitor slower than lockstep lags behind,
                    # and more than one trial may be finishing at once)
                    ending = _Finishing(self._core, self._stamp, msg.stamp.to_ns(), self._ground_truth)
                    self._core = None
                    if ending.core._last_ns is not None and ending.core._last_ns >= ending.end_ns:
                        self._finish(ending)
                    else:
                        self._finishing.append(ending)
                return
            self._core = MonitorCore(ProblemInstance.from_dict(json.loads(msg.problemjson)))
            self._stamp = msg.stamp
            self._ground_truth = []
            cars = self._core.cars
        self._watch_ground_truth(cars)  # outside the lock: a matching callback takes it

    def _finish(self, ending: _Finishing) -> None:
        if ending in self._finishing:
            self._finishing.remove(ending)
        if ending.core.steps:
            report = msgspec.structs.replace(ending.core.report(ending.stamp),
                                             ground_truth_subscribers=ending.ground_truth)
            self._report.put(report)
            self.reports += 1

    def _on_states(self, msg: ModelStates) -> None:
        with self._lock:
            stamp_ns = msg.header.stamp.to_ns()
            # a state belongs to the oldest finishing trial whose end it does not pass
            ending = next((f for f in self._finishing if stamp_ns <= f.end_ns), None)
            core = ending.core if ending is not None else self._core
            if core is None:
                return
            poses = np.array(msg.rows())
            speeds = np.array([t.linear.x for t in msg.twist])
            labels, new = core.observe(stamp_ns, list(msg.name), poses, speeds)
            # every state's labels, for whoever listens (no bundled controller does): put only then
            self._labels.put_if_heard(LabelStamped(msg.header, labels))
            for f in new:
                self._infractions.put(f)
            if ending is not None:
                ending.deadline = time.monotonic() + FINISH_WAIT  # its states still come: wait on
                if stamp_ns >= ending.end_ns:
                    self._finish(ending)

    def tick(self) -> None:
        """Report a finishing trial whose last state never came (called periodically)."""
        with self._lock:
            for ending in [f for f in self._finishing if time.monotonic() > f.deadline]:
                log.warning("the last state of a trial never arrived; reporting without it")
                self._finish(ending)
