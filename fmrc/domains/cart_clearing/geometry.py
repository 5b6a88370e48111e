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


def cart_to_world(cart, p) -> np.ndarray:
    """A cart-frame point in the world frame (`cart`: the instance's CartGeometry)."""
    cy, sy = np.cos(cart.yaw), np.sin(cart.yaw)
    return np.array(cart.origin) + np.array([cy * p[0] - sy * p[1], sy * p[0] + cy * p[1], p[2]])


def world_to_cart(cart, p) -> np.ndarray:
    d = np.asarray(p, dtype=float) - np.array(cart.origin)
    cy, sy = np.cos(cart.yaw), np.sin(cart.yaw)
    return np.array([cy * d[0] + sy * d[1], -sy * d[0] + cy * d[1], d[2]])


def grasp_target(inst, objects, tip, axis) -> tuple[object | None, str]:
    """The object among `objects` (CartObject-like: cells, height) whose grasp region holds the
    tool tip, and "" — or (the object under the tip or None, why not: outside_region | tilted).
    The region: the tip's x, y in one of the object's cells shrunk by ``grasp.inset``, its height
    above the object's top in [min_gap, max_gap], the tool axis within max_tilt of straight down."""
    g, gr = inst.cart, inst.grasp
    local = world_to_cart(g, tip)
    cell = cell_at(local[0], local[1], g.cell_size, gr.inset)
    o = next((o for o in objects if cell is not None and tuple(cell) in map(tuple, o.cells)), None)
    if o is None or not gr.min_gap <= local[2] - o.height <= gr.max_gap:
        return o, "outside_region"
    if float(np.arccos(np.clip(-np.asarray(axis)[2], -1, 1))) > gr.max_tilt:
        return o, "tilted"
    return o, ""


def static_boxes(inst, cart_present: bool) -> list[tuple[str, np.ndarray, np.ndarray, tuple]]:
    """(name, centre, full size, quaternion) of the static obstacles in the world frame: the cart
    body (the grid's footprint from the floor to the top surface, while a cart is at the station)
    and each bin's floor slab and four walls."""
    out = []
    g = inst.cart
    if cart_present:
        size = np.array([g.rows * g.cell_size, g.cols * g.cell_size, g.origin[2]])
        out.append(("cart", cart_to_world(g, np.array([size[0] / 2, size[1] / 2, -size[2] / 2])), size,
                    yaw_quat(g.yaw)))
    for b in inst.bins:
        (cx, cy), (wx, wy), h, t = b.position, b.size, b.height, b.wall
        parts = [("floor", (cx, cy, t / 2), (wx, wy, t)),
                 ("wall-x", (cx - (wx - t) / 2, cy, h / 2), (t, wy, h)),
                 ("wall+x", (cx + (wx - t) / 2, cy, h / 2), (t, wy, h)),
                 ("wall-y", (cx, cy - (wy - t) / 2, h / 2), (wx, t, h)),
                 ("wall+y", (cx, cy + (wy - t) / 2, h / 2), (wx, t, h))]
        out += [(f"{b.id}.{n}", np.array(c, dtype=float), np.array(s, dtype=float), (0.0, 0.0, 0.0, 1.0))
                for n, c, s in parts]
    return out


def bin_under(inst, tip):
    """The bin whose opening (inside its walls) is under or around the tool tip, or None."""
    return next((b for b in inst.bins
                 if abs(tip[0] - b.position[0]) <= b.size[0] / 2 - b.wall
                 and abs(tip[1] - b.position[1]) <= b.size[1] / 2 - b.wall and tip[2] >= b.wall), None)
