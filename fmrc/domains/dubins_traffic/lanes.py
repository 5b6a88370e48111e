"""Lane geometry of a road network for a vehicle width w, the labels of poses, and spawn poses in the lanes.

Rules 7.1 widen every edge to 4w; here each road is two lanes of 2w with
right-hand traffic: travelling along a segment from (x0, y0) to (x1, y1), the
right lane is the one on the right of that direction ("right" side below),
and the other lane ("left" side) carries the opposite direction.  Each
intersection is a square of side 4w centred on its grid point and aligned
with the grid; a segment's road runs 2w past each endpoint, so it covers the
squares at its ends exactly.  Between the two squares is the segment's
"body", the only place where lanes (and wrong-lane driving) are defined.

The reference road, 1.2 m wide with 0.6 m lanes extending 0.6 m past each
end, is w = 0.3.  All queries use true point-to-segment distances (the
reference used segment midpoints).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from fmrc.domains.dubins_traffic.compiled import loaded
from fmrc.domains.dubins_traffic.roads import RoadNetwork, Segment, Vertex, intersection_name, segment_name

if TYPE_CHECKING:
    from fmrc.domains.dubins_traffic.collision import CarBody

Side = Literal["right", "left"]

_TIE = 1e-9  # metres: distances closer than this count as equal

_LABEL = re.compile(r"^(?P<car>.+)_(?:s((?:_-?\d+){4})|t((?:_-?\d+){2}))$")


def point_segment_distance(points: Any, a: Any, b: Any) -> np.ndarray:
    """True Euclidean distance from point(s) (..., 2) to the closed segment a-b."""
    p = np.asarray(points, dtype=float)
    a = np.asarray(a, dtype=float)
    ab = np.asarray(b, dtype=float) - a
    denom = float(ab @ ab)
    t = np.zeros(p.shape[:-1]) if denom == 0 else np.clip((p - a) @ ab / denom, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def parse_label(label: str) -> tuple[str, str, tuple[int, ...]]:
    """Split `<car>_s_x0_y0_x1_y1` or `<car>_t_x_y` into (car, "s" | "t", coordinates)."""
    m = _LABEL.match(label)
    if m is None:
        raise ValueError(f"{label!r} is neither '<car>_s_x0_y0_x1_y1' nor '<car>_t_x_y'")
    kind, coords = ("s", m.group(2)) if m.group(2) else ("t", m.group(3))
    return m.group("car"), kind, tuple(int(v) for v in coords[1:].split("_"))


@dataclass(frozen=True)
class Arc:
    """A path of constant curvature: straight (curvature 0) or a circular arc.

    `start` is a world pose (x, y, heading); positive curvature turns left.  A
    unicycle at speed v follows it exactly with omega = v * curvature.
    """

    start: tuple[float, float, float]
    curvature: float
    length: float

    def pose_at(self, s: Any) -> np.ndarray:
        """Pose(s) at arc length s (scalar -> (3,), array -> (n, 3))."""
        # the closed form of `dynamics.step` from the start, written out: drivers call this per state
        s = np.asarray(s, dtype=float)
        x0, y0, h0 = self.start
        k = self.curvature
        h = h0 + k * s
        if k == 0.0:
            x, y = x0 + s * math.cos(h0), y0 + s * math.sin(h0)
        else:
            x, y = x0 + (np.sin(h) - math.sin(h0)) / k, y0 - (np.cos(h) - math.cos(h0)) / k
        return np.stack(np.broadcast_arrays(x, y, (h + math.pi) % (2 * math.pi) - math.pi), axis=-1)

    @property
    def end(self) -> np.ndarray:
        return self.pose_at(self.length)

    def sample(self, count: int = 16) -> np.ndarray:
        """`count` >= 2 poses evenly spaced along the path, both ends included."""
        return self.pose_at(np.linspace(0.0, self.length, max(count, 2)))


@dataclass(frozen=True)
class Location:
    """Where a pose is on the network.

    `segment` is the nearest (by true distance) segment whose road contains
    the point, the first in network order on a tie; `intersection` the
    square containing it; `side` is the lane relative to the segment's own
    direction, only in the segment's body; `wrong_lane` means that lane
    carries traffic against the pose's heading.
    """

    on_road: bool
    segment: Segment | None
    intersection: Vertex | None
    side: Side | None
    wrong_lane: bool
    # `segment`'s index in the network (-1: off road), for the monitor's every state (not compared)
    segment_index: int = field(default=-1, compare=False, repr=False)


class LaneGeometry:
    """Roads, lanes and intersection squares of `network` for vehicle width w."""

    def __init__(self, network: RoadNetwork, vehicle_width: float) -> None:
        if not math.isfinite(vehicle_width) or vehicle_width <= 0:
            raise ValueError(f"vehicle width must be a finite number > 0, got {vehicle_width!r}")
        if network.length <= 4 * vehicle_width:
            raise ValueError(
                f"grid length {network.length} m must exceed the road width 4w = {4 * vehicle_width} m, "
                "or intersection squares would overlap"
            )
        self.network = network
        self.vehicle_width = float(vehicle_width)
        self.compiled = True  # `locate_many_local`'s compiled loop once `compiled.warm_up` loaded it (False: numpy's)
        self.lane_width = 2 * self.vehicle_width
        self.road_width = 4 * self.vehicle_width
        self.half_width = 2 * self.vehicle_width
        segs = np.array(network.segments, dtype=float)
        self._start = network.to_world(segs[:, :2])
        end = network.to_world(segs[:, 2:])
        delta = end - self._start
        self._seg_length = np.linalg.norm(delta, axis=1)
        self._dir = delta / self._seg_length[:, None]
        self._heading = np.arctan2(self._dir[:, 1], self._dir[:, 0])
        self.segment_headings: list[float] = self._heading.tolist()  # per segment index, as plain floats
        # the columns of _start and _dir, contiguous: every state's _local works on them
        self._start_x, self._start_y = self._start[:, 0].copy(), self._start[:, 1].copy()
        self._dir_x, self._dir_y = self._dir[:, 0].copy(), self._dir[:, 1].copy()
        self._vertices = network.intersections
        self._vertex_world = network.to_world(np.array(self._vertices, dtype=float))
        self._vertex_local = network.length * np.array(self._vertices, dtype=float)
        self._segment_index = {s: k for k, s in enumerate(network.segments)}
        self._origin, self._rotation = np.array(network.transform[:2]), network.rotation  # of every state's queries
        # every state's locations and labels come from a few (car, segment, square) cases: built once each
        self._locations: dict[tuple[int, int, bool, bool], Location] = {}
        self._label_names: dict[tuple[str, int, bool], str] = {}  # (car, index, is a segment) -> label
        # squares well apart (length > 2 half widths is enforced above; the margin keeps a point's
        # rounding clear of the halfway line): the only square a point can be in is that of the vertex
        # its network-frame coordinates round to (a lookup instead of a test against every square)
        self._square_of: dict[tuple[int, int], int] | None = None
        if network.length > 2.2 * self.half_width:
            self._square_of = {}
            for k, v in enumerate(self._vertices):
                self._square_of.setdefault((int(v[0]), int(v[1])), k)
        self._vertex_local_rows: list[list[float]] = self._vertex_local.tolist()

    # -- elementary queries ----------------------------------------------------

    def _local(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Along-segment s and left-positive lateral offset of points (N, 2) for every segment: (N, M)."""
        # points - start per coordinate (the same differences as one broadcast (N, M, 2) array, on
        # contiguous columns: a third of the time)
        rel_x, rel_y = points[:, 0:1] - self._start_x, points[:, 1:2] - self._start_y
        s = rel_x * self._dir_x + rel_y * self._dir_y
        lat = self._dir_x * rel_y - self._dir_y * rel_x
        return s, lat

    def local_coordinates(self, points: Any) -> tuple[np.ndarray, np.ndarray]:
        """Along-segment distance and left-positive lateral offset (N, M) of points (N, 2) for every segment."""
        return self._local(np.asarray(points, dtype=float).reshape(-1, 2))

    def segment_index(self, segment: Segment) -> int:
        return self._index(segment)

    def _network_frame(self, points: np.ndarray) -> np.ndarray:
        """Points in the un-rotated, un-translated network frame, in metres."""
        return (points - self._origin) @ self._rotation

    def distances(self, points: Any) -> np.ndarray:
        """True distances (N, M) from points (N, 2) to every segment centreline."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        s, lat = self._local(p)
        return np.hypot(s - np.clip(s, 0.0, self._seg_length), lat)

    def _in_roads(self, points: np.ndarray) -> np.ndarray:
        s, lat = self._local(points)
        h = self.half_width
        return (s >= -h) & (s <= self._seg_length + h) & (np.abs(lat) <= h)

    def on_road(self, points: Any) -> np.ndarray:
        """Whether each point (N, 2) lies on some road (intersection squares included)."""
        return self._in_roads(np.asarray(points, dtype=float).reshape(-1, 2)).any(axis=1)

    def segments_containing(self, point: Any) -> list[Segment]:
        """Every segment whose road (including its end squares) contains the point."""
        inside = self._in_roads(np.asarray(point, dtype=float).reshape(1, 2))[0]
        return [self.network.segments[k] for k in np.flatnonzero(inside)]

    def nearest_segment(self, point: Any) -> tuple[Segment, float]:
        """The segment nearest to the point by true distance (first on a tie), and that distance."""
        d = self.distances(point)[0]
        k = int(np.argmax(d <= d.min() + _TIE))
        return self.network.segments[k], float(d[k])

    def intersection_at(self, point: Any) -> Vertex | None:
        """The intersection whose square contains the point, if any."""
        k = self._square_index(np.asarray(point, dtype=float).reshape(1, 2))[0]
        return None if k < 0 else self._vertices[k]

    def _square_index(self, points: np.ndarray) -> np.ndarray:
        """Index of the square containing each point, -1 for none (squares are disjoint)."""
        q = self._network_frame(points)
        if self._square_of is None:
            # the arrays' methods, not numpy's wrappers of them (every state: they cost as much as the work)
            inside = np.abs(q[:, None, :] - self._vertex_local[None, :, :]).max(axis=2) <= self.half_width
            return np.where(inside.any(axis=1), inside.argmax(axis=1), -1)
        # the same comparisons on the one candidate square, in plain floats (exact: a difference and abs)
        h, length, vertices, of = self.half_width, self.network.length, self._vertex_local_rows, self._square_of
        out = []
        for qx, qy in q.tolist():
            k = of.get((round(qx / length), round(qy / length)), -1) if math.isfinite(qx + qy) else -1
            if k >= 0 and not (abs(qx - vertices[k][0]) <= h and abs(qy - vertices[k][1]) <= h):
                k = -1
            out.append(k)
        return np.array(out, dtype=np.intp)

    def lane_side(self, point: Any, segment: Segment) -> Side:
        """Lane of the point relative to the segment's direction (the centreline counts as right)."""
        k = self._index(segment)
        _, lat = self._local(np.asarray(point, dtype=float).reshape(1, 2))
        return "right" if lat[0, k] <= 0 else "left"

    def axis_cosine(self, heading: float, segment: Segment) -> float:
        """cos of the angle between a heading and the segment's direction (0: across the road)."""
        return math.cos(heading - self._heading[self._index(segment)])

    def travels_forward(self, heading: float, segment: Segment) -> bool:
        """Whether a heading points along the segment's direction rather than against it."""
        return math.cos(heading - self._heading[self._index(segment)]) >= 0

    def in_wrong_lane(self, pose: Any, segment: Segment) -> bool:
        """Whether the pose is in the lane of `segment` whose traffic runs against its heading."""
        x, y, theta = (float(v) for v in pose)
        return (self.lane_side((x, y), segment) == "right") != self.travels_forward(theta, segment)

    # -- per-car summaries ----------------------------------------------------

    def locate_many(self, poses: Any) -> list[Location]:
        """`Location` of each pose (N, 3), vectorised over cars."""
        return self.locate_many_local(poses)[0]

    def locate_many_local(self, poses: Any) -> tuple[list[Location], np.ndarray, np.ndarray]:
        """`locate_many` and the `local_coordinates` (s, lat) of the poses it computed on the way."""
        p = np.asarray(poses, dtype=float).reshape(-1, 3)
        xy = p[:, :2]
        h = self.half_width
        compiled = loaded("locate") if self.compiled else None
        if compiled is not None:  # the same operations car by car (numpy's calls cost most of a state's labelling)
            n, m = len(p), len(self._seg_length)
            s, lat = np.empty((n, m)), np.empty((n, m))
            nearest, on_road, right_of = np.empty(n, dtype=np.intp), np.empty(n, dtype=bool), np.empty(n, dtype=bool)
            compiled(np.ascontiguousarray(xy), self._start_x, self._start_y, self._dir_x, self._dir_y,
                     self._seg_length, h, _TIE, s, lat, nearest, on_road, right_of)
            right = right_of.tolist()
        else:
            s, lat = self._local(xy)
            inside = (s >= -h) & (s <= self._seg_length + h) & (np.abs(lat) <= h)
            # np.clip(s, 0, length) as clip computes it (minimum of maximum), without its wrapper
            dist = np.where(inside, np.hypot(s - np.minimum(np.maximum(s, 0.0), self._seg_length), lat), np.inf)
            # Beyond the ends of several roads a point is equally far from all of them;
            # take the first in network order so that the choice survives rounding.
            nearest = (dist <= dist.min(axis=1, keepdims=True) + _TIE).argmax(axis=1)
            on_road = inside.any(axis=1)
            right = (lat[np.arange(len(p)), nearest] <= 0).tolist()
        square = self._square_index(xy)
        forward = (np.cos(p[:, 2] - self._heading[nearest]) >= 0).tolist()
        segments, vertices = self.network.segments, self._vertices
        out = []
        # plain lists in the loop: indexing numpy arrays element by element cost more than the rest
        known = self._locations
        for i, (road, k, sq) in enumerate(zip(on_road.tolist(), nearest.tolist(), square.tolist(), strict=True)):
            key = (k, sq, right[i], forward[i]) if road else (-1, -1, False, False)
            loc = known.get(key)
            if loc is None:
                in_body = sq < 0
                loc = known[key] = Location(
                    on_road=True,
                    segment=segments[k],
                    intersection=None if in_body else vertices[sq],
                    side=("right" if right[i] else "left") if in_body else None,
                    wrong_lane=in_body and right[i] != forward[i],
                    segment_index=k,
                ) if road else Location(False, None, None, None, False)
            out.append(loc)
        return out, s, lat

    def locate(self, pose: Any) -> Location:
        return self.locate_many(np.asarray(pose, dtype=float).reshape(1, 3))[0]

    def labels_many(self, cars: Sequence[str], poses: Any, intersection_radius: float,
                    locations: Sequence[Location] | None = None) -> list[str]:
        """Labels of all cars: `<car>_s_x0_y0_x1_y1` for the segment it is on (when on a road)
        and `<car>_t_x_y` for each intersection within `intersection_radius` (world distance).
        ``locations``: ``locate_many(poses)``, when the caller has it already."""
        p = np.asarray(poses, dtype=float).reshape(-1, 3)
        if len(cars) != len(p):
            raise ValueError(f"{len(cars)} car names for {len(p)} poses")
        d = p[:, None, :2] - self._vertex_world[None, :, :]
        # np.linalg.norm(d, axis=2) unwrapped; its sum of two squares written as one addition (the same
        # bits, without a reduction over an axis of length 2)
        d2 = d * d
        near = np.sqrt(d2[..., 0] + d2[..., 1]) <= intersection_radius
        cars_near, vertices_near = np.nonzero(near)  # row-major: each car's intersections in order
        close: list[list[int]] = [[] for _ in cars]
        for i, k in zip(cars_near.tolist(), vertices_near.tolist(), strict=True):
            close[i].append(k)
        labels: list[str] = []
        locations = self.locate_many(p) if locations is None else locations
        names = self._label_names
        for car, loc, ks in zip(cars, locations, close, strict=True):
            if loc.segment is not None:
                key = (car, loc.segment_index, True)
                label = names.get(key)
                if label is None:
                    label = names[key] = f"{car}_{segment_name(loc.segment)}"
                labels.append(label)
            for k in ks:
                label = names.get((car, k, False))
                if label is None:
                    label = names[car, k, False] = f"{car}_{intersection_name(self._vertices[k])}"
                labels.append(label)
        return labels

    def labels(self, car: str, pose: Any, intersection_radius: float) -> list[str]:
        return self.labels_many([car], pose, intersection_radius)

    # -- paths ---------------------------------------------------------------------

    def right_lane(self, segment: Segment, forward: bool = True) -> Arc:
        """Centreline of the right lane for travel along (or, if not `forward`, against)
        the segment, from the edge of one intersection square to the next."""
        k = self._index(segment)
        a = (segment[0], segment[1]) if forward else (segment[2], segment[3])
        b = (segment[2], segment[3]) if forward else (segment[0], segment[1])
        d = _unit(a, b)
        start = (
            self.network.length * np.array(a, dtype=float)
            + self.half_width * d
            + self.vehicle_width * _right(d)
        )
        return Arc(self._world_pose(start, d), 0.0, float(self._seg_length[k] - 2 * self.half_width))

    def turn(self, previous: Sequence[int], at: Sequence[int], following: Sequence[int]) -> Arc:
        """Path across the square of `at` from the right lane coming from `previous`
        to the right lane going to `following`: straight (4w), right quarter circle
        (radius w), left quarter circle (radius 3w), or a U-turn half circle (radius w)
        when `following` is `previous`."""
        prev, here, nxt = (tuple(int(c) for c in v) for v in (previous, at, following))
        for a, b in ((prev, here), (here, nxt)):
            if self.network.segment_between(a, b) is None:
                raise ValueError(f"no segment joins {list(a)} and {list(b)}")
        d_in, d_out = _unit(prev, here), _unit(here, nxt)
        w, h = self.vehicle_width, self.half_width
        entry = self.network.length * np.array(here, dtype=float) - h * d_in + w * _right(d_in)
        cross = d_in[0] * d_out[1] - d_in[1] * d_out[0]
        if cross > 0:
            curvature, length = 1 / (h + w), math.pi / 2 * (h + w)
        elif cross < 0:
            curvature, length = -1 / (h - w), math.pi / 2 * (h - w)
        elif d_in @ d_out > 0:
            curvature, length = 0.0, 2 * h
        else:
            curvature, length = 1 / w, math.pi * w
        return Arc(self._world_pose(entry, d_in), curvature, length)

    def _world_pose(self, local: np.ndarray, direction: np.ndarray) -> tuple[float, float, float]:
        x, y = local @ self.network.rotation.T + np.array(self.network.transform[:2])
        heading = math.atan2(direction[1], direction[0]) + self.network.transform[2]
        return (float(x), float(y), float((heading + math.pi) % (2 * math.pi) - math.pi))

    def _index(self, segment: Segment) -> int:
        try:
            return self._segment_index[tuple(segment)]
        except KeyError:
            raise ValueError(f"{list(segment)} is not a segment of this road network") from None


def _unit(a: Sequence[int], b: Sequence[int]) -> np.ndarray:
    d = np.array(b, dtype=float) - np.array(a, dtype=float)
    return d / np.linalg.norm(d)


def _right(d: np.ndarray) -> np.ndarray:
    """Right-hand normal of a direction."""
    return np.array([d[1], -d[0]])


def spawn_poses(
    geometry: LaneGeometry,
    body: CarBody,
    count: int,
    rng: np.random.Generator | int,
    gap: float | None = None,
    first_away_from: tuple[Any, float] | None = None,
) -> np.ndarray:
    """`count` poses (count, 3) in right lanes, heading along the lane, bodies apart.

    ``first_away_from`` (points (k, 2), radius): the first pose (the ego's) is farther than
    radius from every point (the goals: a car spawned in a goal region would score a visit
    without moving); the other draws are the same as without it.

    Each lane of each segment, between the intersection squares at its ends, is
    cut into equal slots at least `body.length + gap` long (gap defaults to the
    car width); cars take distinct random slots.  A car centred on its lane
    stays inside that lane, lanes of different segments are disjoint, so no
    two bodies can overlap and none sits in an intersection.
    """
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    if body.width > geometry.lane_width:
        raise ValueError(f"a car {body.width} m wide does not fit a {geometry.lane_width} m lane")
    gap = body.width if gap is None else gap
    if gap < 0:
        raise ValueError(f"gap must be >= 0, got {gap}")
    generator = np.random.default_rng(rng) if isinstance(rng, (int, np.integer)) else rng
    pitch = body.length + gap
    slots: list[tuple[Any, float]] = []
    for segment in geometry.network.segments:
        for forward in (True, False):
            lane = geometry.right_lane(segment, forward)
            n = int(lane.length // pitch)
            slots.extend((lane, (k + 0.5) * lane.length / n) for k in range(n))
    if count > len(slots):
        raise ValueError(
            f"cannot place {count} cars of length {body.length} with gap {gap}: the lanes hold {len(slots)}"
        )
    chosen = generator.choice(len(slots), size=count, replace=False)
    if first_away_from is not None and count:
        points, radius = first_away_from
        points = np.asarray(points, dtype=float).reshape(-1, 2)

        def far(k: int) -> bool:
            xy = slots[k][0].pose_at(slots[k][1])[:2]
            return bool(np.hypot(*(points - xy).T).min(initial=np.inf) > radius)

        if not far(int(chosen[0])):
            taken = set(chosen.tolist())
            free = (int(k) for k in generator.permutation(len(slots)) if int(k) not in taken)
            chosen[0] = next((k for k in free if far(k)), -1)
            if chosen[0] < 0:
                raise ValueError(f"no free lane slot farther than {radius} m from every goal for the first car")
    return np.array([slots[k][0].pose_at(slots[k][1]) for k in chosen]).reshape(count, 3)
