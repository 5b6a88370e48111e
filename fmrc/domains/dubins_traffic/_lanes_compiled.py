"""The compiled loop of `lanes.LaneGeometry.locate_many_local` (imported only when first needed:
numba's import costs a fraction of a second; compiled once and kept in numba's cache).  The same
operations in the same order as numpy's path there, car by car and segment by segment: a
difference, products and a sum or difference (never fused: numba leaves fast-math off), the C
library's hypot (numpy's as numba's), comparisons."""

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
