"""All-way stops (``right_of_way``): first come first served, the tie-break, the turn's timeout,
running a stop, the monitor's infraction, and drivers that obey it, on hand-made crossings."""

from __future__ import annotations

import numpy as np

from fmrc.domains.dubins_traffic.instance import EAgentSpec, ProblemInstance
from fmrc.domains.dubins_traffic.lanes import LaneGeometry
from fmrc.domains.dubins_traffic.monitor import MonitorCore
from fmrc.domains.dubins_traffic.right_of_way import TURN_TIMEOUT, AllWayStop
from fmrc.domains.dubins_traffic.roads import RoadNetwork

# a crossing at vertex (1, 1), world (3, 3), and a corner (0, 1)-(0, 2) that is not a stop
NET = RoadNetwork.from_segments([[0, 1, 1, 1], [1, 1, 2, 1], [1, 0, 1, 1], [1, 1, 1, 2], [0, 1, 0, 2]], length=3.0)
INST = ProblemInstance(goals=((2, 1),), rnd=NET, all_way_stop=True,
                       e_agents=(EAgentSpec("a0", "x/wander", "wander", {}),))
GEO = LaneGeometry(NET, INST.vehicle.width)
W, L = INST.vehicle.width, INST.vehicle.length
AT_LINE = 2 * W + L / 2 + 0.05  # centre to vertex of a car standing at the stop line


def west(d=AT_LINE):  # eastbound, in the right lane of (0,1)->(1,1)
    return (3 - d, 3 - W, 0.0)


def south(d=AT_LINE):  # northbound, in the right lane of (1,0)->(1,1)
    return (3 + W, 3 - d, np.pi / 2)


def east(d=AT_LINE):  # westbound, in the right lane of (1,1)->(2,1)
    return (3 + d, 3 + W, np.pi)


INSIDE = (3.0, 3.0 - W / 2, 0.0)  # in the square
FAR = (4.5 + 3, 3 + W, np.pi)  # far east on (1,1)->(2,1), out of everything


def feed(rule, states, t0=0.0, dt=0.1):
    runs = []
    for k, cars in enumerate(states):
        names = sorted(cars)
        runs += rule.observe(t0 + k * dt, names, np.array([cars[n] for n in names], dtype=float))
    return runs


def test_only_crossings_of_three_or_more_roads_are_stops():
    assert AllWayStop(GEO, L).stops == {(1, 1)}


def test_first_come_first_served_and_running_out_of_turn():
    rule = AllWayStop(GEO, L)
    runs = feed(rule, [{"b": west(), "a": south(1.5)}, {"b": west(), "a": south(1.5)},  # b stands first
                       {"b": west(), "a": south()}, {"b": west(), "a": south()}])  # then a
    assert runs == [] and rule.turn == {(1, 1): "b"} and set(rule.waiting) == {"a", "b"}
    assert rule.speed_limit("a", south()) < 0.1 and rule.speed_limit("b", west()) == float("inf")
    runs = feed(rule, [{"b": INSIDE, "a": south()}], t0=1.0)
    assert runs == [] and rule.turn == {(1, 1): "b"}  # b crosses; a still waits
    # a enters while b is in the square: out of turn
    runs = feed(rule, [{"b": INSIDE, "a": (3 + W, 3 - W, np.pi / 2)}], t0=1.1)
    assert [(r.car, r.vertex, r.why) for r in runs] == [("a", (1, 1), "out of turn")]


def test_the_turn_passes_when_the_square_is_clear_and_ties_go_by_name():
    rule = AllWayStop(GEO, L)
    feed(rule, [{"zed": west(), "amy": east(), "bob": south()}] * 2)  # all three stand at the same state
    assert rule.turn == {(1, 1): "amy"}  # the tie-break: alphabetical order
    feed(rule, [{"zed": west(), "amy": INSIDE, "bob": south()}], t0=1.0)
    assert rule.turn == {(1, 1): "amy"}
    feed(rule, [{"zed": west(), "amy": (3 - 2 * W - L, 3 + W, np.pi), "bob": south()}], t0=1.1)  # out, westbound
    assert rule.turn == {(1, 1): "bob"}  # the earliest arrival of the rest; tie again: by name


def test_a_car_given_the_turn_that_does_not_go_loses_it_to_the_next():
    rule = AllWayStop(GEO, L)
    feed(rule, [{"a": west(), "b": FAR}] * 2 + [{"a": west(), "b": south()}] * 2)
    assert rule.turn == {(1, 1): "a"}
    feed(rule, [{"a": west(), "b": south()}] * 2, t0=0.4 + TURN_TIMEOUT)
    assert rule.turn == {(1, 1): "b"}  # a timed out: to the back of the queue
    assert rule.waiting["a"][1] > rule.waiting["b"][1]


def test_driving_through_without_stopping_is_running_the_stop():
    rule = AllWayStop(GEO, L)
    xs = np.linspace(AT_LINE + 1.0, 0.0, 12)  # 0.1 s apart: about 1 m/s, never standing
    runs = feed(rule, [{"a": west(d)} for d in xs])
    assert [(r.car, r.why) for r in runs] == [("a", "without stopping")]


def test_the_monitor_records_an_all_way_stop_infraction_and_counts_stops_run():
    m = MonitorCore(INST, ["ego", "a0"])
    xs = np.linspace(AT_LINE + 1.0, 0.0, 12)
    kinds = []
    for k, d in enumerate(xs):
        _, new = m.observe(k * 100_000_000, ["ego", "a0"], np.array([west(d), FAR]), np.array([1.0, 0.0]))
        kinds += [(f.kind, f.cars) for f in new]
    assert ("all_way_stop", ["ego"]) in kinds
    assert m.summary()["ego"]["stops_run"] == 1 and m.summary()["cars"]["a0"]["stops_run"] == 0
    # without the option there is no such record and no such count
    plain = MonitorCore(ProblemInstance(goals=((2, 1),), rnd=NET, e_agents=INST.e_agents), ["ego", "a0"])
    for k, d in enumerate(xs):
        _, new = plain.observe(k * 100_000_000, ["ego", "a0"], np.array([west(d), FAR]), np.array([1.0, 0.0]))
        assert all(f.kind != "all_way_stop" for f in new)
    assert "stops_run" not in plain.summary()["ego"]


def test_e_agents_and_the_reference_controller_obey_the_all_way_stops():
    from .test_views_score_agents import simulated_trial

    trial = simulated_trial(("wander", "follower"), seconds=20, seed=4, all_way_stop=True)
    cars = trial["monitor"]["summary"]["cars"]
    assert all(c["stops_run"] == 0 and c["collisions"] == 0 and c["off_road_s"] == 0 for c in cars.values()), cars
    from fmrc.domains.dubins_traffic.record import trajectory_poses

    _, _, poses, inputs = trajectory_poses(trial)
    for k in range(poses.shape[1]):
        assert np.hypot(*np.diff(poses[:, k, :2], axis=0).T).sum() > 3.0  # every car drove on through stops
    assert (inputs[40:, :, 0] < 0.03).any()  # and stood at a stop line now and then


def test_e_agents_sharing_one_core_drive_as_with_one_core_each():
    from fmrc.domains.dubins_traffic.eagents import EAgent
    from fmrc.domains.dubins_traffic.instance import TrialsConfig
    from fmrc.domains.dubins_traffic.messages import twist
    from fmrc.domains.dubins_traffic.runner import MaestroCore, Mode

    conf = TrialsConfig.from_dict({
        "version": 0, "problem_domain": "dubins_traffic", "all_way_stop": True,
        "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [3, 3]},
        "e-agents": [{"type": "fmrc/wander", "name": f"a{i}"} for i in range(4)],
        "duration_bounds": [60, 60], "number_trials": 1})
    core = MaestroCore(conf, 5, clock="lockstep")
    core.begin(0)
    core.handle_mode(Mode.START, 1)
    inst = core.trial.instance
    geometry = LaneGeometry(inst.rnd, W)
    shared = AllWayStop(geometry, L)
    hosted = [EAgent(a.name, inst, a.strategy, a.params, k, geometry, shared) for k, a in enumerate(inst.e_agents)]
    alone = [EAgent(a.name, inst, a.strategy, a.params, k) for k, a in enumerate(inst.e_agents)]
    granted = 0
    for k in range(200):
        t = core.trial
        got = [a.act(k * 0.05, t.cars, t.poses, t.u) for a in hosted]
        assert got == [a.act(k * 0.05, t.cars, t.poses, t.u) for a in alone], k
        for a, (u, w) in zip(hosted, got, strict=True):
            core.handle_velocity(a.name, twist(u, w), 0)
        core.step(wall_ns=0)
        granted += bool(shared.turn)
    assert granted > 0  # the stops were in play
