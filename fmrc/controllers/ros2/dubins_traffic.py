"""A Dubins-traffic controller as a team writes it in ROS 2 (rclpy, the reference's names).

Subscribes `dubins_traffic_maestro/probleminstance_JSON` (latched) and its car's `odom`, calls
`dubins_traffic_maestro/mode` (READY, then START), and answers every odometry message with one
Twist on `mobile_base/commands/velocity` (what lockstep needs): it steers towards the first goal
at a walking pace and stops there.  Names are relative to the car: run it as
`--ros-args -r __ns:=/ego` (the default here), or under a team namespace `/team1/ego`.

    .venv-ros2/bin/python -m fmrc.controllers.ros2.dubins_traffic --trials 1
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import rclpy
from dynamaestro.msg import ProblemInstanceJSON
from dynamaestro.srv import MMode
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
SPEED = 0.3  # m/s
TURN_GAIN = 1.5


class DubinsController(Node):
    def __init__(self) -> None:
        super().__init__("dubins_controller")
        self.create_subscription(ProblemInstanceJSON, "/dubins_traffic_maestro/probleminstance_JSON",
                                 self.on_instance, LATCHED)
        self.create_subscription(Odometry, "odom", self.on_odom, LATCHED)
        self.cmd = self.create_publisher(Twist, "mobile_base/commands/velocity", 100)
        self.mode = self.create_client(MMode, "/dubins_traffic_maestro/mode")
        self.goal: tuple[float, float] | None = None
        self.ended = False
        self.commands = 0
        # one executor for the node's life, rclpy's events executor: each message handled as it arrives
        # (a SingleThreadedExecutor rebuilds its wait set in Python at every wake-up)
        self.spinner = EventsExecutor()
        self.spinner.add_node(self)

    def on_instance(self, msg: ProblemInstanceJSON) -> None:
        if not msg.problemjson:  # an empty instance ends the trial
            self.ended = True
            return
        inst = json.loads(msg.problemjson)
        rnd, (gx, gy) = inst["rnd"], inst["goals"][0]
        tx, ty, theta = rnd.get("transform", [0, 0, 0])
        x, y = rnd["length"] * gx, rnd["length"] * gy
        self.goal = (tx + math.cos(theta) * x - math.sin(theta) * y, ty + math.sin(theta) * x + math.cos(theta) * y)
        self.ended = False

    def on_odom(self, msg: Odometry) -> None:
        cmd = Twist()
        if self.goal is not None:
            p, q = msg.pose.pose.position, msg.pose.pose.orientation
            heading = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
            dx, dy = self.goal[0] - p.x, self.goal[1] - p.y
            error = math.atan2(math.sin(math.atan2(dy, dx) - heading), math.cos(math.atan2(dy, dx) - heading))
            if math.hypot(dx, dy) > 0.3:
                cmd.linear.x = SPEED if abs(error) < 0.5 else 0.0
                cmd.angular.z = max(-1.0, min(1.0, TURN_GAIN * error))
        self.cmd.publish(cmd)
        self.commands += 1

    def request(self, mode: int) -> bool:
        future = self.mode.call_async(MMode.Request(mode=mode))
        self.spinner.spin_until_future_complete(future, timeout_sec=5.0)
        return future.result() is not None and future.result().result

    def play(self, trials: int) -> int:
        self.mode.wait_for_service()
        # a DDS publisher drops what it sends before it has discovered the subscriber: wait for it
        while self.cmd.get_subscription_count() == 0 and rclpy.ok():
            self.spinner.spin_once(timeout_sec=0.1)
        played = 0
        while played < trials and rclpy.ok():
            while not self.request(MMode.Request.READY):
                self.spinner.spin_once(timeout_sec=0.2)
            if not self.request(MMode.Request.START):
                continue
            self.ended = False
            while not self.ended and rclpy.ok():
                self.spinner.spin_once(timeout_sec=0.5)
            played += 1
            self.get_logger().info(f"trial {played} of {trials} played, {self.commands} commands sent")
        return played


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=1)
    args, ros_args = p.parse_known_args(argv)
    if "__ns:=" not in " ".join(ros_args):
        ros_args = ["--ros-args", "-r", "__ns:=/ego", *ros_args]
    rclpy.init(args=[sys.argv[0], *ros_args])
    node = DubinsController()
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
