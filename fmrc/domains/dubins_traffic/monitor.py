"""The monitor's pure core: labels of every car and typed infraction records (its node: ``monitor_node``).

Per state it labels every car the reference's way (`<car>_s_x0_y0_x1_y1` for its
segment, by true distance, and `<car>_t_x_y` within the instance's
intersection radius), plus `<car>_lane_right` / `<car>_lane_left` (the side of
its segment it is on, in a segment's body), `<car>_wrong_lane` and
`<car>_off_road`.  Infractions (kind, time, position, cars; the first car is
the offender):

- ``collision``: two bodies overlap (python-fcl); one record when contact begins.
- ``lane_departure``: a car leaves its lane (its centre no longer inside the lane
  of its direction, in a segment's body) while some other car moves (|u| > 1 cm/s).

A car's direction of travel, which says which lane is its own, is its heading the
last time it moved (|u| > 1 cm/s) with a heading more than ``HEADING_DEAD_BAND``
(10 degrees) away from perpendicular to the road it is on: a car turning in place
(u = 0) or standing or creeping across the road keeps the lane it was driving in,
so neither begins a lane departure or a wrong-lane stretch (before a car has ever
moved, its heading counts).
- ``wrong_lane``: a car enters the lane of the opposite traffic when its own
  lane is not blocked, i.e. no slower car (speed < half of umax) sits in its
  own lane between one body length behind it and ``block_distance`` (2 m)
  ahead on the same segment.  A wrong-lane stretch that begins blocked is an
  overtaking manoeuvre and justified until the car is back in its lane.
- ``off_road``: a car's centre leaves every road.
- ``all_way_stop`` (instances with ``all_way_stop``): a car's centre enters the square of an
  all-way stop without holding the turn, "without stopping" or "out of turn"
  (``right_of_way`` states the rule); each car's summary then counts them as ``stops_run``.

The times (off-road, wrong lane, unnecessary wrong lane) are integrated over
the states: the status at a state counts for the step that led to it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...msgs import Header, Time
from .collision import CollisionChecker
from .instance import EGO, ProblemInstance
from .lanes import LaneGeometry
from .messages import Infraction, MonitorReport, Point
from .right_of_way import AllWayStop
from .roads import Vertex

MOVING = 0.01  # m/s: a car slower than this is standing
# a heading within this of perpendicular to the road says nothing about the direction of travel
HEADING_DEAD_BAND = np.radians(10.0)
_SIN_DEAD_BAND = float(np.sin(HEADING_DEAD_BAND))


class _Car:
    def __init__(self) -> None:
        self.in_lane: bool | None = None
        self.heading: float | None = None  # the heading it last moved along a road with
        self.off_road = False
        self.wrong = False
        self.justified = False
        self.collisions = 0
        self.lane_departures = 0
        self.lane_departures_moving = 0
        self.off_road_s = 0.0
        self.wrong_lane_s = 0.0
        self.wrong_lane_unnecessary_s = 0.0
        self.stops_run: int | None = None  # counted under an all-way-stop rule

    def summary(self) -> dict[str, Any]:
        stops = {} if self.stops_run is None else {"stops_run": self.stops_run}
        return stops | {"collisions": self.collisions, "lane_departures": self.lane_departures,
                "lane_departures_while_others_move": self.lane_departures_moving,
                "off_road_s": self.off_road_s, "wrong_lane_s": self.wrong_lane_s,
                "wrong_lane_unnecessary_s": self.wrong_lane_unnecessary_s}


class MonitorCore:
    """Watches one trial; `observe` takes each state in order."""

    def __init__(self, instance: ProblemInstance, cars: list[str] | None = None, block_distance: float = 2.0,
                 geometry: LaneGeometry | None = None) -> None:
        self.instance = instance
        self.geometry = geometry or LaneGeometry(instance.rnd, instance.vehicle.width)
        self.cars = cars or [EGO] + [a.name for a in instance.e_agents]
        self.block_distance = block_distance
        self.checker = CollisionChecker(instance.vehicle, len(self.cars))
        self.state = {c: _Car() for c in self.cars}
        # every car's own labels (every state's: built once)
        self._own_labels = [{"off_road": f"{c}_off_road", "wrong_lane": f"{c}_wrong_lane", "left": f"{c}_lane_left",
                             "right": f"{c}_lane_right"} for c in self.cars]
        self.stops = AllWayStop(self.geometry, instance.vehicle.length) if instance.all_way_stop else None
        if self.stops is not None:
            for st in self.state.values():
                st.stops_run = 0
        self._pairs: set[tuple[int, int]] = set()
        self._last_ns: int | None = None
        self._first_ns: int | None = None
        self.steps = 0
        self.infractions: list[Infraction] = []
        self.label_log: list[list[Any]] = []
        self._last_labels: list[str] | None = None
        self._goals: list[Vertex] = list(instance.goals)
        self._goal_xy = instance.rnd.to_world(np.array(self._goals, dtype=float))
        self._in_goal: int | None = None
        self.goal_visits = 0
        self.unique_goal_visits = 0
        self._last_goal: int | None = None
        self.visited: set[int] = set()

    def observe(self, stamp_ns: int, names: list[str], poses: np.ndarray, speeds: np.ndarray
                ) -> tuple[list[str], list[Infraction]]:
        """Labels of this state and the infractions that begin at it."""
        if list(names) != self.cars:
            order = [list(names).index(c) for c in self.cars]
            poses, speeds = poses[order], speeds[order]
        dt = 0.0 if self._last_ns is None else (stamp_ns - self._last_ns) / 1e9
        self._first_ns = stamp_ns if self._first_ns is None else self._first_ns
        self._last_ns = stamp_ns
        self.steps += 1
        geo, inst = self.geometry, self.instance
        stamp = Time.from_ns(stamp_ns)
        new: list[Infraction] = []
        locs, s_all, lat_all = geo.locate_many_local(poses)
        labels = geo.labels_many(self.cars, poses, inst.intersection_radius, locs)
        moving = (np.abs(speeds) > MOVING).tolist()
        n_moving = sum(moving)
        xytheta = poses.tolist()
        w = geo.vehicle_width
        headings, own = geo.segment_headings, self._own_labels
        for i, (car, loc) in enumerate(zip(self.cars, locs, strict=True)):
            st = self.state[car]
            x, y, theta = xytheta[i]
            others_move = n_moving - moving[i] > 0
            in_lane: bool | None
            if not loc.on_road:
                labels.append(own[i]["off_road"])
                st.off_road_s += dt
                if not st.off_road:
                    new.append(Infraction(Header(stamp), "off_road", [car], Point(x, y, 0.0), "centre off every road"))
                st.off_road = True
                in_lane = False
            else:
                st.off_road = False
                in_lane = st.in_lane
            wrong = False
            if loc.on_road and loc.segment is not None:
                k = loc.segment_index
                along = math.cos(theta - headings[k])  # `axis_cosine`
                if moving[i] and abs(along) >= _SIN_DEAD_BAND:
                    st.heading = theta
                # the direction of travel: its heading when it last moved along a road (a car
                # turning in place, or standing across the road, keeps the lane it was driving in)
                heading = theta if st.heading is None else st.heading
                forward = (along if heading == theta else math.cos(heading - headings[k])) >= 0  # `travels_forward`
                if loc.side is not None:  # a side only in a segment's body
                    labels.append(own[i][loc.side])
                    lane_centre = -w if forward else w
                    in_lane = bool(abs(lat_all[i, k] - lane_centre) <= w / 2 + 1e-9)
                    wrong = (loc.side == "right") != forward
            if wrong:
                labels.append(own[i]["wrong_lane"])
                if not st.wrong:
                    st.justified = self._blocked(i, loc.segment, poses, speeds, s_all, lat_all)
                    if not st.justified:
                        new.append(Infraction(Header(stamp), "wrong_lane", [car], Point(x, y, 0.0),
                                              f"against the traffic on {loc.segment} with its lane free"))
                elif not st.justified:
                    st.justified = self._blocked(i, loc.segment, poses, speeds, s_all, lat_all)
                st.wrong_lane_s += dt
                if not st.justified:
                    st.wrong_lane_unnecessary_s += dt
                st.wrong = True
            elif loc.side is not None or not loc.on_road:
                st.wrong = False
            if st.in_lane and in_lane is False:
                st.lane_departures += 1
                if others_move:
                    st.lane_departures_moving += 1
                    new.append(Infraction(Header(stamp), "lane_departure", [car], Point(x, y, 0.0),
                                          "left its lane while other cars move"))
            st.in_lane = in_lane
        pairs = set(self.checker.colliding_pairs(poses))
        for a, b in sorted(pairs - self._pairs):
            for c in (a, b):
                self.state[self.cars[c]].collisions += 1
            mid = (poses[a, :2] + poses[b, :2]) / 2
            new.append(Infraction(Header(stamp), "collision", [self.cars[a], self.cars[b]],
                                  Point(float(mid[0]), float(mid[1]), 0.0), "bodies overlap"))
        self._pairs = pairs
        if self.stops is not None:
            for run in self.stops.observe(stamp_ns / 1e9, self.cars, poses):
                self.state[run.car].stops_run = (self.state[run.car].stops_run or 0) + 1
                new.append(Infraction(Header(stamp), "all_way_stop", [run.car], Point(*run.position, 0.0),
                                      f"entered the all-way stop {list(run.vertex)} {run.why}"))
        self._goal_step(poses[self.cars.index(EGO)] if EGO in self.cars else None)
        if labels != self._last_labels:
            self.label_log.append([stamp.sec, stamp.nanosec, labels])
            self._last_labels = labels
        self.infractions.extend(new)
        return labels, new

    def _blocked(self, i: int, segment: Any, poses: np.ndarray, speeds: np.ndarray,
                 s_all: np.ndarray, lat_all: np.ndarray) -> bool:
        """Whether a slower car sits in car i's own lane just ahead of it on the same segment."""
        geo = self.geometry
        k = geo.segment_index(segment)
        forward = geo.travels_forward(float(poses[i, 2]), segment)
        sign = 1.0 if forward else -1.0
        slow = 0.5 * self.instance.umax
        for j in range(len(self.cars)):
            if j == i or abs(speeds[j]) >= slow:
                continue
            if abs(lat_all[j, k]) > geo.half_width or not -geo.half_width <= s_all[j, k] <= geo._seg_length[k] + geo.half_width:
                continue
            own_lane = (lat_all[j, k] < 0) == forward
            ahead = sign * (s_all[j, k] - s_all[i, k])
            if own_lane and -self.instance.vehicle.length - 0.3 <= ahead <= self.block_distance:
                return True
        return False

    def _goal_step(self, ego: np.ndarray | None) -> None:
        if ego is None or not len(self._goals):
            return
        rel = self._goal_xy - ego[:2]
        inside = np.hypot(rel[:, 0], rel[:, 1]) <= self.instance.intersection_radius
        g = int(inside.argmax()) if inside.any() else None  # the first goal it is inside
        if g is not None and g != self._in_goal:
            self.goal_visits += 1
            if g != self._last_goal:
                self.unique_goal_visits += 1
            self._last_goal = g
            self.visited.add(g)
        self._in_goal = g

    def summary(self) -> dict[str, Any]:
        duration = 0.0 if self._first_ns is None or self._last_ns is None else (self._last_ns - self._first_ns) / 1e9
        ego = self.state.get(EGO)
        out: dict[str, Any] = {"duration_s": duration, "cars": {c: s.summary() for c, s in self.state.items()}}
        if ego is not None:
            collisions_ego = sum(1 for f in self.infractions if f.kind == "collision" and EGO in f.cars)
            out["ego"] = {
                **ego.summary(), "collisions": collisions_ego,
                "goals": len(self._goals), "goals_visited": sorted(self.visited),
                "goal_visits": self.goal_visits, "unique_goal_visits": self.unique_goal_visits,
            }
        return out

    def report(self, instance_stamp: Time) -> MonitorReport:
        return MonitorReport(instance_stamp, self.steps, self.summary(), list(self.infractions), self.label_log)


def monitor_record(record: dict) -> dict[str, Any]:
    """The monitor's report of a recorded trial, recomputed from its trajectory (same core)."""
    import msgspec

    from .record import trajectory_poses

    inst = ProblemInstance.from_dict(record["problem_instance"])
    cars, times, poses, inputs = trajectory_poses(record)
    core = MonitorCore(inst, cars)
    for k in range(len(times)):
        ns = record["trajectory"][k][0] * 1_000_000_000 + record["trajectory"][k][1]
        core.observe(int(ns), cars, poses[k], inputs[k, :, 0])
    return msgspec.to_builtins(core.report(Time(*record["instance_time"])))
