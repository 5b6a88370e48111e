"""The ROS 2 bridge's cost: state -> controller -> input round trip through `fmrc bridge ros2` and an
rclpy controller, divided by the same controller over raw Zenoh (fmrc's bus) in the same run; and
lockstep steps per second of a whole session with the example rclpy controller behind the bridge,
beside the same session with the Zenoh example controller.

Targets: round-trip ratio of medians <= 2.0 at n·m = 3 (reported up to n·m = 1000); lockstep
>= 1000 steps/s through the bridge at n·m = 3.  Needs `make ros2` (.venv-ros2).

    .venv/bin/python tools/bench/ros2_bridge.py [--count 2000]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import REPO, chain_instance  # noqa: E402
from roundtrip import fmrc_roundtrip  # noqa: E402

from fmrc.bus import Bus, BusConfig, free_tcp_endpoint, wait_for_endpoint  # noqa: E402
from fmrc.domains.integrator_chains.messages import Vector, VectorStamped  # noqa: E402
from fmrc.launch import stop_process  # noqa: E402
from fmrc.msgs import Header, Time  # noqa: E402

ROS_PYTHON = REPO / ".venv-ros2" / "bin" / "python"

# the round trip's controller as a ROS 2 node: the same work as roundtrip.py's Zenoh one
ROS_ECHO = r"""
import sys
import rclpy
from dynamaestro.msg import Vector, VectorStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
n = int(sys.argv[1])
rclpy.init()
node = rclpy.create_node("echo_controller")
pub = node.create_publisher(VectorStamped, "/input", 100)
qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
node.create_subscription(VectorStamped, "/state", lambda m: pub.publish(
    VectorStamped(header=m.header, v=Vector(point=[-v for v in m.v.point[:n]]))), qos)
print("ready", flush=True)
try:
    rclpy.spin(node)
except BaseException:
    pass
"""


def bridge_roundtrip(ep: str, n: int, m: int, count: int, listen: list[str], warmup: int = 200) -> list[float]:
    ctl = subprocess.Popen([str(ROS_PYTHON), "-c", ROS_ECHO, str(n)], stdout=subprocess.PIPE, text=True, cwd=REPO)
    ctl.stdout.readline()
    bus = Bus(BusConfig(connect=[ep], listen=listen), "bench_runner")
    got = threading.Event()
    bus.subscribe("input", VectorStamped, lambda msg: got.set())
    pub = bus.publisher("state", latched=True)
    x = np.random.default_rng(0).normal(size=n * m)
    rtts: list[float] = []
    deadline = time.monotonic() + 30  # until the bridge and the node have found each other
    while not got.is_set() and time.monotonic() < deadline:
        pub.put(VectorStamped(Header(Time.now()), Vector(x.tolist())))
        got.wait(0.2)
    for i in range(warmup + count):
        got.clear()
        t0 = time.perf_counter()
        pub.put(VectorStamped(Header(Time.now()), Vector(x.tolist())))
        if not got.wait(5.0):
            raise RuntimeError("the ROS controller did not answer through the bridge")
        if i >= warmup:
            rtts.append(time.perf_counter() - t0)
    bus.close()
    stop_process(ctl, grace=5)
    return rtts


def lockstep_session(tmp: Path, controller: str, n: int, m: int, duration: int) -> dict:
    tmp.mkdir(parents=True, exist_ok=True)
    inst, conf, results = tmp / "instances.json", tmp / "conf.json", tmp / "results.json"
    inst.write_text(json.dumps([chain_instance(n, m, 0.01)]))
    conf.write_text(json.dumps({"version": 0, "duration_bounds": [duration, duration]}))
    argv = [sys.executable, "-m", "fmrc", "run", "integrator-chains", "--listen", free_tcp_endpoint(),
            "--instances", str(inst), "--trialconf", str(conf), "--clock", "lockstep", "--controller", controller,
            "--results", str(results), "--seed", "1"]
    env = {**os.environ, "FMRC_ROS2_PYTHON": str(ROS_PYTHON)}
    session = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    node = None
    if controller == "ros2":
        node = subprocess.Popen([str(ROS_PYTHON), "-m", "fmrc.controllers.ros2.integrator_chains"], cwd=REPO, env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    session.wait(timeout=600)
    if node is not None:
        stop_process(node, grace=5)
    return json.loads(results.read_text())["trials"][0]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--count", type=int, default=2000)
    p.add_argument("--duration", type=int, default=10, help="lockstep trial, simulated seconds of 0.01 s steps")
    p.add_argument("--lockstep-only", action="store_true", help="skip the round trips")
    args = p.parse_args()
    if not ROS_PYTHON.exists():
        sys.exit(f"{ROS_PYTHON} is missing: run `make ros2` first")
    print(f"# {' '.join(sys.argv)}")
    domain_id = str(100 + os.getpid() % 100)
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=domain_id, PYTHONPATH=str(REPO))
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["ROS_LOG_DIR"] = str(Path(tmp) / "ros-logs")
        ep = free_tcp_endpoint()
        listen = ["tcp/127.0.0.1:0"]  # every node a peer of the others, as `fmrc run` makes them
        router = subprocess.Popen([sys.executable, "-m", "fmrc", "router", "--listen", ep], stderr=subprocess.DEVNULL)
        assert wait_for_endpoint(ep, 15)
        bridge = subprocess.Popen([str(ROS_PYTHON), "-m", "fmrc", "bridge", "ros2", "--connect", ep, "--listen",
                                   listen[0]], cwd=REPO, stderr=subprocess.DEVNULL)
        print(f"{'n*m':>6} {'bridge median us':>17} {'zenoh median us':>16} {'ratio':>6} {'bridge p99 us':>14}")
        try:
            for n, m in () if args.lockstep_only else ((3, 1), (10, 3), (10, 10), (100, 10)):
                via_bridge = bridge_roundtrip(ep, n, m, args.count, listen)
                raw = fmrc_roundtrip(ep, n, m, args.count, listen)
                b, z = np.median(via_bridge) * 1e6, np.median(raw) * 1e6
                print(f"{n * m:>6} {b:>17.0f} {z:>16.0f} {b / z:>6.2f} {np.percentile(via_bridge, 99) * 1e6:>14.0f}")
        finally:
            stop_process(bridge, grace=5)
            stop_process(router, grace=5)
        print(f"\n{'n*m':>6} {'controller':>22} {'steps':>7} {'steps/s':>8} {'budget expired':>14}")
        for controller, label in (("ros2", "rclpy through bridge"), ("example", "zenoh example")):
            t = lockstep_session(Path(tmp) / controller, controller, 3, 1, args.duration)
            print(f"{3:>6} {label:>22} {t['steps']:>7} {t['lockstep_steps_per_s']:>8.0f} {t['step_budget_expired']:>14}")


if __name__ == "__main__":
    main()
