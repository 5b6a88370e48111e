"""The maestro as its own process on a real bus: the protocol, and every bad velocity command."""

from __future__ import annotations

import json
import sys
import time

import numpy as np
import pytest

from fmrc.bus import BusError
from fmrc.domains.dubins_traffic.messages import EAgentCommands, ModelStates, Odometry, Twist, Vector3, twist
from fmrc.domains.dubins_traffic.protocol import (
    EAGENT_COMMANDS,
    INSTANCE,
    MODE,
    MODEL_STATES,
    ORGANISER_MODE,
    odom_key,
    velocity_key,
)
from fmrc.domains.dubins_traffic.runner import Mode
from fmrc.launch import stop_process
from fmrc.msgs import Header, ModeReply, ModeRequest, ProblemInstanceJSON, Time
from fmrc.results import load

from ..conftest import start
from ..test_bus import wait_until


@pytest.fixture
def maestro(router, tmp_path):
    conf = tmp_path / "conf.json"
    conf.write_text(json.dumps({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [2, 3]},
        "e-agents": [{"type": "fmrc/wander", "name": "a0"}], "number_e_agents_bounds": [0, 0],
        "duration_bounds": [2, 2], "umax": 0.7, "omega_max": 2.0}))
    results = tmp_path / "results.json"
    log = tmp_path / "maestro.log"
    proc = start([sys.executable, "-m", "fmrc", "node", "dubins-maestro", "--connect", router, "--trials", "1",
                  "--seed", "7", "--trialconf", str(conf), "--results", str(results)], log)
    yield results, proc, log
    stop_process(proc, grace=5)


def mode(bus, m):
    return bus.call(MODE, ModeRequest(int(m)), ModeReply, timeout=3.0).result


def _ready(bus) -> bool:
    try:
        return mode(bus, Mode.READY)
    except BusError:
        return False


def test_every_bad_velocity_command_is_rejected_and_recorded_and_nothing_crashes(maestro, bus_factory):
    results, proc, log = maestro
    ctl = bus_factory("test_controller")
    instances, odoms, states = [], [], []
    ctl.subscribe(INSTANCE, ProblemInstanceJSON, instances.append)
    ctl.subscribe(odom_key("ego"), Odometry, odoms.append)
    ctl.subscribe(MODEL_STATES, ModelStates, states.append)
    ego = ctl.publisher(velocity_key("ego"))
    other = ctl.publisher(velocity_key("a0"))
    batch = ctl.publisher(EAGENT_COMMANDS)  # the hosted e-agents' key: the same rules per command
    assert wait_until(lambda: _ready(ctl), timeout=20), log.read_text()
    latched = ctl.get_latched(INSTANCE, ProblemInstanceJSON)
    problem = json.loads(latched.problemjson)  # the instance is there before START
    assert problem["spawn"]["ego"] and not states

    ego.put(twist(0.2, 0.0))  # before START
    time.sleep(0.3)
    assert mode(ctl, Mode.START) is True
    assert wait_until(lambda: odoms and states)
    spawn = problem["spawn"]["ego"]
    assert odoms[0].pose.pose.xytheta() == pytest.approx(spawn, abs=1e-9)
    for payload in [
        b"not json at all",
        b'{"linear": {"x": NaN}, "angular": {"z": 0}}',
        b'{"linear": {"x": 1e999}, "angular": {"z": 0}}',
        b'{"speed": 1}',
        b"[0.1, 0.2]",
        b'{"linear": {"x": "fast"}, "angular": {}}',
    ]:
        ego.put_bytes(payload)
    ego.put(twist(5.0, -7.0))  # outside the bounds: applied clipped, recorded
    ego.put(Twist(Vector3(0.1, 0.3), Vector3(0.2, 0.0, 0.1)))  # a unicycle cannot slip sideways
    other.put(twist(0.1, 0.0))  # a0 is not in this trial
    header = Header(states[-1].header.stamp)
    batch.put_bytes(b'{"header": 1, "name": [], "twist": []}')
    batch.put(EAgentCommands(header, ["a0", "ego"], [twist(0.1, 0.0)]))  # a name without its twist
    batch.put(EAgentCommands(header, ["a0"], [twist(0.1, 0.0)]))  # as on a0's own key
    batch.put(EAgentCommands(header, ["a0"] * 1001, [twist(0.1, 0.0)] * 1001))  # over the bound: one rejection
    ego.put(twist(0.3, 0.1))
    assert wait_until(lambda: instances and instances[-1].problemjson == "", timeout=15), log.read_text()
    proc.wait(timeout=15)
    assert proc.returncode == 0, log.read_text()

    trial = load(results)["trials"][0]
    assert trial["rejected_input_counts"] == {"before_start": 1, "malformed": 9, "not_in_trial": 2}
    assert trial["violation_counts"] == {"input_bounds": 1, "ignored_components": 1}
    bounds = next(v for v in trial["violations"] if v["kind"] == "input_bounds")
    assert bounds["value"] == [5.0, -7.0] and bounds["applied"] == [0.7, -2.0]
    details = " ".join(r["detail"] for r in trial["rejected_inputs"])
    assert "malformed JSON" in details and "Number out of range" in details and "Twist" in details
    assert "invalid EAgentCommands" in details and "2 names but 1 twists" in details and "length <= 1000" in details
    assert {r["car"] for r in trial["rejected_inputs"] if r["reason"] == "not_in_trial"} == {"a0"}
    assert trial["end_reason"] == "duration" and trial["steps"] == 40
    assert trial["seed"] == 7 and trial["time_to_begin_s"] > 0.3
    assert trial["monitor"] is None  # no monitor on this bus: the scorer recomputes it
    assert "no monitor on the bus" in trial["monitor_missing"] and "no monitor report" in log.read_text()
    assert trial["controller"] == ctl.sender_id and trial["time_base"] == "simulated"
    speeds = {round(s.twist[0].linear.x, 6) for s in states}
    assert 0.3 in speeds and all(abs(v) <= 0.7 for v in speeds)
    assert "rejected (malformed)" in log.read_text()


def test_bad_mode_requests_do_not_crash_the_maestro(maestro, bus_factory):
    _, proc, log = maestro
    ctl = bus_factory("prober")
    assert wait_until(lambda: _ready(ctl), timeout=20), log.read_text()
    assert mode(ctl, 42) is False and mode(ctl, Mode.RESTART) is False
    with pytest.raises(BusError, match="refused"):
        ctl.call(MODE, {"mode": "start"}, ModeReply)
    # RESET is the organiser's: refused on the controller's key, served on the organiser's
    assert mode(ctl, Mode.RESET) is False
    assert ctl.call(ORGANISER_MODE, ModeRequest(int(Mode.RESET)), ModeReply, timeout=3.0).result is True
    assert proc.poll() is None and _ready(ctl)
    assert "RESET and RESTART are served on dubins_traffic_maestro/organiser/mode" in log.read_text()


def test_the_e_agents_node_never_answers_a_trials_last_state_nor_replays_an_older_instance(bus_factory, router,
                                                                                            tmp_path):
    """A late answer to the state a trial ends with would be taken for the answer to the next
    trial's first state (and shift every answer by one state): the node does not send one."""
    from fmrc.domains.dubins_traffic.instance import TrialsConfig
    from fmrc.domains.dubins_traffic.messages import pose_msgs
    from fmrc.domains.dubins_traffic.runner import MaestroCore, Publish

    conf = TrialsConfig.from_dict({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [2, 3]},
        "e-agents": [{"type": "fmrc/wander", "name": "a0"}], "duration_bounds": [2, 2]})
    core = MaestroCore(conf, seed=1, clock="lockstep")
    offered = [e.msg for e in core.begin(10**18) if isinstance(e, Publish) and e.name == INSTANCE][0]
    inst = json.loads(offered.problemjson)
    bus = bus_factory("test_eagents_driver")
    answers: list[EAgentCommands] = []  # hosted: one message a state, every e-agent's command in it
    bus.subscribe(EAGENT_COMMANDS, EAgentCommands, answers.append)
    instance_pub = bus.publisher(INSTANCE, latched=True)
    states = bus.publisher(MODEL_STATES)
    proc = start([sys.executable, "-m", "fmrc", "node", "dubins-eagents", "--connect", router],
                 tmp_path / "eagents.log")
    try:
        instance_pub.put(offered)
        poses = pose_msgs(np.array([inst["spawn"]["ego"], inst["spawn"]["a0"]]))
        zero = [twist(0.0, 0.0)] * 2

        def state(k: int, last: bool = False) -> ModelStates:
            return ModelStates(Header(Time.from_ns(10**18 + k * 50_000_000)), ["ego", "a0"], poses, zero, last)

        assert wait_until(lambda: (states.put(state(0)), len(answers) >= 1)[1], timeout=30), \
            (tmp_path / "eagents.log").read_text()
        time.sleep(0.5)
        answers.clear()
        for k in range(1, 4):
            states.put(state(k))
            assert wait_until(lambda k=k: len(answers) == k, timeout=10)
        states.put(state(4, last=True))
        time.sleep(1.0)
        assert len(answers) == 3  # the last state got no answer
        assert all(a.name == ["a0"] and len(a.twist) == 1 for a in answers)
        assert [a.header.stamp.to_ns() for a in answers] == [10**18 + k * 50_000_000 for k in range(1, 4)]
        # an older trial's instance arriving late is not played again
        older = ProblemInstanceJSON(Time.from_ns(offered.stamp.to_ns() - 10**9), offered.problemjson)
        instance_pub.put(ProblemInstanceJSON(Time.from_ns(10**18 + 4 * 50_000_000), ""))  # the trial ends
        instance_pub.put(older)
        time.sleep(1.0)
        states.put(state(5))
        time.sleep(1.0)
        assert len(answers) == 3
        assert "older than the trial being played" in (tmp_path / "eagents.log").read_text()
    finally:
        stop_process(proc, grace=5)
