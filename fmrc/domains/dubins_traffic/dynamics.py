"""Unicycle dynamics of every car, input bounds, and spawn poses.

x' = u cos(theta), y' = u sin(theta), theta' = omega (rules, eqs. 9-11).  With
(u, omega) held over a step of length dt the solution is closed form:

    theta1 = theta0 + omega dt
    (x1, y1) = (x0, y0) + u dt sinc(omega dt / 2) (cos, sin)(theta0 + omega dt / 2)

where sinc(a) = sin(a)/a.  Written this way it needs no branch for omega -> 0
(numpy's sinc is exact at 0 and accurate near it), unlike u/omega (sin theta1 -
sin theta0).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from fmrc.domains.dubins_traffic.collision import CarBody

if TYPE_CHECKING:
    from fmrc.domains.dubins_traffic.lanes import LaneGeometry


def wrap_angle(theta: Any) -> Any:
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(theta, dtype=float) + math.pi) % (2 * math.pi) - math.pi


def step(poses: Any, u: Any, omega: Any, dt: float) -> np.ndarray:
    """Exact zero-order-hold step of N unicycles: poses (N, 3) or (3,), u and omega (N,) or scalars.

    The returned heading is wrapped to [-pi, pi).
    """
    if not math.isfinite(dt) or dt < 0:
        raise ValueError(f"time step must be finite and >= 0, got {dt!r}")
    p = np.asarray(poses, dtype=float)
    u = np.asarray(u, dtype=float)
    omega = np.asarray(omega, dtype=float)
    x, y, theta = p[..., 0], p[..., 1], p[..., 2]
    half = omega * dt / 2
    mid = theta + half
    travel = u * dt * np.sinc(half / math.pi)
    x1, y1, theta1 = np.broadcast_arrays(
        x + travel * np.cos(mid), y + travel * np.sin(mid), wrap_angle(theta + 2 * half)
    )
    return np.stack([x1, y1, theta1], axis=-1)


def clamp_inputs(
    u: Any, omega: Any, umax: float, omega_max: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Clip to |u| <= umax, |omega| <= omega_max; also say which entries were clipped.

    Non-finite inputs are rejected rather than clipped: they are malformed
    messages, not bound violations.
    """
    u = np.asarray(u, dtype=float)
    omega = np.asarray(omega, dtype=float)
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(omega))):
        raise ValueError("inputs must be finite numbers")
    if umax < 0 or omega_max < 0:
        raise ValueError(f"bounds must be >= 0, got umax={umax!r}, omega_max={omega_max!r}")
    u_c = np.clip(u, -umax, umax)
    omega_c = np.clip(omega, -omega_max, omega_max)
    return u_c, omega_c, (u_c != u) | (omega_c != omega)


def spawn_poses(
    geometry: LaneGeometry,
    body: CarBody,
    count: int,
    rng: np.random.Generator | int,
    gap: float | None = None,
) -> np.ndarray:
    """`count` poses (count, 3) in right lanes, heading along the lane, bodies apart.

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
    return np.array([slots[k][0].pose_at(slots[k][1]) for k in chosen]).reshape(count, 3)
