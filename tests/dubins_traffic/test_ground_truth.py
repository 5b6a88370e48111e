"""Organiser-only ground truth: the protocol names it, and the monitor records a subscriber to an
e-agent's odometry (Zenoh's matching status) with the non-organiser nodes alive at the time, and
to the state itself when the maestro runs every helper (nobody of the organiser's reads it then)."""

from __future__ import annotations

import json
import sys
import threading
import time

from fmrc.domains.dubins_traffic import protocol
from fmrc.domains.dubins_traffic.instance import EAgentSpec, ProblemInstance
from fmrc.domains.dubins_traffic.messages import ModelStates, MonitorReport, Odometry, pose_msgs, twist
from fmrc.domains.dubins_traffic.monitor_node import MonitorNode
from fmrc.domains.dubins_traffic.roads import RoadNetwork
from fmrc.launch import stop_process
from fmrc.msgs import Header, ProblemInstanceJSON, Time

from ..conftest import recorded_trials, start, start_trial


def test_the_protocol_names_model_states_and_e_agent_odometry_organiser_only_but_not_the_egos():
    by_key = {e.key: e for e in protocol.PROTOCOL}
    assert by_key[protocol.MODEL_STATES].organiser_only and "controller" not in by_key[protocol.MODEL_STATES].receivers
    assert by_key[protocol.ODOM].organiser_only
    assert not by_key[protocol.EGO_ODOM].organiser_only and by_key[protocol.EGO_ODOM].receivers == ("controller",)
    assert protocol.ground_truth_keys(["ego", "a0"]) == ["gazebo/model_states", "a0/odom"]
    # the hosted e-agents' commands are the organiser's too: no controller sends or reads them
    batch = by_key[protocol.EAGENT_COMMANDS]
    assert batch.organiser_only and "controller" not in batch.senders + batch.receivers
    assert sum(e.organiser_only for e in protocol.PROTOCOL) == 3


def _instance() -> str:
    net = RoadNetwork.from_segments([[0, 0, 1, 0], [1, 0, 2, 0]], length=3.0)
    inst = ProblemInstance(goals=((2, 0),), rnd=net, intersection_radius=1.0,
                           e_agents=(EAgentSpec("a0", "x/wander", "wander", {}),))
    return json.dumps(inst.to_dict())


def _play_trial(runner, instance_pub, states_pub, stamp_s: int, steps: int = 3) -> None:
    instance_pub.put(ProblemInstanceJSON(Time(stamp_s, 0), _instance()))
    time.sleep(0.3)
    for k in range(steps):
        header = Header(Time(stamp_s + 1, k * 50_000_000))
        states_pub.put(ModelStates(header, ["ego", "a0"], pose_msgs([(0.5, -0.3, 0.0), (4.5, -0.3, 0.0)]),
                                   [twist(0, 0), twist(0, 0)]))
        time.sleep(0.05)
    instance_pub.put(ProblemInstanceJSON(Time(stamp_s + 1, (steps - 1) * 50_000_000), ""))


def _monitor_and_runner(bus_factory):
    """A monitor node, a fake runner's instance and state publishers, and the reports the monitor sends
    (with the condition notified on each)."""
    MonitorNode(bus_factory("dubins_traffic_monitor"))
    runner = bus_factory("dubins_traffic_maestro")
    instance_pub = runner.publisher(protocol.INSTANCE, latched=True)
    states_pub = runner.publisher(protocol.MODEL_STATES, latched=True)
    reports: list[MonitorReport] = []
    got = threading.Condition()

    def on_report(r: MonitorReport) -> None:
        with got:
            reports.append(r)
            got.notify_all()

    bus_factory("fmrc_test_organiser").subscribe(protocol.REPORT, MonitorReport, on_report)
    return runner, instance_pub, states_pub, reports, got


def test_the_monitor_records_a_controller_subscribed_to_an_e_agents_odometry(bus_factory):
    runner, instance_pub, states_pub, reports, got = _monitor_and_runner(bus_factory)
    time.sleep(0.3)

    def wait_reports(n: int) -> None:
        with got:
            assert got.wait_for(lambda: len(reports) >= n, timeout=10)

    honest = bus_factory("honest_controller")  # its own odometry only
    honest.subscribe(protocol.EGO_ODOM, Odometry, lambda m: None)
    time.sleep(0.3)
    _play_trial(runner, instance_pub, states_pub, 100)
    wait_reports(1)
    assert reports[0].ground_truth_subscribers == []

    sneaky = bus_factory("sneaky_controller")
    sneaky.subscribe("a0/odom", Odometry, lambda m: None)
    time.sleep(0.3)
    _play_trial(runner, instance_pub, states_pub, 200)
    wait_reports(2)
    (seen,) = reports[1].ground_truth_subscribers
    assert seen["key"] == "a0/odom" and seen["time_s"] == 0.0
    assert any(n.startswith("sneaky_controller/") for n in seen["non_organiser_nodes_alive"])
    assert not any(n.startswith(("dubins_traffic_", "fmrc_")) for n in seen["non_organiser_nodes_alive"])


def test_a_monitor_two_trials_behind_reports_each_trial_with_all_its_states(bus_factory):
    """In fast lockstep the monitor lags: trials can end (their empty instances arrive) before their
    states have been handled; each is still reported, with every state."""
    runner, instance_pub, states_pub, reports, got = _monitor_and_runner(bus_factory)
    time.sleep(0.5)
    steps = {100: 3, 200: 4}
    for stamp_s, n in steps.items():  # both trials announced and ended before any of their states
        instance_pub.put(ProblemInstanceJSON(Time(stamp_s, 0), _instance()))
        time.sleep(0.2)
        instance_pub.put(ProblemInstanceJSON(Time(stamp_s + 1, (n - 1) * 50_000_000), ""))
        time.sleep(0.2)
    for stamp_s, n in steps.items():
        for k in range(n):
            states_pub.put(ModelStates(Header(Time(stamp_s + 1, k * 50_000_000)), ["ego", "a0"],
                                       pose_msgs([(0.5, -0.3, 0.0), (4.5, -0.3, 0.0)]), [twist(0, 0), twist(0, 0)]))
    with got:
        assert got.wait_for(lambda: len(reports) >= 2, timeout=10), reports
    assert {r.instance_stamp.sec: r.steps for r in reports} == steps


def test_a_controller_reading_the_state_is_recorded_when_the_maestro_runs_every_helper(router, bus_factory,
                                                                                       tmp_path):
    conf = tmp_path / "conf.json"
    conf.write_text(json.dumps({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [2, 3]},
        "e-agents": [{"type": "fmrc/wander", "name": "a0"}], "duration_bounds": [1, 1]}))
    results, log = tmp_path / "results.json", tmp_path / "maestro.log"
    proc = start([sys.executable, "-m", "fmrc", "node", "dubins-maestro", "--connect", router, "--trials", "1",
                  "--seed", "3", "--trialconf", str(conf), "--results", str(results), "--monitor", "maestro",
                  "--eagents", "maestro", "--tracker", "maestro", "--clock", "lockstep", "--step-budget", "0.02",
                  "--lost-after", "0"], log)
    try:
        sneaky = bus_factory("sneaky_controller")
        sneaky.subscribe(protocol.MODEL_STATES, ModelStates, lambda m: None)

        assert start_trial(sneaky, protocol.MODE), log.read_text()
        trials = recorded_trials(results)
        assert trials, log.read_text()
        seen = trials[0]["monitor"]["ground_truth_subscribers"]
        assert [g["key"] for g in seen] == [protocol.MODEL_STATES], seen
        assert any(n.startswith("sneaky_controller/") for n in seen[0]["non_organiser_nodes_alive"])
    finally:
        stop_process(proc, grace=5)
