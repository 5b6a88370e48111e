"""Driving policy of the reference Dubins controller, pure: (time, own pose, sensed cars) -> (u, omega).

``DrivingPolicy(instance).act(t, pose, others) -> (u, omega)``: ``t`` the odometry time (s), ``pose``
the ego's (x, y, theta), ``others`` the tracked cars (name -> (x, y, theta)) as the pose tracker
reports them within the sensing radius.  No bus, no threads: the bus wiring (reference.py, or any
SDK) calls ``act`` once per ``ego/odom`` message and publishes the result.

Route: the goals cyclically, in the order of the shortest walk (in hops) through
all of them from where the car starts; at each intersection the
next segment is the first step of a shortest path (in hops) to the current
goal, a U-turn costing two extra hops, so it reverses only at dead ends or when
that is really shorter.  Motion: the right lane of each segment and arcs across
intersections (`fmrc.domains.dubins_traffic.paths.LaneDriver`).  Safety: it
slows and stops for any sensed car on its path ahead (pose tracker, within the
sensing radius); it enters an intersection square only when the square is free, its exit
lane has room and it has the precedence among the sensed cars about to enter ("don't block
the box", `fmrc.domains.dubins_traffic.paths.BoxRule`).  Overtaking: only when a car stands still in its own lane
ahead for `WAIT_BEFORE_OVERTAKE` seconds, the overtake can end before the
lane does and within the sensing radius, and nobody is sensed in the other
lane from here to the end of the lane; it moves into the other lane, passes,
and moves back.  If a car comes into sight in the other lane before it has
drawn level with the blocker, it gives up and goes back behind the blocker.
(A car coming the other way from beyond the sensing radius during the
manoeuvre is trusted to stop for a car in its path, as every e-agent does.)
Right of way: with the instance's ``all_way_stop`` it runs the rule's own core
(`fmrc.domains.dubins_traffic.right_of_way`) on the cars it senses, stops at
each stop line and enters only with the turn.
"""

from __future__ import annotations

import itertools
import logging
import math

import numpy as np

from fmrc.domains.dubins_traffic.instance import EGO, ProblemInstance
from fmrc.domains.dubins_traffic.lanes import LaneGeometry
from fmrc.domains.dubins_traffic.paths import BoxRule, LaneDriver, free_distance, graph_distances, project
from fmrc.domains.dubins_traffic.right_of_way import AllWayStop

log = logging.getLogger("fmrc.controller.dubins_reference")

WAIT_BEFORE_OVERTAKE = 1.5  # s a car must stand in our lane before we pass it
STANDING = 0.03  # m/s


class DrivingPolicy:
    """Pure policy: (time, own pose, sensed cars) -> (u, omega)."""

    def __init__(self, instance: ProblemInstance, cruise: float | None = None) -> None:
        self.instance = instance
        self.geometry = LaneGeometry(instance.rnd, instance.vehicle.width)
        self.body = instance.vehicle
        self.goals = list(instance.goals)
        self.target = 0
        self._dist = {g: graph_distances(self.geometry, g) for g in self.goals}
        self._ordered = False
        self.driver = LaneDriver(self.geometry, instance.umax, instance.omega_max, self._choose,
                                 cruise=0.9 * instance.umax if cruise is None else min(cruise, 0.9 * instance.umax))
        self._started = False
        self._seen: dict[str, tuple[float, np.ndarray]] = {}  # name -> (time it last moved, pose then)
        # (lane arc id, arc length past which we return, the blocker's arc length, its name)
        self._overtaking: tuple[int, float, float, str] | None = None
        self.stops = AllWayStop(self.geometry, self.body.length) if instance.all_way_stop else None
        self.clearance = self.body.width + 0.15  # a sensed car's centre this close to our path is in the way
        self.keep = self.clearance + 0.3 - self.body.width / 2  # we stop this far before such a point
        self.box = BoxRule(self.geometry, self.body.length, self.clearance, self.keep,
                           self.stops.stops if self.stops is not None else frozenset())

    def _order_goals(self, at) -> None:
        """Visit the goals in the order of the shortest walk (in hops) from where we start."""
        self._ordered = True
        if len(self.goals) > 7:
            return
        def cost(order):
            legs = [self._dist[order[0]][at]] + [self._dist[b][a] for a, b in zip(order, order[1:])]
            return sum(legs) + self._dist[order[0]][order[-1]] * 1e-3  # ties: the shorter lap
        self.goals = list(min(itertools.permutations(self.goals), key=cost))

    def _choose(self, prev, at):
        if not self._ordered:
            self._order_goals(at)
        if at == self.goals[self.target]:
            self.target = (self.target + 1) % len(self.goals)
        dist = self._dist[self.goals[self.target]]
        options = self.geometry.network.neighbours(at)
        return min(options, key=lambda o: 1 + dist[o] + (2 if o == prev and len(options) > 1 else 0))

    def act(self, t: float, pose: np.ndarray, others: dict[str, np.ndarray]) -> tuple[float, float]:
        if not self._started:
            self.driver.reset(pose)
            self._started = True
        self.driver.advance(pose)
        names = sorted(others)
        xy = np.array([others[n][:2] for n in names]).reshape(-1, 2)
        self._track_standing(t, others)
        # how close the nearest sensed car is: one farther than a path's reach plus the clearance
        # cannot be on it (`LaneDriver.reach`; the 1 µm covers rounding), and its points need not be built
        nearest = float(np.hypot(xy[:, 0] - pose[0], xy[:, 1] - pose[1]).min()) if len(xy) else math.inf
        self._maybe_overtake(t, names, xy, nearest)
        free = (self.driver.free_ahead(self.body.length + 1.5, xy, self.clearance)
                if nearest <= self.driver.reach(self.body.length + 1.5) + self.clearance + 1e-6 else math.inf)
        u_wanted = max(0.0, 2.0 * (free - self.keep))
        sensed = np.array([others[n] for n in names], dtype=float).reshape(-1, 3)
        u_wanted = min(u_wanted, self.box.speed_limit(t, self.driver, EGO, pose, names, sensed))
        if self.stops is not None:  # all-way stops: on what it senses, as the monitor on the truth
            self.stops.observe(t, [EGO, *names], np.vstack([pose[None, :3], sensed]))
            if self.driver.on_lane and self.driver.offset == 0.0:
                u_wanted = min(u_wanted, self.stops.speed_limit(EGO, pose))
        return self.driver.steer(pose, u_wanted)

    def _track_standing(self, t: float, others: dict[str, np.ndarray]) -> None:
        for n, p in others.items():
            last = self._seen.get(n)
            if last is None or np.hypot(*(p[:2] - last[1][:2])) > STANDING * 0.5 + 0.02:
                self._seen[n] = (t, p.copy())

    def _maybe_overtake(self, t: float, names: list[str], xy: np.ndarray, nearest: float) -> None:
        """`nearest`: the distance from our pose to the nearest sensed car."""
        d = self.driver
        arc, lane = d.arcs[0]
        lane_w = self.geometry.lane_width
        if self._overtaking is not None:
            arc_id, back_at, s_b, name = self._overtaking
            if arc_id != id(arc) or d.s >= back_at:
                self._overtaking, d.offset = None, 0.0
            elif d.s < s_b - self.body.length - 0.3 and not self._other_lane_free(names, xy, name):
                # a car came into sight in the other lane before we drew level: back behind the blocker
                self._overtaking, d.offset = None, 0.0
                log.info("overtaking of %s abandoned: a car comes the other way", name)
            return
        if not lane or not len(names):
            return
        clearance = self.body.width + 0.15
        if nearest > d.reach(self.body.length + 1.0) + clearance + 1e-6:
            return  # nobody near enough to be in our lane ahead (the bound of `act`)
        free, k = free_distance(d.ahead(self.body.length + 1.0, offset=0.0), xy, clearance)
        if k < 0 or free > 1.0:
            return
        name = names[k]
        since, _ = self._seen.get(name, (t, None))
        if t - since < WAIT_BEFORE_OVERTAKE:
            return
        s_b, lat_b, _ = project(arc, xy[k])
        back_at = s_b + self.body.length + 0.3
        if abs(lat_b) > lane_w / 2 or back_at + 0.25 > arc.length:
            return  # not in our lane, or no room to get back before the lane ends
        if back_at - d.s + self.body.length + 0.5 > self.instance.sensing_radius:
            return  # we could not see whether the other lane is free for the whole manoeuvre
        if self._other_lane_free(names, xy, name):
            self._overtaking, d.offset = (id(arc), back_at, s_b, name), lane_w
            log.info("overtaking %s standing in our lane", name)

    def _other_lane_free(self, names: list[str], xy: np.ndarray, blocker: str) -> bool:
        """Nobody sensed in the other lane from here to the end of this lane (and a little beyond)."""
        d = self.driver
        arc, _ = d.arcs[0]
        others = np.array([p for n, p in zip(names, xy) if n != blocker]).reshape(-1, 2)
        clear, _ = free_distance(d.ahead(arc.length - d.s + 1.0, offset=self.geometry.lane_width), others,
                                 self.body.width + 0.3)
        return math.isinf(clear)


