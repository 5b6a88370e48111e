"""The node of one e-agent: its `EAgent` policy (``eagents``) on the bus, one trial at a time."""

from __future__ import annotations

import json
import logging
import threading

import numpy as np

from ...bus import Bus
from ...msgs import ProblemInstanceJSON
from .eagents import EAgent, agent_seed
from .instance import ProblemInstance
from .messages import ModelStates, twist
from .protocol import follow_trials, velocity_key

log = logging.getLogger("fmrc.dubins_traffic.eagent")


class EAgentNode:
    """Plays e-agent `name` in every trial whose instance lists it; idles otherwise."""

    def __init__(self, bus: Bus, name: str) -> None:
        self.bus, self.name = bus, name
        self._lock = threading.Lock()
        self._agent: EAgent | None = None
        self._pub = bus.publisher(velocity_key(name))
        self.trials = 0
        follow_trials(bus, self._on_instance, self._on_states)

    def _on_instance(self, msg: ProblemInstanceJSON) -> None:
        with self._lock:
            self._agent = None
            if not msg.problemjson:
                return
            inst = ProblemInstance.from_dict(json.loads(msg.problemjson))
            spec = next((a for a in inst.e_agents if a.name == self.name), None)
            if spec is None:
                return
            try:
                self._agent = EAgent(self.name, inst, spec.strategy, spec.params, agent_seed(self.name, msg.problemjson))
                self.trials += 1
            except ValueError as exc:
                log.error("%s cannot play this trial: %s", self.name, exc)

    def _on_states(self, msg: ModelStates) -> None:
        with self._lock:
            agent = self._agent
            if agent is None or self.name not in msg.name:
                return
            poses = np.array([p.xytheta() for p in msg.pose])
            speeds = np.array([tw.linear.x for tw in msg.twist])
            u, omega = agent.act(msg.header.stamp.to_seconds(), msg.name, poses, speeds)
            self._pub.put(twist(u, omega))
