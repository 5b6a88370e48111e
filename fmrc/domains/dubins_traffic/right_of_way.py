"""All-way stops at intersections (rules 7.2, "not used 2016"): the instance option ``all_way_stop``.

A pure core, run on what its user sees: the monitor on the true states (it records running a
stop as an infraction), every e-agent on every car's pose, the reference controller on its own
pose and the tracked cars.  The rule, in numbers (w the vehicle width, L the car length):

- **Stops**: every intersection where three or more roads meet (corners and dead ends have none).
- **Stop line**: the edge of the intersection square, 2w (half the road width) from the vertex
  along each road.  The **stop zone** of an approach is the right lane of a road ending at that
  intersection (the lane whose traffic runs toward it), with the car's front between the stop
  line and ``STOP_ZONE`` (0.6 m) before it (centre 2w + L/2 to 2w + L/2 + 0.6 m from the vertex,
  measured along the road; 15 cm past the line still counts).
- **Arrival**: a car arrives when it stands (moved less than ``STANDING`` m/s times the time since
  the previous state) with its centre in a stop zone.  It waits in that intersection's queue
  until it enters the square; leaving the zone any other way (reversing, turning back) drops it.
- **First come, first served**: the queue is ordered by the time of arrival (the stamp of the
  state at which the car was first seen standing in the zone); **tie-break**: cars arriving at
  the same state go in alphabetical order of their names.
- **The turn**: the head of the queue gets the turn when the square holds no car's centre; it may
  then enter and keeps the turn until its centre has left the square.  A car given the turn that
  has not entered within ``TURN_TIMEOUT`` (3 s) goes to the back of the queue (its arrival time
  becomes now), so a car that cannot or will not go never blocks the others.
- **Running the stop**: a car whose centre enters the square of a stop from a road without
  holding the turn (``without stopping`` when it was not in the queue, ``out of turn`` when it
  was).  The monitor records each as an ``all_way_stop`` infraction.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .lanes import LaneGeometry
from .roads import Vertex

STOP_ZONE = 0.6  # m before the stop line in which a standing car has arrived
PAST_LINE = 0.15  # m past the line that still counts as stopped at it
AIM = 0.02  # m before the line where the drivers here stop
STANDING = 0.02  # m/s
TURN_TIMEOUT = 3.0  # s a car given the turn has to enter


@dataclass(frozen=True)
class StopRun:
    """A car entered the square of `vertex` without holding the turn (`why`)."""

    car: str
    vertex: Vertex
    why: str
    position: tuple[float, float]


class AllWayStop:
    """The queues and turns of every stop, updated state by state (``observe``)."""

    def __init__(self, geometry: LaneGeometry, car_length: float) -> None:
        self.geometry = geometry
        net = geometry.network
        self.stops: set[Vertex] = {v for v in net.intersections if net.degree(v) >= 3}
        self._vertex_index = {v: k for k, v in enumerate(net.intersections)}
        w = geometry.vehicle_width
        self._line = geometry.half_width  # stop line: distance from the vertex along the road
        self._centre_near = self._line + car_length / 2 - PAST_LINE
        self._centre_far = self._line + car_length / 2 + STOP_ZONE
        self._lane_centre = w  # |lateral offset| of a lane centre
        self._last: dict[str, tuple[float, np.ndarray]] = {}  # car -> (time, xy) when last seen
        self._square: dict[str, Vertex | None] = {}  # the stop square each car's centre is in
        self.waiting: dict[str, tuple[Vertex, float, str]] = {}  # car -> (stop, arrival time, name tie-break)
        self.turn: dict[Vertex, str] = {}  # stop -> the car holding its turn
        self._granted: dict[Vertex, float] = {}
        self._zones: dict[str, tuple[Vertex, float] | None] = {}  # of the cars in the last state
        self._observed: tuple[float, list[str], np.ndarray] | None = None

    # -- geometry ------------------------------------------------------------------
    def stop_ahead(self, xy: Sequence[float]) -> tuple[Vertex, float] | None:
        """(stop, distance of the car's centre to where its front meets the stop line) for a car in
        the right lane of a road toward a stop; None elsewhere."""
        zone = self._approach(np.asarray(xy, dtype=float).reshape(1, 2))[0]
        if zone is None:
            return None
        v, centre_to_vertex = zone
        return v, centre_to_vertex - self._centre_near - PAST_LINE

    def _approach(self, xy: np.ndarray, squares: np.ndarray | None = None) -> list[tuple[Vertex, float] | None]:
        """Per point: (the stop it approaches, its centre's distance to the vertex along the road)
        when it is in the right lane of a road's body leading to a stop."""
        geo = self.geometry
        s, lat = geo.local_coordinates(xy)
        length = geo._seg_length[None, :]
        inside = (s >= 0) & (s <= length) & (np.abs(lat) <= geo.half_width)
        body = (geo._square_index(xy) if squares is None else squares) < 0
        first = np.argmax(inside, axis=1)
        rows = np.arange(len(xy))
        lat_k, s_k = lat[rows, first], s[rows, first]
        # the right lane of a -> b has lat <= 0 and runs toward b; that of b -> a toward a
        toward_end = lat_k <= 0
        dist = np.where(toward_end, geo._seg_length[first] - s_k, s_k)
        out: list[tuple[Vertex, float] | None] = []
        for i in range(len(xy)):
            if not (body[i] and inside[i, first[i]]):
                out.append(None)
                continue
            seg = geo.network.segments[first[i]]
            v = (seg[2], seg[3]) if toward_end[i] else (seg[0], seg[1])
            out.append((v, float(dist[i])) if v in self.stops else None)
        return out

    # -- the rule ---------------------------------------------------------------------
    def observe(self, t: float, names: Sequence[str], poses: np.ndarray) -> list[StopRun]:
        """Update with the poses (N, 3) of the cars seen at time `t` (s); the stops run since the
        previous state.  Cars not seen are forgotten."""
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        seen_before = self._observed
        if seen_before is not None and seen_before[0] == t and seen_before[1] == list(names) \
                and np.array_equal(seen_before[2], poses):
            return []  # the same state again (e-agents hosted in one node share one core)
        self._observed = (t, list(names), poses.copy())
        xy = poses[:, :2]
        geo = self.geometry
        seen = set(names)
        for gone in [c for c in self._last if c not in seen]:
            self._forget(gone)
        squares = geo._square_index(xy)
        zones = self._approach(xy, squares)
        self._zones = dict(zip(names, zones, strict=True))
        vertices = geo.network.intersections
        runs: list[StopRun] = []
        for i, car in enumerate(names):
            v_now = vertices[squares[i]] if squares[i] >= 0 and vertices[squares[i]] in self.stops else None
            before = self._square.get(car, "unseen")
            if v_now is not None and before is None:  # came into the square from a road
                if self.turn.get(v_now) != car:
                    queued = self.waiting.get(car, (None,))[0] == v_now
                    runs.append(StopRun(car, v_now, "out of turn" if queued else "without stopping",
                                        (float(xy[i, 0]), float(xy[i, 1]))))
                self.waiting.pop(car, None)
            if before not in (None, "unseen") and v_now != before and self.turn.get(before) == car:
                del self.turn[before]  # it has left the square: the turn passes on
            self._square[car] = v_now
            last = self._last.get(car)
            standing = last is not None and np.hypot(*(xy[i] - last[1])) <= STANDING * max(t - last[0], 1e-9)
            self._last[car] = (t, xy[i].copy())
            zone = zones[i]
            in_zone = zone is not None and self._centre_near <= zone[1] <= self._centre_far
            if car in self.waiting and (not in_zone or zone[0] != self.waiting[car][0]):
                if v_now is None:
                    del self.waiting[car]  # left the zone, not into the square
            elif in_zone and standing and car not in self.waiting and v_now is None:
                self.waiting[car] = (zone[0], t, car)
        occupied = {v for v in self._square.values() if v is not None}
        for v in self.stops:
            holder = self.turn.get(v)
            if holder is not None and self._square.get(holder) != v:  # given the turn, not in yet
                if holder not in self.waiting:
                    del self.turn[v]
                elif t - self._granted[v] > TURN_TIMEOUT:
                    self.waiting[holder] = (v, t, holder)  # to the back of the queue
                    del self.turn[v]
            if v not in self.turn and v not in occupied:
                queue = sorted((arrived, name) for (stop, arrived, name) in self.waiting.values() if stop == v)
                if queue:
                    self.turn[v] = queue[0][1]
                    self._granted[v] = t
        return runs

    def may_enter(self, car: str, stop: Vertex) -> bool:
        return self.turn.get(stop) == car

    def speed_limit(self, car: str, pose: Sequence[float]) -> float:
        """For a driver obeying the rule (after ``observe`` of this state): the speed that stops
        `car` at the stop line of the stop it drives toward unless it holds that stop's turn."""
        zone = self._zones[car] if car in self._zones else self._approach(np.asarray(pose[:2], float).reshape(1, 2))[0]
        if zone is None:
            return math.inf
        v, gap = zone[0], zone[1] - self._centre_near - PAST_LINE
        vx, vy = self.geometry.network.to_world(np.array([v], dtype=float))[0]
        if math.cos(math.atan2(vy - pose[1], vx - pose[0]) - float(pose[2])) <= 0 or self.may_enter(car, v):
            return math.inf  # driving away from it (against the traffic), or its turn
        return max(0.0, 2.0 * (gap - AIM))

    def _forget(self, car: str) -> None:
        self._last.pop(car, None)
        self._square.pop(car, None)
        self.waiting.pop(car, None)
        for v in [v for v, c in self.turn.items() if c == car]:
            del self.turn[v]
