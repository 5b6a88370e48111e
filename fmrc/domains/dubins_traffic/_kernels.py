"""Compiled loops (numba) of the per-state work of the maestro, its e-agents and the monitor, loaded through
`compiled` (numba's import costs a fraction of a second: only a node that asks for them pays it; each
is compiled once and kept in numba's cache).  Each does the operations of its numpy path in the same
order, element by element: differences, products, sums (never fused: numba leaves fast-math off),
comparisons, and the C library's sin, cos and hypot (numpy's as numba's), so their results are
numpy's to the bit (tests/dubins_traffic/test_lanes.py and test_dynamics.py compare them)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def locate(xy: np.ndarray, start_x: np.ndarray, start_y: np.ndarray, dir_x: np.ndarray, dir_y: np.ndarray,
           seg_length: np.ndarray, half_width: float, tie: float, s: np.ndarray, lat: np.ndarray,
           nearest: np.ndarray, on_road: np.ndarray, right: np.ndarray) -> None:
    """Per point i of `xy` (N, 2) and segment j: s[i, j], lat[i, j] (`LaneGeometry._local`); the
    nearest segment whose road contains the point by true distance (the first within `tie` of the
    least; 0 when none does), whether one does, and whether the point is right of that segment."""
    m = start_x.shape[0]
    dist = np.empty(m)
    for i in range(xy.shape[0]):
        px, py = xy[i, 0], xy[i, 1]
        least = math.inf
        inside_any = False
        for j in range(m):
            rx, ry = px - start_x[j], py - start_y[j]
            sj = rx * dir_x[j] + ry * dir_y[j]
            lj = dir_x[j] * ry - dir_y[j] * rx
            s[i, j], lat[i, j] = sj, lj
            if sj >= -half_width and sj <= seg_length[j] + half_width and abs(lj) <= half_width:
                inside_any = True
                dist[j] = np.hypot(sj - min(max(sj, 0.0), seg_length[j]), lj)
                least = min(least, dist[j])
            else:
                dist[j] = math.inf
        k = 0
        while k < m - 1 and not dist[k] <= least + tie:
            k += 1
        nearest[i], on_road[i], right[i] = k, inside_any, lat[i, k] <= 0


@njit(cache=True, nogil=True)
def unicycle_step(poses: np.ndarray, u: np.ndarray, omega: np.ndarray, dt: float, eps: float,
                  out: np.ndarray) -> None:
    """`dynamics.step` of N unicycles, poses (N, 3), u and omega (N,), into out (N, 3)."""
    for i in range(poses.shape[0]):
        x, y, theta = poses[i, 0], poses[i, 1], poses[i, 2]
        half = omega[i] * dt / 2
        mid = theta + half
        arg = math.pi * (half / math.pi)
        if arg == 0.0:
            arg = eps
        travel = u[i] * dt * (math.sin(arg) / arg)
        out[i, 0] = x + travel * math.cos(mid)
        out[i, 1] = y + travel * math.sin(mid)
        out[i, 2] = (theta + 2 * half + math.pi) % (2 * math.pi) - math.pi


@njit(cache=True, nogil=True)
def standing_update(t: float, xy: np.ndarray, since: np.ndarray, where: np.ndarray, patience: float,
                    out: np.ndarray) -> None:
    """`paths.StandingTracker.update` for the same cars as last time, in place: a car that moved
    more than 2 cm (hypot, the C library's as numpy's) since `where` last moved at `t`; out[i]:
    whether car i has stood still for `patience` seconds."""
    for i in range(xy.shape[0]):
        if np.hypot(xy[i, 0] - where[i, 0], xy[i, 1] - where[i, 1]) > 0.02:
            since[i] = t
            where[i, 0] = xy[i, 0]
            where[i, 1] = xy[i, 1]
        out[i] = t - since[i] >= patience
