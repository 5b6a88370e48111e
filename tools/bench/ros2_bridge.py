"""The ROS 2 bridge's cost: state -> controller -> input round trip through `fmrc bridge ros2` and an
rclpy controller, divided by the same controller over raw Zenoh (fmrc's bus) in the same run; and
lockstep steps per second of a whole session with the example rclpy controller behind the bridge,
beside the same session with the Zenoh example controller and, as its ceiling, as many back-to-back
round trips between two rclpy nodes (the floor's ping-pong: what DDS and rclpy cost without fmrc).

Both modes of the bridge in the same run against the same Zenoh baseline: `fmrc bridge ros2` as a
process between the runner and the ROS node, and the bridge hosted on the runner's own session
(`fmrc node dynamaestro --ros2`, what `fmrc run ... --controller ros2` starts).  Also, as the floor,
an rclpy node pinging the same echo node directly (two DDS hops, no bridge), and the hosted bridge
with the SingleThreadedExecutor beside the EventsExecutor.
Targets: round-trip ratio of medians <= 2.0 at n·m = 3 (reported up to n·m = 1000); lockstep
>= 1000 steps/s through the bridge at n·m = 3.  Needs `make ros2` (.venv-ros2, or $FMRC_ROS2_PYTHON).

    .venv/bin/python tools/bench/ros2_bridge.py [--count 2000] [--lockstep-only] [--baseline DIR]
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

from fmrc.bus import Bus, BusConfig, free_tcp_endpoint, wait_for_endpoint  # noqa: E402
from fmrc.domains.integrator_chains.messages import Vector, VectorStamped  # noqa: E402
from fmrc.launch import stop_process  # noqa: E402
from fmrc.msgs import Header, Time  # noqa: E402

REPO = Path(__file__).resolve().parents[2]  # common.REPO, without common's imports (the ROS 2 Python runs this file too)
ROS_PYTHON = Path(os.environ.get("FMRC_ROS2_PYTHON") or REPO / ".venv-ros2" / "bin" / "python")

# the round trip's controller as a ROS 2 node (the same work as roundtrip.py's Zenoh one), spun by
# the executor named on its command line: argv = n, executor, state topic, input topic
ROS_ECHO = r"""
import sys
import rclpy
from dynamaestro.msg import Vector, VectorStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
n, kind, state, answer = int(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4]
rclpy.init()
node = rclpy.create_node("echo_controller")
pub = node.create_publisher(VectorStamped, answer, 100)
qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
node.create_subscription(VectorStamped, state, lambda m: pub.publish(
    VectorStamped(header=m.header, v=Vector(point=[-v for v in m.v.point[:n]]))), qos)
executor = EventsExecutor() if kind == "events" else SingleThreadedExecutor()
executor.add_node(node)
print("ready", flush=True)
try:
    while True:  # spin_once: this rclpy's EventsExecutor.spin() stalls a publisher in another thread
        executor.spin_once(timeout_sec=0.1)
except BaseException:
    pass
"""

# the floor: the bridge's two DDS hops without the bridge: an rclpy node publishes the state from its
# main thread (as the bridge does from Zenoh's) and its executor, in another thread, receives the
# answer of ROS_ECHO; argv = n, m, count, warmup, executor[, chained].  Prints the round trips (s) as
# JSON.  "chained": each answer's callback publishes the next state itself, on the executor's thread,
# as the hosted bridge's runner steps (the lockstep rows' ceiling); the round trips are then the
# intervals between answers.
ROS_PING = r"""
import json, os, sys, threading, time
import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from dynamaestro.msg import Vector, VectorStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header
n, m, count, warmup, kind = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
chained = sys.argv[6:7] == ["chained"]
rclpy.init()
node = rclpy.create_node("bench_ping")
got = threading.Event()
qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
pub = node.create_publisher(VectorStamped, "/ping", qos)
answers = []  # chained: the time of each answer


def on_pong(msg):
    if chained and answers is not None:
        answers.append(time.perf_counter())
        if len(answers) > warmup + count:
            got.set()
            return
        pub.publish(state())
    else:
        got.set()


node.create_subscription(VectorStamped, "/pong", on_pong, 100)
executor = EventsExecutor() if kind == "events" else SingleThreadedExecutor()
executor.add_node(node)


def spin():
    while True:
        executor.spin_once(timeout_sec=0.1)


threading.Thread(target=spin, daemon=True).start()
x = np.random.default_rng(0).normal(size=n * m)

def state():
    ns = time.time_ns()
    return VectorStamped(header=Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9)), v=Vector(point=x.tolist()))

deadline = time.monotonic() + 30  # until the echo node has been discovered and answers
saved, answers = answers, None
while not got.is_set() and time.monotonic() < deadline:
    pub.publish(state())
    got.wait(0.2)
if chained:
    time.sleep(0.5)  # the discovery's pings answered
    got.clear()
    answers = saved
    pub.publish(state())
    if not got.wait(600):
        sys.exit("the echo node stopped answering")
    intervals = [b - a for a, b in zip(answers[warmup:], answers[warmup + 1:])]
    print(json.dumps(intervals), flush=True)
    os._exit(0)
rtts = []
for i in range(warmup + count):
    got.clear()
    t0 = time.perf_counter()
    pub.publish(state())
    if not got.wait(5.0):
        sys.exit("the echo node did not answer")
    if i >= warmup:
        rtts.append(time.perf_counter() - t0)
print(json.dumps(rtts), flush=True)
os._exit(0)  # not through interpreter teardown: the EventsExecutor's spinning thread would abort it
"""


def ros_echo(n: int, executor: str, state: str = "/state", answer: str = "/input") -> subprocess.Popen:
    ctl = subprocess.Popen([str(ROS_PYTHON), "-c", ROS_ECHO, str(n), executor, state, answer],
                           stdout=subprocess.PIPE, text=True, cwd=REPO)
    ctl.stdout.readline()
    return ctl


def start_bridge(ep: str, listen: list[str], executor: str) -> subprocess.Popen:
    return subprocess.Popen([str(ROS_PYTHON), "-m", "fmrc", "bridge", "ros2", "--connect", ep, "--executor", executor,
                             *(f"--listen={ep}" for ep in listen)], cwd=REPO, stderr=subprocess.DEVNULL)


def time_round_trips(bus: Bus, n: int, m: int, count: int, warmup: int) -> list[float]:
    """State out on ``bus``, the controller's input back on it: ``count`` round trips (s) after
    ``warmup``, once the ROS controller answers at all."""
    got = threading.Event()
    bus.subscribe("input", VectorStamped, lambda msg: got.set(), inline_local=True)  # as the runner does
    pub = bus.publisher("state", latched=True)
    x = np.random.default_rng(0).normal(size=n * m)
    deadline = time.monotonic() + 30  # until the bridge and the node have found each other
    while not got.is_set() and time.monotonic() < deadline:
        pub.put(VectorStamped(Header(Time.now()), Vector(x.tolist())))
        got.wait(0.2)
    rtts: list[float] = []
    for i in range(warmup + count):
        got.clear()
        t0 = time.perf_counter()
        pub.put(VectorStamped(Header(Time.now()), Vector(x.tolist())))
        if not got.wait(5.0):
            raise RuntimeError("the ROS controller did not answer through the bridge")
        if i >= warmup:
            rtts.append(time.perf_counter() - t0)
    return rtts


def bridge_roundtrip(ep: str, n: int, m: int, count: int, listen: list[str], executor: str,
                     warmup: int = 200) -> list[float]:
    """Zenoh state -> bridge process -> rclpy echo -> bridge -> Zenoh input, the bridge and the echo
    node both spun by `executor`."""
    bridge = start_bridge(ep, listen, executor)
    ctl = ros_echo(n, executor)
    bus = Bus(BusConfig(connect=[ep], listen=listen), "bench_runner")
    try:
        return time_round_trips(bus, n, m, count, warmup)
    finally:
        bus.close()
        stop_process(ctl, grace=5)
        stop_process(bridge, grace=5)


def hosted_roundtrip(ep: str, n: int, m: int, count: int, listen: list[str], executor: str,
                     warmup: int = 200) -> list[float]:
    """The bridge hosted on the measuring session (as `fmrc node dynamaestro --ros2` hosts it on the
    runner's): state -> DDS -> rclpy echo -> DDS -> input, measured in a ROS 2 Python (this file's
    --hosted-child)."""
    ctl = ros_echo(n, executor)
    try:
        out = subprocess.run([str(ROS_PYTHON), __file__, "--hosted-child", ep, str(n), str(m), str(count), str(warmup),
                              executor, *listen], capture_output=True, text=True, cwd=REPO, timeout=600)
    finally:
        stop_process(ctl, grace=5)
    if out.returncode != 0:
        raise RuntimeError(f"the hosted bridge's round trips failed: {out.stderr[-1500:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def hosted_child(ep: str, n: str, m: str, count: str, warmup: str, executor: str, *listen: str) -> None:
    from fmrc.bridge_ros.hosted import HostedBridge

    bus = Bus(BusConfig(connect=[ep], listen=list(listen)), "bench_runner")
    hosted = HostedBridge(bus, "integrator_chains", executor=executor)
    rtts = time_round_trips(bus, int(n), int(m), int(count), int(warmup))
    print(json.dumps(rtts), flush=True)
    hosted.close()
    bus.close()


def rclpy_roundtrip(n: int, m: int, count: int, executor: str, warmup: int = 200, chained: bool = False) -> list[float]:
    """The floor: the same echo node answering an rclpy publisher directly (two DDS hops, no bridge);
    ``chained``: each next state published from the answer's callback (see ROS_PING)."""
    ctl = ros_echo(n, executor, "/ping", "/pong")
    try:
        out = subprocess.run([str(ROS_PYTHON), "-c", ROS_PING, str(n), str(m), str(count), str(warmup), executor,
                              *(["chained"] if chained else [])],
                             capture_output=True, text=True, cwd=REPO, timeout=600)
    finally:
        stop_process(ctl, grace=5)
    if out.returncode != 0:
        raise RuntimeError(f"the rclpy ping-pong failed: {out.stderr[-1000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def lockstep_session(tmp: Path, controller: str, n: int, m: int, duration: int, bridge: str = "hosted",
                     repo: Path = REPO) -> dict:
    """One `fmrc run integrator-chains` lockstep session; its first trial's record.  ``repo``: the
    checkout whose fmrc runs it (--baseline), this one's by default."""
    from common import chain_instance

    tmp.mkdir(parents=True, exist_ok=True)
    inst, conf, results = tmp / "instances.json", tmp / "conf.json", tmp / "results.json"
    inst.write_text(json.dumps([chain_instance(n, m, 0.01)]))
    conf.write_text(json.dumps({"version": 0, "duration_bounds": [duration, duration]}))
    argv = [sys.executable, "-m", "fmrc", "run", "integrator-chains", "--listen", free_tcp_endpoint(),
            "--instances", str(inst), "--trialconf", str(conf), "--clock", "lockstep", "--controller", controller,
            "--results", str(results), "--seed", "1"]
    if controller == "ros2":
        argv += ["--ros2-bridge", bridge]
    env = {**os.environ, "FMRC_ROS2_PYTHON": str(ROS_PYTHON), "PYTHONPATH": str(repo)}
    session = subprocess.Popen(argv, cwd=repo, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    node = None
    if controller == "ros2":
        node = subprocess.Popen([str(ROS_PYTHON), "-m", "fmrc.controllers.ros2.integrator_chains"], cwd=repo, env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    session.wait(timeout=600)
    if node is not None:
        stop_process(node, grace=5)
    return json.loads(results.read_text())["trials"][0]


def load() -> str:
    return "load average " + " ".join(f"{v:.1f}" for v in os.getloadavg())


# the lockstep rows' ceiling: the state's and the input's DDS hops between two rclpy nodes, no fmrc at
# all, each next state published from the answer's callback as the hosted runner does
FLOOR = "rclpy ping-pong (no fmrc)"
BASELINE = "baseline: rclpy, bridge hosted"


def main() -> None:
    if sys.argv[1:2] == ["--hosted-child"]:  # this file run by the ROS 2 Python: the hosted bridge's side
        return hosted_child(*sys.argv[2:])
    from roundtrip import fmrc_roundtrip

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--count", type=int, default=2000)
    p.add_argument("--duration", type=int, default=10, help="lockstep trial, simulated seconds of 0.01 s steps")
    p.add_argument("--sizes", default="3x1,10x3,10x10,100x10", help="n x m of the round trips")
    p.add_argument("--lockstep-only", action="store_true", help="skip the round trips")
    p.add_argument("--lockstep-rounds", type=int, default=3, help="lockstep sessions of each kind, taken in turn")
    p.add_argument("--baseline", type=Path, help="a checkout of other code: its hosted-bridge sessions too, in the "
                                                 "same rounds (the ratio this code / that code)")
    args = p.parse_args()
    if not ROS_PYTHON.exists():
        sys.exit(f"{ROS_PYTHON} is missing: run `make ros2` first")
    print(f"# {' '.join(sys.argv)}  ({os.cpu_count()} cores, {load()})")
    domain_id = str(100 + os.getpid() % 100)
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=domain_id, PYTHONPATH=str(REPO))
    sizes = [tuple(map(int, s.split("x"))) for s in args.sizes.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["ROS_LOG_DIR"] = str(Path(tmp) / "ros-logs")
        ep = free_tcp_endpoint()
        listen = ["tcp/127.0.0.1:0"]  # every node a peer of the others, as `fmrc run` makes them
        router = subprocess.Popen([sys.executable, "-m", "fmrc", "router", "--listen", ep], stderr=subprocess.DEVNULL)
        assert wait_for_endpoint(ep, 15)
        print("median round trips (us); ratios against raw Zenoh of the same row. process = `fmrc bridge ros2` "
              "between the runner and the ROS node, hosted = the bridge on the runner's session (--ros2); "
              "ev = rclpy's EventsExecutor in the bridge and the echo node, st = SingleThreadedExecutor in both; "
              "floor = rclpy ping-pong between two processes, no bridge")
        print(f"{'n*m':>6} {'zenoh':>7} {'process':>7} {'ratio':>6} {'hosted':>7} {'ratio':>6} {'p99':>7} "
              f"{'host st':>7} {'ratio':>6} {'floor ev':>8}  load")
        try:
            for n, m in () if args.lockstep_only else sizes:
                raw = np.median(fmrc_roundtrip(ep, n, m, args.count, listen)) * 1e6
                process = np.median(bridge_roundtrip(ep, n, m, args.count, listen, "events")) * 1e6
                hosted = np.array(hosted_roundtrip(ep, n, m, args.count, listen, "events")) * 1e6
                single = np.median(hosted_roundtrip(ep, n, m, args.count, listen, "single")) * 1e6
                floor_ev = np.median(rclpy_roundtrip(n, m, args.count, "events")) * 1e6
                host = np.median(hosted)
                print(f"{n * m:>6} {raw:>7.0f} {process:>7.0f} {process / raw:>6.2f} {host:>7.0f} {host / raw:>6.2f} "
                      f"{np.percentile(hosted, 99):>7.0f} {single:>7.0f} {single / raw:>6.2f} {floor_ev:>8.0f}  "
                      f"{load()}", flush=True)
        finally:
            stop_process(router, grace=5)
        print(f"\n{'n*m':>6} {'controller':>30} {'steps':>7} {'steps/s':>8} {'budget expired':>14}  load")
        modes = (("ros2", "hosted", "rclpy, bridge hosted"), ("ros2", "process", "rclpy, bridge process"),
                 ("example", "", "zenoh example"), ("floor", "", FLOOR))
        if args.baseline is not None:
            modes = (*modes, ("baseline", "hosted", BASELINE))
        rates: dict[str, list[float]] = {label: [] for _, _, label in modes}
        for round_ in range(args.lockstep_rounds):  # the four in turn: a load that comes and goes hits each
            for controller, bridge, label in modes:
                if controller == "floor":  # the ceiling: as many round trips, back to back, without fmrc
                    rtts = rclpy_roundtrip(3, 1, 100 * args.duration, "events", chained=True)
                    rates[label].append(len(rtts) / sum(rtts))
                    print(f"{3:>6} {label:>30} {len(rtts):>7} {rates[label][-1]:>8.0f} {'':>14}  {load()}", flush=True)
                    continue
                repo = args.baseline.resolve() if controller == "baseline" else REPO
                t = lockstep_session(Path(tmp) / f"{controller}-{bridge}-{round_}", "ros2" if controller == "baseline"
                                     else controller, 3, 1, args.duration, bridge, repo)
                rates[label].append(t["lockstep_steps_per_s"])
                print(f"{3:>6} {label:>30} {t['steps']:>7} {t['lockstep_steps_per_s']:>8.0f} "
                      f"{t['step_budget_expired']:>14}  {load()}", flush=True)
        print("median steps/s of the rounds: " + ", ".join(f"{label} {np.median(r):.0f}" for label, r in rates.items()))
        ratio = [h / f for h, f in zip(rates["rclpy, bridge hosted"], rates[FLOOR], strict=True)]
        print(f"rclpy, bridge hosted / {FLOOR}, round by round: " + " ".join(f"{r:.2f}" for r in ratio)
              + f"; median {np.median(ratio):.2f}")
        if args.baseline is not None:
            ratio = [h / b for h, b in zip(rates["rclpy, bridge hosted"], rates[BASELINE], strict=True)]
            print(f"rclpy, bridge hosted / {BASELINE}, round by round: " + " ".join(f"{r:.2f}" for r in ratio)
                  + f"; median {np.median(ratio):.2f}")


if __name__ == "__main__":
    main()
