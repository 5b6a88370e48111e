"""Driving along lanes: routes of arcs, path following, and the free distance ahead.

Shared by the e-agents and the reference controller.  A route is a chain of
`Arc`s from `lanes`: the right lane of a segment (a -> b), the turn across the
square of b to the next vertex c, the lane b -> c, and so on; which c comes
next is the caller's choice (`choose_next`).  The follower projects the pose on
its current arc and steers with

    omega = u * kappa - k_lat * u * (e_lat - offset) - k_head * max(u, u_min) * e_head

(feed-forward curvature plus lateral and heading feedback, both per metre
travelled, critically damped over about 0.4 m), so a unicycle on the path
stays on it exactly and one off it converges back; `u_min` lets a standing
car still turn to the path.  `offset`
(left-positive, lanes only) moves the car into the other lane to overtake.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from . import compiled as loops
from .lanes import Arc, LaneGeometry
from .roads import Vertex

ChooseNext = Callable[[Vertex, Vertex], Vertex]


def project(arc: Arc, point: Any) -> tuple[float, float, float]:
    """(arc length s of the nearest point, left-positive lateral offset, path heading at s)."""
    x0, y0, h0 = arc.start
    px, py = float(point[0]) - x0, float(point[1]) - y0
    if arc.curvature == 0.0:
        c, s = math.cos(h0), math.sin(h0)
        return px * c + py * s, c * py - s * px, h0
    r = 1.0 / arc.curvature
    cx, cy = -math.sin(h0) * r, math.cos(h0) * r  # centre relative to the start
    phi0 = math.atan2(-cy, -cx)
    phi = math.atan2(py - cy, px - cx)
    sign = 1.0 if arc.curvature > 0 else -1.0
    dphi = ((phi - phi0) * sign + math.pi / 2) % (2 * math.pi) - math.pi / 2
    s_arc = dphi * abs(r)
    dist = math.hypot(px - cx, py - cy)
    return s_arc, sign * (abs(r) - dist), h0 + arc.curvature * s_arc


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def graph_distances(geometry: LaneGeometry, target: Vertex) -> dict[Vertex, int]:
    """Hops from every intersection to `target` (BFS; the network is connected)."""
    net = geometry.network
    dist = {target: 0}
    queue = deque([target])
    while queue:
        v = queue.popleft()
        for n in net.neighbours(v):
            if n not in dist:
                dist[n] = dist[v] + 1
                queue.append(n)
    return dist


class LaneDriver:
    """Follows right lanes and turns along a route chosen vertex by vertex."""

    K_LAT = 6.0  # 1/m^2
    K_HEAD = 5.0  # 1/m, about 2 sqrt(K_LAT)
    U_MIN = 0.15  # m/s

    def __init__(self, geometry: LaneGeometry, umax: float, omega_max: float, choose_next: ChooseNext,
                 cruise: float | None = None) -> None:
        self.geometry = geometry
        self.umax, self.omega_max = umax, omega_max
        self.cruise = min(cruise if cruise is not None else 0.5, umax)
        self.choose_next = choose_next
        self.arcs: deque[tuple[Arc, bool]] = deque()  # (arc, is a lane)
        self.prev: Vertex | None = None
        self.at: Vertex | None = None
        self.s = 0.0
        self.lat = 0.0  # lateral offset of the last `advance`'s pose from the route
        self.offset = 0.0
        self._sampled: dict[tuple[int, float], tuple[Arc, np.ndarray, np.ndarray, np.ndarray]] = {}
        self._settled: tuple[float, float, float, Arc, float, float, float] | None = None  # the last projection
        self.route_version = 0  # changes whenever `arcs` does (`policy_kernels.RoutePack` rereads it then)

    def reset(self, pose: Any) -> None:
        """Start on the lane the pose is in, heading to the end it faces."""
        geo = self.geometry
        loc = geo.locate(pose)
        seg = loc.segment if loc.segment is not None else geo.nearest_segment(pose[:2])[0]
        forward = geo.travels_forward(float(pose[2]), seg)
        a, b = ((seg[0], seg[1]), (seg[2], seg[3])) if forward else ((seg[2], seg[3]), (seg[0], seg[1]))
        self.arcs.clear()
        self.arcs.append((geo.right_lane(seg, forward), True))
        self.route_version += 1
        self.prev, self.at = a, b
        self.s = 0.0
        self._extend()

    def _extend(self, count: int = 4) -> None:
        while len(self.arcs) < count:
            nxt = self.choose_next(self.prev, self.at)
            seg = self.geometry.network.segment_between(self.at, nxt)
            self.arcs.append((self.geometry.turn(self.prev, self.at, nxt), False))
            self.arcs.append((self.geometry.right_lane(seg, (seg[0], seg[1]) == self.at), True))
            self.route_version += 1
            self.prev, self.at = self.at, nxt

    @property
    def on_lane(self) -> bool:
        return self.arcs[0][1]

    def advance(self, pose: Any) -> tuple[float, float]:
        """Move along the route to the arc the pose is on; return (lateral error, heading error)."""
        x, y, theta = float(pose[0]), float(pose[1]), float(pose[2])
        done = self._settled
        if done is not None and done[0] == x and done[1] == y and done[2] == theta and done[3] is self.arcs[0][0]:
            # the same pose on the same arc again (steer after advance): the same projection, no move
            s, lat, heading = done[4], done[5], done[6]
        else:
            for _ in range(8):
                arc, _lane = self.arcs[0]
                s, lat, heading = project(arc, pose)
                if s < arc.length or len(self.arcs) == 1:
                    break
                self.arcs.popleft()
                self.route_version += 1
                self._extend()
            self.s = s
            if abs(lat) > 3 * self.geometry.lane_width:  # thrown off the route: start again where we are
                self.reset(pose)
                arc, _ = self.arcs[0]
                s, lat, heading = project(arc, pose)
            arc = self.arcs[0][0]
            # settled: a second call with this pose would neither move along the route nor reset it
            settled = s < arc.length and abs(lat) <= 3 * self.geometry.lane_width
            self._settled = (x, y, theta, arc, s, lat, heading) if settled else None
        self.s, self.lat = s, lat
        offset = self.offset if self.on_lane else 0.0
        return lat - offset, wrap(theta - heading)

    def reach(self, distance: float) -> float:
        """A bound on how far from the pose of the last `advance` any point of `ahead(distance)`
        (any offset up to the current one) lies: to the path (lateral error, and back along the
        arc when before its start or past its end), then along it (a chord is no longer than its
        arc), plus the offset."""
        arc = self.arcs[0][0]
        return abs(self.lat) + max(0.0, -self.s) + max(0.0, self.s - arc.length) + distance + abs(self.offset)

    def steer(self, pose: Any, u_wanted: float, advanced: bool = False) -> tuple[float, float]:
        """(u, omega) within the bounds for the wanted speed along the route; `advanced`: `advance`
        was called with this very pose last and nothing moved along the route since (its settled
        projection is then taken as is, without comparing the pose again)."""
        done = self._settled
        if advanced and done is not None:
            arc, lane = self.arcs[0]
            e_lat, e_head = done[5] - (self.offset if lane else 0.0), wrap(done[2] - done[6])
        else:
            e_lat, e_head = self.advance(pose)
            arc = self.arcs[0][0]
        kappa = arc.curvature
        u = min(u_wanted, self.cruise)
        if kappa != 0.0:
            u = min(u, 0.8 * self.omega_max / abs(kappa))
        u *= max(0.0, math.cos(e_head)) ** 2
        if abs(e_lat) > 0.5 * self.geometry.lane_width:
            u = min(u, 0.6 * self.cruise)
        omega = u * kappa - self.K_LAT * u * e_lat - self.K_HEAD * max(u, self.U_MIN) * e_head
        omega = max(-self.omega_max, min(self.omega_max, omega))
        return max(0.0, min(u, self.umax)), omega

    def ahead(self, distance: float, spacing: float = 0.1, offset: float | None = None) -> np.ndarray:
        """Points (M, 3): x, y, path distance from here, along the route for `distance` metres
        (the points of each arc every `spacing` metres from its start, sampled once per arc)."""
        out = []
        # called for every car at every state: bisect on lists and one preallocated array per
        # arc (numpy's searchsorted/column_stack/vstack on a few points cost most of the call)
        for xy, grid, travelled, start in self._ahead_parts(distance, spacing, offset):
            part = np.empty((len(xy), 3))
            part[:, :2] = xy
            part[:, 2] = travelled + grid - start
            out.append(part)
        return (out[0] if len(out) == 1 else np.concatenate(out)) if out else np.zeros((0, 3))

    def free_ahead(self, distance: float, others: np.ndarray, clearance: float, offset: float | None = None,
                   spacing: float = 0.1) -> float:
        """``free_distance(self.ahead(distance, spacing, offset), others, clearance)[0]``, the path
        distance computed only for the point that comes within `clearance` of a car."""
        parts = self._ahead_parts(distance, spacing, offset)
        if not parts:
            return math.inf
        k, _ = first_hit(parts[0][0] if len(parts) == 1 else np.concatenate([xy for xy, _, _, _ in parts]),
                         others, clearance)
        if k < 0:
            return math.inf
        for xy, grid, travelled, start in parts:
            if k < len(xy):
                return travelled + float(grid[k]) - start
            k -= len(xy)
        raise AssertionError("a hit beyond the points")

    def _ahead_parts(self, distance: float, spacing: float, offset: float | None
                     ) -> list[tuple[np.ndarray, np.ndarray, float, float]]:
        """`ahead` arc by arc: (points' x y, their arc lengths, path distance travelled before the
        arc, arc length where the part starts); path distance = travelled + arc length - start."""
        offset = self.offset if offset is None else offset
        parts = []
        travelled = 0.0
        start = max(self.s, 0.0)
        sampled = self._sampled
        for arc, lane in self.arcs:  # (not changed while we read it)
            length = arc.length - start
            if length > 0:
                got = sampled.get((id(arc), spacing))  # `_samples`, its lookup inlined (every car, every state)
                if got is None or got[0] is not arc:
                    self._samples(arc, spacing)  # (it may have replaced the dict)
                    sampled = self._sampled
                    got = sampled[(id(arc), spacing)]
                _, grid, grid_list, xy, normal = got
                lo = bisect.bisect_left(grid_list, start)
                hi = max(bisect.bisect_right(grid_list, start + distance - travelled), lo)
                parts.append((xy[lo:hi] + normal[lo:hi] * offset if lane and offset else xy[lo:hi], grid[lo:hi],
                              travelled, start))
                travelled += length
            start = 0.0
            if travelled >= distance:
                break
        return parts

    def _samples(self, arc: Arc, spacing: float) -> tuple[np.ndarray, list[float], np.ndarray, np.ndarray]:
        key = (id(arc), spacing)
        got = self._sampled.get(key)
        if got is None or got[0] is not arc:
            if len(self._sampled) > 32:  # arcs of the route left behind
                live = {id(a) for a, _ in self.arcs}
                self._sampled = {k: v for k, v in self._sampled.items() if k[0] in live}
            grid = np.arange(0.0, arc.length + 1e-9, spacing)
            pts = arc.pose_at(grid).reshape(-1, 3)
            got = self._sampled[key] = (arc, grid, grid.tolist(), pts[:, :2].copy(),
                                        np.column_stack([-np.sin(pts[:, 2]), np.cos(pts[:, 2])]))
        return got[1], got[2], got[3], got[4]


class AheadOfAll:
    """Every driver's `ahead` (its own offset), the points' x y stacked in `xy` (M, 2), each
    driver's block after the previous one's (`sizes`).  The path distances (`ahead`'s third column)
    are computed only where asked for (`distance` of a row): the same numbers
    as one `ahead` call per driver, most never needed (only the first point in another car's way)."""

    def __init__(self, drivers: Sequence[LaneDriver], distances: Sequence[float], spacing: float = 0.1) -> None:
        self._part_rows: list[int] = []  # first row of every part, in order
        self._part_at: list[tuple[np.ndarray, float, float]] = []  # (grid, travelled, start) of every part
        self.sizes: list[int] = []
        xys = []
        row = 0
        for d, dist in zip(drivers, distances, strict=True):
            parts = d._ahead_parts(dist, spacing, None)
            size = 0
            for xy, grid, travelled, start in parts:
                self._part_rows.append(row + size)
                self._part_at.append((grid, travelled, start))
                xys.append(xy)
                size += len(xy)
            self.sizes.append(size)
            row += size
        self.xy = np.concatenate(xys) if xys else np.zeros((0, 2))

    def distance(self, row: int) -> float:
        """Path distance of point `row` (`ahead`'s third column: travelled + arc length - start)."""
        k = bisect.bisect_right(self._part_rows, row) - 1
        while k > 0 and self._part_rows[k] == self._part_rows[k - 1]:
            k -= 1  # (an empty part shares its first row with the next one)
        while len(self._part_at[k][0]) <= row - self._part_rows[k]:
            k += 1
        grid, travelled, start = self._part_at[k]
        return travelled + float(grid[row - self._part_rows[k]]) - start


def first_hit(points: np.ndarray, others: np.ndarray, clearance: float) -> tuple[int, int]:
    """(first row of `points` (M, >= 2) within `clearance` of a centre of `others` (N, 2), the first
    such centre's row), (-1, -1) if none."""
    if len(points) == 0 or len(others) == 0:
        return -1, -1
    dx, dy = points[:, None, 0] - others[None, :, 0], points[:, None, 1] - others[None, :, 1]
    # hypot (the exact test) only where the squared distance says it may hit: the margin covers
    # the square's rounding, so the hits are hypot's to the bit; nonzero keeps row-major order
    rows, cols = np.nonzero(dx * dx + dy * dy < (clearance * (1 + 1e-9)) ** 2)
    if len(rows) == 0:
        return -1, -1
    exact = np.hypot(dx[rows, cols], dy[rows, cols]) < clearance
    k = int(exact.argmax())
    return (int(rows[k]), int(cols[k])) if exact[k] else (-1, -1)


def free_distance(points: np.ndarray, others: np.ndarray, clearance: float) -> tuple[float, int]:
    """Path distance to the first point ahead that comes within `clearance` of another car's
    centre (inf if none), and the index of that car (-1)."""
    row, car = first_hit(points, others, clearance)
    return (math.inf, -1) if row < 0 else (float(points[row, 2]), car)


def first_hits(points: np.ndarray, sizes: Sequence[int], xy: np.ndarray, own: Sequence[int],
               clearance: float) -> list[int]:
    """`free_distance` of many cars at once (the e-agents one process plays, every state), as the
    row of the first point of each car's path that comes within `clearance` of another car's
    centre (-1 if none): the points' x y (M, 2) of car i's path stacked in `points` (blocks of
    `sizes`, `AheadOfAll`), every car's centre `xy` (N, 2), `own[i]` the row of car i in `xy`
    (never an obstacle to itself).  One distance matrix for all: the same points, bit for bit, as
    one call per car, at the cost of one."""
    out = [-1] * len(sizes)
    if len(points) == 0 or len(xy) < 2:
        return out
    dx, dy = points[:, None, 0] - xy[None, :, 0], points[:, None, 1] - xy[None, :, 1]
    # hypot (the exact test of free_distance) only where the squared distance says it may hit:
    # the margin covers the square's rounding, so the hits are free_distance's to the bit
    rows, cols = np.nonzero(dx * dx + dy * dy < (clearance * (1 + 1e-9)) ** 2)
    if len(rows) == 0:
        return out
    not_own = cols != np.repeat(np.asarray(own), sizes)[rows]
    rows, cols = rows[not_own], cols[not_own]
    hits = rows[np.hypot(dx[rows, cols], dy[rows, cols]) < clearance]  # ascending (row-major order)
    if len(hits) == 0:
        return out
    ends = np.cumsum(sizes)
    at = np.searchsorted(hits, ends - np.asarray(sizes))  # the first hit row of each car's block
    for i, (k, end) in enumerate(zip(at.tolist(), ends.tolist(), strict=True)):
        if k < len(hits) and hits[k] < end:
            out[i] = int(hits[k])
    return out


BOX_DECIDE = 0.35  # m: a car whose front is this close to an intersection square decides whether to enter
BOX_AIM = 0.02  # m before the square's edge where a car told to wait stops
BOX_RANK = 0.1  # m: fronts within the same band of distances to the square arrived together
BOX_PATIENCE = 1.5  # s: a car standing this long in the square no longer keeps the others out


class StandingTracker:
    """Which cars have stood still (moved less than 2 cm) for `BOX_PATIENCE` seconds, tracked state
    by state (a car not in the previous call starts afresh).  Per car it depends only on that car's
    poses, so the e-agents one process plays share one over every car instead of one each."""

    def __init__(self, compiled: bool = True) -> None:
        """``compiled``: the per-car loop compiled once `compiled.warm_up` has loaded it (with the
        policies' kernel: a tracker never waits for numba's import; numpy's otherwise)."""
        self.compiled = compiled
        # the cars of the previous call, the time each last moved and where it was then
        self._names: tuple[str, ...] = ()
        self._since = np.zeros(0)
        self._xy = np.zeros((0, 2))

    def update(self, t: float, names: Sequence[str], xy: np.ndarray) -> np.ndarray:
        """Per car of `names` (centres `xy`, (N, 2)) at time `t` (s): whether it has stood still long."""
        key = tuple(names)
        if key != self._names:  # other cars than last time: carry over the ones still here
            known = {c: k for k, c in enumerate(self._names)}
            since = np.array([self._since[known[c]] if c in known else t for c in key], dtype=float)
            where = np.array([self._xy[known[c]] if c in known else xy[i] for i, c in enumerate(key)],
                             dtype=float).reshape(-1, 2)
            self._names, self._since, self._xy = key, since, where
        compiled = loops.loaded("standing_update") if self.compiled else None
        if compiled is not None:  # the same comparisons car by car (numpy's calls cost most of the update)
            out = np.empty(len(key), dtype=bool)
            compiled(t, np.ascontiguousarray(xy, dtype=float), self._since, self._xy, BOX_PATIENCE, out)
            return out
        moved = np.hypot(xy[:, 0] - self._xy[:, 0], xy[:, 1] - self._xy[:, 1]) > 0.02
        self._since[moved] = t
        self._xy[moved] = xy[moved]
        return t - self._since >= BOX_PATIENCE


class BoxRule:
    """"Don't block the box": when a car may drive into the square of the intersection ahead.

    Two cars whose centres are in one square at once (typically both turning left, or one
    turning across the other's lane) can each stand in the other's path with no way out; so a
    car whose front is within `BOX_DECIDE` of the square it is about to cross enters only when

    1. **the square is free**: no other car's centre is in it, except a car that has stood still
       (moved less than 2 cm) for `BOX_PATIENCE` seconds: it waits for something, possibly for
       this very car (a rule breaker coming back from the wrong lane into its path), and the
       car's own look-ahead still keeps it from driving into it (such a car does not count in 2.
       either);
    2. **the exit has room**: its route from here across the square and `body length / 2 + keep`
       metres into the lane it leaves on comes within `clearance` of no car's centre, `keep` being
       how far the driver stays behind the first point of its path that comes within `clearance`
       of a car (so it never stands half inside the square behind a car that does not move on);
    3. **it has the precedence** among the cars about to enter: every other car heading toward
       the square, its centre not yet in it, with its front within `BOX_DECIDE` of it (or
       already past its edge) precedes it when its front is in a nearer band of `BOX_RANK`
       metres (front distance = Chebyshev
       distance of the centre to the intersection in the network's frame, minus half the road
       width and half the body length); **tie-break** inside one band: alphabetical order of the
       car names (the ego is ``ego``).  Every car computes these from the same poses, so two cars
       never both take precedence.  At the stops of an ``all_way_stop`` instance the stop's
       turn (``right_of_way``) orders the cars instead, and 3. is skipped.

    A car told to wait stops `BOX_AIM` before the square's edge; once its front is past the edge it
    has entered and drives on (stopping there would block the box).  Used by every e-agent on every
    car's pose and by the reference controller on the cars it senses."""

    def __init__(self, geometry: LaneGeometry, body_length: float, clearance: float, keep: float,
                 stops: frozenset[Vertex] | set[Vertex] = frozenset()) -> None:
        self.geometry = geometry
        self.half_length = body_length / 2
        self.clearance, self.keep = clearance, keep
        self.stops = stops
        self._vertex_of: dict[int, tuple[Arc, Vertex]] = {}  # id(turn arc) -> (arc, the square's vertex)
        self._still = StandingTracker()
        rotation = geometry.network.rotation
        self._cos_sin = (float(rotation[0, 0]), float(rotation[1, 0]))
        # the network's frame, built once per rule (to_grid/to_world rebuilt it at every call, for
        # every car about to enter a square, every state): the same operations, the same bits
        self._origin, self._rotation = np.array(geometry.network.transform[:2]), rotation
        self._vertex_world: dict[Vertex, tuple[np.ndarray, np.ndarray]] = {}  # grid and world coordinates

    def front_distances(self, vertex: Vertex, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per pose (N, 3): the front's distance to the square of `vertex`, whether the centre is in
        the square, whether the car heads toward the vertex."""
        cheb = self._chebyshev(vertex, poses)
        return cheb - self.geometry.half_width - self.half_length, cheb <= self.geometry.half_width, \
            self._toward(vertex, poses)

    def _chebyshev(self, vertex: Vertex, poses: np.ndarray) -> np.ndarray:
        """Chebyshev distance of each pose's centre to `vertex` in the network's frame (m)."""
        net = self.geometry.network
        local = (((poses[:, :2] - self._origin) @ self._rotation) / net.length - self._vertex_at(vertex)[0]) * net.length
        return np.maximum(np.abs(local[:, 0]), np.abs(local[:, 1]))  # (max(axis=1) costs more, same values)

    def _toward(self, vertex: Vertex, poses: np.ndarray) -> np.ndarray:
        """Whether each pose heads toward `vertex` (within 60 degrees)."""
        to_vertex = self._vertex_at(vertex)[1] - poses[:, :2]
        return np.cos(np.arctan2(to_vertex[:, 1], to_vertex[:, 0]) - poses[:, 2]) > 0.5

    def _vertex_at(self, vertex: Vertex) -> tuple[np.ndarray, np.ndarray]:
        got = self._vertex_world.get(vertex)
        if got is None:
            at = np.asarray(vertex, dtype=float)
            got = self._vertex_world[vertex] = (at, self.geometry.network.to_world(at))
        return got

    def _vertex(self, turn: Arc) -> Vertex:
        got = self._vertex_of.get(id(turn))
        if got is None or got[0] is not turn:
            if len(self._vertex_of) > 64:
                self._vertex_of.clear()
            got = self._vertex_of[id(turn)] = (turn, self.geometry.intersection_at(turn.pose_at(turn.length / 2)[:2]))
        return got[1]

    def _front(self, vertex: Vertex, x: float, y: float) -> float:
        """`front_distances` of one car's centre (x, y), in plain floats (every car, every state)."""
        net = self.geometry.network
        c, s = self._cos_sin
        px, py = x - net.transform[0], y - net.transform[1]
        lx = px * c + py * s - vertex[0] * net.length
        ly = py * c - px * s - vertex[1] * net.length
        return max(abs(lx), abs(ly)) - self.geometry.half_width - self.half_length

    def speed_limit(self, t: float, driver: LaneDriver, name: str, pose: Any, names: Sequence[str],
                    poses: np.ndarray) -> float:
        """The speed that stops the car ``name`` (own pose ``pose``, following ``driver``) before the
        square ahead unless it may enter it; ``names``/``poses`` (N, 3): the other cars it knows of
        at time ``t`` (s; call it at every state, it tracks who stands still)."""
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        standing = self._still.update(t, names, poses[:, :2])
        approach = self.approach(driver, pose)
        return math.inf if approach is None else self.limit(approach, driver, name, names, poses, standing)

    def approach(self, driver: LaneDriver, pose: Any) -> tuple[float, Vertex, Arc, Arc] | None:
        """(front distance, vertex, lane, turn) of a car deciding whether to enter the square ahead;
        None when it is not about to (not there yet, or already entering: it drives on)."""
        if not driver.on_lane or len(driver.arcs) < 3:
            return None
        lane, turn = driver.arcs[0][0], driver.arcs[1][0]
        vertex = self._vertex(turn)
        if vertex is None:
            return None
        front = self._front(vertex, float(pose[0]), float(pose[1]))
        if front > BOX_DECIDE or front < 0.0:
            return None
        return front, vertex, lane, turn

    def limit(self, approach: tuple[float, Vertex, Arc, Arc], driver: LaneDriver, name: str, names: Sequence[str],
              poses: np.ndarray, standing: np.ndarray) -> float:
        """`speed_limit` of a car about to decide (`approach`), the others' poses (N, 3) and whether
        each has stood still long (`StandingTracker`, updated with this state)."""
        front, vertex, lane, turn = approach
        waiting_inside = np.zeros(len(poses), dtype=bool)
        if len(poses):
            cheb = self._chebyshev(vertex, poses)  # (front_distances, the heading only when needed)
            inside = cheb <= self.geometry.half_width
            if (inside & ~standing).any():
                return self._stop(front)
            waiting_inside = inside & standing
            if vertex not in self.stops:
                fronts, toward = cheb - self.geometry.half_width - self.half_length, self._toward(vertex, poses)
                rank = math.floor(front / BOX_RANK)
                # plain floats and bools: iterating numpy arrays element by element cost more
                for other, f, heading_in, in_square in zip(names, fronts.tolist(), toward.tolist(), inside.tolist(),
                                                           strict=True):
                    # (a car already in the square is 1.'s business, not a contender)
                    if heading_in and not in_square and f <= BOX_DECIDE and (math.floor(f / BOX_RANK), other) < (rank, name):
                        return self._stop(front)
        # room beyond the square; a car standing inside is left to the driver's own look-ahead
        across = lane.length - driver.s + turn.length
        need = across + self.half_length + self.keep + BOX_AIM
        free = driver.free_ahead(need + 0.1, poses[~waiting_inside, :2], self.clearance, offset=0.0)
        return math.inf if free >= need else self._stop(front)

    @staticmethod
    def _stop(front: float) -> float:
        return max(0.0, 2.0 * (front - BOX_AIM))
