"""The ROS 2 bridge hosted in the runner's process (`fmrc node dynamaestro --ros2`): rclpy controllers
in their own processes play through it, and its ROS side going away is recorded as a lost controller."""

from __future__ import annotations

import json

from fmrc.bus import Bus, BusConfig, wait_for_endpoint
from fmrc.results import load

from ..test_bus import wait_until
from .test_bridge import BAD_CONTROLLER, assert_exact_lockstep


def ic_conf(tmp_path, duration: float):
    conf = tmp_path / "conf.json"
    conf.write_text(json.dumps({"version": 0, "problem_domain": "integrator_chains", "duration_bounds": [duration] * 2,
                                "output_dim_bounds": [1, 1], "number_integrators_bounds": [3, 3],
                                "period_bounds": [0.02, 0.02]}))
    return conf


def hosted_runner_argv(endpoint: str, conf, results, trials: int, *extra: str) -> list[str]:
    return ["-m", "fmrc", "node", "dynamaestro", "--ros2", "--listen", endpoint, "--trials", str(trials), "--seed", "5",
            "--trialconf", str(conf), "--results", str(results), "--clock", "lockstep", *extra]


# a ROS node that takes /clock and the labels (the example controller takes neither): the hosted runner
# publishes both only while heard, and the bridge listens to them only once a ROS node subscribes
CLOCK_LISTENER = """
import json, time
import rclpy
from dynamaestro.msg import LabelStamped
from rosgraph_msgs.msg import Clock
rclpy.init()
node = rclpy.create_node("clock_listener")
clocks, labels = [], []
node.create_subscription(Clock, "/clock", lambda m: clocks.append((m.clock.sec, m.clock.nanosec)), 1000)
node.create_subscription(LabelStamped, "/dynamaestro/loutput",
                         lambda m: labels.append((m.header.stamp.sec, m.header.stamp.nanosec)), 1000)
while not (node.count_publishers("/clock") and node.count_publishers("/dynamaestro/loutput")):
    rclpy.spin_once(node, timeout_sec=0.1)  # discovery of the bridge's publishers (the runner's process)
print("discovered", flush=True)
began = last = time.monotonic()
while time.monotonic() - (last if clocks else began) < (3 if clocks else 60):
    before = len(clocks)
    rclpy.spin_once(node, timeout_sec=0.2)
    if len(clocks) > before:
        last = time.monotonic()
print(json.dumps({"clocks": clocks, "labels": labels}), flush=True)
"""


def test_lockstep_trials_through_the_hosted_bridge_are_exact_and_name_the_ros_controller(ros_env, procs, tmp_path,
                                                                                         endpoint):
    sent = tmp_path / "sent.jsonl"
    listener = procs.ros("listener", ["-c", CLOCK_LISTENER])
    results = tmp_path / "results.json"
    # a budget no scheduling hiccup of a loaded machine reaches: every state is answered in time
    runner = procs.ros("runner", hosted_runner_argv(endpoint, ic_conf(tmp_path, 2), results, 2, "--step-budget", "5"))
    assert wait_for_endpoint(endpoint, timeout=30), procs.log("runner")
    # the listener has found the bridge's publishers before any trial starts (a lockstep session of two 2 s
    # trials can be over within the time DDS discovery takes on a loaded machine)
    assert wait_until(lambda: "discovered" in procs.log("listener"), timeout=60), procs.log("listener")
    ctl = procs.ros("controller", ["-m", "fmrc.controllers.ros2.integrator_chains", "--trials", "2",
                                   "--sent-log", str(sent)])
    with Bus(BusConfig(connect=[endpoint]), "test_watcher") as bus:  # what `fmrc nodes` lists
        # the bridge's own identity, a second token on the runner's session (the runner's pid)
        assert wait_until(lambda: f"ros2_bridge/{runner.pid}@" in " ".join(bus.alive_nodes()), timeout=30), \
            procs.log("runner")
    assert runner.wait(timeout=90) == 0, procs.log("runner") + procs.log("controller")
    assert ctl.wait(timeout=20) == 0, procs.log("controller")
    trials = load(results)["trials"]
    assert len(trials) == 2
    # behind the hosted bridge: the ROS node's name, in the runner's process
    assert_exact_lockstep(trials, sent, "ros2_bridge/ic_controller/")
    assert all(t["controller"].endswith(f"/{runner.pid}@" + t["controller"].rsplit("@", 1)[1]) for t in trials)
    assert "hosted on the runner's session" in procs.log("runner")
    # /clock and the labels reached the ROS node that takes them, up to the last state of the last trial
    assert listener.wait(timeout=90) == 0, procs.log("listener")
    heard = json.loads(procs.log("listener").strip().splitlines()[-1])
    last_state = trials[-1]["trajectory"][-1][:2]
    assert heard["clocks"][-1] == last_state and heard["labels"][-1] == last_state, (heard, last_state)
    # each the stamp of a state: a trial's first (its start time, the instance's stamp) or a stepped one
    states = {tuple(t["start_time"]) for t in trials} | {tuple(row[:2]) for t in trials for row in t["trajectory"]}
    assert all(tuple(c) in states for c in heard["clocks"] + heard["labels"])


def test_bad_ros_messages_through_the_hosted_bridge_are_rejected_as_over_zenoh(ros_env, procs, tmp_path, endpoint):
    """Hosted, a clean input reaches the runner as the decoded message itself (Publisher.put_decoded);
    a NaN (JSON null) and bytes that are no VectorStamped go the whole way: the same rejections as
    through the bridge process (test_bridge's bad controller) and over Zenoh."""
    results = tmp_path / "results.json"
    runner = procs.ros("runner", hosted_runner_argv(endpoint, ic_conf(tmp_path, 30), results, 1))
    assert wait_for_endpoint(endpoint, timeout=30), procs.log("runner")
    (tmp_path / "bad.py").write_text(BAD_CONTROLLER)
    bad = procs.ros("bad", [str(tmp_path / "bad.py")])
    assert bad.wait(timeout=60) == 0, procs.log("bad") + procs.log("runner")
    assert runner.wait(timeout=30) == 0, procs.log("runner")
    (t,) = load(results)["trials"]
    assert t["controller"].startswith("ros2_bridge/bad_controller/") and t["realizable"] is False
    assert t["rejected_input_counts"] == {"malformed": 2, "wrong_length": 1}, t["rejected_inputs"]
    nan = [r for r in t["rejected_inputs"] if r["reason"] == "malformed" and "null" in r.get("detail", "")]
    assert nan, t["rejected_inputs"]  # the NaN as the runner's decode saw it: null where a number must be


# the runner of `fmrc node dynamaestro --ros2`, in this process; once the ROS node of the second trial has
# answered 20 states (its --sent-log), ROS is shut down in the runner's process: the bridge's thread ends
RUNNER_LOSING_ROS = """
import sys, threading, time
from pathlib import Path
import rclpy
from fmrc.cli import main

sent = Path(sys.argv[1])

def shut_ros_down():
    while not (sent.exists() and len(sent.read_text().splitlines()) > 20):
        time.sleep(0.05)
    print("shutting ROS down in the runner's process", file=sys.stderr, flush=True)
    rclpy.shutdown()

threading.Thread(target=shut_ros_down, daemon=True).start()
sys.exit(main(sys.argv[2:]))
"""


def test_a_ros_node_that_leaves_and_then_ros_gone_from_the_hosting_runner_are_lost_controllers(
        ros_env, procs, tmp_path, endpoint):
    results = tmp_path / "results.json"
    sent0, sent1 = tmp_path / "sent0.jsonl", tmp_path / "sent1.jsonl"
    (tmp_path / "runner.py").write_text(RUNNER_LOSING_ROS)
    # --lost-after 0: unanswered states never end a trial, only the controller's identity going away does
    runner = procs.ros("runner", [str(tmp_path / "runner.py"), str(sent1),
                                  *hosted_runner_argv(endpoint, ic_conf(tmp_path, 60), results, 2, "--step-budget", "5",
                                                      "--lost-after", "0")[2:]])
    for trial, sent in enumerate((sent0, sent1)):
        ctl = procs.ros(f"controller{trial}", ["-m", "fmrc.controllers.ros2.integrator_chains", "--sent-log", str(sent)])
        assert wait_until(lambda: sent.exists() and len(sent.read_text().splitlines()) > 20, timeout=40), \
            procs.log(f"controller{trial}") + procs.log("runner")
        if trial == 0:  # the ROS node stops (SIGTERM): it leaves the ROS graph, the bridge withdraws its identity
            ctl.terminate()
            ctl.wait(timeout=10)
            assert wait_until(lambda: len(load(results)["trials"]) == 1 if results.exists() else False, timeout=20), \
                procs.log("runner")
    assert runner.wait(timeout=30) == 0, procs.log("runner")
    first, second = load(results)["trials"]
    assert first["end_reason"] == second["end_reason"] == "controller_lost", (first["end_reason"], second["end_reason"])
    assert first["controller"].startswith("ros2_bridge/ic_controller/")
    assert second["controller"].startswith("ros2_bridge/ic_controller_2/")  # a new identity for a new controller
    log = procs.log("runner")
    assert "left the ROS graph" in log and "the hosted ROS 2 bridge stopped: withdrew ros2_bridge/ic_controller_2/" in log
    assert log.count("went away") >= 2  # both ended by the identity's liveliness token, not by silence


def test_a_runner_without_rclpy_refuses_ros2_in_one_line_before_it_opens_anything(tmp_path):
    import importlib.util
    import subprocess
    import sys

    import pytest

    from ..conftest import REPO

    if importlib.util.find_spec("rclpy") is not None:
        pytest.skip("this Python has rclpy: the runner would host the bridge")
    results = tmp_path / "results.json"
    out = subprocess.run([sys.executable, "-m", "fmrc", "node", "dynamaestro", "--ros2", "--listen", "tcp/127.0.0.1:0",
                          "--clock", "lockstep", "--results", str(results)], capture_output=True, text=True, timeout=60,
                         cwd=REPO)
    assert out.returncode == 2, out.stderr
    assert "--ros2 hosts the ROS 2 bridge in the runner" in out.stderr and "make ros2" in out.stderr
    assert not results.exists()  # refused before the results file (or the session) was opened
