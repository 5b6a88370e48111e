"""Don't block the box (`paths.BoxRule`): the intersection knots of dense traffic, in process.

A plus-shaped network of four dead-end roads around the intersection (1, 1) (world (3, 3), its
square |x - 3|, |y - 3| <= 0.6): two cars start 0.9 m from the vertex on opposite roads, both
about to turn left across each other's path, the knot of the dense bench (its trial 22: the ego
and a wanderer, each in the other's path inside one square, for 118 s).  The pure policies
answer every state and the closed-form unicycle steps them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmrc.controllers.dubins_traffic.driving import DrivingPolicy
from fmrc.domains.dubins_traffic.dynamics import step
from fmrc.domains.dubins_traffic.eagents import EAgent
from fmrc.domains.dubins_traffic.instance import ProblemInstance
from fmrc.domains.dubins_traffic.paths import BOX_AIM, BOX_DECIDE, BOX_PATIENCE, BOX_RANK

from ..conftest import REPO

EAST = (3.9, 3.3, math.pi)  # westbound, 0.9 m east of the vertex; its left turn goes south
WEST = (2.1, 2.7, 0.0)  # eastbound, 0.9 m west of the vertex; its left turn goes north
PERIOD = 0.05


def plus_instance(agents: list[str], spawn: dict) -> ProblemInstance:
    return ProblemInstance.from_dict({
        "version": 0, "goals": [[1, 0]], "intersection_radius": 1.0,
        "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [3, 3],
                "segments": [[0, 1, 1, 1], [1, 1, 2, 1], [1, 1, 1, 2], [1, 0, 1, 1]]},
        "e-agents": [{"name": n, "type": "fmrc/wander", "strategy": "wander", "params": {}} for n in agents],
        "spawn": {n: list(p) for n, p in spawn.items()}})


def in_square(xy: np.ndarray) -> np.ndarray:
    return np.max(np.abs(xy - 3.0), axis=-1) <= 0.6


def play(inst: ProblemInstance, seconds: float) -> tuple[list[str], np.ndarray, dict[str, EAgent | DrivingPolicy]]:
    """Every car's pose per state (steps, cars, 3); the ego sees the cars within its sensing radius."""
    names = list(inst.spawn)
    poses = np.array([inst.spawn[n] for n in names], dtype=float)
    drivers: dict[str, EAgent | DrivingPolicy] = {a.name: EAgent(a.name, inst, a.strategy, a.params, seed=0)
                                                  for a in inst.e_agents}
    if "ego" in names:
        drivers["ego"] = DrivingPolicy(inst)
    u = np.zeros(len(names))
    track = [poses.copy()]
    for k in range(round(seconds / PERIOD)):
        t = k * PERIOD
        commands = []
        for i, n in enumerate(names):
            if n == "ego":
                near = {c: poses[j].copy() for j, c in enumerate(names)
                        if j != i and math.dist(poses[j, :2], poses[i, :2]) <= inst.sensing_radius}
                commands.append(drivers[n].act(t, poses[i].copy(), near))
            else:
                commands.append(drivers[n].act(t, names, poses.copy(), u.copy()))
        u = np.array([c[0] for c in commands])
        poses = step(poses, u, np.array([c[1] for c in commands]), PERIOD)
        track.append(poses.copy())
    return names, np.array(track), drivers


@pytest.mark.parametrize("cars", [("ego", "agent"), ("a", "b")], ids=["ego-and-wanderer", "two-wanderers"])
def test_two_cars_turning_left_across_each_other_take_the_square_in_turn(cars):
    inst = plus_instance([c for c in cars if c != "ego"], {cars[0]: EAST, cars[1]: WEST})
    names, track, drivers = play(inst, 12.0)
    # the knot's set-up: both turn left at the first intersection, across each other's path
    assert [track_turn(track, names.index(n)) for n in cars] == ["south", "north"]
    inside = in_square(track[:, :, :2])
    assert not (inside.sum(axis=1) >= 2).any()  # never two cars in the square at once
    gaps = np.hypot(*(track[:, 0, :2] - track[:, 1, :2]).T)
    assert gaps.min() >= inst.vehicle.width  # bodies never touch
    # both are through within 12 s (the old policies stood in the square, each waiting for the other)
    assert (track[:, names.index(cars[0]), 1] < 2.0).any() and (track[:, names.index(cars[1]), 1] > 4.0).any()


def track_turn(track: np.ndarray, i: int) -> str:
    """Where car i left the square first: the arm its centre was on 0.5 m past the square."""
    past = np.max(np.abs(track[:, i, :2] - 3.0), axis=1) > 1.1
    crossed = np.flatnonzero(in_square(track[:, i, :2]))
    assert len(crossed), "it never entered the square"
    left = np.flatnonzero(past[crossed[0]:])
    assert len(left), "it never left the square (a knot)"
    after = crossed[0] + left[0]
    dx, dy = track[after, i, :2] - 3.0
    return ("east" if dx > 0 else "west") if abs(dx) > abs(dy) else ("north" if dy > 0 else "south")


def agent_at(inst: ProblemInstance, name: str, pose: tuple, others: dict) -> EAgent:
    """An e-agent having acted once at `pose` with `others` (name -> pose) standing around it."""
    agent = EAgent(name, inst, "wander", {}, seed=0)
    act(agent, 0.0, pose, others)
    return agent


def act(agent: EAgent, t: float, pose: tuple, others: dict) -> float:
    """The box rule's speed limit for `agent` at `pose` (after its policy acted on this state)."""
    names = [agent.name, *others]
    poses = np.array([pose, *others.values()], dtype=float)
    agent.act(t, names, poses, np.zeros(len(names)))
    return agent.box.speed_limit(t, agent.driver, agent.name, pose, list(others), poses[1:])


AT_LINE = 0.6 + 0.15 + 0.1  # centre 10 cm before the square (front 10 cm from its edge)


def test_precedence_nearest_front_first_then_alphabetical_and_the_square_must_be_free():
    inst = plus_instance(["a", "b", "z"], {"a": EAST, "b": WEST, "z": (3.3, 1.0, math.pi / 2)})
    east, west = (3 + AT_LINE, 3.3, math.pi), (3 - AT_LINE, 2.7, 0.0)
    nearer_west = (3 - AT_LINE + 0.15, 2.7, 0.0)
    alone = agent_at(inst, "b", west, {})
    assert act(alone, 0.05, west, {}) == math.inf
    # the same band of distances: alphabetical order
    a, b = agent_at(inst, "a", east, {"b": west}), agent_at(inst, "b", west, {"a": east})
    assert act(a, 0.05, east, {"b": west}) == math.inf
    assert act(b, 0.05, west, {"a": east}) < 0.2
    # a nearer front goes first whatever its name
    z = agent_at(inst, "z", nearer_west, {"a": east})
    assert act(z, 0.05, nearer_west, {"a": east}) == math.inf
    assert act(a, 0.1, east, {"z": nearer_west}) < 0.2
    # a car driving in the square (off our path, a left turn) keeps everybody out; one standing in it
    # for BOX_PATIENCE does not
    a = agent_at(inst, "a", east, {"z": (2.5, 3.45, math.pi / 2)})
    assert act(a, 0.05, east, {"z": (2.5, 3.5, math.pi / 2)}) < 0.2
    assert act(a, 0.05 + BOX_PATIENCE - 0.05, east, {"z": (2.5, 3.5, math.pi / 2)}) < 0.2
    assert act(a, 0.05 + BOX_PATIENCE, east, {"z": (2.5, 3.5, math.pi / 2)}) == math.inf


def test_a_car_does_not_enter_the_square_when_its_exit_lane_has_no_room():
    inst = plus_instance(["a", "z"], {"a": EAST, "z": (0.5, 2.7, 0.0)})
    east = (3 + AT_LINE, 3.3, math.pi)
    a = agent_at(inst, "a", east, {})
    exit_lane = a.driver.arcs[2][0]
    standing = tuple(float(v) for v in exit_lane.pose_at(0.2))  # just past the square, in its way
    assert act(a, 0.05, east, {"z": standing}) < 0.2
    further = tuple(float(v) for v in exit_lane.pose_at(1.2))
    assert act(a, 0.1, east, {"z": further}) == math.inf


def test_the_documented_numbers_are_the_codes():
    doc = (REPO / "docs" / "dubins_traffic.md").read_text().split("## Driving at intersections")[1].split("\n## ")[0]
    text = " ".join(doc.split())
    assert f"front** is within {BOX_DECIDE:g} m of the square" in text
    assert f"for {BOX_PATIENCE:g} s (`BOX_PATIENCE`)" in text
    assert f"nearer {100 * BOX_RANK:g} cm band" in text and f"stops {100 * BOX_AIM:g} cm before" in text


def test_a_rule_breaker_is_back_in_its_own_lane_before_it_reaches_a_square():
    long_roads = plus_instance([], {}).to_dict()
    long_roads["rnd"]["length"] = 10  # lanes of 8.8 m; the intersection at (10, 10)
    inst = ProblemInstance.from_dict({**long_roads, "spawn": {"rb": [19.0, 10.3, math.pi]}, "e-agents": [
        {"name": "rb", "type": "fmrc/wander", "strategy": "wander", "params": {"rule_breaking": 1.0}}]})
    _, track, _ = play(inst, 22.0)
    x, y = track[:, 0, 0], track[:, 0, 1]
    westbound = (x > 10.6) & (np.abs(track[:, 0, 2]) > 2.5) & (np.arange(len(x)) < np.argmin(x))
    assert (y[westbound] < 10.0).any()  # it drove in the wrong lane (below the centreline: the eastbound one)
    at_edge = westbound & (x - 10.6 - 0.15 <= 0.05)  # its front within 5 cm of the square's edge
    lane_half_width = inst.vehicle.width
    assert at_edge.any() and np.abs(y[at_edge] - 10.3).max() < lane_half_width  # its centre back in its own lane
