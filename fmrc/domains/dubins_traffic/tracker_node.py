"""The pose tracker's node: `TrackerCore` (``tracker``) on the bus, seeded per trial by its instance."""

from __future__ import annotations

import json
import logging
import threading
import zlib

import numpy as np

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
                radius = json.loads(msg.problemjson).get("sensing_radius", 3.0)
                self._core = TrackerCore(float(radius), self.config, zlib.crc32(msg.problemjson.encode()))

    def _on_states(self, msg: ModelStates) -> None:
        with self._lock:
            if self._core is None:
                return
            poses = np.array([p.xytheta() for p in msg.pose])
            for out in self._core.observe(msg.header.stamp.to_ns(), list(msg.name), poses):
                self._pub.put(out)
