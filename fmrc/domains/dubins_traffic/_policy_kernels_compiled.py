"""The compiled functions of `policy_kernels` (imported only when first needed: numba's import
costs a fraction of a second; the functions are compiled once and kept in numba's cache)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def bisect_left(grid: np.ndarray, lo: int, hi: int, x: float) -> int:
    while lo < hi:
        mid = (lo + hi) // 2
        if grid[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True)
def bisect_right(grid: np.ndarray, lo: int, hi: int, x: float) -> int:
    while lo < hi:
        mid = (lo + hi) // 2
        if x < grid[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True, nogil=True)
def first_hit(i: int, s: float, distance: float, offset: float, clearance: float, own: int,
              skip: np.ndarray, cars: np.ndarray, arcs: np.ndarray, n_arcs: np.ndarray,
              grid: np.ndarray, xy: np.ndarray, normal: np.ndarray) -> float:
    """`LaneDriver.free_ahead(distance, others, clearance, offset)` of agent i: the others being
    every car but row `own` and the rows where `skip` is true."""
    travelled = 0.0
    start = max(s, 0.0)
    near = (clearance * (1 + 1e-9)) ** 2
    for j in range(n_arcs[i]):
        first, count, length_of, lane = int(arcs[i, j, 0]), int(arcs[i, j, 1]), arcs[i, j, 2], arcs[i, j, 3]
        length = length_of - start
        if length > 0:
            lo = bisect_left(grid, first, first + count, start)
            hi = max(bisect_right(grid, first, first + count, start + distance - travelled), lo)
            shifted = lane != 0.0 and offset != 0.0
            for k in range(lo, hi):
                if shifted:
                    px, py = xy[k, 0] + normal[k, 0] * offset, xy[k, 1] + normal[k, 1] * offset
                else:
                    px, py = xy[k, 0], xy[k, 1]
                for c in range(cars.shape[0]):
                    if c == own or skip[c]:
                        continue
                    dx, dy = px - cars[c, 0], py - cars[c, 1]
                    # hypot (the test) only where the square may pass it: the margin covers the rounding
                    if dx * dx + dy * dy < near and np.hypot(dx, dy) < clearance:
                        return travelled + grid[k] - start
            travelled += length
        start = 0.0
        if travelled >= distance:
            break
    return math.inf


@njit(cache=True, nogil=True)
def decide(rows: np.ndarray, cars: np.ndarray, standing: np.ndarray, name_rank: np.ndarray,
           arcs: np.ndarray, n_arcs: np.ndarray, grid: np.ndarray, xy: np.ndarray, normal: np.ndarray,
           frame: np.ndarray, out: np.ndarray) -> None:
    """Per agent i: out[i] = (free distance ahead, the same with the tight clearance over `look`,
    the "don't block the box" speed limit or inf).  rows[i] (floats, flags as 0/1): own row in
    `cars`, driver.s, driver.offset, free_look, look, clearance, tight clearance, about to enter a
    square, then (when so) its front distance, the vertex in grid and world coordinates, whether it
    is an all-way stop, the lengths of the lane and the turn, then the agent's name rank, its body's
    half length and keep.  cars: every pose (N, 3); standing: `StandingTracker` of this state;
    name_rank: every car's name's place in alphabetical order; arcs, n_arcs, grid, xy, normal:
    `RoutePack`; frame: network origin, rotation (row-major), length, half road width, BOX_DECIDE,
    BOX_RANK, BOX_AIM, STANDING (the second distance is inf for a car that would drive on)."""
    n = cars.shape[0]
    none = np.zeros(n, dtype=np.bool_)
    waiting_inside = np.zeros(n, dtype=np.bool_)
    cheb = np.zeros(n)
    ox, oy, r00, r01, r10, r11, net_length, half_width, box_decide, box_rank, box_aim, standing_speed = (
        frame[0], frame[1], frame[2], frame[3], frame[4], frame[5], frame[6], frame[7], frame[8], frame[9],
        frame[10], frame[11])
    for i in range(rows.shape[0]):
        row = rows[i]
        own, s, offset = int(row[0]), row[1], row[2]
        clearance = row[5]
        out[i, 0] = first_hit(i, s, row[3], offset, clearance, own, none, cars, arcs, n_arcs, grid, xy, normal)
        out[i, 1] = math.inf  # squeezing past: asked only of a car that would stand
        if max(0.0, 2.0 * (out[i, 0] - row[18])) < standing_speed:
            out[i, 1] = first_hit(i, s, row[4], offset, row[6], own, none, cars, arcs, n_arcs, grid, xy, normal)
        out[i, 2] = math.inf
        if row[7] == 0.0:
            continue
        front, vgx, vgy, vwx, vwy = row[8], row[9], row[10], row[11], row[12]
        stop = max(0.0, 2.0 * (front - box_aim))
        half_length = row[17]
        blocked = False
        for c in range(n):  # 1. the square is free (a car standing in it long excepted)
            waiting_inside[c] = False
            if c == own:
                continue
            # the Chebyshev distance to the vertex in the network's frame (`BoxRule._chebyshev`)
            px, py = cars[c, 0] - ox, cars[c, 1] - oy
            lx = ((px * r00 + py * r10) / net_length - vgx) * net_length
            ly = ((px * r01 + py * r11) / net_length - vgy) * net_length
            cheb[c] = max(abs(lx), abs(ly))
            inside = cheb[c] <= half_width
            blocked = blocked or (inside and not standing[c])
            waiting_inside[c] = inside and standing[c]
        if blocked:
            out[i, 2] = stop
            continue
        if row[13] == 0.0:  # 3. precedence among the cars about to enter (not at an all-way stop)
            rank = math.floor(front / box_rank)
            for c in range(n):
                if c == own or cheb[c] <= half_width:
                    continue  # (a car in the square is 1.'s business)
                f = cheb[c] - half_width - half_length
                if f > box_decide:
                    continue
                if math.cos(math.atan2(vwy - cars[c, 1], vwx - cars[c, 0]) - cars[c, 2]) <= 0.5:
                    continue  # not heading toward the vertex
                other_rank = math.floor(f / box_rank)
                if other_rank < rank or (other_rank == rank and name_rank[c] < row[16]):
                    blocked = True
                    break
        if blocked:
            out[i, 2] = stop
            continue
        # 2. room beyond the square (a car standing inside is left to the driver's look-ahead)
        across = row[14] - s + row[15]
        need = across + half_length + row[18] + box_aim
        free = first_hit(i, s, need + 0.1, 0.0, clearance, own, waiting_inside, cars, arcs, n_arcs, grid, xy,
                         normal)
        out[i, 2] = math.inf if free >= need else stop

