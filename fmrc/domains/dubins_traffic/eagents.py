"""Adversaries ("e-agents"): the policies, a pure core (``eagents_node`` runs one as its own process).

Every e-agent drives like a car of the rules: same body, same unicycle, same
bounds, following the right lane of a segment and turning along arcs across
intersections (`paths.LaneDriver`), and it slows and stops for any car on its
path ahead (it never rams a car in front of it).  It enters an intersection
square only when the square is free, its exit lane has room and it has the
precedence among the cars about to enter ("don't block the box",
`paths.BoxRule`, documented in docs/dubins_traffic.md).  Two cars that wait for
each other (typically two arcs crossing an intersection square close by)
would wait for ever; so an e-agent that has waited for `PATIENCE` seconds
(drawn per agent, so that two do not give in at once) keeps only the
clearance its body needs and squeezes past.  Strategies, chosen per
e-agent in the trials configuration (`strategy`, `params`):

- ``wander``: at each intersection a random next segment (reversing only at a
  dead end), as the reference's wander meant to do.
- ``blocker``: wanders, and on entering a lane stops in its middle with
  probability ``stop_probability`` (default 0.5) for a time drawn from
  ``stop_bounds`` (default [3, 8] s), forcing the ego car to wait or overtake.
  It stops only in its own lane (a rule breaker in the wrong lane drives on),
  never within ``intersection_radius`` of a goal, and always drives on
  again, so the fairness assumption []<> free(goal_i) of rule 7.2 holds.
- ``follower``: at each intersection takes the way toward the ego car.

With the instance's ``all_way_stop`` every e-agent obeys the all-way stops (``right_of_way``):
it stops at the stop line and enters only with the turn (a rule breaker driving against the
traffic does not).  Common params: ``speed`` (cruise speed, default 0.5 m/s, capped by umax),
``gap`` (distance kept to the car ahead, default 0.25 m between bodies), and
``rule_breaking`` (default 0): the probability that a lane is driven in the
wrong lane instead, while nobody comes the other way and up to `BACK_IN_LANE`
(1 m) before the lane's end (rules 7.2 allow violations by other cars).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from . import policy_kernels
from .instance import EGO, ProblemInstance
from .lanes import LaneGeometry
from .paths import (
    BOX_AIM,
    BOX_DECIDE,
    BOX_RANK,
    AheadOfAll,
    BoxRule,
    LaneDriver,
    StandingTracker,
    first_hits,
    free_distance,
    graph_distances,
    project,
)
from .right_of_way import AllWayStop

STRATEGIES = ("wander", "blocker", "follower")
STANDING = 0.02  # m/s: slower than this, an e-agent is waiting
PATIENCE = (2.0, 4.0)  # s of waiting (drawn per agent) before it squeezes past a standing car
BACK_IN_LANE = 1.0  # m before a lane's end by which a rule breaker is heading back to its own lane


class EAgent:
    """One e-agent's policy: (simulated time, every car's pose and speed) -> (u, omega)."""

    def __init__(self, name: str, instance: ProblemInstance, strategy: str, params: dict[str, Any],
                 seed: int, geometry: LaneGeometry | None = None, stops: AllWayStop | None = None) -> None:
        """``stops``: the all-way-stop core to use (e-agents seeing the same states may share one)."""
        if strategy not in STRATEGIES:
            raise ValueError(f"unknown e-agent strategy {strategy!r}; known: {', '.join(STRATEGIES)}")
        known = {"speed", "gap", "rule_breaking", "stop_probability", "stop_bounds"}
        unknown = sorted(set(params) - known)
        if unknown:
            raise ValueError(f"e-agent {name!r}: unknown params {unknown}; known: {sorted(known)}")
        self.name, self.instance, self.strategy = name, instance, strategy
        self.geometry = geometry or LaneGeometry(instance.rnd, instance.vehicle.width)
        self.rng = np.random.default_rng(seed)
        self.body = instance.vehicle
        self.gap = float(params.get("gap", 0.25))
        self.rule_breaking = float(params.get("rule_breaking", 0.0))
        self.stop_probability = float(params.get("stop_probability", 0.5))
        lo, hi = params.get("stop_bounds", [3.0, 8.0])
        self.stop_bounds = (float(lo), float(hi))
        self.driver = LaneDriver(self.geometry, instance.umax, instance.omega_max, self._choose,
                                 cruise=float(params.get("speed", 0.5)))
        self._ego_xy: np.ndarray | None = None
        self._lane_id: int | None = None
        self._stop_at: float | None = None  # arc length of the planned stop on the current lane
        self._stopped_until: float | None = None
        self._breaking = False
        self._started = False
        self._waiting_since: float | None = None
        self._patience = float(self.rng.uniform(*PATIENCE))  # distinct per agent: no two give in at once
        self.stops = None
        if instance.all_way_stop:
            self.stops = stops if stops is not None else AllWayStop(self.geometry, self.body.length)
        self.look = self.body.length + self.gap + 1.0  # m of route ahead where cars are looked for
        self.clearance = self.body.width + 0.1  # another car's centre this close to our path is in the way
        self.keep = self.clearance + self.gap - self.body.width / 2  # we stop this far before such a point
        self.tight = self.body.width + 0.02  # the clearance of a car squeezing past a standing one
        # a car farther ahead than this cannot change the command: 2 (free - keep) is then above
        # the cruise speed, which caps the speed in `steer` (what `act_all` looks for; 0.2 m margin)
        self.free_look = min(self.look, self.keep + self.driver.cruise / 2 + 0.2)
        self.box = BoxRule(self.geometry, self.body.length, self.clearance, self.keep,
                           self.stops.stops if self.stops is not None else frozenset())

    # -- route choice ----------------------------------------------------------
    def _choose(self, prev: Any, at: Any) -> Any:
        net = self.geometry.network
        options = [n for n in net.neighbours(at) if n != prev] or [prev]
        if self.strategy == "follower" and self._ego_xy is not None:
            grid = self.geometry.network.to_grid(self._ego_xy)
            target = min(net.intersections, key=lambda v: (v[0] - grid[0]) ** 2 + (v[1] - grid[1]) ** 2)
            dist = graph_distances(self.geometry, target)
            best = min(dist[o] for o in options)
            options = [o for o in options if dist[o] == best]
        return options[int(self.rng.integers(len(options)))]

    # -- control -----------------------------------------------------------------
    def act(self, t: float, names: list[str], poses: np.ndarray, speeds: np.ndarray) -> tuple[float, float]:
        """One state's command, computed for this e-agent alone (`act_all` plays many at once, to
        the same bits)."""
        me, pose = self._prepare(t, names, poses)
        ahead = self.driver.ahead(self.look)
        others = np.concatenate((poses[:me, :2], poses[me + 1:, :2]))  # np.delete's overhead was a third of act
        free, _ = free_distance(ahead, others, self.clearance)
        return self._decide(t, names, poses, me, pose, lambda: free_distance(ahead, others, self.tight)[0], free,
                            lambda: self.box.speed_limit(t, self.driver, self.name, pose, names[:me] + names[me + 1:],
                                                         np.concatenate((poses[:me], poses[me + 1:]))))

    def _prepare(self, t: float, names: list[str], poses: np.ndarray, me: int | None = None, ego: int | None = None,
                 pose: Any = None) -> tuple[int, Any]:
        """Follow the route to this state's pose, pick the lane; (own row, own pose).  Then look
        `look` metres ahead along the route for cars.  `act_all` passes what it found once for
        all: our row `me`, the ego's row `ego` (-1: none) and our pose as plain floats."""
        if me is None:
            me = names.index(self.name)
            ego = names.index(EGO) if EGO in names else -1
        if pose is None:
            pose = poses[me]
        if ego >= 0 and self.strategy == "follower":  # (only a follower's route choice reads it)
            self._ego_xy = poses[ego, :2]
        if not self._started:
            self.driver.reset(poses[me])
            self._started = True
        self.driver.advance(pose)
        self._on_new_lane(t)
        if self._breaking:
            self._choose_lane(np.concatenate((poses[:me, :2], poses[me + 1:, :2])))
        else:
            self.driver.offset = 0.0
        return me, pose

    def _decide(self, t: float, names: list[str], poses: np.ndarray, me: int, pose: Any,
                squeeze: Callable[[], float], free: float, box_limit: Callable[[], float],
                batched: bool = False) -> tuple[float, float]:
        """The command, given the free distance ahead, the free distance with the tight clearance
        of a car squeezing past (`squeeze()`, over `look` metres; asked only when needed) and the
        "don't block the box" limit (called once, after the blocker's own limit, as the rule's
        trackers expect); `batched` (by `act_all`): the all-way-stop core has seen this state
        already and `box_limit` has no side effects (the standing-still tracker is act_all's)."""
        u_wanted = max(0.0, 2.0 * (free - self.keep))
        if u_wanted < STANDING:
            if self._waiting_since is None:
                self._waiting_since = t
            if t - self._waiting_since >= self._patience:
                # standing for long behind a car that does not move either: squeeze past it
                # as closely as the bodies allow (breaks mutual waits at intersections)
                u_wanted = max(0.0, 2.0 * (squeeze() - (self.tight + 0.05 - self.body.width / 2)))
        else:
            self._waiting_since = None
        u_wanted = min(u_wanted, self._blocker_speed(t, pose))
        # limits are >= 0: at 0 already, a limit without side effects need not be asked
        if u_wanted > 0.0 or not batched:
            u_wanted = min(u_wanted, box_limit())
        if self.stops is not None:
            if not batched:
                self.stops.observe(t, names, poses)
            if self.driver.on_lane and self.driver.offset == 0.0 and u_wanted > 0.0:
                u_wanted = min(u_wanted, self.stops.speed_limit(self.name, pose))
        return self.driver.steer(pose, u_wanted, advanced=True)  # (by `_prepare`, for this pose)

    def _approach(self, pose: Any) -> tuple[float, Any, Any, Any] | None:
        """`BoxRule.approach` of this car: None when it is not deciding whether to enter a square."""
        driver = self.driver
        if driver.arcs[0][0].length - driver.s - self.box.half_length > BOX_DECIDE + 1e-6:
            # too far from the square ahead to decide (its front's Chebyshev distance to the square
            # is at least the lane left): `approach` would say None (the 1 µm covers rounding)
            return None
        return self.box.approach(driver, pose)

    def _box_limit(self, me: int, pose: Any, names: list[str], poses: np.ndarray, standing: np.ndarray) -> float:
        approach = self._approach(pose)
        if approach is None:
            return math.inf
        rest = np.concatenate((poses[:me], poses[me + 1:]))
        return self.box.limit(approach, self.driver, self.name, names[:me] + names[me + 1:], rest,
                              np.concatenate((standing[:me], standing[me + 1:])))

    def _on_new_lane(self, t: float) -> None:
        arc, lane = self.driver.arcs[0]
        if not lane or id(arc) == self._lane_id:
            return
        self._lane_id = id(arc)
        self._stop_at = None
        self._breaking = self.rule_breaking > 0 and self.rng.random() < self.rule_breaking
        if self.strategy == "blocker" and self.rng.random() < self.stop_probability:
            stop = arc.pose_at(arc.length / 2)[:2]
            goals = self.geometry.network.to_world(np.array(self.instance.goals, dtype=float))
            far = np.hypot(*(goals - stop).T).min() > self.instance.intersection_radius + self.body.length
            if far:
                self._stop_at = arc.length / 2

    def _choose_lane(self, others: np.ndarray) -> None:
        """Rule breakers drive against the traffic only while nobody comes the other way, and head
        back to their own lane `BACK_IN_LANE` metres before the square at the lane's end (their
        centre is back in it at the square's edge, so they never wait there in the other lane, in
        the way of the cars leaving the square)."""
        arc = self.driver.arcs[0][0]
        if not self.driver.on_lane or self.driver.s > arc.length - BACK_IN_LANE:
            self.driver.offset = 0.0
            return
        wrong = self.geometry.lane_width
        clear = self.driver.free_ahead(3.0, others, self.body.width + 0.15, offset=wrong)
        self.driver.offset = wrong if math.isinf(clear) else 0.0

    def _blocker_speed(self, t: float, pose: Any) -> float:
        if self._stopped_until is not None:
            if t < self._stopped_until:
                return 0.0
            self._stopped_until = None
            self._stop_at = None
        if self._stop_at is not None and self.driver.on_lane:
            remaining = self._stop_at - self.driver.s
            if remaining <= 0.02 and not self._in_own_lane(pose):
                self._stop_at = None  # a rule breaker in the wrong lane does not stop there too
                return math.inf
            if remaining <= 0.02:
                self._stopped_until = t + float(self.rng.uniform(*self.stop_bounds))
                self._stop_at = None
                return 0.0
            return 2.0 * remaining
        return math.inf


    def _in_own_lane(self, pose: Any) -> bool:
        """Within 10 cm of the centre of its right lane (not driving in, or coming back from, the other)."""
        return self.driver.offset == 0.0 and abs(project(self.driver.arcs[0][0], pose)[1]) <= 0.1


def act_all(agents: Sequence[EAgent], t: float, names: list[str], poses: np.ndarray,
            standing: StandingTracker, pack: policy_kernels.RoutePack | None = None,
            compiled: bool = True) -> list[tuple[float, float]]:
    """Every e-agent's `EAgent.act` on one state, the same commands to the bit, at a fraction of the
    cost: one distance matrix for all their paths ahead (`first_hits`), only as far as a car could
    change the command (`free_look`), a path's points' distances computed only where needed; one
    standing-still tracker for every car instead of one each; each all-way-stop core told of the
    state once; the other cars' poses built only for the cars about to enter a square.
    `standing`: the agents' one tracker (they must all see every state from their first on, as one
    node's do).  With numba (`compiled`, and the agents sharing one geometry) the free distances and
    box limits come from `policy_kernels`, to the same bits; `pack` caches the routes it reads
    (one per set of agents, kept from state to state)."""
    if not agents:
        return []
    row = {name: k for k, name in enumerate(names)}
    ego = row.get(EGO, -1)
    plain = poses.tolist()  # the same floats as the rows: the drivers' scalar maths reads them faster
    prepared = [a._prepare(t, names, poses, row[a.name], ego, plain[row[a.name]]) for a in agents]
    decide = policy_kernels.kernel() if compiled else None
    if decide is not None and all(a.geometry is agents[0].geometry for a in agents):
        return _act_all_compiled(decide, pack if pack is not None else policy_kernels.RoutePack(), agents, t, names,
                                 poses, standing, prepared)
    own = [me for me, _ in prepared]
    # a cheap bound first: an agent with no other car within its path's reach plus the clearance
    # has nothing in its way (inf), its points are not even built (1 µm covers rounding)
    xy = poses[:, :2]
    apart = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    np.fill_diagonal(apart, math.inf)
    nearest = apart.min(axis=1).tolist() if len(xy) > 1 else [math.inf] * len(xy)
    looking = [i for i, (a, me) in enumerate(zip(agents, own, strict=True))
               if nearest[me] <= a.driver.reach(a.free_look) + a.clearance + 1e-6]
    free = [math.inf] * len(agents)
    if len({agents[i].clearance for i in looking}) == 1:
        ahead = AheadOfAll([agents[i].driver for i in looking], [agents[i].free_look for i in looking])
        hits = first_hits(ahead.xy, ahead.sizes, xy, [own[i] for i in looking], agents[looking[0]].clearance)
        for i, k in zip(looking, hits, strict=True):
            free[i] = ahead.distance(k) if k >= 0 else math.inf
    else:  # bodies of different sizes: one by one
        for i in looking:
            a, me = agents[i], own[i]
            free[i] = a.driver.free_ahead(a.free_look, np.concatenate((xy[:me], xy[me + 1:])), a.clearance)
    still = _observe(agents, t, names, poses, standing)
    out = []
    for a, (me, pose), f in zip(agents, prepared, free, strict=True):
        out.append(a._decide(t, names, poses, me, pose,
                             lambda a=a, me=me: free_distance(a.driver.ahead(a.look), np.concatenate(
                                 (xy[:me], xy[me + 1:])), a.tight)[0], f,
                             lambda a=a, me=me, pose=pose: a._box_limit(me, pose, names, poses, still),
                             batched=True))
    return out


def _observe(agents: Sequence[EAgent], t: float, names: list[str], poses: np.ndarray,
             standing: StandingTracker) -> np.ndarray:
    """Tell the agents' shared trackers of this state, before any agent reads them: who has stood
    still long (returned, per car) and each all-way-stop core, once (their state depends on the
    states only)."""
    still = standing.update(t, names, poses[:, :2])
    cores = {id(a.stops): a.stops for a in agents if a.stops is not None}
    for stops in cores.values():
        stops.observe(t, names, poses)
    return still


def _kernel_constants(agents: Sequence[EAgent], names: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The kernel's rows (`_policy_kernels_compiled.decide`) with only what does not move filled in
    (each agent's look-ahead, clearances, name rank, half length and keep; not about to enter a
    square), every car's name rank, and the network's frame, for these agents and these cars."""
    by_name = {name: k for k, name in enumerate(sorted(names))}  # the tie-break's alphabetical order
    rows = np.zeros((len(agents), 19))
    for i, a in enumerate(agents):
        rows[i, 3:7] = (a.free_look, a.look, a.clearance, a.tight)
        rows[i, 16:19] = (by_name[a.name], a.box.half_length, a.box.keep)
    box0, geometry = agents[0].box, agents[0].geometry
    frame = np.array([box0._origin[0], box0._origin[1], box0._rotation[0, 0], box0._rotation[0, 1],
                      box0._rotation[1, 0], box0._rotation[1, 1], geometry.network.length, geometry.half_width,
                      BOX_DECIDE, BOX_RANK, BOX_AIM, STANDING])
    return rows, np.array([by_name[n] for n in names], dtype=float), frame


def _act_all_compiled(decide: Any, pack: policy_kernels.RoutePack, agents: Sequence[EAgent], t: float,
                      names: list[str], poses: np.ndarray, standing: StandingTracker,
                      prepared: list[tuple[int, Any]]) -> list[tuple[float, float]]:
    """`act_all` after `_prepare`, the free distances and box limits from the compiled kernel
    (`policy_kernels`): the same numbers, the same order of the agents' own decisions."""
    still = _observe(agents, t, names, poses, standing)
    pack.update([a.driver for a in agents])
    # what stays from state to state (the agents' own constants, the cars' alphabetical ranks, the
    # network's frame) is kept in `pack`; only the columns that move are filled in here
    rows, name_rank, frame = pack.constants(agents, names, _kernel_constants)
    rows[:, 0] = [me for me, _ in prepared]
    rows[:, 1] = [a.driver.s for a in agents]
    rows[:, 2] = [a.driver.offset for a in agents]
    for i, (a, (_, pose)) in enumerate(zip(agents, prepared, strict=True)):
        approach = a._approach(pose)
        if approach is not None:
            box = a.box
            front, vertex, lane, turn = approach
            grid, world = box._vertex_at(vertex)
            rows[i, 7:16] = (1.0, front, grid[0], grid[1], world[0], world[1], 1.0 if vertex in box.stops else 0.0,
                             lane.length, turn.length)
    got = np.empty((len(agents), 3))
    decide(rows, np.ascontiguousarray(poses, dtype=float), still, name_rank, pack.arcs, pack.n_arcs, pack.grid,
           pack.xy, pack.normal, frame, got)
    return [a._decide(t, names, poses, me, pose, lambda v=tight: v, free, lambda v=limit: v, batched=True)
            for a, (me, pose), (free, tight, limit) in zip(agents, prepared, got.tolist(), strict=True)]


def agent_seed(name: str, problemjson: str) -> int:
    """A seed fixed by the instance and the agent's name, so a trial replays identically."""
    return zlib.crc32(f"{name}\0{problemjson}".encode())
