"""Lawful overtaking of the reference controller on hand-made scenarios, in process, without a bus.

A 2x2 grid of 10 m segments: the ego car starts at the beginning of the right
lane of s_0_0_1_0 (8.8 m between the squares).  The maestro core steps the
cars, the e-agents' and the controller's own policies answer every state (the
controller sees only cars within the sensing radius), and the monitor core
judges it.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from fmrc.controllers.dubins_traffic.driving import DrivingPolicy
from fmrc.domains.dubins_traffic.eagents import EAgent
from fmrc.domains.dubins_traffic.instance import TrialsConfig
from fmrc.domains.dubins_traffic.lanes import LaneGeometry
from fmrc.domains.dubins_traffic.messages import twist
from fmrc.domains.dubins_traffic.monitor import MonitorCore
from fmrc.domains.dubins_traffic.paths import project
from fmrc.domains.dubins_traffic.runner import MaestroCore, Mode

SEGMENT = (0, 0, 1, 0)
PARKED = {"stop_probability": 1.0, "stop_bounds": [60, 60]}  # a blocker that stops mid-lane and stays


def run(agents, seconds=24.0):
    """agents: (name, strategy, params, (segment, forward, s)) each.  Returns the monitor, the ego
    car's (time, s, lateral offset) along the right lane of SEGMENT, and every car's x per step."""
    conf = TrialsConfig.from_dict({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 10, "transform": [0, 0, 0], "shape": [2, 2]},
        "e-agents": [{"type": f"fmrc/{s}", "name": n, "params": p} for n, s, p, _ in agents],
        "duration_bounds": [600, 600], "number_trials": 1, "number_goals_bounds": [1, 1]})
    core = MaestroCore(conf, seed=3, clock="lockstep")
    core.begin(0)
    t = core.trial
    geo = LaneGeometry(t.instance.rnd, t.instance.vehicle.width)
    lane = geo.right_lane(SEGMENT, True)
    t.poses[0] = lane.pose_at(0.5).reshape(3)
    for i, (*_, (seg, forward, s)) in enumerate(agents, 1):
        t.poses[i] = geo.right_lane(seg, forward).pose_at(s).reshape(3)
    t.instance = inst = replace(t.instance, spawn={c: tuple(map(float, p)) for c, p in zip(t.cars, t.poses)})
    assert core.handle_mode(Mode.START, 0)[0]
    ego = DrivingPolicy(inst)
    eagents = {n: EAgent(n, inst, s, p, seed=k) for k, (n, s, p, _) in enumerate(agents)}
    monitor = MonitorCore(inst, t.cars)
    monitor.observe(t.last_stamp_ns, t.cars, t.poses, t.u)
    track, xs = [], []
    while t.steps * core.period_ns / 1e9 < seconds:
        now = t.steps * core.period_ns / 1e9
        near = {c: t.poses[i].copy() for i, c in enumerate(t.cars)
                if i and math.dist(t.poses[i, :2], t.poses[0, :2]) <= inst.sensing_radius}
        core.handle_velocity("ego", twist(*ego.act(now, t.poses[0].copy(), near)), 0)
        for name, agent in eagents.items():
            core.handle_velocity(name, twist(*agent.act(now, t.cars, t.poses.copy(), t.u.copy())), 0)
        core.step(wall_ns=0)
        monitor.observe(t.last_stamp_ns, t.cars, t.poses, t.u)
        s, lat, _ = project(lane, t.poses[0])
        track.append((now, s, lat))
        xs.append(t.poses[:, 0].copy())
    return monitor, np.array(track), np.array(xs), lane, geo.lane_width


def on_segment(track, lane):
    return track[(track[:, 1] >= 0) & (track[:, 1] <= lane.length)]


def test_a_car_standing_in_the_lane_is_overtaken_in_the_free_other_lane_lawfully():
    blocker_s = 4.4
    monitor, track, xs, lane, lane_w = run([("blocker", "blocker", PARKED, (SEGMENT, True, blocker_s))])
    ego = monitor.summary()["ego"]
    assert ego["collisions"] == 0 and not [f for f in monitor.infractions if f.kind == "collision"]
    assert xs[-1, 1] == xs[0, 1]  # the blocker never moved
    seg = on_segment(track, lane)
    wrong = seg[seg[:, 2] > lane_w / 2]
    assert len(wrong) and wrong[:, 1].min() < blocker_s < wrong[:, 1].max()  # it passed in the other lane
    assert seg[seg[:, 1] > blocker_s + 2.0][:, 2].max() < 0.1  # and was back in its lane well before the end
    assert track[-1, 1] > lane.length  # and drove on
    assert ego["wrong_lane_s"] > 1.0 and ego["wrong_lane_unnecessary_s"] == 0.0
    assert not [f for f in monitor.infractions if f.kind in ("wrong_lane", "off_road") and "ego" in f.cars]
    assert ego["off_road_s"] == 0.0 and ego["lane_departures_while_others_move"] == 0


def test_the_ego_car_waits_behind_the_blocker_while_a_car_comes_the_other_way():
    blocker_s = 4.4
    monitor, track, xs, lane, lane_w = run([
        ("blocker", "blocker", PARKED, (SEGMENT, True, blocker_s)),
        ("oncoming", "wander", {"speed": 0.3}, (SEGMENT, False, 2.5)),  # from x = 6.9 towards the ego
    ], seconds=30.0)
    ego = monitor.summary()["ego"]
    assert ego["collisions"] == 0 and not [f for f in monitor.infractions if f.kind == "collision"]
    ego_x, oncoming_x = xs[:, 0], xs[:, 2]
    in_other_lane = (track[:, 2] > 0.25 * lane_w) & (track[:, 1] > 0) & (track[:, 1] < lane.length)
    assert in_other_lane.any()  # it did overtake in the end...
    first = int(np.argmax(in_other_lane))
    assert track[first, 0] > 8.0  # ...after waiting (it stood behind the blocker from t ~ 4.5 s)...
    assert oncoming_x[first] < ego_x[first]  # ...only once the oncoming car had gone by
    assert (oncoming_x[in_other_lane] < ego_x[in_other_lane]).all()
    assert ego["wrong_lane_unnecessary_s"] == 0.0


def test_the_ego_car_stays_in_its_lane_when_the_lane_is_not_blocked():
    monitor, track, xs, lane, lane_w = run([
        ("slow", "wander", {"speed": 0.2}, (SEGMENT, True, 2.0)),  # slower, but moving
        ("oncoming", "wander", {"speed": 0.5}, (SEGMENT, False, 1.0)),
    ], seconds=20.0)
    ego = monitor.summary()["ego"]
    seg = on_segment(track, lane)
    assert np.abs(seg[:, 2]).max() < 0.1  # never left its lane
    assert ego["wrong_lane_s"] == 0.0 and ego["collisions"] == 0 and ego["lane_departures"] == 0
    gaps = xs[:, 1] - xs[:, 0]
    assert gaps[xs[:, 1] < 9.0].min() > 0.3  # followed at a distance, bodies never touching
