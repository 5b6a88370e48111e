"""Python SDK for cart-clearing controllers: the bus side of playing trials, for any planner.

``play(bus, trials, make_planner)`` follows the station's instances, sends START for each, feeds the
planner what the station publishes (objects, cart status, the partner's cells, bin signals) and
answers every ``joint_states`` message with one joint command (lockstep-safe), calling the grasp,
release, ready and done services when the planner asks for them.  The reference controller and the
test suite's scripted controller are two planners on this one loop.
"""

from __future__ import annotations

import json
import queue
import threading
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from ...msgs import Mode, ModeReply, ModeRequest, ProblemInstanceJSON
from . import protocol as P
from .instance import ProblemInstance
from .messages import (
    BinSignal,
    CartObjects,
    CartStatus,
    CellOccupancy,
    Empty,
    Float64MultiArray,
    JointState,
    TriggerReply,
)


class Planner(Protocol):
    status: CartStatus | None
    occupancy: CellOccupancy | None
    signals: dict[str, str]  # object -> the bin signalled for it
    plan: Any  # a non-empty plan after a reply: act again on the same state

    def perceive(self, objects: CartObjects) -> None: ...

    def act(self, q: np.ndarray) -> tuple[Any, str | None]:
        """The joint target to command after joint positions ``q``, and a service to call or None."""

    def replied(self, service: str, reply: TriggerReply, q: np.ndarray) -> None: ...

    def close(self) -> None: ...


def play(bus: Any, trials: int | None, make_planner: Callable[[ProblemInstance], Planner]) -> int:
    """Play trials on ``bus`` (an ``fmrc.bus.Bus``) with a planner made for each instance; returns
    the number played."""
    inbox: queue.Queue = queue.Queue()
    lock = threading.Lock()
    latest: dict[str, object] = {}

    def keep(name):
        def on(msg):
            with lock:
                latest[name] = msg
        return on

    signals: list[BinSignal] = []

    def on_signal(msg: BinSignal) -> None:
        with lock:
            signals.append(msg)

    bus.subscribe(P.INSTANCE, ProblemInstanceJSON, lambda m: inbox.put(("instance", m)))
    bus.subscribe(P.JOINT_STATES, JointState, lambda m: inbox.put(("state", m)))
    bus.subscribe(P.OBJECTS, CartObjects, keep("objects"))
    bus.subscribe(P.STATUS, CartStatus, keep("status"))
    bus.subscribe(P.CELLS, CellOccupancy, keep("cells"))
    bus.subscribe(P.BIN_SIGNAL, BinSignal, on_signal)
    commands = bus.publisher(P.COMMANDS)
    services = {"grasp": P.GRASP, "release": P.RELEASE, "ready": P.READY, "done": P.DONE}
    latched = bus.get_latched(P.INSTANCE, ProblemInstanceJSON, timeout=2.0)
    if latched is not None:
        inbox.put(("instance", latched))
    played, planner, stamp = 0, None, None
    seen_objects = None
    while trials is None or played < trials:
        kind, msg = inbox.get()
        if kind == "instance":
            if not msg.problemjson:
                if planner is not None:
                    planner.close()
                    planner, played = None, played + 1
                continue
            if msg.stamp == stamp:
                continue
            stamp = msg.stamp
            with lock:
                latest.clear()
                signals.clear()
            planner = make_planner(ProblemInstance.from_json(json.loads(msg.problemjson)))
            seen_objects = None
            bus.call(P.MODE, ModeRequest(Mode.START), ModeReply, timeout=5.0)
            continue
        if planner is None:
            continue
        with lock:
            objects = latest.get("objects")
            planner.status = latest.get("status", planner.status)  # type: ignore[assignment]
            planner.occupancy = latest.get("cells", planner.occupancy)  # type: ignore[assignment]
            for s in signals:
                planner.signals[s.object] = s.bin
            signals.clear()
        if objects is not None and objects is not seen_objects:
            seen_objects = objects
            planner.perceive(objects)  # type: ignore[arg-type]
        q = np.array(msg.position)
        target, service = planner.act(q)
        if service is not None:
            try:
                reply = bus.call(services[service], Empty(), TriggerReply, timeout=5.0)
            except Exception as exc:  # noqa: BLE001 - a refused call is a failed one
                reply = TriggerReply(False, str(exc))
            planner.replied(service, reply, q)
            target, _ = planner.act(q) if planner.plan else (target, None)
        commands.put(Float64MultiArray([float(v) for v in target]))
    return played
