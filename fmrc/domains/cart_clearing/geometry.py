"""Pure geometry of cart clearing (numpy only, no pybullet): rotations, footprints, regions.

Shared by the runner, the world and the nodes that must not import pybullet (monitor, partner).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np


def quat_to_matrix(q) -> np.ndarray:
    """The rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """The unit quaternion (x, y, z, w, w >= 0) of a rotation matrix (Shepperd's method)."""
    t = np.trace(m)
    if t > 0:
        s = 2 * np.sqrt(t + 1)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2 * np.sqrt(1 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i], q[j], q[k] = s / 4, (m[j, i] + m[i, j]) / s, (m[k, i] + m[i, k]) / s
    q = np.array(q)
    return -q if q[3] < 0 else q


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2)))


def footprint_polygon(cells: Iterable[tuple[int, int]], cell_size: float) -> list[tuple[float, float]]:
    """The outline of a polyomino (cell (r, c) is [r, r+1] x [c, c+1] * cell_size) as a
    counter-clockwise polygon without collinear vertices: the outer boundary, traced along the
    cell edges that no other cell of the set shares."""
    cells = set(map(tuple, cells))
    edges: set[tuple[tuple[int, int], tuple[int, int]]] = set()
    for r, c in cells:  # each cell's edges counter-clockwise; shared edges cancel
        corners = [(r, c), (r + 1, c), (r + 1, c + 1), (r, c + 1)]
        for a, b in zip(corners, corners[1:] + corners[:1], strict=True):
            if (b, a) in edges:
                edges.discard((b, a))
            else:
                edges.add((a, b))
    following: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for a, b in sorted(edges):
        following.setdefault(a, []).append(b)
    loops = []
    while following:
        start = min(following)
        loop, point = [start], start
        while True:
            nxt = following[point].pop()
            if not following[point]:
                del following[point]
            if nxt == start:
                break
            loop.append(nxt)
            point = nxt
        loops.append(loop)
    outer = max(loops, key=lambda lp: abs(_area(lp)))
    kept = [p for i, p in enumerate(outer) if not _collinear(outer[i - 1], p, outer[(i + 1) % len(outer)])]
    return [(x * cell_size, y * cell_size) for x, y in kept]


def _area(loop: list[tuple[int, int]]) -> float:
    return 0.5 * sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(loop, loop[1:] + loop[:1], strict=True))


def _collinear(a, b, c) -> bool:
    return (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]) == 0


def cell_at(x: float, y: float, cell_size: float, inset: float = 0.0) -> tuple[int, int] | None:
    """The cell whose square shrunk by `inset` holds cart-frame (x, y), or None."""
    r, c = int(np.floor(x / cell_size)), int(np.floor(y / cell_size))
    u, v = x - r * cell_size, y - c * cell_size
    if inset <= u <= cell_size - inset and inset <= v <= cell_size - inset:
        return r, c
    return None
