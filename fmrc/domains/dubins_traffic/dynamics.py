"""Unicycle dynamics of every car and input bounds (spawn poses: ``lanes.spawn_poses``).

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
from typing import Any

import numpy as np

from . import compiled

_EPS = float(np.finfo(float).eps)  # np.sinc's stand-in for 0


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
    kernel = compiled.loaded("unicycle_step")
    if kernel is not None and p.ndim == 2 and p.shape[1] == 3 and u.shape == omega.shape == p.shape[:1]:
        # every car of a state: the same operations car by car (numpy's calls on a few cars cost
        # most of the maestro's step)
        out = np.empty(p.shape)
        kernel(np.ascontiguousarray(p), np.ascontiguousarray(u), np.ascontiguousarray(omega), float(dt), _EPS, out)
        return out
    x, y, theta = p[..., 0], p[..., 1], p[..., 2]
    half = omega * dt / 2
    mid = theta + half
    # np.sinc(half / pi), written out as numpy does it (the same operations, the same bits,
    # without its wrapper: it cost as much as the rest of the step)
    arg = math.pi * (half / math.pi)
    arg = np.where(arg, arg, _EPS)
    travel = u * dt * (np.sin(arg) / arg)
    # wrap_angle written out (its asarray and call cost a tenth of the step on a few cars)
    x1, y1 = x + travel * np.cos(mid), y + travel * np.sin(mid)
    theta1 = (theta + 2 * half + math.pi) % (2 * math.pi) - math.pi
    shape = x1.shape
    if not shape == y1.shape == theta1.shape:
        shape = np.broadcast_shapes(shape, y1.shape, theta1.shape)
    out = np.empty(shape + (3,))
    out[..., 0], out[..., 1], out[..., 2] = x1, y1, theta1
    return out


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
