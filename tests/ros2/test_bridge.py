"""rclpy controllers in their own processes play fmrc trials through `fmrc bridge ros2`."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import numpy as np

from fmrc.bus import Bus, BusConfig
from fmrc.domains.integrator_chains.dynamics import Chain
from fmrc.results import load

from ..conftest import REPO
from ..test_bus import wait_until
from .conftest import ROS_PYTHON


def ic_runner(procs, endpoint, tmp_path, duration, trials, *, m=3, extra=()):
    conf = tmp_path / "conf.json"
    conf.write_text(json.dumps({"version": 0, "problem_domain": "integrator_chains", "duration_bounds": [duration] * 2,
                                "output_dim_bounds": [1, 1], "number_integrators_bounds": [m, m],
                                "period_bounds": [0.02, 0.02]}))
    results = tmp_path / "results.json"
    runner = procs.fmrc("runner", ["node", "dynamaestro", "--connect", endpoint, "--trials", str(trials), "--seed", "5",
                                   "--trialconf", str(conf), "--results", str(results), "--clock", "lockstep", *extra])
    return runner, results


def test_lockstep_trials_through_the_bridge_under_a_namespace_are_exact_and_name_the_ros_controller(ros_router, procs, tmp_path):
    # under a namespace: Zenoh keys team1/..., ROS names /team1/... (the node's own relative names)
    procs.bridge(ros_router, "--namespace", "team1")
    sent = tmp_path / "sent.jsonl"
    ctl = procs.ros("controller", ["-m", "fmrc.controllers.ros2.integrator_chains", "--trials", "2",
                                   "--sent-log", str(sent), "--ros-args", "-r", "__ns:=/team1"])
    # the ROS side up first (it is asking READY through the bridge): a trial's duration runs from its
    # instance, before START, and a cold start of rclpy on a loaded machine took longer than a trial
    assert wait_until(lambda: "plays as" in procs.log("bridge"), timeout=60), procs.log("bridge") + procs.log("controller")
    # a budget no scheduling hiccup of a loaded machine reaches: every state is answered in time
    runner, results = ic_runner(procs, ros_router, tmp_path, duration=2, trials=2,
                                extra=["--step-budget", "5", "--namespace", "team1"])
    with Bus(BusConfig(connect=[ros_router]), "test_watcher") as bus:  # what `fmrc nodes` lists
        assert wait_until(lambda: any(n.startswith("team1/ros2_bridge/") for n in bus.alive_nodes()), timeout=30), \
            procs.log("bridge")
    assert runner.wait(timeout=60) == 0, procs.log("runner") + procs.log("bridge") + procs.log("controller")
    assert ctl.wait(timeout=20) == 0, procs.log("controller")
    data = load(results)
    assert len(data["trials"]) == 2
    assert_exact_lockstep(data["trials"], sent, "team1/ros2_bridge/ic_controller/")


def assert_exact_lockstep(trials: list[dict], sent, controller: str) -> None:
    """Every trial played by the ROS node ``controller`` (an identity prefix) to its duration, every
    input the one the node sent (its --sent-log) for the state before, every state its exact ZOH successor."""
    answers = {}
    for line in sent.read_text().splitlines():
        sec, nanosec, u = json.loads(line)
        answers[(sec, nanosec)] = u
    for t in trials:
        # the runner tells a controller behind the bridge, and which ROS node it is
        assert t["controller"].startswith(controller), t["controller"]
        assert t["end_reason"] == "duration" and t["realizable"] is True
        # every lockstep answer (the state's header copied through ROS) accepted as over Zenoh
        assert t["rejected_input_counts"] == {} and t["step_budget_expired"] == 0, (t["rejected_inputs"],
                                                                                     t["step_budget_expired"])
        inst = t["problem_instance"]
        chain = Chain(1, 3, inst["period"])
        x = np.array(inst["Xinit"], dtype=float)
        stamp = tuple(t["start_time"])
        assert len(t["trajectory"]) >= 40  # 2 s of 0.02 s steps, less the decision time
        for row in t["trajectory"]:
            u, nxt = np.array(row[2:3]), np.array(row[3:])
            # the input applied is, bit for bit, the one the ROS node sent for the previous state
            assert row[2:3] == answers[stamp], (stamp, row)
            assert np.array_equal(nxt, chain.step(x, u))  # the exact ZOH successor, not a float's width off
            x, stamp = nxt, (row[0], row[1])


BAD_CONTROLLER = """
import math, sys, time
import rclpy
from dynamaestro.msg import ProblemInstanceJSON, Vector, VectorStamped
from dynamaestro.srv import DMMode
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header
rclpy.init()
node = rclpy.create_node("bad_controller")
instances = []
qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
node.create_subscription(ProblemInstanceJSON, "/dynamaestro/probleminstance_JSON", instances.append, qos)
client = node.create_client(DMMode, "/dynamaestro/mode")
client.wait_for_service()
pub = node.create_publisher(VectorStamped, "/input", 10)

def call(mode):
    future = client.call_async(DMMode.Request(mode=mode))
    rclpy.spin_until_future_complete(node, future, timeout_sec=5)
    print("mode", mode, future.result().result, flush=True)
    return future.result().result

while not call(DMMode.Request.READY):
    time.sleep(0.1)
call(99)  # no such mode: refused
call(DMMode.Request.RESET)  # the organiser's: refused on the controller's key
call(DMMode.Request.START)
while not instances:
    rclpy.spin_once(node, timeout_sec=0.1)
header = Header(stamp=instances[-1].stamp, frame_id="map")  # a decision carries the instance's stamp
while pub.get_subscription_count() == 0:  # the bridge's subscription discovered: nothing sent is lost
    rclpy.spin_once(node, timeout_sec=0.1)
pub.publish(VectorStamped(header=header, v=Vector(point=[math.nan])))  # no JSON number: malformed
pub.publish(VectorStamped(header=header, v=Vector(point=[1.0, 2.0, 3.0])))  # three inputs for one output axis
pub.publish(b"\\x00\\x01\\x00\\x00\\x07\\x00")  # serialized bytes cut short: no VectorStamped, malformed
time.sleep(0.3)
pub.publish(VectorStamped(header=header, v=Vector(point=[])))  # the decision: unrealizable (empty keeps its meaning)
time.sleep(1.0)
"""

LATE_LISTENER = """
import json
import rclpy
from dynamaestro.msg import ProblemInstanceJSON
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
rclpy.init()
node = rclpy.create_node("late_listener")
got, clock = [], []
qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
node.create_subscription(ProblemInstanceJSON, "/dynamaestro/probleminstance_JSON", got.append, qos)
node.create_subscription(Clock, "/clock", clock.append, qos)  # lockstep: the simulated time, latched
while not (got and clock):
    rclpy.spin_once(node, timeout_sec=0.2)
print(json.dumps({"instance": got[0].problemjson, "stamp": [got[0].stamp.sec, got[0].stamp.nanosec],
                  "clock": [clock[-1].clock.sec, clock[-1].clock.nanosec]}), flush=True)
"""


def test_mode_service_both_ways_bad_ros_messages_recorded_and_latched_instance_for_a_late_node(
        ros_router, procs, tmp_path):
    runner, results = ic_runner(procs, ros_router, tmp_path, duration=30, trials=1)
    procs.bridge(ros_router)
    (tmp_path / "bad.py").write_text(BAD_CONTROLLER)
    bad = procs.ros("bad", [str(tmp_path / "bad.py")])
    assert bad.wait(timeout=60) == 0, procs.log("bad") + procs.log("bridge")
    assert runner.wait(timeout=30) == 0, procs.log("runner")
    out = procs.log("bad")
    assert "mode 99 False" in out and "mode 0 False" in out and "mode 5 True" in out
    assert "mode request 99" in procs.log("runner")  # refused and said so by the runner, as over Zenoh
    (t,) = load(results)["trials"]
    assert t["controller"].startswith("ros2_bridge/bad_controller/")
    assert t["realizable"] is False and t["end_reason"] != "controller_lost"
    counts = t["rejected_input_counts"]
    assert sum(counts.values()) == 3 and len(counts) == 2 and counts["malformed"] == 2, t["rejected_inputs"]
    assert "does not decode as dynamaestro/msg/VectorStamped" in procs.log("bridge")
    # a ROS node that starts after the trial gets the latched instance (transient local)
    (tmp_path / "late.py").write_text(LATE_LISTENER)
    late = procs.ros("late", [str(tmp_path / "late.py")])
    assert late.wait(timeout=30) == 0, procs.log("late")
    seen = json.loads(procs.log("late").strip().splitlines()[-1])
    assert json.loads(seen["instance"]) == t["problem_instance"] and seen["stamp"] == t["start_time"]
    assert seen["clock"] >= t["start_time"]  # /clock (rosgraph_msgs/Clock) carries the simulated time


def test_a_ros_node_that_leaves_and_then_the_bridge_killed_mid_trial_are_lost_controllers(ros_router, procs, tmp_path):
    runner, results = ic_runner(procs, ros_router, tmp_path, duration=60, trials=2, extra=["--step-budget", "5"])
    bridge = procs.bridge(ros_router)
    for trial, sent in enumerate((tmp_path / "sent0.jsonl", tmp_path / "sent1.jsonl")):
        ctl = procs.ros(f"controller{trial}", ["-m", "fmrc.controllers.ros2.integrator_chains", "--sent-log", str(sent)])
        assert wait_until(lambda: sent.exists() and len(sent.read_text().splitlines()) > 20, timeout=40), \
            procs.log(f"controller{trial}") + procs.log("bridge")
        if trial == 0:  # the ROS node stops (SIGTERM): it leaves the ROS graph, the bridge withdraws its identity
            ctl.terminate()
            ctl.wait(timeout=10)
            assert wait_until(lambda: len(load(results)["trials"]) == 1 if results.exists() else False, timeout=20), \
                procs.log("runner") + procs.log("bridge")
        else:  # the bridge dies (SIGKILL): its sessions and tokens go with it
            os.kill(bridge.pid, signal.SIGKILL)
    assert runner.wait(timeout=20) == 0, procs.log("runner")
    first, second = load(results)["trials"]
    assert first["end_reason"] == second["end_reason"] == "controller_lost", (first["end_reason"], second["end_reason"])
    assert first["controller"].startswith("ros2_bridge/ic_controller/")
    assert second["controller"].startswith("ros2_bridge/ic_controller_2/")  # a new identity for a new controller
    assert "left the ROS graph" in procs.log("bridge")


def test_a_dubins_trial_with_a_ros2_controller_through_fmrc_run(ros_env, procs, tmp_path, endpoint):
    conf = tmp_path / "conf.json"
    conf.write_text(json.dumps({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [2, 2]},
        "e-agents": [], "number_trials": 1, "duration_bounds": [3, 3], "number_goals_bounds": [1, 1]}))
    results = tmp_path / "results.json"
    session = subprocess.Popen(
        [sys.executable, "-m", "fmrc", "run", "dubins-traffic", "--controller", "ros2", "--listen", endpoint,
         "--trialconf", str(conf), "--seed", "4", "--clock", "lockstep", "--step-budget", "5", "--results", str(results)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO,
        env={**os.environ, "FMRC_ROS2_PYTHON": str(ROS_PYTHON)}, start_new_session=True)
    procs.procs.append(session)
    ctl = procs.ros("controller", ["-m", "fmrc.controllers.ros2.dubins_traffic", "--trials", "1"])
    out, _ = session.communicate(timeout=120)
    assert session.returncode == 0, out + procs.log("controller")
    (t,) = load(results)["trials"]
    assert t["end_reason"] == "duration" and t["steps"] > 0
    assert t["controller"].startswith("ros2_bridge/dubins_controller/"), t["controller"]
    assert t["rejected_input_counts"] == {} or set(t["rejected_input_counts"]) <= {"stale"}
    assert len(t["trajectory"]) == t["steps"] + 1 and t["step_budget_expired"] == 0  # the ROS node answered every state
    assert ctl.wait(timeout=20) == 0, procs.log("controller")


CART_CONF = {"version": 0, "problem_domain": "cart_clearing", "number_trials": 1, "time_limit_bounds": [30, 30],
             "carts_bounds": [1, 1], "rows_bounds": [1, 1], "cols_bounds": [2, 2], "fill_bounds": [0.5, 0.5],
             "object_cells_bounds": [1, 1], "priority_levels_bounds": [1, 1], "partner_strategies": ["none"],
             "arrival_variants": ["on_ready"], "grasp_failure_bounds": [0.0, 0.0], "grasp_max_attempts_bounds": [1, 1],
             "perception_delay_bounds": [0.2, 0.2], "bin_signal_delay_bounds": [0.3, 0.3],
             "travel_time_bounds": [0.5, 0.5]}


def test_a_cart_clearing_trial_with_a_ros2_controller_through_fmrc_run(ros_env, procs, tmp_path, endpoint):
    """sensor_msgs/JointState in, std_msgs/Float64MultiArray out, every std_srvs/Trigger service of the
    station and the tool called from ROS: the example node clears the cart and it is counted."""
    from fmrc.domains.cart_clearing.score import score_trial

    (tmp_path / "conf.json").write_text(json.dumps(CART_CONF))
    results = tmp_path / "results.json"
    session = subprocess.Popen(
        [sys.executable, "-m", "fmrc", "run", "cart-clearing", "--controller", "ros2", "--listen", endpoint,
         "--trialconf", str(tmp_path / "conf.json"), "--seed", "5", "--clock", "lockstep", "--step-budget", "5",
         "--monitor-wait", "60", "--results", str(results)],  # a loaded machine once kept the monitor 10 s behind
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO,
        env={**os.environ, "FMRC_ROS2_PYTHON": str(ROS_PYTHON)}, start_new_session=True)
    procs.procs.append(session)
    ctl = procs.ros("controller", ["-m", "fmrc.controllers.ros2.cart_clearing", "--trials", "1"])
    out, _ = session.communicate(timeout=120)
    assert session.returncode == 0, out + procs.log("controller")
    (t,) = load(results)["trials"]
    assert t["controller"].startswith("ros2_bridge/cart_controller/"), t["controller"]
    assert t["end_reason"] == "all_carts", (t["end_reason"], procs.log("controller")[-2000:])
    # every state answered in time by a command of the right length, nothing rejected
    assert t["rejected_input_counts"] == {} and t["step_budget_expired"] == 0, (t["rejected_inputs"],
                                                                                 t["step_budget_expired"])
    # the Trigger services crossed both ways: the runner's answers are the ROS responses the node acted on
    calls = {e["kind"]: e["success"] for e in t["events"] if e["kind"] in ("ready", "grasp", "release", "done")}
    assert calls == {"ready": True, "grasp": True, "release": True, "done": True}, t["events"]
    assert t["monitor"] is not None, t.get("monitor_missing")
    s = score_trial(t)
    assert s["carts_counted"] == 1 and s["infractions"] == 0, s["cart_outcomes"]
    assert ctl.wait(timeout=20) == 0, procs.log("controller")


ROS_SERVER = """
import sys, threading
import rclpy
from dynamaestro.srv import DMMode
from rclpy.executors import SingleThreadedExecutor
from fmrc.bridge_ros.bridge import Bridge
from fmrc.bus import BusConfig
from fmrc.domains.spec import Domain, ProtocolEntry
from fmrc.msgs import ModeReply, ModeRequest

rclpy.init()
# a service the controller serves (no domain has one yet): the bridge makes Zenoh queries ROS calls
entry = ProtocolEntry("probe/ask", ModeRequest, ("runner",), ("controller",), "asked of the controller",
                      reply=ModeReply, service=True, ros_type="dynamaestro/srv/DMMode")
domain = Domain("probe", "Probe", "a one-key domain", (entry,), lambda commands, bus_args: None)
server = rclpy.create_node("ros_server")
server.create_service(DMMode, "/probe/ask", lambda req, resp: setattr(resp, "result", req.mode == 5) or resp)
spinner = SingleThreadedExecutor()
spinner.add_node(server)
threading.Thread(target=spinner.spin, daemon=True).start()
bridge = Bridge(domain, BusConfig(connect=[sys.argv[1]]))
print("ready", flush=True)
try:
    bridge.spin()
finally:
    bridge.close()
"""


def test_a_service_the_ros_side_serves_is_called_from_zenoh(ros_router, procs, tmp_path):
    from fmrc.bus import BusError
    from fmrc.msgs import ModeReply, ModeRequest

    (tmp_path / "server.py").write_text(ROS_SERVER)
    procs.ros("server", [str(tmp_path / "server.py"), ros_router])
    with Bus(BusConfig(connect=[ros_router]), "test_runner") as bus:
        def answer(mode):
            try:
                return bus.call("probe/ask", ModeRequest(mode), ModeReply, timeout=3.0).result
            except BusError:
                return None
        assert wait_until(lambda: answer(5) is True, timeout=30), procs.log("server")
        assert answer(4) is False  # the ROS server's own answer, carried back
