"""Car bodies and pairwise collisions between them (python-fcl).

Every car has the same rigid body (rules 7.1): a rectangle length x width,
long side along the heading, or a circle whose diameter is the width; its pose
(x, y, theta) is the body's centre.  Bodies are checked as thin 3-D slabs at
z = 0 so that fcl's narrow phase decides planar overlap; a cheap
bounding-circle test first discards pairs that cannot touch.

python-fcl is the optional `sim` extra, so it is imported only where
collisions are checked: `CarBody` is needed by every reader of an instance.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

if TYPE_CHECKING:
    import fcl

BodyShape = Literal["rectangle", "circle"]

_SLAB = 1.0  # slab thickness; all bodies share z = 0, so any value > 0 works


@dataclass(frozen=True)
class CarBody:
    """Rigid body shared by all cars; `length` equals `width` for a circle."""

    shape: BodyShape
    width: float
    length: float

    def __post_init__(self) -> None:
        if self.shape not in ("rectangle", "circle"):
            raise ValueError(f"vehicle shape must be 'rectangle' or 'circle', got {self.shape!r}")
        for name in ("width", "length"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not math.isfinite(value)
                or value <= 0
            ):
                raise ValueError(f"vehicle {name} must be a finite number > 0, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.shape == "circle" and self.length != self.width:
            raise ValueError("a circular vehicle has length == width (its diameter)")

    @classmethod
    def rectangle(cls, length: float, width: float) -> CarBody:
        return cls("rectangle", float(width), float(length))

    @classmethod
    def circle(cls, diameter: float) -> CarBody:
        return cls("circle", float(diameter), float(diameter))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CarBody:
        """`{"shape": "rectangle", "length": l, "width": w}` or `{"shape": "circle", "width": d}`."""
        if not isinstance(data, Mapping):
            raise ValueError(f"vehicle must be an object, got {data!r}")
        shape = data.get("shape")
        allowed = {"rectangle": {"shape", "length", "width"}, "circle": {"shape", "width"}}
        if shape not in allowed:
            raise ValueError(f"vehicle shape must be 'rectangle' or 'circle', got {shape!r}")
        unknown = sorted(set(data) - allowed[shape])
        if unknown:
            raise ValueError(f"vehicle of shape {shape!r} has unknown keys {unknown}")
        missing = sorted(allowed[shape] - set(data))
        if missing:
            raise ValueError(f"vehicle of shape {shape!r} is missing {missing}")
        width = data["width"]
        return cls(shape, width, data["length"] if shape == "rectangle" else width)

    def to_dict(self) -> dict[str, Any]:
        if self.shape == "circle":
            return {"shape": "circle", "width": self.width}
        return {"shape": "rectangle", "length": self.length, "width": self.width}

    @property
    def bounding_radius(self) -> float:
        """Radius of the smallest circle about the centre that holds the body."""
        if self.shape == "circle":
            return self.width / 2
        return math.hypot(self.length, self.width) / 2

    def geometry(self) -> fcl.CollisionGeometry:
        import fcl

        if self.shape == "circle":
            return fcl.Cylinder(self.width / 2, _SLAB)
        return fcl.Box(self.length, self.width, _SLAB)

    def outline(self, pose: Any, samples: int = 32) -> np.ndarray:
        """World outline of the body at `pose` as a closed polygon (k, 2), for drawing."""
        x, y, theta = (float(v) for v in pose)
        if self.shape == "circle":
            t = np.linspace(0.0, 2 * math.pi, samples, endpoint=False)
            local = np.column_stack([np.cos(t), np.sin(t)]) * (self.width / 2)
        else:
            hl, hw = self.length / 2, self.width / 2
            local = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
        c, s = math.cos(theta), math.sin(theta)
        return local @ np.array([[c, s], [-s, c]]) + np.array([x, y])


class CollisionChecker:
    """Reusable fcl objects for a fixed number of cars sharing one body."""

    def __init__(self, body: CarBody, count: int) -> None:
        import fcl

        self.body = body
        self._objects = [fcl.CollisionObject(body.geometry(), fcl.Transform()) for _ in range(count)]
        self._request = fcl.CollisionRequest()
        self._upper = np.triu(np.ones((count, count), dtype=bool), k=1)  # pairs i < j

    def colliding_pairs(self, poses: Any) -> list[tuple[int, int]]:
        """Index pairs (i < j) of cars whose bodies overlap or touch at `poses` (N, 3)."""
        import fcl

        p = np.asarray(poses, dtype=float).reshape(-1, 3)
        if len(p) != len(self._objects):
            raise ValueError(f"expected {len(self._objects)} poses, got {len(p)}")
        if len(p) < 2:  # no pair (a trial without e-agents: every state)
            return []
        x, y = p[:, 0], p[:, 1]  # the pairwise differences per coordinate (not one strided (N, N, 2) array)
        near = np.hypot(x[:, None] - x, y[:, None] - y) <= 2 * self.body.bounding_radius
        candidates = np.argwhere(near & self._upper)
        if len(candidates) == 0:
            return []
        touched = {int(k) for k in np.unique(candidates)}
        for k in touched:
            x, y, theta = p[k]
            obj = self._objects[k]
            obj.setTranslation(np.array([x, y, 0.0]))
            obj.setQuatRotation(np.array([math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2)]))
        pairs = []
        for i, j in candidates:
            if fcl.collide(self._objects[i], self._objects[j], self._request, fcl.CollisionResult()):
                pairs.append((int(i), int(j)))
        return pairs


def colliding_pairs(poses: Any, body: CarBody) -> list[tuple[int, int]]:
    """One-off form of `CollisionChecker.colliding_pairs`."""
    p = np.asarray(poses, dtype=float).reshape(-1, 3)
    return CollisionChecker(body, len(p)).colliding_pairs(p)
