"""The monitor's node: `MonitorCore` (``monitor``) on the bus, one core per trial."""

from __future__ import annotations

import json
import logging
import threading
import time

import numpy as np

from ...bus import Bus
from ...msgs import LabelStamped, ProblemInstanceJSON, Time
from .instance import ProblemInstance
from .messages import ModelStates
from .monitor import MonitorCore
from .protocol import INFRACTIONS, LABELS, REPORT, follow_trials

log = logging.getLogger("fmrc.dubins_traffic.monitor")

FINISH_WAIT = 2.0  # s to wait for a trial's last state after its end was announced


class MonitorNode:
    """Labels every state on `loutput`, streams infractions, and reports each trial when it ends."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self._lock = threading.Lock()
        self._core: MonitorCore | None = None
        self._stamp: Time | None = None
        self._finishing: tuple[MonitorCore, Time, int, float] | None = None
        self.reports = 0
        self._labels = bus.publisher(LABELS, latched=True)
        self._infractions = bus.publisher(INFRACTIONS)
        self._report = bus.publisher(REPORT)
        follow_trials(bus, self._on_instance, self._on_states)

    def _on_instance(self, msg: ProblemInstanceJSON) -> None:
        with self._lock:
            if not msg.problemjson:
                if self._core is not None:
                    # the trial ends with the state stamped like this message; it may still be on its way
                    self._finishing = (self._core, self._stamp, msg.stamp.to_ns(), time.monotonic() + FINISH_WAIT)
                    self._core = None
                    if self._finishing[0]._last_ns is not None and self._finishing[0]._last_ns >= msg.stamp.to_ns():
                        self._finish()
                return
            self._core = MonitorCore(ProblemInstance.from_dict(json.loads(msg.problemjson)))
            self._stamp = msg.stamp

    def _finish(self) -> None:
        core, stamp, _, _ = self._finishing
        self._finishing = None
        if core.steps:
            self._report.put(core.report(stamp))
            self.reports += 1

    def _on_states(self, msg: ModelStates) -> None:
        with self._lock:
            stamp_ns = msg.header.stamp.to_ns()
            late = self._finishing is not None and stamp_ns <= self._finishing[2]
            core = self._finishing[0] if late else self._core
            if core is None:
                return
            poses = np.array([p.xytheta() for p in msg.pose])
            speeds = np.array([t.linear.x for t in msg.twist])
            labels, new = core.observe(stamp_ns, list(msg.name), poses, speeds)
            self._labels.put(LabelStamped(msg.header, labels))
            for f in new:
                self._infractions.put(f)
            if late and stamp_ns >= self._finishing[2]:
                self._finish()

    def tick(self) -> None:
        """Report a finishing trial whose last state never came (called periodically)."""
        with self._lock:
            if self._finishing is not None and time.monotonic() > self._finishing[3]:
                log.warning("the last state of a trial never arrived; reporting without it")
                self._finish()
