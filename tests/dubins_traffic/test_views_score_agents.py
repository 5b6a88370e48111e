"""Plots, rerun recordings, scoring, e-agents and the pose tracker, without a bus."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmrc.domains.dubins_traffic.dynamics import step
from fmrc.domains.dubins_traffic.eagents import EAgent
from fmrc.domains.dubins_traffic.instance import EAgentSpec, ProblemInstance, TrialsConfig
from fmrc.domains.dubins_traffic.monitor import monitor_record
from fmrc.domains.dubins_traffic.roads import RoadNetwork
from fmrc.domains.dubins_traffic.runner import MaestroCore, Mode
from fmrc.domains.dubins_traffic.score import rule_2016, score_results, weighted_score
from fmrc.domains.dubins_traffic.tracker import TrackerConfig, TrackerCore
from fmrc.events import TrialDone

from ..conftest import fixture_path


def simulated_trial(strategies=("wander", "blocker"), seconds=12, seed=1, params=None, ego="reference",
                    all_way_stop=False) -> dict:
    """A trial played in-process: e-agents drive with their real policies, the ego car with the
    reference controller's policy (true poses within the sensing radius) or stands still."""
    from fmrc.controllers.dubins_traffic.driving import DrivingPolicy

    conf = TrialsConfig.from_dict({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [0.5, -1, 0.4], "shape": [3, 3]},
        "e-agents": [{"type": f"fmrc/{s}", "name": f"a{i}", "params": (params or {}).get(s, {})}
                     for i, s in enumerate(strategies)],
        "duration_bounds": [seconds, seconds], "number_trials": 1, "all_way_stop": all_way_stop})
    core = MaestroCore(conf, seed, clock="lockstep", period=0.05)
    core.begin(0)
    core.handle_mode(Mode.START, 1)
    inst = core.trial.instance
    agents = {a.name: EAgent(a.name, inst, a.strategy, a.params, seed=k) for k, a in enumerate(inst.e_agents)}
    policy = DrivingPolicy(inst) if ego == "reference" else None
    from fmrc.domains.dubins_traffic.messages import twist

    while True:
        t = core.trial
        speeds = t.u.copy()
        if policy is not None:
            near = {c: t.poses[i] for i, c in enumerate(t.cars)
                    if i and np.hypot(*(t.poses[i, :2] - t.poses[0, :2])) <= inst.sensing_radius}
            core.handle_velocity("ego", twist(*policy.act(t.steps * 0.05, t.poses[0], near)), 0)
        for name, agent in agents.items():
            u, w = agent.act(t.steps * 0.05, t.cars, t.poses, speeds)
            core.handle_velocity(name, twist(u, w), 0)
        for ev in core.step(wall_ns=0):
            if isinstance(ev, TrialDone):
                ev.record["monitor"] = monitor_record(ev.record)
                return ev.record


def test_wanderers_and_blockers_keep_their_lanes_and_blockers_stop_and_drive_on():
    trial = simulated_trial(seconds=20, params={"blocker": {"stop_probability": 1.0, "stop_bounds": [1, 2]}})
    cars = trial["monitor"]["summary"]["cars"]
    for name in ("ego", "a0", "a1"):
        assert cars[name]["off_road_s"] == 0 and cars[name]["wrong_lane_s"] == 0 and cars[name]["collisions"] == 0
    from fmrc.domains.dubins_traffic.record import trajectory_poses

    _, _, poses, inputs = trajectory_poses(trial)
    speed = inputs[:, 2, 0]
    stopped = speed < 1e-3
    assert stopped[20:].any() and (speed[20:] > 0.3).any()  # the blocker stood and drove again
    travelled = np.hypot(*np.diff(poses[:, 2, :2], axis=0).T).sum()
    assert travelled > 3.0


def test_a_rule_breaker_drives_against_the_traffic_and_the_monitor_sees_it():
    trial = simulated_trial(strategies=("wander",), seconds=15, params={"wander": {"rule_breaking": 1.0}})
    assert trial["monitor"]["summary"]["cars"]["a0"]["wrong_lane_s"] > 1.0


def test_follower_heads_for_the_ego_car():
    net = RoadNetwork.grid(3, 3, 3.0)
    inst = ProblemInstance(goals=((0, 0),), rnd=net, e_agents=(EAgentSpec("f", "x/follower", "follower", {}),))
    agent = EAgent("f", inst, "follower", {}, seed=0)
    poses = np.array([[6.0, 6.3, math.pi], [0.3, 0.9, math.pi / 2]])  # ego near (2, 2), follower near (0, 0)
    d0 = np.hypot(*(poses[1, :2] - poses[0, :2]))
    for _ in range(400):
        u, w = agent.act(0.0, ["ego", "f"], poses, np.zeros(2))
        poses[1] = step(poses[1], u, w, 0.05)
    assert np.hypot(*(poses[1, :2] - poses[0, :2])) < min(d0 / 2, 3.0)
    with pytest.raises(ValueError, match="unknown e-agent strategy"):
        EAgent("f", inst, "teleport", {}, seed=0)


def test_tracker_sensing_radius_rate_latency_noise_and_dropouts():
    names = ["ego", "near", "far"]
    poses = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    core = TrackerCore(3.0, TrackerConfig(rate=10, latency=0.2), seed=0)
    out = [(k, m) for k in range(40) for m in core.observe(k * 50_000_000, names, poses)]
    assert len(out) == 18  # 10 Hz over 2 s (20), those of the last 0.2 s still in flight
    k, first = out[0]
    assert k == 4 and first.header.stamp.to_ns() == 0 and first.name == ["ego", "near"]
    noisy = TrackerCore(3.0, TrackerConfig(noise_xy=0.05, dropout=0.5), seed=1)
    got = [m for k in range(200) for m in noisy.observe(k * 50_000_000, names, poses)]
    assert 60 < len(got) < 140 and noisy.dropped == 200 - len(got)
    xs = np.array([m.pose[0].position.x for m in got])
    assert 0.02 < xs.std() < 0.08


def test_scores_the_2016_rule_the_weights_and_curves():
    crit = {"started": True, "collisions": 0, "e_agents": 2, "rows": 3, "cols": 4, "unique_goal_visits": 5,
            "off_road_s": 0.5, "time_to_begin_s": 1.0, "goals_fraction": 1.0, "lane_departures": 2,
            "off_road_fraction": 0.01, "wrong_lane_fraction": 0.0}
    assert rule_2016(crit) == 2 * 3 * 4 * 5
    assert rule_2016({**crit, "off_road_s": 4.0}) == 2 * 3 * 4 * 5 / 4
    assert rule_2016({**crit, "collisions": 1}) == -1
    assert rule_2016({**crit, "started": False}) == 0
    assert weighted_score(crit) == pytest.approx(-0.1 + 10 - 1.0 - 0.1)
    assert weighted_score(crit, {"lane_departures": 0.0}) == pytest.approx(-0.1 + 10 - 0.1)
    with pytest.raises(ValueError, match=r"weights: Object contains unknown field `speed` - at `\$`"):
        weighted_score(crit, {"speed": 1})
    trial = simulated_trial(seconds=5, ego="still")
    scores = score_results([{"trials": [trial, trial]}])
    t = scores["trials"][0]
    assert t["goals_fraction"] == 0.0 and t["score_2016"] == 0.0  # the ego car stood still
    assert scores["curves"]["e_agents"]["2"]["trials"] == 2 and "3x3" in scores["curves"]["road_size"]


def test_plot_of_an_rnd_an_instance_and_a_trial_and_the_rerun_recording(tmp_path):
    from PIL import Image

    from fmrc.domains.dubins_traffic.app import plot_file
    from fmrc.domains.dubins_traffic.replay import entity_paths, record_trial
    from fmrc.results import ResultsWriter

    trial = simulated_trial(seconds=4)
    results = tmp_path / "results.json"
    ResultsWriter(results, {"seed": 1}).append(trial)
    for src in (fixture_path("dubins_traffic-rnd-square.rnd"), results):
        png = plot_file(src, tmp_path / (src.name + ".png"))
        img = np.asarray(Image.open(png).convert("L"))
        assert img.shape[0] > 400 and img.std() > 20  # not a blank canvas
    rrd = record_trial(trial, tmp_path / "trial.rrd")
    paths = entity_paths(rrd)
    for car in trial["cars"]:
        assert f"/world/cars/{car}/body" in paths and f"/world/cars/{car}/path" in paths and f"/labels/{car}" in paths
    assert {"/world/roads", "/world/lanes", "/world/goals"} <= paths
