"""Planning: from the oracle's witness polyline to the inputs the flight will hold.  The route (form
(7): goals re-asked in nearest-neighbour order, goal points tightened, needless waypoints dropped;
form (8): the oracle's earliest-deadline tour as it is), the rest-to-rest input profile of each
straight segment within ``speed``·U, consecutive moves blended where the cut corner is free, and
the choice of the plan that passes the exact check (and meets every deadline of form (8)).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Iterator
from dataclasses import replace
from functools import lru_cache
from math import comb

import numpy as np

from fmrc.domains.integrator_chains.checker import check_motion
from fmrc.domains.integrator_chains.instance import ProblemInstance
from fmrc.domains.integrator_chains.oracle import Realizable, Witness, as_box, segment_hits, verify_witness
from fmrc.domains.integrator_chains.oracle import decide as oracle_decide
from fmrc.domains.integrator_chains.polytope import TOLERANCE, Polytope
from fmrc.domains.integrator_chains.spec import Spec, spec_of

from .fly import CHUNK, Flight

log = logging.getLogger("fmrc.controller.reference")

SPEED = 0.9  # fraction of U used by the nominal plan; the rest is headroom for corrections
DECISION_VERIFY_ROWS = 1024  # rows verified before the decision is sent
DEADLINE_MARGIN = 0.02  # s added to the time spent deciding when checking form (8) deadlines
BANG_BANG_3 = False  # m = 3: time-optimal bang-bang profile (saturates U throughout: little headroom left)


# -- rest-to-rest segments -----------------------------------------------------------
def direction_scale(U: Polytope | None, d: np.ndarray) -> float:
    """Largest v with ±v·d in U (U a polytope with 0 inside); 1/|d|_inf when U is absent."""
    if U is None:
        return 1.0 / float(np.max(np.abs(d)))
    hd = np.abs(U.H @ d)
    rows = hd > 0
    if np.any(U.K[rows] <= 0):
        return 0.0
    return float(np.min(U.K[rows] / hd[rows])) if np.any(rows) else math.inf


def unit_profile(m: int, period: float, vmax: float) -> np.ndarray:
    """Scalar inputs v (one per period, |v| <= vmax) moving s from 0 to 1, rest to rest, with s
    monotone in continuous time (so the output y = a + (b - a)·s never leaves the segment).

    m <= 3: the time-optimal bang-bang profile with switching times rounded up to whole
    periods (m = 1: constant speed; m = 2: +a, -a; m = 3: +a, -a, -a, +a, each piece tau,
    displacement 2·a·tau³; velocity rises on [0, 2 tau] and falls back to 0 by symmetry).
    m > 3: the m-th derivative of the B-spline of the oracle's docstring (m pieces of width w)."""
    if m == 1:
        steps = max(1, math.ceil(1.0 / (vmax * period) - 1e-12))
        return np.full(steps, 1.0 / (steps * period))
    if m == 2:
        steps = max(1, math.ceil(math.sqrt(1.0 / vmax) / period - 1e-12))
        a = 1.0 / (steps * period) ** 2
        return np.r_[np.full(steps, a), np.full(steps, -a)]
    if m == 3 and BANG_BANG_3:
        steps = max(1, math.ceil((0.5 / vmax) ** (1.0 / 3.0) / period - 1e-12))
        a = 0.5 / (steps * period) ** 3
        return np.r_[np.full(steps, a), np.full(2 * steps, -a), np.full(steps, a)]
    cmax = comb(m - 1, (m - 1) // 2)
    steps = max(1, math.ceil((cmax / vmax) ** (1.0 / m) / period - 1e-12))
    w = steps * period
    values = np.array([(-1) ** k * comb(m - 1, k) / w**m for k in range(m)])
    return np.repeat(values, steps)


def rest_to_rest(delta: np.ndarray, m: int, period: float, vmax: float) -> np.ndarray:
    """Inputs (rows, n) moving the output by ``delta`` from rest to rest along a straight line,
    with the scalar profile bounded by ``vmax`` (input = delta·v, |v| <= vmax)."""
    return unit_profile(m, period, vmax)[:, None] * delta[None, :]


@lru_cache(maxsize=512)
def _unit(m: int, period: float, vmax: float) -> tuple[np.ndarray, np.ndarray]:
    """(v, s): the unit profile and s after each whole period (s[0] = 0, s[-1] = 1), exactly:
    s(t) = Σ_p Δv_p·(t - t_p)₊^m / m! over the jumps Δv_p of the piecewise-constant v."""
    v = unit_profile(m, period, vmax)
    jumps = np.diff(np.r_[0.0, v, 0.0])
    at = np.flatnonzero(jumps)
    t = np.arange(len(v) + 1, dtype=float)
    lag = np.maximum(t[:, None] - at[None, :], 0.0) * period
    s = (lag**m / math.factorial(m)) @ jumps[at]
    s[0], s[-1] = 0.0, 1.0
    return v, s


def segment_inputs(instance: ProblemInstance, waypoints: list[np.ndarray], loop_start: int,
                   speed: float, blend: bool = False) -> Iterator[np.ndarray]:
    """Input blocks: the prefix and first lap, then the loop forever; rest holds where nothing moves.

    ``blend``: consecutive segments overlap in time where that is safe (``blended``); the prefix
    with the first lap is then one block, and the loop another, each from rest to rest."""
    n, m, h = instance.n, instance.m, instance.period
    hold = np.zeros((CHUNK, n))

    def block(a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
        d = b - a
        if not np.any(d):
            return None
        vmax = speed * direction_scale(instance.U, d)
        return rest_to_rest(d, m, h, vmax) if vmax > 0 else None

    pairs = list(zip(waypoints[:-1], waypoints[1:]))
    if blend:
        first, loop = blended(instance, pairs, speed), blended(instance, pairs[loop_start:], speed)
        if len(first):
            yield first
        while True:
            yield loop if len(loop) else hold
    for a, b in pairs:
        blk = block(a, b)
        if blk is not None:
            yield blk
    loop = [blk for blk in (block(a, b) for a, b in pairs[loop_start:]) if blk is not None]
    while True:
        if loop:
            yield from loop
        else:
            yield hold


def region_boxes(instance: ProblemInstance):
    """(Y box or None, obstacle boxes, goal boxes) when every region is a box, else None."""
    Y = None
    if instance.Y is not None:
        Y = as_box(instance.Y)
        if Y is None:
            return None
    obs = [as_box(o.poly) for o in instance.obstacles]
    goals = [as_box(g.poly) for g in instance.goals]
    if any(b is None for b in obs + goals):
        return None
    return Y, obs, goals


OVERLAP_FRACTIONS = (1.0, 0.8, 0.6, 0.45, 0.3, 0.2, 0.1, 0.05)


def blended(instance: ProblemInstance, pairs: list[tuple[np.ndarray, np.ndarray]], speed: float) -> np.ndarray:
    """Rest-to-rest moves along the segments, each started before the previous one ends.

    The output is the sum of the moves, y = a_0 + Σ d_j·s_j(t - t_j), with each s_j monotone
    from 0 to 1.  At most two moves overlap at a time; while moves j and j+1 overlap by o
    rows, y stays in the parallelogram b - [0, ε1]·d_j + [0, ε2]·d_{j+1} at their common
    waypoint b (ε1 = 1 - s_j at the start of the overlap, ε2 = s_{j+1} at its end) and is on
    the segments otherwise.  For each corner the longest overlap is taken such that

    * the parallelogram's bounding box lies in Y and misses every obstacle (inflated),
    * the summed inputs lie in ``speed``·U (the headroom for corrections is kept),
    * every goal the cut-off corner meets contains the corner's first or last point (which
      the output passes through), so no visit of the polyline is lost.

    Returns the inputs (rows, n).  Not a box instance: no overlaps (plain rest to rest)."""
    inst = instance
    n, m, h = inst.n, inst.m, inst.period
    segs = []  # (a, b, d, v·d rows, s)
    for a, b in pairs:
        d = np.asarray(b, float) - np.asarray(a, float)
        if not np.any(d):
            continue
        vmax = speed * direction_scale(inst.U, d)
        if not vmax > 0:
            continue
        v, sc = _unit(m, h, vmax)
        segs.append((np.asarray(a, float), np.asarray(b, float), d, v[:, None] * d[None, :], sc))
    if not segs:
        return np.zeros((0, n))
    boxes = region_boxes(inst)
    inflate = 4 * TOLERANCE
    overlaps = [0] * (len(segs) - 1)
    if boxes is not None:
        Y, obs, goals = boxes
        prev = 0
        for j in range(len(segs) - 1):
            _, b, d1, u1, s1 = segs[j]
            _, _, d2, u2, s2 = segs[j + 1]
            T1, T2 = len(u1), len(u2)
            omax = min(T1 - prev, T2)
            chosen = 0
            for frac in OVERLAP_FRACTIONS:
                o = int(omax * frac)
                if o <= 0:
                    break
                if _corner_ok(inst, Y, obs, goals, b, d1, d2, 1.0 - s1[T1 - o], s2[o],
                              u1[T1 - o:] + u2[:o], speed, inflate):
                    chosen = o
                    break
            overlaps[j] = prev = chosen
    total = sum(len(sg[3]) for sg in segs) - sum(overlaps)
    out = np.zeros((total, n))
    t = 0
    for j, sg in enumerate(segs):
        out[t:t + len(sg[3])] += sg[3]
        t += len(sg[3]) - (overlaps[j] if j < len(overlaps) else 0)
    return out


def _corner_ok(instance: ProblemInstance, Y, obs, goals, b: np.ndarray, d1: np.ndarray, d2: np.ndarray,
               e1: float, e2: float, window: np.ndarray, speed: float, inflate: float) -> bool:
    p1, p2 = b - e1 * d1, b + e2 * d2
    corners = np.array([b, p1, p2, p1 + p2 - b])
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    if Y is not None and (np.any(lo < Y[0]) or np.any(hi > Y[1])):
        return False
    for olo, ohi in obs:
        if np.all(hi >= olo - inflate) and np.all(lo <= ohi + inflate):
            return False
    U = instance.U
    if U is not None and not np.all(window @ U.H.T <= speed * U.K[None, :]):
        return False
    for (glo, ghi), g in zip(goals, instance.goals):
        if not (np.all(hi >= glo) and np.all(lo <= ghi)):
            continue  # the corner's box misses the goal: so does the cut-off corner
        if not (segment_hits(p1, b, g.poly) or segment_hits(b, p2, g.poly)):
            continue
        if not (g.poly.contains(p1, -TOLERANCE) or g.poly.contains(p2, -TOLERANCE)):
            return False
    return True


# -- shortening the witness -----------------------------------------------------------
def segment_time(instance: ProblemInstance, d: np.ndarray, speed: float) -> float:
    """Duration of the rest-to-rest move by ``d`` (what the planner will fly)."""
    if not np.any(d):
        return 0.0
    vmax = speed * direction_scale(instance.U, d)
    return instance.period * len(rest_to_rest(d, instance.m, instance.period, vmax)) if vmax > 0 else math.inf


def nearest_goal_order(instance: ProblemInstance) -> ProblemInstance:
    """The instance with its goals in greedy nearest-neighbour order from y0 (box centres, inf-norm):
    a shorter tour than label order, so every goal is reached sooner in a finite trial."""
    centres = []
    for g in instance.goals:
        box = as_box(g.poly)
        centres.append(None if box is None or not np.all(np.isfinite(box[0] + box[1])) else (box[0] + box[1]) / 2)
    if any(c is None for c in centres):
        return instance
    here, left, order = instance.Xinit[:instance.n], list(range(len(centres))), []
    while left:
        i = min(left, key=lambda j: float(np.max(np.abs(centres[j] - here))))
        order.append(i)
        left.remove(i)
        here = centres[i]
    return replace(instance, goals=[instance.goals[i] for i in order])


def tighten(instance: ProblemInstance, witness: Witness, speed: float) -> Witness:
    """Move each goal-visit waypoint of a box goal to the goal point nearest a neighbour when both
    adjacent segments stay free and the flight gets shorter; re-verified, else unchanged.

    The oracle aims at the middle of goal ∩ cell; reaching the goal's near face is enough."""
    pts = [np.asarray(p, float) for p in witness.waypoints]
    last = len(pts) - 1
    loop = witness.loop_start
    goals = {g.label: g for g in instance.goals}

    def neighbours(i: int) -> list[int]:
        out = [j for j in (i - 1, i + 1) if 0 <= j <= last]
        if i == loop and last > loop:
            out.append(last - 1)  # the loop's closing point is the same point
        return [j if j != last else loop for j in out if j != i]

    def cost(i: int, p: np.ndarray) -> float:
        return sum(segment_time(instance, p - pts[j], speed) for j in neighbours(i))

    for label, i in witness.visits:
        if i == last or i == 0:
            continue
        box = as_box(goals[label].poly)
        if box is None:
            continue
        lo, hi = box
        if instance.Y is not None and (yb := as_box(instance.Y)) is not None:
            lo, hi = np.maximum(lo, yb[0]), np.minimum(hi, yb[1])
        pad = np.minimum(1e-6, (hi - lo) / 4)
        best, best_cost = pts[i], cost(i, pts[i])
        for j in neighbours(i):
            p = np.clip(pts[j], lo + pad, hi - pad)
            c = cost(i, p)
            if c < best_cost and all(not any(segment_hits(p, pts[q], o.poly, 4 * TOLERANCE)
                                             for o in instance.obstacles) for q in neighbours(i)):
                best, best_cost = p, c
        pts[i] = best
        if i == loop:
            pts[last] = best
    out = Witness([p.tolist() for p in pts], witness.visits, loop)
    return out if verify_witness(instance, out) else witness


def simplify(instance: ProblemInstance, points: list[np.ndarray], loop_start: int,
             speed: float) -> tuple[list[np.ndarray], int]:
    """Drop waypoints the flight does not need (form 7): a waypoint goes when the straight segment
    between its neighbours is free and faster, and the loop still meets every goal (a goal crossed
    mid-segment is visited).  Every stop costs a whole rest-to-rest move, so fewer stops reach
    the goals sooner in a finite trial."""
    pts = list(points)
    inflate = 4 * TOLERANCE

    def free(a: np.ndarray, b: np.ndarray) -> bool:
        return not any(segment_hits(a, b, o.poly, inflate) for o in instance.obstacles)

    def loop_covers(cand: list[np.ndarray], ls: int) -> bool:
        loop = cand[ls:]
        return all(any(segment_hits(a, b, g.poly) for a, b in zip(loop[:-1], loop[1:])) or
                   (len(loop) == 1 and g.poly.contains(loop[0])) for g in instance.goals)

    changed = True
    while changed:
        changed = False
        for i in range(1, len(pts) - 1):
            if i == loop_start:
                continue
            a, b = pts[i - 1], pts[i + 1]
            if segment_time(instance, b - a, speed) >= (segment_time(instance, pts[i] - a, speed)
                                                        + segment_time(instance, b - pts[i], speed)):
                continue
            cand = pts[:i] + pts[i + 1:]
            ls = loop_start - (1 if i < loop_start else 0)
            if free(a, b) and loop_covers(cand, ls):
                pts, loop_start, changed = cand, ls, True
                break
    return pts, loop_start


# -- the plan flown -----------------------------------------------------------------------
def route(instance: ProblemInstance, witness: Witness, speed: float) -> Witness:
    """The witness to fly: for form (7) re-asked in nearest-goal order (shorter tours) with
    tightened goal points; form (8) keeps the oracle's earliest-deadline tour unchanged."""
    if spec_of(instance).form != 7:
        return witness  # its timing is what the oracle proved: fly it as it is
    if len(instance.goals) > 2:
        again = oracle_decide(nearest_goal_order(instance))
        if isinstance(again, Realizable) and verify_witness(instance, again.witness):
            witness = again.witness
    return tighten(instance, witness, speed)


def plan_flight(instance: ProblemInstance, witness: Witness, speed: float, started: float) -> Flight | None:
    """The flight along ``witness`` whose first rows pass the exact check (blended moves, else rest
    to rest), or None.  Form (8): the first lap must meet every deadline counting the time since
    ``started`` (perf_counter s), at ``speed`` or else at full speed."""
    spec = spec_of(instance)
    speeds = (speed, 1.0) if spec.form == 8 and speed < 1.0 else (speed,)
    points = [np.asarray(p, float) for p in witness.waypoints]
    loop_start = witness.loop_start
    if spec.form == 7:
        points, loop_start = simplify(instance, points, loop_start, speed)
    flight = None
    for pace in speeds:
        flight = Flight(instance, instance.Xinit,
                        segment_inputs(instance, points, loop_start, pace, blend=spec.form == 7))
        if not flight.verify(DECISION_VERIFY_ROWS) and spec.form == 7:
            log.info("the blended plan failed the exact check; trying rest to rest")
            flight = Flight(instance, instance.Xinit, segment_inputs(instance, points, loop_start, pace))
            if not flight.verify(DECISION_VERIFY_ROWS):
                return None
        elif flight.broken_at is not None:
            return None
        if spec.form != 8:
            return flight
        elapsed = time.perf_counter() - started + DEADLINE_MARGIN
        if meets_deadlines(instance, spec, flight, points, loop_start, pace, elapsed):
            return flight
        log.info("speed %.2f misses a deadline; trying faster", pace)
    return flight  # the oracle proved the deadlines reachable: fly the fastest plan


def meets_deadlines(instance: ProblemInstance, spec: Spec, flight: Flight, points: list[np.ndarray],
                    loop_start: int, speed: float, decision: float) -> bool:
    """Does the planned prefix and first lap, started at ``decision`` s, meet every deadline
    (exact checker, spec form 8)?"""
    rows = sum(len(blk) for blk, _ in zip(segment_inputs(instance, points, loop_start, speed),
                                           range(max(0, len(points) - 1))))
    flight.extend(rows)
    inputs = np.array(flight.inputs[:rows]).reshape(rows, instance.n)
    states = np.array(flight.states[1:rows + 1]).reshape(rows, instance.n * instance.m)
    times = decision + instance.period * np.arange(1, rows + 1)
    check = check_motion(instance, decision=decision, times=times, inputs=inputs, states=states,
                         realizable=False, spec=spec)
    return all(g.deadline is None or g.deadline_met is True for g in check.goals)

