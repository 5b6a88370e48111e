"""The ROS 2 bridge hosted in the runner's process (`fmrc node <runner> --ros2`, `fmrc run ...
--controller ros2`): the bridge on the runner's own Zenoh session, spun on a thread of its own.

A step then costs runner -> DDS -> ROS controller -> DDS -> runner: the runner's state reaches the
bridge, and the bridge's input the runner, inside the process, as the message objects themselves
(``Publisher.put_decoded``: no JSON decoded, no routing through Zenoh; the state on the thread that
published it, the input on the executor's thread that received it).  An input that would not decode
as it is (a NaN, which JSON writes as null) goes the whole way instead, and the runner rejects it as
over Zenoh.
The separate `fmrc bridge ros2` process remains for a runner on another machine.

What the runner sees is what it sees of the bridge as a process: the ROS controller speaks under
its own identity (``ros2_bridge/<ros node>/<pid>@<host>``, a second liveliness token on the runner's
session), withdrawn when the ROS node leaves the ROS graph; when the bridge's thread ends for any
reason but the runner's stop, that identity goes too, and the trial is lost as a controller's.
"""

from __future__ import annotations

import logging
import threading

import rclpy
from rclpy.signals import SignalHandlerOptions

from ..bus import Bus
from ..domains import registry
from .bridge import Bridge

log = logging.getLogger("fmrc.bridge_ros")

JOIN_S = 2.0  # the spinning thread sees the stop within one spin_once (0.1 s)


class HostedBridge:
    def __init__(self, bus: Bus, domain: str, cars: tuple[str, ...] = ("ego",), executor: str = "events") -> None:
        found = registry.find(domain)
        if found is None:
            raise ValueError(f"no domain {domain!r} to bridge")
        # the runner's StopFlag owns SIGINT and SIGTERM: rclpy must not install handlers of its own
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        try:
            self.bridge = Bridge(found, bus.config, cars, executor=executor, bus=bus)
        except BaseException:
            rclpy.shutdown()
            raise
        self._stopping = threading.Event()
        self.thread = threading.Thread(target=self._spin, name="ros2-bridge", daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            self.bridge.spin(self._stopping.is_set)
        except BaseException:
            log.exception("the hosted ROS 2 bridge failed")
        finally:
            if not self._stopping.is_set():  # ROS is gone from this process: so is the controller behind it
                who = self.bridge.withdraw_controller()
                log.error("the hosted ROS 2 bridge stopped%s", f": withdrew {who}" if who else "")

    @property
    def alive(self) -> bool:
        return self.thread.is_alive()

    def close(self) -> None:
        self._stopping.set()
        self.thread.join(JOIN_S)
        try:
            self.bridge.close()
        except Exception:  # ROS already gone from the process (its context shut down): the identities went first
            log.exception("closing the hosted ROS 2 bridge")
        if rclpy.ok():
            rclpy.shutdown()
