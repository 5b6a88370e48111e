"""Monitor logic on hand-made cases: labels, lanes, wrong lane blocked or not, off-road, collisions, goals."""

from __future__ import annotations

import numpy as np

from fmrc.domains.dubins_traffic.instance import EAgentSpec, ProblemInstance
from fmrc.domains.dubins_traffic.monitor import MonitorCore
from fmrc.domains.dubins_traffic.roads import RoadNetwork

S = 1_000_000_000
CARS = ["ego", "a0"]


def core(goals=((2, 0),)) -> MonitorCore:
    net = RoadNetwork.from_segments([[0, 0, 1, 0], [1, 0, 2, 0]], length=3.0)
    inst = ProblemInstance(goals=tuple(goals), rnd=net, intersection_radius=1.0,
                           e_agents=(EAgentSpec("a0", "x/wander", "wander", {}),))
    return MonitorCore(inst)


def run(m, states, dt=0.5):
    out = []
    for k, (ego, agent, speeds) in enumerate(states):
        out.append(m.observe(k * round(dt * S), CARS, np.array([ego, agent], dtype=float), np.array(speeds, float)))
    return out


FAR = (4.5, -0.3, 0.0)  # the agent, out of the way in its lane of the second segment


def test_labels_by_true_distance_and_lane_side():
    m = core()
    (labels, new), = run(m, [((0.9, -0.3, 0.0), FAR, (0.5, 0.0))])
    assert "ego_s_0_0_1_0" in labels and "ego_lane_right" in labels and "ego_t_0_0" in labels
    assert "a0_s_1_0_2_0" in labels and not [lb for lb in labels if lb.startswith("a0_t")]
    assert not [lb for lb in labels if "wrong" in lb or "off_road" in lb] and new == []


def test_wrong_lane_with_the_lane_free_is_an_infraction_and_timed():
    m = core()
    results = run(m, [((1.0, -0.3, 0.0), FAR, (0.5, 0)), ((1.2, 0.3, 0.0), FAR, (0.5, 0)),
                      ((1.4, 0.3, 0.0), FAR, (0.5, 0)), ((1.6, -0.3, 0.0), FAR, (0.5, 0))])
    assert "ego_wrong_lane" in results[1][0] and "ego_lane_left" in results[1][0]
    kinds = [f.kind for _, new in results for f in new]
    assert kinds.count("wrong_lane") == 1 and kinds.count("lane_departure") == 0  # the agent stands still
    ego = m.summary()["ego"]
    assert ego["wrong_lane_s"] == ego["wrong_lane_unnecessary_s"] == 1.0
    assert ego["lane_departures"] == 1 and ego["lane_departures_while_others_move"] == 0


def test_overtaking_a_car_standing_in_the_lane_is_justified_but_a_departure_while_others_move():
    m = core()
    blocker = (1.7, -0.3, 0.0)
    results = run(m, [((1.0, -0.3, 0.0), blocker, (0.5, 0)), ((1.3, 0.3, 0.0), blocker, (0.5, 0)),
                      ((2.0, 0.3, 0.0), blocker, (0.5, 0.0)), ((2.3, -0.3, 0.0), blocker, (0.5, 0))])
    assert not [f for _, new in results for f in new if f.kind == "wrong_lane"]
    ego = m.summary()["ego"]
    assert ego["wrong_lane_s"] == 1.0 and ego["wrong_lane_unnecessary_s"] == 0.0
    # the same departure while the other car drives is counted by criterion 4
    m2 = core()
    run(m2, [((1.0, -0.3, 0.0), FAR, (0.5, 0.3)), ((1.0, 0.0, 0.0), FAR, (0.5, 0.3))])
    assert m2.summary()["ego"]["lane_departures_while_others_move"] == 1


def test_a_car_driving_the_other_way_in_its_own_lane_does_not_block():
    m = core()
    oncoming = (1.6, 0.3, np.pi)  # in the other lane, where the ego car wants to go
    results = run(m, [((1.0, -0.3, 0.0), (2.0, -0.3, np.pi), (0.5, 0.5)), ((1.2, 0.3, 0.0), oncoming, (0.5, 0.5))])
    assert [f.kind for f in results[1][1]].count("wrong_lane") == 1
    assert "a0_wrong_lane" in results[0][0]  # the agent drove against the traffic first


def test_off_road_time_and_a_single_record_per_excursion():
    m = core()
    results = run(m, [((1.0, -0.3, 0.0), FAR, (0.5, 0)), ((1.0, -2.0, 0.0), FAR, (0.5, 0)),
                      ((1.0, -2.5, 0.0), FAR, (0.5, 0)), ((1.0, -0.3, 0.0), FAR, (0.5, 0))])
    assert "ego_off_road" in results[1][0] and not [lb for lb in results[1][0] if "_s_" in lb and lb.startswith("ego")]
    assert [f.kind for _, new in results for f in new].count("off_road") == 1
    assert m.summary()["ego"]["off_road_s"] == 1.0


def test_collisions_are_recorded_once_per_contact_with_both_cars():
    m = core()
    results = run(m, [((1.0, -0.3, 0.0), (1.5, -0.3, 0.0), (0.5, 0)), ((1.3, -0.3, 0.0), (1.5, -0.3, 0.0), (0.5, 0)),
                      ((1.35, -0.3, 0.0), (1.5, -0.3, 0.0), (0.5, 0)), ((0.9, -0.3, 0.0), (1.5, -0.3, 0.0), (0.5, 0))])
    collisions = [f for _, new in results for f in new if f.kind == "collision"]
    assert len(collisions) == 1 and collisions[0].cars == ["ego", "a0"]
    assert abs(collisions[0].position.x - 1.4) < 1e-9
    assert m.summary()["ego"]["collisions"] == 1 and m.summary()["cars"]["a0"]["collisions"] == 1


def test_goal_visits_count_entries_and_unique_visits_skip_repeats():
    m = core(goals=((0, 0), (2, 0)))
    inside_a, inside_b, between = (0.2, -0.3, 0.0), (6.0, -0.3, 0.0), (3.0, -2.5, 0.0)
    far = (3.0, 4.0, 0.0)
    run(m, [(p, far, (0.5, 0)) for p in (inside_a, between, inside_a, between, inside_b, between, inside_a)])
    ego = m.summary()["ego"]
    assert ego["goal_visits"] == 4 and ego["unique_goal_visits"] == 3 and ego["goals_visited"] == [0, 1]


def test_turning_in_place_is_neither_a_lane_departure_nor_wrong_lane():
    m = core()
    turning = [((1.5, -0.3, 0.0), FAR, (0.3, 0.3))]  # drives along its right lane, then turns on the spot
    turning += [((1.5, -0.3, a), FAR, (0.0, 0.3)) for a in np.linspace(0.3, np.pi, 12)]
    out = run(m, turning)
    assert not [lb for labels, _ in out for lb in labels if lb == "ego_wrong_lane"]
    assert [f for _, new in out for f in new] == []
    ego = m.summary()["ego"]
    assert ego["lane_departures"] == 0 and ego["wrong_lane_s"] == 0
    # once it moves off against the traffic in that lane, it is wrong lane
    (labels, new), = run(m, [((1.4, -0.3, np.pi), FAR, (0.3, 0.3))])
    assert "ego_wrong_lane" in labels and "wrong_lane" in [f.kind for f in new]


def test_a_car_stopped_just_past_perpendicular_keeps_its_lane():
    m = core()
    past = np.pi / 2 + np.radians(0.17)
    out = run(m, [((1.5, -0.3, 0.0), FAR, (0.3, 0.3)), ((1.5, -0.3, 1.2), FAR, (0.3, 0.3)),
                  ((1.5, -0.3, past), FAR, (0.05, 0.3)), ((1.5, -0.3, past), FAR, (0.0, 0.3))])
    assert not [lb for labels, _ in out for lb in labels if lb == "ego_wrong_lane"]
    assert m.summary()["ego"]["lane_departures"] == 0
    # a car moving across the road but clearly (> 10 degrees) against the traffic is wrong lane
    (labels, _), = run(m, [((1.5, -0.3, np.pi / 2 + np.radians(30)), FAR, (0.3, 0.3))])
    assert "ego_wrong_lane" in labels
