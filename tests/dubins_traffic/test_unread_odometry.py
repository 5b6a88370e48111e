"""The maestro puts the ground truth (an e-agent's odometry, the state) only while a subscriber matches
its key: a subscriber gets every state's, and the latched value of a key nobody reads is still the
newest pose."""

from __future__ import annotations

import json
import sys

from fmrc.domains.dubins_traffic.messages import ModelStates, Odometry
from fmrc.domains.dubins_traffic.protocol import MODE, MODEL_STATES, odom_key
from fmrc.launch import stop_process

from ..conftest import recorded_trials, start, start_trial
from ..test_bus import wait_until


def test_an_e_agents_odometry_reaches_its_subscriber_every_state_and_the_latch_holds_the_newest(
        router, bus_factory, tmp_path):
    conf = tmp_path / "conf.json"
    conf.write_text(json.dumps({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [2, 3]},
        "e-agents": [{"type": "fmrc/wander", "name": "a0"}, {"type": "fmrc/wander", "name": "a1"}],
        "duration_bounds": [2, 2]}))
    results, log = tmp_path / "results.json", tmp_path / "maestro.log"
    proc = start([sys.executable, "-m", "fmrc", "node", "dubins-maestro", "--connect", router, "--trials", "1",
                  "--seed", "7", "--trialconf", str(conf), "--results", str(results), "--eagents", "maestro",
                  "--clock", "lockstep", "--step-budget", "0.02", "--lost-after", "0"], log)
    try:
        ctl = bus_factory("test_controller")
        states: list[ModelStates] = []
        read: list[Odometry] = []
        ctl.subscribe(MODEL_STATES, ModelStates, states.append)
        bus_factory("fmrc_test_reader").subscribe(odom_key("a0"), Odometry, read.append)

        assert start_trial(ctl, MODE), log.read_text()
        # nobody answers for the ego: every state comes after the 20 ms step budget, 40 of them
        assert recorded_trials(results), log.read_text()
        assert wait_until(lambda: len(states) == 41 and len(read) == 41, timeout=5), (len(states), len(read))
        cars = states[-1].name
        for state, odom in zip(states, read, strict=True):
            assert odom.header.stamp == state.header.stamp
            assert odom.pose.pose == state.pose[cars.index("a0")]
        latched = ctl.get_latched(odom_key("a1"), Odometry)  # never subscribed: held, not put
        assert latched is not None and latched.header.stamp == states[-1].header.stamp
        assert latched.pose.pose == states[-1].pose[cars.index("a1")]
        assert latched.pose.pose != states[0].pose[cars.index("a1")]  # it drove: the newest, not the first
    finally:
        stop_process(proc, grace=5)


def test_a_state_nobody_subscribes_to_is_held_and_its_latch_answers_with_the_last_one(router, bus_factory, tmp_path):
    """With the e-agents, the tracker and the monitor in the maestro (`fmrc run`'s defaults) nobody
    reads `gazebo/model_states`: it is not put, and a late joiner still gets the trial's last state."""
    conf = tmp_path / "conf.json"
    conf.write_text(json.dumps({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [2, 3]},
        "e-agents": [{"type": "fmrc/wander", "name": "a0"}], "duration_bounds": [1, 1]}))
    results, log = tmp_path / "results.json", tmp_path / "maestro.log"
    proc = start([sys.executable, "-m", "fmrc", "node", "dubins-maestro", "--connect", router, "--trials", "1",
                  "--seed", "3", "--trialconf", str(conf), "--results", str(results), "--monitor", "maestro",
                  "--clock", "lockstep", "--step-budget", "0.02", "--lost-after", "0"], log)
    try:
        ctl = bus_factory("test_controller")

        assert start_trial(ctl, MODE), log.read_text()
        trials = recorded_trials(results)
        assert trials, log.read_text()
        t = trials[0]
        assert t["monitor"] is not None and t["monitor"]["steps"] == t["steps"] + 1  # the hosted monitor saw every state
        latched = bus_factory("fmrc_test_late").get_latched(MODEL_STATES, ModelStates)
        assert latched is not None and latched.last
        assert [latched.header.stamp.sec, latched.header.stamp.nanosec] == t["trajectory"][-1][:2]
    finally:
        stop_process(proc, grace=5)
