"""Reference controller of Dubins traffic: the bus wiring around the pure driving policy.

The driving (route, lanes, safety, overtaking, right of way) is
`fmrc.controllers.dubins_traffic.driving.DrivingPolicy`; this module only feeds it.
It uses nothing but the public protocol: the instance, `ego/odom` (its own
pose; one command per odometry message, which is what lockstep needs), the
pose tracker's key for other cars, the mode service, and its velocity key.
"""

from __future__ import annotations

import json
import logging
import sys
import threading
import time

import numpy as np

from fmrc.bus import Bus, BusError
from fmrc.controllers.dubins_traffic.driving import DrivingPolicy
from fmrc.domains.dubins_traffic.instance import EGO, ProblemInstance
from fmrc.domains.dubins_traffic.messages import Odometry, TrackedPoses, twist
from fmrc.domains.dubins_traffic.protocol import INSTANCE, MODE, TRACKED, odom_key, velocity_key
from fmrc.domains.dubins_traffic.runner import Mode
from fmrc.launch import controller_main
from fmrc.msgs import ModeReply, ModeRequest, ProblemInstanceJSON

log = logging.getLogger("fmrc.controller.dubins_reference")


class ReferenceController:
    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self._lock = threading.Lock()
        self._policy: DrivingPolicy | None = None
        self._instance: ProblemInstanceJSON | None = None
        self._new_instance = threading.Event()
        self._others: dict[str, np.ndarray] = {}
        self._pub = bus.publisher(velocity_key(EGO))
        self.trials = 0
        bus.subscribe(INSTANCE, ProblemInstanceJSON, self._on_instance)
        bus.subscribe(odom_key(EGO), Odometry, self._on_odom)
        bus.subscribe(TRACKED, TrackedPoses, self._on_tracked)

    def _on_instance(self, msg: ProblemInstanceJSON) -> None:
        with self._lock:
            self._policy = None
            self._others = {}
            if msg.problemjson:
                self._instance = msg
                self._new_instance.set()

    def _on_tracked(self, msg: TrackedPoses) -> None:
        with self._lock:
            self._others = {n: np.array(p.xytheta()) for n, p in zip(msg.name, msg.pose, strict=True) if n != EGO}

    def _on_odom(self, msg: Odometry) -> None:
        with self._lock:
            if self._policy is None:
                return
            pose = np.array(msg.pose.pose.xytheta())
            u, omega = self._policy.act(msg.header.stamp.to_seconds(), pose, self._others)
        self._pub.put(twist(u, omega))

    def _mode(self, mode: Mode) -> bool:
        return self.bus.call(MODE, ModeRequest(int(mode)), ModeReply, timeout=2.0).result

    def run(self, max_trials: int | None = None, give_up_after: float = 10.0) -> int:
        """Play trials until ``max_trials`` were started or the maestro stops answering."""
        silent_since = time.monotonic()
        while max_trials is None or self.trials < max_trials:
            try:
                ready = self._mode(Mode.READY)
                silent_since = time.monotonic()
            except BusError:
                if time.monotonic() - silent_since > give_up_after:
                    return self.trials
                time.sleep(0.1)
                continue
            if not ready:
                time.sleep(0.02)
                continue
            if not self._new_instance.wait(0.5):
                latched = self.bus.get_latched(INSTANCE, ProblemInstanceJSON)
                if latched is None or not latched.problemjson:
                    continue
                self._on_instance(latched)
            with self._lock:
                self._new_instance.clear()
                inst = ProblemInstance.from_dict(json.loads(self._instance.problemjson))
                self._policy = DrivingPolicy(inst)
            if self._mode(Mode.START):
                self.trials += 1
                log.info("trial %d started: %d goals", self.trials, len(inst.goals))
        return self.trials


def main(argv: list[str] | None = None) -> int:
    return controller_main("dubins_reference_controller", lambda bus, args: ReferenceController(bus).run(args.trials),
                           description=__doc__.split("\n")[0], argv=argv)


if __name__ == "__main__":
    sys.exit(main())
