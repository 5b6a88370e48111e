"""A cart-clearing controller as a team writes it in ROS 2 (rclpy, the domain's ROS names).

Subscribes `cart_clearing_runner/probleminstance_JSON` and `joint_states` (sensor_msgs/JointState),
and the station's topics (`cart_station/objects`, `status`, `bin_signal`, `partner/cells`: their
JSON text in std_msgs/String); calls `cart_clearing_runner/mode` (dynamaestro/DMMode: READY until
a trial is on offer, then START) and the std_srvs/Trigger services `end_effector/grasp`,
`end_effector/release`, `cart_station/ready` and `cart_station/done`; answers every joint state
with one std_msgs/Float64MultiArray on `arm_controller/commands` (what lockstep needs).

What to do is the reference controller's planner (fmrc.controllers.cart_clearing.reference:
its kinematics and clearance check need the `sim` extra, which `make ros2` installs): priority
order, grasp, lift, wait for the bin signal, carry, release, `done` when the cart is empty.
Callbacks only store messages; the services are called from the main loop, between a state and
its command, never from inside a callback.  Names are relative: run it under a namespace with
`--ros-args -r __ns:=/team1`.

    .venv-ros2/bin/python -m fmrc.controllers.ros2.cart_clearing --trials 1
"""

from __future__ import annotations

import argparse
import json
import sys

import msgspec
import numpy as np
import rclpy
from dynamaestro.msg import ProblemInstanceJSON
from dynamaestro.srv import DMMode
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from fmrc.controllers.cart_clearing.reference import Planner
from fmrc.domains.cart_clearing.client import Perception, answer_state
from fmrc.domains.cart_clearing.instance import ProblemInstance
from fmrc.domains.cart_clearing.messages import BinSignal, CartObjects, CartStatus, CellOccupancy, TriggerReply

LATCHED = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
SERVICES = {"grasp": "end_effector/grasp", "release": "end_effector/release", "ready": "cart_station/ready",
            "done": "cart_station/done"}


def stamp(msg: ProblemInstanceJSON) -> tuple[int, int]:
    return msg.stamp.sec, msg.stamp.nanosec


class CartController(Node):
    def __init__(self) -> None:
        super().__init__("cart_controller")
        self.create_subscription(ProblemInstanceJSON, "cart_clearing_runner/probleminstance_JSON", self.on_instance,
                                 LATCHED)
        self.create_subscription(JointState, "joint_states", self.on_joint_states, LATCHED)
        self.perception = Perception()  # what came since the previous state (fmrc's cart SDK)
        # the station's messages have no ROS type of their own: their JSON text, decoded with fmrc's types
        p = self.perception
        for topic, kind, keep in (("cart_station/objects", CartObjects, p.on_objects),
                                  ("cart_station/status", CartStatus, p.on_status),
                                  ("cart_station/bin_signal", BinSignal, p.on_signal),
                                  ("partner/cells", CellOccupancy, p.on_cells)):
            self.create_subscription(String, topic, lambda msg, k=kind, f=keep: self.on_json(msg, k, f), LATCHED)
        self.commands = self.create_publisher(Float64MultiArray, "arm_controller/commands", 100)
        self.mode = self.create_client(DMMode, "cart_clearing_runner/mode")
        self.triggers = {name: self.create_client(Trigger, srv) for name, srv in SERVICES.items()}
        self.state: JointState | None = None  # the newest joint state not answered yet
        self.instance: ProblemInstanceJSON | None = None
        self.ended = False
        self.sent = 0
        # one executor for the node's life, rclpy's events executor: each message handled as it arrives
        # (a SingleThreadedExecutor rebuilds its wait set in Python at every wake-up)
        self.spinner = EventsExecutor()
        self.spinner.add_node(self)

    def on_instance(self, msg: ProblemInstanceJSON) -> None:
        if not msg.problemjson:  # an empty instance ends the trial
            self.ended = True
        else:
            self.instance = msg

    def on_joint_states(self, msg: JointState) -> None:
        # only the newest is answered: after a late answer (the runner stepped without it) an older
        # state would keep every later command one state behind
        self.state = msg

    def on_json(self, msg: String, kind: type, keep) -> None:
        try:
            value = msgspec.json.decode(msg.data, type=kind)
        except msgspec.DecodeError as exc:
            self.get_logger().warning(f"not a {kind.__name__}: {exc}")
            return
        keep(value)

    def spin_until(self, future, timeout: float = 5.0):
        self.spinner.spin_until_future_complete(future, timeout_sec=timeout)
        return future.result()

    def request(self, mode: int) -> bool:
        reply = self.spin_until(self.mode.call_async(DMMode.Request(mode=mode)))
        return reply is not None and reply.result

    def trigger(self, name: str) -> TriggerReply:
        reply = self.spin_until(self.triggers[name].call_async(Trigger.Request()))
        return TriggerReply(False, "no answer") if reply is None else TriggerReply(reply.success, reply.message)

    def play_trial(self) -> None:
        """One trial with the reference's planner: a command for every joint state until the trial ends."""
        planner = Planner(ProblemInstance.from_json(json.loads(self.instance.problemjson)))
        try:
            while not self.ended and rclpy.ok():
                if self.state is None:
                    self.spinner.spin_once(timeout_sec=0.5)
                    continue
                q, self.state = np.array(self.state.position), None
                target = answer_state(planner, q, self.perception.take(), self.trigger)
                self.commands.publish(Float64MultiArray(data=[float(v) for v in target]))
                self.sent += 1
        finally:
            planner.close()

    def play(self, trials: int) -> int:
        self.mode.wait_for_service()
        # a DDS publisher drops what it sends before it has discovered the subscriber: wait for it
        while self.commands.get_subscription_count() == 0 and rclpy.ok():
            self.spinner.spin_once(timeout_sec=0.1)
        played, last = 0, None
        while played < trials and rclpy.ok():
            while not self.request(DMMode.Request.READY):
                self.spinner.spin_once(timeout_sec=0.2)
            while (self.instance is None or stamp(self.instance) == last) and rclpy.ok():  # the trial on offer
                self.spinner.spin_once(timeout_sec=0.2)
            last = stamp(self.instance)
            self.state = None
            self.perception.clear()
            self.ended = False
            if not self.request(DMMode.Request.START):
                continue
            self.play_trial()
            played += 1
            self.get_logger().info(f"trial {played} of {trials} played, {self.sent} commands sent")
        return played


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=1)
    args, ros_args = p.parse_known_args(argv)
    rclpy.init(args=[sys.argv[0], *ros_args])
    node = CartController()
    try:
        node.play(args.trials)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.spinner.shutdown()  # before destroy_node: the executor holds the node's entities, and a
        node.destroy_node()      # participant left undestroyed lingers in the ROS graph until its lease
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
