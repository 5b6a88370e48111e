"""The controller's side of the Dubins-traffic protocol, for controllers written with fmrc.

A controller supplies a driver factory: ``make_driver(instance)`` once per trial, then
``driver.act(t, pose, others) -> (u, omega)`` for its states; ``DubinsClient`` does the rest:
READY/START, receiving the instance, feeding the driver the ego's own odometry (``ego/odom``)
and the other cars the pose tracker reports (within the sensing radius), publishing one command
per odometry message (which lockstep needs), and noticing the end of each trial (an empty
instance).  It reads no organiser-only key (see docs/protocol.md).

The driver acts on the odometry subscription's own thread (``Bus.subscribe_newest``), always on
the newest pose: a driver slower than the period answers the latest state instead of working
through a backlog of stale ones (under lockstep only one state is ever outstanding, so nothing is
skipped there), and no second thread stands between a pose and its answer.  It takes the pose
tracker's newest measurement just before it acts, so every state is answered with the measurements
published before it (the maestro puts them before the state's odometry).  An odometry message of an
ended trial (stamped at or before the stamp its empty instance carries) is never answered, and a
measurement of one never used.  Every wait is bounded: when the maestro stops answering its mode
service for ``give_up_after`` seconds, ``run`` returns.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable
from typing import Protocol

import numpy as np

from ...bus import Bus
from ...client import RunnerClient, ask_start
from ...msgs import ProblemInstanceJSON
from .instance import EGO, ProblemInstance
from .messages import Odometry, TrackedPoses, twist
from .protocol import EGO_ODOM, INSTANCE, MODE, TRACKED, velocity_key
from .runner import Mode

log = logging.getLogger("fmrc.controller")


class Driver(Protocol):
    def act(self, t: float, pose: np.ndarray, others: dict[str, np.ndarray]) -> tuple[float, float]:
        """(u, omega) to hold after the state stamped `t` (s): `pose` is the ego's [x, y, theta],
        `others` the tracker's latest [x, y, theta] of every other car it senses."""


class DubinsClient(RunnerClient):
    def __init__(self, bus: Bus, make_driver: Callable[[ProblemInstance], Driver], give_up_after: float = 5.0):
        super().__init__(bus, MODE, give_up_after)
        self.make_driver = make_driver
        self.commands_sent = 0
        self._lock = threading.Lock()  # the driver, the sensed cars, the trial's bounds
        self._driver: Driver | None = None
        self._others: dict[str, np.ndarray] = {}
        self._ended_ns = -1  # stamp of the last ended trial's last state: older odometry is stale
        self._instance: ProblemInstanceJSON | None = None
        self._got_instance = threading.Event()
        self._fresh_pose = threading.Event()  # an odometry message newer than the last ended trial
        self._pub = bus.publisher(velocity_key(EGO))
        # Zenoh's network thread never needs the GIL (a policy may hold it for long); the driver acts
        # on the odometry's own thread, on the newest pose, after taking the tracker's newest
        # measurement: the maestro puts a state's measurements before its odometry, so they are in
        # their ring by then (`Ring`), and each state is answered with what was published before it
        # (a subscription of their own ran late and left the driver one measurement behind).  Across
        # keys the stamps tell trials apart (``_ended_ns``).
        bus.subscribe(INSTANCE, ProblemInstanceJSON, self._on_instance)
        self._tracked = bus.ring(TRACKED, TrackedPoses)
        bus.subscribe_newest(EGO_ODOM, Odometry, self._on_odom, thread_name="driver")

    # -- messages ---------------------------------------------------------------------
    def _on_instance(self, msg: ProblemInstanceJSON) -> None:
        if msg.problemjson:
            self._instance = msg
            self._got_instance.set()
            return
        with self._lock:  # the trial is over: its state stamps end at msg.stamp
            self._driver, self._others = None, {}
            self._ended_ns = max(self._ended_ns, msg.stamp.to_ns())
        self._trial_over.set()

    def _on_tracked(self, msg: TrackedPoses) -> None:
        if msg.header.stamp.to_ns() <= self._ended_ns:
            return  # a measurement of an ended trial
        others = {n: np.array(p.xytheta()) for n, p in zip(msg.name, msg.pose, strict=True) if n != EGO}
        with self._lock:
            self._others = others

    def _on_odom(self, msg: Odometry) -> None:
        tracked = self._tracked.newest()
        if tracked is not None:
            self._on_tracked(tracked)
        if msg.header.stamp.to_ns() > self._ended_ns:
            self._fresh_pose.set()
        self._act_on_pose(msg)  # (a policy's exception is logged by the bus; the next pose is acted on)

    def _act_on_pose(self, msg: Odometry) -> None:
        with self._lock:
            stamp_ns = msg.header.stamp.to_ns()
            if self._driver is None or stamp_ns <= self._ended_ns:
                return  # between trials, or a state of an ended trial
            u, omega = self._driver.act(stamp_ns / 1e9, np.array(msg.pose.pose.xytheta()), self._others)
            self._pub.put(twist(u, omega))
            self.commands_sent += 1

    # -- trials ---------------------------------------------------------------------
    def run(self, max_trials: int | None = None) -> int:
        """Play trials until `max_trials` have ended or the maestro stops answering; returns the
        number played to their end."""
        while max_trials is None or self.trials_done < max_trials:
            if not self._wait_ready():
                break
            if not self._got_instance.wait(1.0):
                latched = self.bus.get_latched(INSTANCE, ProblemInstanceJSON)
                if latched is None or not latched.problemjson:
                    continue
                self._instance = latched
            offered = self._instance
            instance = ProblemInstance.from_dict(json.loads(offered.problemjson))
            driver = self.make_driver(instance)
            self._trial_over.clear()
            self._got_instance.clear()  # before START: a short trial's successor may come before its reply
            with self._lock:  # before START: the initial state may overtake START's reply
                self._driver, self._others = driver, {}
            self._fresh_pose.clear()
            # a lost reply: the trial began if its first state comes (the driver in place plays it)
            if not ask_start(lambda: self._mode(Mode.START), self._fresh_pose):
                with self._lock:
                    self._driver = None
                continue
            log.info("trial started: %d goals, %d e-agents", len(instance.goals), len(instance.e_agents))
            if not self._wait_trial_over():
                break
            self.trials_done += 1
        return self.trials_done
