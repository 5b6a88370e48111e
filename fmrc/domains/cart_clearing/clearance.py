"""Clearance geometry: minimum distances between the robot's parts and the obstacles (python-fcl).

The robot's *parts* are rigid bodies that move with the arm: every link's collision
geometry, the disc-shaped mount and, while one is held, the held object.  The
*obstacles* are everything else the rules name: the cart, the bins, the objects
still on the cart, the columns above cells the partner occupies, and the
partner's body.  Every body is a list of primitives (box, sphere, cylinder,
capsule) placed in its own frame; a body's pose is a position and a unit
quaternion in pybullet's order ``(x, y, z, w)``.

A query (`ClearanceScene.query`) returns the minimum distance over every
part-obstacle pair, the pair attaining it, and every pair closer than the
requested threshold (the clearance), each with its own minimum.  It is exact
(fcl's narrow phase, GJK on the primitives) where it matters and cheap
elsewhere: world-axis-aligned bounding boxes give a lower bound on every pair's
distance, pairs are visited in the order of that bound, and the walk stops
once the bound exceeds both the threshold and the best distance found, so no
pair that could be closer than either is skipped.  Overlapping bodies have
distance 0 (fcl reports -1 for penetration; depth is not computed).

python-fcl is imported here only: the monitor and the reference controller use
this module, the world (pybullet) does not.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import fcl
import numpy as np

from .geometry import quat_to_matrix

PrimitiveKind = Literal["box", "sphere", "cylinder", "capsule"]
Pose = tuple[Sequence[float], Sequence[float]]  # (position xyz, quaternion xyzw)

IDENTITY: Pose = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))

def _quadratic_table() -> np.ndarray:
    """M (16 x 9) with R(q).ravel() = (q q^T).ravel() @ M / |q|^2 for a quaternion q = (x, y, z, w)."""
    M = np.zeros((4, 4, 3, 3))
    x, y, z, w = range(4)
    for (i, j), terms in {
        (0, 0): [(x, x, 1), (y, y, -1), (z, z, -1), (w, w, 1)], (1, 1): [(x, x, -1), (y, y, 1), (z, z, -1), (w, w, 1)],
        (2, 2): [(x, x, -1), (y, y, -1), (z, z, 1), (w, w, 1)],
        (0, 1): [(x, y, 2), (z, w, -2)], (0, 2): [(x, z, 2), (y, w, 2)], (1, 0): [(x, y, 2), (z, w, 2)],
        (1, 2): [(y, z, 2), (x, w, -2)], (2, 0): [(x, z, 2), (y, w, -2)], (2, 1): [(y, z, 2), (x, w, 2)],
    }.items():
        for a, b, c in terms:
            M[a, b, i, j] += c
    return M.reshape(16, 9)


_QUADRATIC = _quadratic_table()
_SIGNS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)  # box corners


@dataclass(frozen=True)
class Primitive:
    """One convex piece of a body, in the body's frame.

    ``size``: box ``(x, y, z)`` full side lengths; sphere ``(radius,)``; cylinder and
    capsule ``(radius, length)`` along the local z axis (a capsule's length excludes its caps)."""

    kind: PrimitiveKind
    size: tuple[float, ...]
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        expected = {"box": 3, "sphere": 1, "cylinder": 2, "capsule": 2}
        if self.kind not in expected:
            raise ValueError(f"primitive kind must be one of {sorted(expected)}, got {self.kind!r}")
        size = tuple(float(v) for v in self.size)
        if len(size) != expected[self.kind] or not all(math.isfinite(v) and v > 0 for v in size):
            raise ValueError(f"a {self.kind} needs {expected[self.kind]} finite sizes > 0, got {self.size!r}")
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "position", tuple(float(v) for v in self.position))
        object.__setattr__(self, "orientation", _unit_quaternion(self.orientation))
        object.__setattr__(self, "_half", self._own_half_extents())
        object.__setattr__(self, "_corners", _SIGNS * self._half)
        object.__setattr__(self, "_offset", np.array(self.position))
        object.__setattr__(self, "_rotation", quat_to_matrix(self.orientation))

    def geometry(self) -> fcl.CollisionGeometry:
        if self.kind == "box":
            return fcl.Box(*self.size)
        if self.kind == "sphere":
            return fcl.Sphere(self.size[0])
        if self.kind == "cylinder":
            return fcl.Cylinder(*self.size)
        return fcl.Capsule(*self.size)

    def half_extents(self) -> np.ndarray:
        """Half extents of the primitive's own-frame bounding box."""
        return self._half

    def _own_half_extents(self) -> np.ndarray:
        if self.kind == "box":
            return np.array(self.size) / 2
        if self.kind == "sphere":
            return np.full(3, self.size[0])
        r, length = self.size
        return np.array([r, r, length / 2 + (r if self.kind == "capsule" else 0.0)])


def box(size: Sequence[float], position: Sequence[float] = (0.0, 0.0, 0.0),
        orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0)) -> Primitive:
    return Primitive("box", tuple(size), tuple(position), tuple(orientation))


def sphere(radius: float, position: Sequence[float] = (0.0, 0.0, 0.0)) -> Primitive:
    return Primitive("sphere", (radius,), tuple(position))


def cylinder(radius: float, length: float, position: Sequence[float] = (0.0, 0.0, 0.0),
             orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0)) -> Primitive:
    return Primitive("cylinder", (radius, length), tuple(position), tuple(orientation))


def capsule(radius: float, length: float, position: Sequence[float] = (0.0, 0.0, 0.0),
            orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0)) -> Primitive:
    return Primitive("capsule", (radius, length), tuple(position), tuple(orientation))


def _unit_quaternion(q: Sequence[float]) -> tuple[float, float, float, float]:
    try:
        x, y, z, w = (float(v) for v in q)
    except (TypeError, ValueError):
        raise ValueError(f"an orientation is a quaternion (x, y, z, w), got {q!r}") from None
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"an orientation is a quaternion (x, y, z, w) of non-zero length, got {q!r}")
    return (x / n, y / n, z / n, w / n)


def compose(pose: Pose, local: Pose) -> tuple[np.ndarray, np.ndarray]:
    """World pose of a frame at `local` in the frame at `pose`: (position, 3x3 rotation)."""
    R = quat_to_matrix(_unit_quaternion(pose[1]))
    return (np.asarray(pose[0], dtype=float) + R @ np.asarray(local[0], dtype=float),
            R @ quat_to_matrix(local[1]))


class _Body:
    """fcl objects of one body's primitives and their world frames and AABBs at its current pose.

    The frames and boxes are computed for all primitives at once (numpy); an fcl object's
    transform is set only when a distance query needs it (most pairs are pruned by their boxes)."""

    def __init__(self, name: str, primitives: Sequence[Primitive]) -> None:
        if not primitives:
            raise ValueError(f"body {name!r} has no primitives")
        self.name = name
        self.primitives = tuple(primitives)
        self.objects = [fcl.CollisionObject(p.geometry(), fcl.Transform()) for p in self.primitives]
        self.offsets = np.array([p._offset for p in self.primitives])
        self.rotations = np.array([p._rotation for p in self.primitives])
        self.halves = np.array([p._half for p in self.primitives])
        self.t = np.zeros((len(self.primitives), 3))
        self.R = np.tile(np.eye(3), (len(self.primitives), 1, 1))
        self.lo = np.zeros((len(self.primitives), 3))
        self.hi = np.zeros((len(self.primitives), 3))
        self._stale = [True] * len(self.primitives)  # fcl transform behind the frame
        self.pose: Pose | None = None
        self._key: tuple | None = None

    def place(self, pose: Pose) -> bool:
        """Move the body to `pose`; False when it was there already."""
        key = (tuple(pose[0]), tuple(pose[1]))
        if key == self._key:
            return False  # not moved: frames and boxes are still right
        position = np.array(key[0], dtype=float)
        if position.shape != (3,) or not np.all(np.isfinite(position)):
            raise ValueError(f"pose of {self.name!r}: a position is 3 finite numbers, got {pose[0]!r}")
        q = _unit_quaternion(key[1])
        self.pose = (position, q)
        self._set_frames(position, quat_to_matrix(q))
        self._key = key
        return True

    def _set_frames(self, position: np.ndarray, R: np.ndarray) -> None:
        self.t = position + self.offsets @ R.T
        self.R = R @ self.rotations
        h = np.einsum("kij,kj->ki", np.abs(self.R), self.halves)
        self.lo, self.hi = self.t - h, self.t + h
        self._stale = [True] * len(self.primitives)

    def frame(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        return self.t[k], self.R[k]

    def fcl_object(self, k: int) -> fcl.CollisionObject:
        obj = self.objects[k]
        if self._stale[k]:
            obj.setTransform(fcl.Transform(self.R[k], self.t[k]))
            self._stale[k] = False
        return obj


@dataclass
class Clearance:
    """Answer of one query: the closest pair and every pair nearer than the threshold.

    ``near`` maps (part, obstacle) to that pair's minimum distance."""

    distance: float
    part: str | None
    obstacle: str | None
    near: dict[tuple[str, str], float] = field(default_factory=dict)
    exact_queries: int = 0


class ClearanceScene:
    """The parts and obstacles of one trial; obstacles come and go, parts move every step."""

    def __init__(self, parts: Mapping[str, Sequence[Primitive]] | None = None) -> None:
        self._parts: dict[str, _Body] = {}
        self._obstacles: dict[str, _Body] = {}
        self._request = fcl.DistanceRequest()
        self._stacks: dict[str, tuple] = {}  # "parts"/"obstacles": their pieces and boxes, dropped on a change
        self._part_key: np.ndarray | None = None  # the part poses of the last query (x y z qx qy qz qw rows)
        self._part_t = self._part_lo = self._part_hi = np.zeros((0, 3))
        self._part_R = np.zeros((0, 3, 3))
        self._part_fresh: list[bool] = []
        self._retired: dict[str, _Body] = {}  # removed bodies by name, for reuse
        for name, prims in (parts or {}).items():
            self.set_part(name, prims)

    # -- bodies ---------------------------------------------------------
    def _body(self, name: str, primitives: Sequence[Primitive]) -> _Body:
        """A body of these primitives: the one last removed under this name when it had the same ones
        (a held object back on the list, an object again on the cart), else a new one."""
        body = self._retired.pop(name, None)
        return body if body is not None and body.primitives == tuple(primitives) else _Body(name, primitives)

    def set_part(self, name: str, primitives: Sequence[Primitive]) -> None:
        """Add or replace a moving part (a link, the mount, a held object)."""
        self._parts[name] = self._body(name, primitives)
        self._stacks.pop("parts", None)
        self._part_key = None

    def remove_part(self, name: str) -> None:
        body = self._parts.pop(name, None)
        if body is not None:
            self._retired[name] = body
            self._stacks.pop("parts", None)
            self._part_key = None

    def set_obstacle(self, name: str, primitives: Sequence[Primitive], pose: Pose = IDENTITY) -> None:
        """Add or replace an obstacle at `pose`."""
        body = self._body(name, primitives)
        body.place(pose)
        self._obstacles[name] = body
        self._stacks.pop("obstacles", None)

    def move_obstacle(self, name: str, pose: Pose) -> None:
        if self._obstacles[name].place(pose):
            self._stacks.pop("obstacles", None)

    def remove_obstacle(self, name: str) -> None:
        body = self._obstacles.pop(name, None)
        if body is not None:
            self._retired[name] = body
            self._stacks.pop("obstacles", None)

    def _place_parts(self, part_poses: Mapping[str, Pose]) -> tuple[list[tuple[str, int]], np.ndarray, np.ndarray]:
        """Move every part to its pose, all primitives at once (a handful of numpy operations for the
        whole arm, not a handful per primitive); their pieces and boxes, stacked."""
        pack = self._stacks.get("parts")
        if pack is None:
            bodies = list(self._parts.values())
            sizes = [len(b.primitives) for b in bodies]
            empty = not bodies
            pack = self._stacks["parts"] = (
                [(b.name, k) for b in bodies for k in range(len(b.objects))], bodies,
                np.repeat(np.arange(len(bodies)), sizes),
                np.zeros((0, 3)) if empty else np.concatenate([b.offsets for b in bodies]),
                np.zeros((0, 3, 3)) if empty else np.concatenate([b.rotations for b in bodies]),
                np.zeros((0, 3)) if empty else np.concatenate([b.halves for b in bodies]),
                [o for b in bodies for o in b.objects], [p for b in bodies for p in b.primitives])
            self._part_key = None
        pieces, bodies, index, offsets, rotations, halves, _, _ = pack
        key = [part_poses[b.name] for b in bodies]
        try:
            flat = np.array([(*p, *q) for p, q in key], dtype=float)
            ok = flat.shape == (len(bodies), 7)
        except (TypeError, ValueError):
            ok = False
        if not ok or not np.isfinite(flat[:, :3]).all():
            for b in bodies:  # the per-body check names the bad pose
                b.place(part_poses[b.name])
            raise ValueError(f"part poses: each a finite position (x, y, z) and a quaternion, got {key!r}")
        if self._part_key is not None and (flat == self._part_key).all():  # not moved since the last query
            return pieces, self._part_lo, self._part_hi
        positions, quats = flat[:, :3], flat[:, 3:]
        square = np.einsum("bi,bi->b", quats, quats)
        if not (np.isfinite(square) & (square >= 1e-18)).all():
            for b in bodies:
                _unit_quaternion(part_poses[b.name][1])  # raises, naming the quaternion
        # each rotation entry is a quadratic form of the quaternion, divided by its squared norm
        R = (np.einsum("bi,bj->bij", quats, quats).reshape(-1, 16) @ _QUADRATIC / square[:, None]).reshape(-1, 3, 3)[index]
        t = positions[index] + np.einsum("kij,kj->ki", R, offsets)
        R = R @ rotations
        h = np.einsum("kij,kj->ki", np.abs(R), halves)
        self._part_t, self._part_R = t, R
        self._part_lo, self._part_hi = t - h, t + h
        self._part_fresh = [False] * len(pieces)  # fcl transforms set on demand
        self._part_key = flat
        return pieces, self._part_lo, self._part_hi

    def _stack(self, which: str) -> tuple[list[tuple[str, int]], np.ndarray, np.ndarray]:
        """Every piece (body, primitive) of the parts or the obstacles and their boxes, stacked."""
        cached = self._stacks.get(which)
        if cached is None:
            bodies = (self._parts if which == "parts" else self._obstacles).values()
            pieces = [(b.name, k) for b in bodies for k in range(len(b.objects))]
            lo = np.concatenate([b.lo for b in bodies]) if pieces else np.zeros((0, 3))
            hi = np.concatenate([b.hi for b in bodies]) if pieces else np.zeros((0, 3))
            cached = self._stacks[which] = (pieces, lo, hi)
        return cached

    @property
    def parts(self) -> list[str]:
        return list(self._parts)

    @property
    def obstacles(self) -> list[str]:
        return list(self._obstacles)

    def has_obstacle(self, name: str) -> bool:
        return name in self._obstacles

    # -- queries --------------------------------------------------------
    def query(self, part_poses: Mapping[str, Pose], threshold: float = 0.0,
              exempt: Iterable[tuple[str, str]] = (), exhaustive: bool = False) -> Clearance:
        """Distances at the given poses of the parts (every part needs one).

        `exempt`: (part, obstacle) pairs not checked (the end-effector touching its grasp target).
        `exhaustive`: compute every pair exactly (the baseline the benchmark compares with)."""
        missing = set(self._parts) - set(part_poses)
        if missing:
            raise ValueError(f"no pose for the parts {sorted(missing)}")
        pieces_a, lo_a, hi_a = self._place_parts(part_poses)
        skip = set(exempt)
        pieces_b, lo_b, hi_b = self._stack("obstacles")
        best = Clearance(math.inf, None, None)
        if not pieces_a or not pieces_b:
            return best
        gap = np.maximum(0.0, np.maximum(lo_b[None] - hi_a[:, None], lo_a[:, None] - hi_b[None]))
        bound = np.sqrt((gap * gap).sum(axis=2)).ravel()
        order = np.argsort(bound, kind="stable")
        n_b = len(pieces_b)
        for flat in order:
            lb = bound[flat]
            if not exhaustive and lb >= max(threshold, best.distance):
                break
            ia = int(flat) // n_b
            (pa, _), (ob, kb) = pieces_a[ia], pieces_b[flat % n_b]
            if (pa, ob) in skip:
                continue
            d = self._distance(ia, self._obstacles[ob], kb)
            best.exact_queries += 1
            if d < best.distance:
                best.distance, best.part, best.obstacle = d, pa, ob
            if d < threshold and d < best.near.get((pa, ob), math.inf):
                best.near[(pa, ob)] = d
        return best

    def _distance(self, ia: int, b: _Body, kb: int) -> float:
        """Distance between part piece `ia` (of the stacked parts) and primitive `kb` of obstacle `b`."""
        *_, objects, prims = self._stacks["parts"]
        obj = objects[ia]
        if not self._part_fresh[ia]:
            obj.setTransform(fcl.Transform(self._part_R[ia], self._part_t[ia]))
            self._part_fresh[ia] = True
        d = max(0.0, float(fcl.distance(obj, b.fcl_object(kb), self._request, fcl.DistanceResult())))
        pa, pb = prims[ia], b.primitives[kb]
        if d > 0.0 and pa.kind == "box" and pb.kind == "box":
            # fcl's GJK stops early when an edge or a face lies parallel to a face (a yawed box
            # above the cart), overestimating; corner-to-box distances are exact there, and every
            # value is attained by two points of the bodies, so the least is the closest to truth.
            frame_a = (self._part_t[ia], self._part_R[ia])
            d = min(d, _corners_to_box(pa, *frame_a, pb, *b.frame(kb)), _corners_to_box(pb, *b.frame(kb), pa, *frame_a))
        return d


def _corners_to_box(a: Primitive, ta: np.ndarray, Ra: np.ndarray, b: Primitive, tb: np.ndarray, Rb: np.ndarray) -> float:
    """Least distance from a corner of box `a` to box `b` (exact point-box distance in b's frame)."""
    local = (a._corners @ Ra.T + (ta - tb)) @ Rb
    gap = np.maximum(np.abs(local) - b._half, 0.0)
    return float(np.sqrt((gap * gap).sum(axis=1).min()))
