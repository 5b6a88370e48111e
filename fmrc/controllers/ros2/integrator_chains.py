"""An integrator-chains controller as a team writes it in ROS 2 (rclpy, the reference's names).

Subscribes `dynamaestro/probleminstance_JSON` and `state` (latched: transient local), calls
`dynamaestro/mode` (READY until the runner is ready, then START), and answers every state on
`input` with the state's header copied (the lockstep answer).  Its law: per output axis, drive
y to the first goal's centre with the characteristic polynomial (s + a)^m, clipped to the
instance's U box.  Names are relative: run it under a namespace with `--ros-args -r __ns:=/team1`.

    .venv-ros2/bin/python -m fmrc.controllers.ros2.integrator_chains --trials 2
"""

from __future__ import annotations

import argparse
import json
import sys
from math import comb

import rclpy
from dynamaestro.msg import ProblemInstanceJSON, VectorStamped
from dynamaestro.srv import DMMode
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
POLE = 1.0


def box_bounds(H: list[list[float]], K: list[float], n: int) -> tuple[list[float], list[float]]:
    """Per-axis [lower, upper] of an axis-aligned box {z : H z <= K}."""
    lower, upper = [-1e9] * n, [1e9] * n
    for row, k in zip(H, K):
        for j, h in enumerate(row):
            if h > 0:
                upper[j] = min(upper[j], k / h)
            elif h < 0:
                lower[j] = max(lower[j], k / h)
    return lower, upper


class ChainsController(Node):
    def __init__(self, sent_log: str | None = None) -> None:
        super().__init__("ic_controller")
        self.create_subscription(ProblemInstanceJSON, "dynamaestro/probleminstance_JSON", self.on_instance, LATCHED)
        self.create_subscription(VectorStamped, "state", self.on_state, LATCHED)
        self.input_pub = self.create_publisher(VectorStamped, "input", 100)
        self.answer = VectorStamped()  # one message, refilled per state (publish() copies it out)
        self.mode = self.create_client(DMMode, "dynamaestro/mode")
        self.instance: dict | None = None
        self.instance_stamp = (0, 0)
        self.ended = False
        self.early_state: VectorStamped | None = None  # a state that came before its trial's instance
        self.sent_log = open(sent_log, "a") if sent_log else None
        # one executor for the node's life, rclpy's events executor: each message handled as it arrives
        # (a SingleThreadedExecutor rebuilds its wait set in Python at every wake-up)
        self.spinner = EventsExecutor()
        self.spinner.add_node(self)

    def on_instance(self, msg: ProblemInstanceJSON) -> None:
        if not msg.problemjson:
            return
        self.instance = json.loads(msg.problemjson)
        self.instance_stamp = (msg.stamp.sec, msg.stamp.nanosec)
        n = len(self.instance["Y"]["H"][0]) if self.instance.get("Y") else 1
        self.n, self.m = n, len(self.instance["Xinit"]) // n
        goal = self.instance["goals"][0]
        lo, hi = box_bounds(goal["H"], goal["K"], n)
        self.target = [(a + b) / 2 for a, b in zip(lo, hi)]
        U = self.instance.get("U")
        self.u_lo, self.u_hi = box_bounds(U["H"], U["K"], n) if U else ([-1.0] * n, [1.0] * n)
        # (s + a)^m: u = -sum_k C(m, k) a^(m-k) e_k, e_0 = y - target, e_k = k-th derivative
        self.gains = [comb(self.m, k) * POLE ** (self.m - k) for k in range(self.m)]
        self.ended = False
        early, self.early_state = self.early_state, None
        if early is not None:
            self.on_state(early)

    def on_state(self, msg: VectorStamped) -> None:
        if self.instance is None or (msg.header.stamp.sec, msg.header.stamp.nanosec) < self.instance_stamp:
            # a state of an earlier trial, or the first of a trial whose instance is still on its way (two
            # topics: DDS keeps no order between them); answered when that instance comes, if it is its own
            self.early_state = msg
            return
        if len(msg.v.point) == 0:  # an empty state ends the trial
            self.ended = True
            return
        x, n = msg.v.point, self.n
        u = []
        for j in range(n):
            value = self.gains[0] * (self.target[j] - x[j]) - sum(
                g * x[k * n + j] for k, g in enumerate(self.gains) if k)
            u.append(min(max(value, self.u_lo[j]), self.u_hi[j]))
        self.answer.header = msg.header  # the state's header, copied
        self.answer.v.point = u
        self.input_pub.publish(self.answer)
        if self.sent_log is not None:
            self.sent_log.write(json.dumps([msg.header.stamp.sec, msg.header.stamp.nanosec, u]) + "\n")
            self.sent_log.flush()

    def request(self, mode: int) -> bool:
        future = self.mode.call_async(DMMode.Request(mode=mode))
        self.spinner.spin_until_future_complete(future, timeout_sec=5.0)
        return future.result() is not None and future.result().result

    def play(self, trials: int) -> int:
        self.mode.wait_for_service()
        # a DDS publisher drops what it sends before it has discovered the subscriber: wait for it
        while self.input_pub.get_subscription_count() == 0 and rclpy.ok():
            self.spinner.spin_once(timeout_sec=0.1)
        played = 0
        while played < trials and rclpy.ok():
            while not self.request(DMMode.Request.READY):
                self.spinner.spin_once(timeout_sec=0.2)
            before = self.instance_stamp
            if not self.request(DMMode.Request.START):
                continue
            # the trial is over once its instance (newer than the last) came and then an empty state
            while not (self.instance_stamp > before and self.ended) and rclpy.ok():
                self.spinner.spin_once(timeout_sec=0.5)
            played += 1
            self.get_logger().info(f"trial {played} of {trials} played")
        return played


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=1)
    p.add_argument("--sent-log", help="append every input sent, as JSON lines [sec, nanosec, u]")
    args, ros_args = p.parse_known_args(argv)
    rclpy.init(args=[sys.argv[0], *ros_args])
    node = ChainsController(args.sent_log)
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
