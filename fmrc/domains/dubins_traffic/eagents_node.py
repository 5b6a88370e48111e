"""The e-agents' node: `EAgent` policies (``eagents``) on the bus, one trial at a time.

One node hosts either one named e-agent (``fmrc node dubins-eagent NAME``, a process per e-agent)
or every e-agent of each trial (``fmrc node dubins-eagents``, ``--eagents hosted`` of ``fmrc run``): it
decodes each state once and answers it with one message carrying every hosted e-agent's command
(``dubins_traffic_eagents/commands``, organiser-only), which the maestro takes command by command
as if each had come on its car's velocity key (same rejections, records and owners); a node of
one e-agent answers on that car's velocity key.  The ego's controller sees neither.  Hosting them
all and batching their answers is what makes lockstep with many cars fast (every process decoding
every state, and a message, a wake-up and a lock per car, were the cost, not the policies).
``EAgentHost`` is the pure part (an instance's e-agents, a state in, their commands out), which the
maestro also plays itself (``--eagents maestro``, the default: no process, no message at all).
"""

from __future__ import annotations

import json
import logging
import threading

import numpy as np

from ...bus import Bus, Publisher
from ...msgs import ProblemInstanceJSON
from .eagents import EAgent, act_all, agent_seed
from .instance import ProblemInstance
from .lanes import LaneGeometry
from .messages import EAgentCommands, ModelStates, Twist, twist
from .paths import StandingTracker
from .policy_kernels import RoutePack
from .protocol import EAGENT_COMMANDS, follow_trials, velocity_key
from .right_of_way import AllWayStop

log = logging.getLogger("fmrc.dubins_traffic.eagent")


class EAgentHost:
    """The e-agents of one trial (every e-agent of its instance, or only `name`), pure: built from
    the instance's JSON as published, each state answered with every hosted e-agent's command.
    The e-agents' node and the maestro (``--eagents maestro``) both play them through this."""

    def __init__(self, problemjson: str, name: str | None = None, compiled: bool = True) -> None:
        """``compiled``: with the policies' compiled part where numba is there (`policy_kernels`);
        False: numpy's path throughout (the same commands, what the tests compare it with)."""
        inst = ProblemInstance.from_dict(json.loads(problemjson))
        # one geometry and one all-way-stop core for all: they see the same states
        geometry = LaneGeometry(inst.rnd, inst.vehicle.width)
        stops = AllWayStop(geometry, inst.vehicle.length) if inst.all_way_stop else None
        self.agents: list[EAgent] = []
        self._standing = StandingTracker(compiled)  # one for all: who stands still depends on the states only
        self._routes = RoutePack()  # their routes as the compiled policies read them, kept between states
        self._compiled = compiled
        for spec in inst.e_agents:
            if name is not None and spec.name != name:
                continue
            try:
                self.agents.append(EAgent(spec.name, inst, spec.strategy, spec.params,
                                          agent_seed(spec.name, problemjson), geometry, stops))
            except ValueError as exc:
                log.error("%s cannot play this trial: %s", spec.name, exc)

    def commands(self, msg: ModelStates) -> tuple[list[str], list[Twist]]:
        """The hosted e-agents in `msg` and their commands answering it (none for a trial's last
        state: an answer could only reach the next trial, where it would be taken for the answer
        to its first state, and every answer would then lag one state behind; the replayed policy
        does not see it either)."""
        names, commands = self.planar(msg)
        return names, [twist(*c) for c in commands]

    def planar(self, msg: ModelStates) -> tuple[list[str], list[tuple[float, float]]]:
        """`commands`, each as its (u, omega) (the maestro's own e-agents: no message objects)."""
        agents = [a for a in self.agents if a.name in msg.name] if not msg.last else []
        if not agents:
            return [], []
        poses = np.array(msg.rows())
        t = msg.header.stamp.to_seconds()
        return [a.name for a in agents], act_all(agents, t, msg.name, poses, self._standing, self._routes,
                                                 self._compiled)


class EAgentNode:
    """Plays e-agent `name` in every trial whose instance lists it (`name` None: every e-agent
    of every trial); idles otherwise."""

    def __init__(self, bus: Bus, name: str | None) -> None:
        self.bus, self.name = bus, name
        self._lock = threading.Lock()
        self._host: EAgentHost | None = None
        self._instance_key: tuple[int, int, bool] | None = None
        self._newest_ns = -1  # stamp of the newest non-empty instance played
        # one e-agent: its car's velocity key; hosted: every command of a state in one message
        self._pub: Publisher = bus.publisher(velocity_key(name) if name is not None else EAGENT_COMMANDS)
        self.trials = 0
        follow_trials(bus, self._on_instance, self._on_states)

    def _on_instance(self, msg: ProblemInstanceJSON) -> None:
        with self._lock:
            key = (msg.stamp.sec, msg.stamp.nanosec, bool(msg.problemjson))
            if key == self._instance_key:
                return  # a repeat (the latched instance read at start-up, then delivered): keep the agents
            stamp_ns = msg.stamp.to_ns()
            if msg.problemjson and stamp_ns < self._newest_ns:
                # an older trial's instance coming late (the start-up catch-up's reply): never replay it
                log.warning("ignored an instance older than the trial being played")
                return
            self._instance_key = key
            self._host = None
            if not msg.problemjson:
                return
            self._newest_ns = stamp_ns
            # one e-agent alone is as fast in numpy: its process does not import numba
            self._host = EAgentHost(msg.problemjson, self.name, compiled=self.name is None)
            if self._host.agents:
                self.trials += 1

    def _on_states(self, msg: ModelStates) -> None:
        with self._lock:
            if self._host is None:
                return
            names, commands = self._host.commands(msg)
        if not names:
            return
        if self.name is not None:
            self._pub.put(commands[0])
        else:
            self._pub.put(EAgentCommands(msg.header, names, commands))
