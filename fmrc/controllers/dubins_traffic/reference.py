"""Reference controller of Dubins traffic: visits the goals again and again, lawfully, without collisions.

Route: the goals cyclically, in the order of the shortest walk (in hops) through
all of them from where the car starts; at each intersection the
next segment is the first step of a shortest path (in hops) to the current
goal, a U-turn costing two extra hops, so it reverses only at dead ends or when
that is really shorter.  Motion: the right lane of each segment and arcs across
intersections (`fmrc.domains.dubins_traffic.paths.LaneDriver`).  Safety: it
slows and stops for any sensed car on its path ahead (pose tracker, within the
sensing radius).  Overtaking: only when a car stands still in its own lane
ahead for `WAIT_BEFORE_OVERTAKE` seconds, the overtake can end before the
lane does and within the sensing radius, and nobody is sensed in the other
lane from here to the end of the lane; it moves into the other lane, passes,
and moves back.  If a car comes into sight in the other lane before it has
drawn level with the blocker, it gives up and goes back behind the blocker.
(A car coming the other way from beyond the sensing radius during the
manoeuvre is trusted to stop for a car in its path, as every e-agent does.)

It uses nothing but the public protocol: the instance, `ego/odom` (its own
pose; one command per odometry message, which is what lockstep needs), the
pose tracker's key for other cars, the mode service, and its velocity key.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import sys
import threading
import time

import numpy as np

from fmrc.bus import Bus, BusError
from fmrc.domains.dubins_traffic.instance import EGO, ProblemInstance
from fmrc.domains.dubins_traffic.lanes import LaneGeometry
from fmrc.domains.dubins_traffic.messages import Odometry, TrackedPoses, twist
from fmrc.domains.dubins_traffic.paths import LaneDriver, free_distance, graph_distances, project
from fmrc.domains.dubins_traffic.protocol import INSTANCE, MODE, TRACKED, odom_key, velocity_key
from fmrc.domains.dubins_traffic.runner import Mode
from fmrc.launch import controller_main
from fmrc.msgs import ModeReply, ModeRequest, ProblemInstanceJSON

log = logging.getLogger("fmrc.controller.dubins_reference")

WAIT_BEFORE_OVERTAKE = 1.5  # s a car must stand in our lane before we pass it
STANDING = 0.03  # m/s


class ReferencePolicy:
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
        self._maybe_overtake(t, names, xy)
        clearance = self.body.width + 0.15
        free, _ = free_distance(self.driver.ahead(self.body.length + 1.5), xy, clearance)
        u_wanted = max(0.0, 2.0 * (free - (clearance + 0.3 - self.body.width / 2)))
        return self.driver.steer(pose, u_wanted)

    def _track_standing(self, t: float, others: dict[str, np.ndarray]) -> None:
        for n, p in others.items():
            last = self._seen.get(n)
            if last is None or np.hypot(*(p[:2] - last[1][:2])) > STANDING * 0.5 + 0.02:
                self._seen[n] = (t, p.copy())

    def _maybe_overtake(self, t: float, names: list[str], xy: np.ndarray) -> None:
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
        free, k = free_distance(d.ahead(self.body.length + 1.0, offset=0.0), xy, self.body.width + 0.15)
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


class ReferenceController:
    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self._lock = threading.Lock()
        self._policy: ReferencePolicy | None = None
        self._instance: ProblemInstanceJSON | None = None
        self._new_instance = threading.Event()
        self._others: dict[str, np.ndarray] = {}
        self._pub = bus.publisher(velocity_key(EGO))
        self.trials = 0
        bus.subscribe(INSTANCE, ProblemInstanceJSON, self._on_instance)
        bus.subscribe(odom_key(EGO), Odometry, self._on_odom)
        bus.subscribe(TRACKED, TrackedPoses, self._on_tracked)

    def _on_instance(self, msg: ProblemInstanceJSON) -> None:
        with self._lock:
            self._policy = None
            self._others = {}
            if msg.problemjson:
                self._instance = msg
                self._new_instance.set()

    def _on_tracked(self, msg: TrackedPoses) -> None:
        with self._lock:
            self._others = {n: np.array(p.xytheta()) for n, p in zip(msg.name, msg.pose, strict=True) if n != EGO}

    def _on_odom(self, msg: Odometry) -> None:
        with self._lock:
            if self._policy is None:
                return
            pose = np.array(msg.pose.pose.xytheta())
            u, omega = self._policy.act(msg.header.stamp.to_seconds(), pose, self._others)
        self._pub.put(twist(u, omega))

    def _mode(self, mode: Mode) -> bool:
        return self.bus.call(MODE, ModeRequest(int(mode)), ModeReply, timeout=2.0).result

    def run(self, max_trials: int | None = None, give_up_after: float = 10.0) -> int:
        """Play trials until ``max_trials`` were started or the maestro stops answering."""
        silent_since = time.monotonic()
        while max_trials is None or self.trials < max_trials:
            try:
                ready = self._mode(Mode.READY)
                silent_since = time.monotonic()
            except BusError:
                if time.monotonic() - silent_since > give_up_after:
                    return self.trials
                time.sleep(0.1)
                continue
            if not ready:
                time.sleep(0.02)
                continue
            if not self._new_instance.wait(0.5):
                latched = self.bus.get_latched(INSTANCE, ProblemInstanceJSON)
                if latched is None or not latched.problemjson:
                    continue
                self._on_instance(latched)
            with self._lock:
                self._new_instance.clear()
                inst = ProblemInstance.from_dict(json.loads(self._instance.problemjson))
                self._policy = ReferencePolicy(inst)
            if self._mode(Mode.START):
                self.trials += 1
                log.info("trial %d started: %d goals", self.trials, len(inst.goals))
        return self.trials


def main(argv: list[str] | None = None) -> int:
    return controller_main("dubins_reference_controller", lambda bus, args: ReferenceController(bus).run(args.trials),
                           description=__doc__.split("\n")[0], argv=argv)


if __name__ == "__main__":
    sys.exit(main())
