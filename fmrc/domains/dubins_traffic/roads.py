"""Road network description (RND), version 0, in its JSON and plaintext containers.

An RND places integer grid points ("intersections") in the world by a scale
`length` (metres per grid unit) and a rigid transform `[x, y, theta]` (not
scaled), and joins them by axis-aligned `segments` `[x0, y0, x1, y1]`, each a
two-lane road directed from (x0, y0) to (x1, y1); the direction only fixes
which lane is "right".  When `segments` is absent, `shape` = [rows, cols]
stands for the complete 4-connected grid (`grid_segments`).  Unlike the
reference, segments are honoured and `length` stays a float.

Validation is strict because a network that crosses itself or repeats a road
would make labels and lane logic ambiguous: segments must be axis-aligned,
non-zero, distinct (also when reversed), may not cross or overlap, and may not
pass through an intersection other than their own endpoints.  That makes the
graph planar with vertex degree <= 4 by construction.
"""

from __future__ import annotations

import json
import math
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
import numpy as np
from msgspec import Meta

from ...config import ConfigError, decode

Vertex = tuple[int, int]
Segment = tuple[int, int, int, int]

RND_VERSION = 0
RND_KEYS = ("version", "length", "transform", "shape", "segments")


def grid_segments(rows: int, cols: int) -> list[Segment]:
    """Complete 4-connected grid in the reference's order.

    For x in 0..cols-2 and y in 0..rows-2: [x,y,x+1,y] then [x,y,x,y+1]; then
    the top row, then the right column: rows*(cols-1) + cols*(rows-1) segments.
    """
    if rows < 1 or cols < 1:
        raise ValueError(f"grid shape must be positive, got [{rows}, {cols}]")
    segments: list[Segment] = []
    for x in range(cols - 1):
        for y in range(rows - 1):
            segments.append((x, y, x + 1, y))
            segments.append((x, y, x, y + 1))
    segments.extend((x, rows - 1, x + 1, rows - 1) for x in range(cols - 1))
    segments.extend((cols - 1, y, cols - 1, y + 1) for y in range(rows - 1))
    return segments


def segment_name(segment: Sequence[int]) -> str:
    """`s_x0_y0_x1_y1`, the reference's name of a segment."""
    x0, y0, x1, y1 = segment
    return f"s_{x0}_{y0}_{x1}_{y1}"


def intersection_name(vertex: Sequence[int]) -> str:
    """`t_x_y`, the reference's name of an intersection."""
    x, y = vertex
    return f"t_{x}_{y}"


def shape_of(segments: Iterable[Segment]) -> tuple[int, int]:
    """(rows, cols) spanned by the segments: (ymax-ymin+1, xmax-xmin+1)."""
    xs: list[int] = []
    ys: list[int] = []
    for x0, y0, x1, y1 in segments:
        xs += (x0, x1)
        ys += (y0, y1)
    if not xs:
        raise ValueError("a road network needs at least one segment")
    return (max(ys) - min(ys) + 1, max(xs) - min(xs) + 1)


def _check_segments(segments: Sequence[Segment]) -> None:
    """Reject zero-length, diagonal, duplicate, crossing or overlapping segments."""
    if not segments:
        raise ValueError("a road network needs at least one segment")
    seen: dict[frozenset[Vertex], Segment] = {}
    endpoints: set[Vertex] = set()
    for seg in segments:
        x0, y0, x1, y1 = seg
        if (x0, y0) == (x1, y1):
            raise ValueError(f"segment {list(seg)} has zero length")
        if x0 != x1 and y0 != y1:
            raise ValueError(f"segment {list(seg)} is diagonal; segments must be axis-aligned")
        key = frozenset(((x0, y0), (x1, y1)))
        if key in seen:
            raise ValueError(f"segment {list(seg)} duplicates segment {list(seen[key])}")
        seen[key] = seg
        endpoints.update(((x0, y0), (x1, y1)))
    interior: dict[Vertex, Segment] = {}
    for seg in segments:
        for point in _interior_points(seg):
            if point in endpoints:
                raise ValueError(
                    f"segment {list(seg)} passes through intersection {list(point)}; split it there"
                )
            if point in interior:
                raise ValueError(
                    f"segments {list(interior[point])} and {list(seg)} cross or overlap at {list(point)}"
                )
            interior[point] = seg


def _interior_points(seg: Segment) -> Iterable[Vertex]:
    x0, y0, x1, y1 = seg
    n = abs(x1 - x0) + abs(y1 - y0)
    dx, dy = (x1 - x0) // n, (y1 - y0) // n
    return ((x0 + k * dx, y0 + k * dy) for k in range(1, n))


GridInt = Annotated[int, Meta(ge=1)]


class RNDFile(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The RND object (JSON form; the plaintext form parses to the same keys)."""

    version: Annotated[Literal[0], Meta(description="format version")]
    length: Annotated[float, Meta(gt=0, description="world length (m) of one grid edge")]
    transform: Annotated[tuple[float, float, float], Meta(description="[x, y, theta]: rigid placement of the grid")]
    shape: Annotated[tuple[GridInt, GridInt], Meta(description=(
        "[rows, cols]; alone it denotes the complete grid; with segments it must agree"))] | None = None
    segments: Annotated[list[tuple[int, int, int, int]], Meta(min_length=1, description=(
        "[x0, y0, x1, y1] rows, integer grid coordinates, one road each"))] | None = None

    def __post_init__(self) -> None:
        if self.shape is None and self.segments is None:
            raise ConfigError("RND needs 'shape', 'segments' or both")
        self.network()  # segments and shape agree

    def network(self) -> RoadNetwork:
        try:
            if self.segments is None:
                assert self.shape is not None
                return RoadNetwork.grid(*self.shape, self.length, self.transform)
            segments = tuple(tuple(s) for s in self.segments)
            return RoadNetwork(length=self.length, transform=self.transform, segments=segments,
                               shape=self.shape if self.shape is not None else shape_of(segments))
        except ConfigError:
            raise
        except ValueError as exc:
            raise ConfigError(str(exc)) from None


@dataclass(frozen=True)
class RoadNetwork:
    """A validated RND; `segments` and `shape` are always both filled in.

    `explicit_segments` (not a format key) remembers whether the source gave
    `segments`, so that writing back a shape-only network stays shape-only.
    """

    length: float
    transform: tuple[float, float, float]
    segments: tuple[Segment, ...]
    shape: tuple[int, int]
    version: int = RND_VERSION
    explicit_segments: bool = field(default=True, compare=False)
    _adjacency: dict[Vertex, tuple[Vertex, ...]] = field(init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "length", as_number(self.length, "RND length"))
        object.__setattr__(self, "transform", _transform_tuple(self.transform))
        object.__setattr__(self, "segments", tuple(_segment_tuple(s, i) for i, s in enumerate(self.segments)))
        object.__setattr__(self, "shape", tuple(self.shape))
        if self.version != RND_VERSION:
            raise ValueError(f"RND version must be {RND_VERSION}, got {self.version!r}")
        if self.length <= 0:
            raise ValueError(f"RND length must be a finite number > 0, got {self.length!r}")
        _check_segments(self.segments)
        derived = shape_of(self.segments)
        if tuple(self.shape) != derived:
            raise ValueError(
                f"RND shape {list(self.shape)} is inconsistent with segments, which span "
                f"{list(derived)} (rows = ymax-ymin+1, cols = xmax-xmin+1)"
            )
        adjacency: dict[Vertex, list[Vertex]] = {}
        for x0, y0, x1, y1 in self.segments:
            adjacency.setdefault((x0, y0), []).append((x1, y1))
            adjacency.setdefault((x1, y1), []).append((x0, y0))
        object.__setattr__(self, "_adjacency", {v: tuple(sorted(n)) for v, n in adjacency.items()})

    # -- construction -------------------------------------------------------

    @classmethod
    def grid(
        cls, rows: int, cols: int, length: float, transform: Sequence[float] = (0.0, 0.0, 0.0)
    ) -> RoadNetwork:
        """The complete grid that `shape` alone denotes."""
        return cls(
            length=length,
            transform=tuple(transform),
            segments=tuple(grid_segments(rows, cols)),
            shape=(rows, cols),
            explicit_segments=False,
        )

    @classmethod
    def from_segments(
        cls, segments: Iterable[Sequence[int]], length: float, transform: Sequence[float] = (0.0, 0.0, 0.0)
    ) -> RoadNetwork:
        segs = tuple(_segment_tuple(s, i) for i, s in enumerate(segments))
        return cls(
            length=length,
            transform=tuple(transform),
            segments=segs,
            shape=shape_of(segs),
        )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "RND") -> RoadNetwork:
        """Read the RND object of either container (already parsed)."""
        return decode(data, RNDFile, source).network()

    # -- serialisation -------------------------------------------------------

    def to_dict(self, with_segments: bool | None = None) -> dict[str, Any]:
        """The RND object; segments are written when given (or when asked)."""
        out: dict[str, Any] = {
            "version": self.version,
            "length": _plain_number(self.length),
            "transform": [_plain_number(v) for v in self.transform],
            "shape": list(self.shape),
        }
        if self.explicit_segments if with_segments is None else with_segments:
            out["segments"] = [list(s) for s in self.segments]
        return out

    def to_json_text(self, with_segments: bool | None = None) -> str:
        return json.dumps(self.to_dict(with_segments), indent=2) + "\n"

    @classmethod
    def from_json_text(cls, text: str) -> RoadNetwork:
        return decode(text, RNDFile, "RND").network()

    def to_rnd_text(self, with_segments: bool | None = None) -> str:
        """Plaintext container: `key: value` lines, `segments:` last."""
        d = self.to_dict(with_segments)
        lines = [
            "# Road network description (RND)",
            f"version: {d['version']}",
            f"length: {d['length']}",
            "transform: " + " ".join(str(v) for v in d["transform"]) + "  # x y theta (radians), not scaled",
            "shape: " + " ".join(str(v) for v in d["shape"]) + "  # rows cols",
        ]
        if "segments" in d:
            lines.append("segments:  # x0 y0 x1 y1, one road per line")
            lines.extend(" ".join(str(v) for v in s) for s in d["segments"])
        return "\n".join(lines) + "\n"

    @classmethod
    def from_rnd_text(cls, text: str) -> RoadNetwork:
        return cls.from_dict(parse_rnd_text(text))

    # -- geometry -------------------------------------------------------------

    @property
    def rotation(self) -> np.ndarray:
        """2x2 rotation matrix R(theta) of the transform."""
        c, s = math.cos(self.transform[2]), math.sin(self.transform[2])
        return np.array([[c, -s], [s, c]])

    def to_world(self, grid_points: Any) -> np.ndarray:
        """World point(s) R(theta)·(length·(x, y)) + (tx, ty); shape (..., 2)."""
        p = np.asarray(grid_points, dtype=float)
        return (self.length * p) @ self.rotation.T + np.array(self.transform[:2])

    def to_grid(self, world_points: Any) -> np.ndarray:
        """Inverse of `to_world` (real-valued grid coordinates)."""
        p = np.asarray(world_points, dtype=float) - np.array(self.transform[:2])
        return (p @ self.rotation) / self.length

    def segment_world(self, segment: Segment) -> tuple[np.ndarray, np.ndarray]:
        """World endpoints (start, end) of a segment."""
        x0, y0, x1, y1 = segment
        start, end = self.to_world([[x0, y0], [x1, y1]])
        return start, end

    def segment_heading(self, segment: Segment) -> float:
        """World heading of travel from (x0, y0) to (x1, y1)."""
        x0, y0, x1, y1 = segment
        return _wrap(math.atan2(y1 - y0, x1 - x0) + self.transform[2])

    # -- graph ------------------------------------------------------------------

    @property
    def intersections(self) -> tuple[Vertex, ...]:
        """Every segment endpoint, sorted."""
        return tuple(sorted(self._adjacency))

    def neighbours(self, vertex: Sequence[int]) -> tuple[Vertex, ...]:
        """Intersections joined to `vertex` by one segment."""
        v = (int(vertex[0]), int(vertex[1]))
        if v not in self._adjacency:
            raise ValueError(f"{list(v)} is not an intersection of this road network")
        return self._adjacency[v]

    def degree(self, vertex: Sequence[int]) -> int:
        return len(self.neighbours(vertex))

    def segments_at(self, vertex: Sequence[int]) -> tuple[Segment, ...]:
        """Segments with an endpoint at `vertex`, in network order."""
        v = (int(vertex[0]), int(vertex[1]))
        self.neighbours(v)
        return tuple(s for s in self.segments if (s[0], s[1]) == v or (s[2], s[3]) == v)

    def segment_between(self, a: Sequence[int], b: Sequence[int]) -> Segment | None:
        """The segment joining two intersections, whichever its direction."""
        key = {(int(a[0]), int(a[1])), (int(b[0]), int(b[1]))}
        for s in self.segments:
            if {(s[0], s[1]), (s[2], s[3])} == key:
                return s
        return None

    def is_connected(self) -> bool:
        start = next(iter(self._adjacency))
        seen = {start}
        queue = deque([start])
        while queue:
            for n in self._adjacency[queue.popleft()]:
                if n not in seen:
                    seen.add(n)
                    queue.append(n)
        return len(seen) == len(self._adjacency)


def parse_rnd_text(text: str) -> dict[str, Any]:
    """Plaintext RND to the dict `RoadNetwork.from_dict` reads.

    `#` starts a comment; every other non-blank line is `key: value` with
    whitespace-separated numbers, except after `segments:`, which must come
    last and is followed by one `x0 y0 x1 y1` row per line.
    """
    data: dict[str, Any] = {}
    segments: list[list[int | float]] | None = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if segments is not None:
            if ":" in line:
                raise ValueError(
                    f"RND line {lineno}: 'segments:' must be the last key, found {line!r} after it"
                )
            row = [_parse_number(tok, lineno) for tok in line.split()]
            if len(row) != 4:
                raise ValueError(
                    f"RND line {lineno}: a segment row needs 4 numbers x0 y0 x1 y1, got {line!r}"
                )
            segments.append(row)
            continue
        key, sep, value = line.partition(":")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"RND line {lineno}: expected 'key: value', got {line!r}")
        if key not in RND_KEYS:
            raise ValueError(f"RND line {lineno}: unknown key {key!r}; known keys are {list(RND_KEYS)}")
        if key in data or (key == "segments" and segments is not None):
            raise ValueError(f"RND line {lineno}: key {key!r} given twice")
        values = [_parse_number(tok, lineno) for tok in value.split()]
        if key == "segments":
            if values:
                raise ValueError(f"RND line {lineno}: segment rows go on the lines after 'segments:'")
            segments = []
        elif key in ("version", "length"):
            if len(values) != 1:
                raise ValueError(f"RND line {lineno}: {key} takes one number, got {value.strip()!r}")
            data[key] = values[0]
        else:
            data[key] = values
    if segments is not None:
        data["segments"] = segments
    return data


def load_rnd(path: str | Path) -> RoadNetwork:
    """Read an RND file: `.json` is JSON, anything else is plaintext unless it starts with `{`."""
    p = Path(path)
    text = p.read_text()
    if p.suffix.lower() == ".json" or text.lstrip().startswith("{"):
        return decode(text, RNDFile, str(p)).network()
    try:
        data = parse_rnd_text(text)
    except ValueError as exc:
        raise ConfigError(f"{p}: {exc}") from None
    return RoadNetwork.from_dict(data, str(p))


def save_rnd(network: RoadNetwork, path: str | Path, with_segments: bool | None = None) -> None:
    """Write an RND file, JSON for `.json`, plaintext otherwise."""
    p = Path(path)
    if p.suffix.lower() == ".json":
        p.write_text(network.to_json_text(with_segments))
    else:
        p.write_text(network.to_rnd_text(with_segments))


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _parse_number(token: str, lineno: int) -> int | float:
    try:
        return int(token)
    except ValueError:
        pass
    try:
        return float(token)
    except ValueError:
        raise ValueError(f"RND line {lineno}: {token!r} is not a number") from None


def _plain_number(value: float) -> int | float:
    """Integral values as ints so that integer-only readers (the reference) still parse them."""
    return int(value) if float(value).is_integer() and abs(value) < 2**53 else float(value)


def as_number(value: Any, what: str) -> float:
    """A finite JSON number (bools excluded) as float, or a ValueError naming `what`."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{what} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite, got {value!r}")
    return float(value)


def _sized_list(value: Any, size: int, what: str) -> Sequence[Any]:
    if not isinstance(value, (list, tuple)) or len(value) != size:
        raise ValueError(f"{what} must be a list of {size} numbers, got {value!r}")
    return value


def _number_list(value: Any, size: int, what: str) -> tuple[float, ...]:
    return tuple(as_number(v, what) for v in _sized_list(value, size, what))


def _transform_tuple(transform: Sequence[float]) -> tuple[float, float, float]:
    x, y, theta = _number_list(transform, 3, "transform [x, y, theta]")
    return (x, y, theta)


def _segment_tuple(row: Any, index: int) -> Segment:
    what = f"segment #{index} {row!r}"
    if not isinstance(row, (list, tuple)) or len(row) != 4:
        raise ValueError(f"{what} must be a row [x0, y0, x1, y1]")
    for v in row:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not float(v).is_integer():
            raise ValueError(f"{what} must have integer grid coordinates")
    x0, y0, x1, y1 = (int(v) for v in row)
    return (x0, y0, x1, y1)
