"""The pose tracker's node: `TrackerCore` (``tracker``) on the bus, seeded per trial by its instance."""

from __future__ import annotations

import logging
import threading

from ...bus import Bus
from ...msgs import ProblemInstanceJSON
from .messages import ModelStates
from .protocol import TRACKED, follow_trials
from .tracker import TrackerConfig, TrackerCore

log = logging.getLogger("fmrc.dubins_traffic.tracker")


class TrackerNode:
    """Publishes the pose tracker's measurements in every trial (one `TrackerCore` a trial, seeded by its instance)."""

    def __init__(self, bus: Bus, config: TrackerConfig) -> None:
        self.bus, self.config = bus, config
        self._lock = threading.Lock()
        self._core: TrackerCore | None = None
        self._pub = bus.publisher(TRACKED)
        follow_trials(bus, self._on_instance, self._on_states)

    def _on_instance(self, msg: ProblemInstanceJSON) -> None:
        with self._lock:
            self._core = None
            if msg.problemjson:
                self._core = TrackerCore.for_trial(msg.problemjson, self.config)

    def _on_states(self, msg: ModelStates) -> None:
        with self._lock:
            if self._core is None:
                return
            for out in self._core.observe_states(msg):
                self._pub.put(out)
