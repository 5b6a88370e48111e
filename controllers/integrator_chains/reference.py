"""The reference controller: decides realizability by proof, then flies a verified plan.

Decision rule
-------------
The decision is the oracle's (``oracle.decide``), never a guess:

* Unrealizable (a checkable reason) -> declare unrealizable.
* Realizable (a re-checked witness polyline) -> plan the motion, verify its
  first rows with the exact checker, and declare realizable.  If the plan
  cannot be verified, ABSTAIN (below).
* Unknown -> ABSTAIN: send no decision at all and let the trial end by its
  duration.  Under the rules a wrong answer scores below no answer and a
  violation below not trying; without a witness an attempt may violate, and
  without a proof "unrealizable" may be wrong, so no answer is the only choice
  that can never score below no answer.  (On the default configuration the
  oracle is exact, so this only happens off the defaults, e.g. form (8) when
  the oracle cannot tell whether a deadline is reachable.)

Planning
--------
The witness is a polyline in free space: y0, then a closed loop through every
goal.  Each straight segment a -> b is flown rest to rest along the segment:
the input is (b - a)·v(t) with v the m-th derivative of the B-spline profile
(m pieces of width w, w a whole number of periods, so the zero-order hold is
exact; see the oracle's docstring for why the output then never leaves the
segment).  The profile uses the fraction ``speed`` (default 0.9) of U along
the segment's direction, exactly for any H-polytope U containing 0 in its
interior, leaving headroom for corrections.  For form (8) the witness is
already in earliest-deadline order;
for form (7) consecutive moves overlap in time at each waypoint where the cut
corner's bounding box is free, the summed inputs stay in 0.9·U and no goal
visit is lost (``blended``), so the flight does not stop at every waypoint.
For m <= 2 the profile is the time-optimal bang-bang one (it equals the
B-spline's; for m = 3 bang-bang is optional, ``BANG_BANG_3``, off: it saturates
U throughout and leaves no headroom for resynchronisation).  For form (8) the planner
checks the planned first lap
against the deadlines (counting the time already spent deciding) and flies at
full speed if 0.9 would miss one.

Verification before commitment
------------------------------
Rows (state, input) are generated ahead of the state received and checked by
the exact continuous-time checker (``check_motion``: obstacles between
samples, Y, U) in chunks, always before they are applied.  A chunk that fails
sends the controller, when it gets there, into recovery (below) instead.

Resynchronisation
-----------------
Every received state is compared with the planned one.  They are normally
bit-identical (the runner steps the same exact ZOH map with the same inputs).
When they differ (an input arrived late, so the runner applied zero input, or
applied a stale one):

1. the state may lie on the plan already (a rest point, or m = 1 lagging one
   step): continue from that row;
2. otherwise rejoin the plan L steps ahead with the minimum-norm correction
   per axis (deadbeat: the chain is controllable in m steps), trying growing L
   until the corrected inputs are in U and the corrected motion passes the
   exact checker;
3. otherwise brake to rest with a brake the exact checker accepts (a braking
   LP inside a free box around the output, then minimum-norm brakes; if none
   is safe, the least violating one), ask the oracle for a new witness from the rest point and fly that.
"""

from __future__ import annotations

import itertools
import logging
import math
import sys
import time
from dataclasses import replace
from functools import lru_cache
from math import comb
from typing import Iterator

import numpy as np

from fmrc.bus import Bus
from fmrc.domains.integrator_chains.checker import INPUT_OUTSIDE_U, SAFETY_KINDS, check_motion
from fmrc.domains.integrator_chains.client import ChainsClient
from fmrc.domains.integrator_chains.dynamics import Chain, chain_matrices
from fmrc.domains.integrator_chains.instance import ProblemInstance
from fmrc.domains.integrator_chains.oracle import (Answer, Realizable, Unrealizable, Witness, as_box, segment_hits,
                                                   verify_witness)
from fmrc.domains.integrator_chains.oracle import decide as oracle_decide
from fmrc.domains.integrator_chains.polytope import TOLERANCE, Polytope
from fmrc.launch import controller_main
from fmrc.domains.integrator_chains.spec import SPEC_KEY, Spec, spec_of

log = logging.getLogger("fmrc.controller.reference")

SPEED = 0.9  # fraction of U used by the nominal plan; the rest is headroom for corrections
CHUNK = 64  # rows verified by the exact checker at a time
LOOKAHEAD = 1024  # rows planned (and verified) ahead of the state received; the longest correction
DECISION_VERIFY_ROWS = 1024  # rows verified before the decision is sent
MATCH_TOL = 1e-10  # received vs planned state: beyond rounding, a real deviation
SEARCH_BACK = 8  # rows searched backwards for the received state (lag after a dropped input)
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


def _boxes(instance: ProblemInstance):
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
    boxes = _boxes(inst)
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


# -- exact checks of planned rows -------------------------------------------------------
def rows_safe(instance: ProblemInstance, x0: np.ndarray, inputs: np.ndarray, states: np.ndarray) -> bool:
    """Do these rows, flown from ``x0``, stay in Y, miss every obstacle between samples too, and
    keep the input in U?  (The exact checker, with no goal requirements.)"""
    times = instance.period * np.arange(1, len(inputs) + 1)
    check = check_motion(instance, decision=0.0, times=times, inputs=inputs, states=states,
                         realizable=False, spec=Spec(), x0=x0)
    return not any(v.kind in SAFETY_KINDS or v.kind == INPUT_OUTSIDE_U for v in check.violations)


def inputs_in_U(U: Polytope | None, inputs: np.ndarray) -> bool:
    return U is None or bool(np.all(inputs @ U.H.T <= U.K[None, :] + TOLERANCE))


@lru_cache(maxsize=256)
def _deadbeat(m: int, period: float, L: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A^L, C_L, pinv(C_L)) of one axis: the state after L steps is A^L x + C_L v, and
    -pinv(C_L) A^L e is the minimum-norm input sequence cancelling an error e in L steps."""
    A, b = chain_matrices(m, period)
    cols = [b]
    for _ in range(L - 1):
        cols.append(A @ cols[-1])
    C = np.column_stack(cols[::-1])  # column l: effect of input l on the state after L steps
    return np.linalg.matrix_power(A, L), C, np.linalg.pinv(C)


def horizons(m: int, limit: int) -> list[int]:
    """Correction horizons to try, shortest first."""
    out, L = [], m
    while L <= limit:
        out.append(L)
        L *= 2
    return out


# -- the planned flight ----------------------------------------------------------------
class Flight:
    """Planned rows from a start state: ``inputs[k]`` is held from ``states[k]`` to ``states[k+1]``.

    Rows are generated lazily from the segment blocks and verified in chunks;
    ``verified`` rows are safe to apply; ``broken_at`` is the first row of a
    chunk that failed (recovery starts there).
    """

    def __init__(self, instance: ProblemInstance, x0: np.ndarray, blocks: Iterator[np.ndarray],
                 preamble: np.ndarray | None = None):
        self.instance = instance
        self.chain = Chain(instance.n, instance.m, instance.period)
        self.states: list[np.ndarray] = [np.asarray(x0, float).copy()]
        self.inputs: list[np.ndarray] = []
        self.verified = 0
        self.broken_at: int | None = None
        self._blocks = blocks
        self._queue: list[np.ndarray] = list(preamble) if preamble is not None else []
        self._qpos = 0

    def extend(self, rows: int) -> None:
        """Make at least ``rows`` rows exist."""
        while len(self.inputs) < rows:
            if self._qpos >= len(self._queue):
                self._queue, self._qpos = list(next(self._blocks)), 0
            u = self._queue[self._qpos]
            self._qpos += 1
            self.inputs.append(u)
            self.states.append(self.chain.step(self.states[-1], u))

    def verify(self, rows: int, max_chunks: int | None = None) -> bool:
        """Verify rows up to ``rows`` (bounded work: ``max_chunks``); False once a chunk failed."""
        done = 0
        while self.broken_at is None and self.verified < rows and (max_chunks is None or done < max_chunks):
            a = self.verified
            b = a + CHUNK
            self.extend(b)
            if rows_safe(self.instance, self.states[a], np.array(self.inputs[a:b]), np.array(self.states[a + 1:b + 1])):
                self.verified = b
            else:
                self.broken_at = a
                log.error("planned rows %d..%d failed the exact check; recovery will start there", a, b)
            done += 1
        return self.broken_at is None

    def matches(self, x: np.ndarray, k: int) -> bool:
        ref = self.states[k]
        return bool(np.max(np.abs(x - ref)) <= MATCH_TOL * (1.0 + float(np.max(np.abs(ref)))))

    def find(self, x: np.ndarray, k: int) -> int | None:
        """A row near ``k`` whose planned state is ``x`` (the plan paused, e.g. at a rest point)."""
        for j in range(k, max(-1, k - SEARCH_BACK - 1), -1):
            if j < len(self.states) and self.matches(x, j):
                return j
        return None

    def rejoin(self, x: np.ndarray, k: int) -> bool:
        """Rewrite rows k..k+L-1 so that, from ``x``, the motion is back on the plan at k+L."""
        inst = self.instance
        n, m, h = inst.n, inst.m, inst.period
        limit = max(LOOKAHEAD, 4 * m)
        self.extend(k + limit)
        E = (np.asarray(x, float) - self.states[k]).reshape(m, n)
        for L in horizons(m, limit):
            AL, _, P = _deadbeat(m, h, L)
            new_u = np.array(self.inputs[k:k + L]) - P @ (AL @ E)
            if not inputs_in_U(inst.U, new_u):
                continue
            new_x = [np.asarray(x, float)]
            for u in new_u:
                new_x.append(self.chain.step(new_x[-1], u))
            if not rows_safe(inst, new_x[0], new_u, np.array(new_x[1:])):
                continue
            self.inputs[k:k + L] = list(new_u)
            self.states[k:k + L] = new_x[:L]  # states[k+L] keeps the plan's value (equal up to rounding)
            self.verified = max(self.verified, k + L)
            return True
        return False


def free_box(instance: ProblemInstance, y: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """A box containing ``y``, inside Y, missing every (box) obstacle: Y cut, obstacle by obstacle,
    on the side that separates ``y`` from it by the widest margin.  None: not a box instance
    or ``y`` is not free."""
    boxes = _boxes(instance)
    if boxes is None:
        return None
    Y, obs, _ = boxes
    n = instance.n
    lo, hi = (np.full(n, -np.inf), np.full(n, np.inf)) if Y is None else (Y[0].copy(), Y[1].copy())
    margin = 8 * TOLERANCE
    for olo, ohi in obs:
        gaps = np.r_[olo - y, y - ohi]  # > 0: y below the obstacle on axis j / above it
        i = int(np.argmax(gaps))
        if gaps[i] <= margin:
            return None
        if i < n:
            hi[i] = min(hi[i], olo[i] - margin)
        else:
            lo[i - n] = max(lo[i - n], ohi[i - n] + margin)
    return lo, hi


def brake_in_box(instance: ProblemInstance, x: np.ndarray, max_rows: int = 4096,
                 shrink: float = 0.0) -> np.ndarray | None:
    """Inputs bringing every derivative to zero with each axis's samples kept in ``free_box`` and
    the input in U's box (a linear programme per axis, shortest horizon first), or None."""
    from scipy.optimize import linprog

    n, m, h = instance.n, instance.m, instance.period
    U = None if instance.U is None else as_box(instance.U)
    box = free_box(instance, np.asarray(x[:n], float))
    if box is None or (instance.U is not None and U is None):
        return None
    box = (box[0] + shrink, box[1] - shrink)  # room for the motion between samples
    if np.any(box[0] > x[:n]) or np.any(box[1] < x[:n]):
        return None
    X = np.asarray(x, float).reshape(m, n)
    A, b = chain_matrices(m, h)
    for L in horizons(m, max_rows):
        # effect of input l on the state after k steps: A^(k-1-l) b for l < k
        powers = [np.eye(m)]
        for _ in range(L):
            powers.append(A @ powers[-1])
        G = np.zeros((L, m, L))  # state after k+1 steps = powers[k+1] X + G[k] u
        for k in range(L):
            for l in range(k + 1):
                G[k, :, l] = powers[k - l] @ b
        out = np.zeros((L, n))
        ok = True
        for j in range(n):
            free = powers[L] @ X[:, j]
            pos0 = np.array([(powers[k + 1] @ X[:, j])[0] for k in range(L)])
            A_ub = np.r_[G[:, 0, :], -G[:, 0, :]]
            b_ub = np.r_[box[1][j] - pos0, pos0 - box[0][j]]
            finite = np.isfinite(b_ub)
            bounds = (None, None) if U is None else (float(U[0][j]), float(U[1][j]))
            res = linprog(np.zeros(L), A_ub=A_ub[finite], b_ub=b_ub[finite], A_eq=G[-1, 1:, :],
                          b_eq=-free[1:], bounds=[bounds] * L, method="highs")
            if res.status != 0:
                ok = False
                break
            out[:, j] = res.x if U is None else np.clip(res.x, U[0][j], U[1][j])
        if ok:
            return out
    return None


def brake(instance: ProblemInstance, x: np.ndarray) -> np.ndarray | None:
    """Inputs bringing every derivative to zero that pass the exact check: the braking LP inside a
    free box (``brake_in_box``), then minimum-norm brakes, shortest horizon first.  If none is
    safe, the candidate within U whose motion leaves the free set least (it is the best left);
    None if none fits U."""
    n, m, h = instance.n, instance.m, instance.period
    X = np.asarray(x, float).reshape(m, n)
    if m == 1:
        return np.zeros((0, n))
    chain = Chain(n, m, h)

    def flown(u: np.ndarray) -> np.ndarray:
        states = [np.asarray(x, float)]
        for row in u:
            states.append(chain.step(states[-1], row))
        return np.array(states[1:])

    candidates = []
    umax = 1.0 if instance.U is None or as_box(instance.U) is None else float(np.max(np.abs(as_box(instance.U))))
    reach = sum(float(np.max(np.abs(X[k]))) * h**k / math.factorial(k) for k in range(1, m)) + umax * h**m / math.factorial(m)
    for shrink in (0.0, reach, 4 * reach):
        lp = brake_in_box(instance, x, shrink=shrink)
        if lp is not None:
            candidates.append(lp)
    for L in horizons(m, 4096):
        AL, C, _ = _deadbeat(m, h, L)
        # only the derivative rows (1..m-1) must vanish: minimum norm over those rows of C_L
        Pd = np.linalg.pinv(C[1:])
        candidates.append(-Pd @ (AL @ X)[1:])
    best, best_depth = None, math.inf
    for u in candidates:
        if not inputs_in_U(instance.U, u):
            continue
        states = flown(u)
        depth = violation_depth(instance, x, u, states)
        if depth == 0.0:
            return u
        if depth < best_depth:
            best, best_depth = u, depth
    return best


def violation_depth(instance: ProblemInstance, x0: np.ndarray, inputs: np.ndarray, states: np.ndarray) -> float:
    """0 when the rows pass ``rows_safe``; otherwise the summed depth of their safety violations."""
    if not len(inputs):
        return 0.0
    times = instance.period * np.arange(1, len(inputs) + 1)
    check = check_motion(instance, decision=0.0, times=times, inputs=inputs, states=states,
                         realizable=False, spec=Spec(), x0=x0)
    bad = [v for v in check.violations if v.kind in SAFETY_KINDS or v.kind == INPUT_OUTSIDE_U]
    return sum(abs(float(v.value or 0.0)) + 1e-12 for v in bad)


# -- the policy ---------------------------------------------------------------------------
class ReferencePolicy:
    """``decide(instance) -> True | False | None`` (None: abstain), then ``act(x) -> u``."""

    def __init__(self, speed: float = SPEED):
        self.speed = speed
        self.instance: ProblemInstance | None = None
        self.answer: Answer | None = None
        self.flight: Flight | None = None
        self.k = 0
        self.resyncs = {"found": 0, "rejoined": 0, "recovered": 0}

    # decision ------------------------------------------------------------------------
    def decide(self, instance: ProblemInstance) -> bool | None:
        started = time.perf_counter()
        self.instance, self.k, self.flight = instance, 0, None
        self.resyncs = {"found": 0, "rejoined": 0, "recovered": 0}
        self.answer = answer = oracle_decide(instance)
        if isinstance(answer, Unrealizable):
            log.info("declaring unrealizable: %s (%s)", answer.reason.kind, answer.reason.detail)
            return False
        if not isinstance(answer, Realizable):
            log.info("abstaining: the oracle cannot tell (%s)", answer.why)
            return None
        self.flight = self._plan(instance, self._route(instance, answer.witness), started)
        if self.flight is None:
            log.warning("abstaining: realizable, but no plan passed the exact check")
            return None
        log.info("declaring realizable (%s), %d waypoints", answer.method, len(answer.witness.waypoints))
        return True

    def _route(self, instance: ProblemInstance, witness: Witness) -> Witness:
        """The witness to fly: for form (7) re-asked in nearest-goal order (shorter tours) with
        tightened goal points; form (8) keeps the oracle's earliest-deadline tour unchanged."""
        if spec_of(instance).form != 7:
            return witness  # its timing is what the oracle proved: fly it as it is
        if len(instance.goals) > 2:
            again = oracle_decide(nearest_goal_order(instance))
            if isinstance(again, Realizable) and verify_witness(instance, again.witness):
                witness = again.witness
        return tighten(instance, witness, self.speed)

    def _plan(self, instance: ProblemInstance, witness: Witness, started: float) -> Flight | None:
        spec = spec_of(instance)
        speeds = (self.speed, 1.0) if spec.form == 8 and self.speed < 1.0 else (self.speed,)
        points = [np.asarray(p, float) for p in witness.waypoints]
        loop_start = witness.loop_start
        if spec.form == 7:
            points, loop_start = simplify(instance, points, loop_start, self.speed)
        flight = None
        for speed in speeds:
            flight = Flight(instance, instance.Xinit,
                            segment_inputs(instance, points, loop_start, speed, blend=spec.form == 7))
            if not flight.verify(DECISION_VERIFY_ROWS) and spec.form == 7:
                log.info("the blended plan failed the exact check; trying rest to rest")
                flight = Flight(instance, instance.Xinit, segment_inputs(instance, points, loop_start, speed))
                if not flight.verify(DECISION_VERIFY_ROWS):
                    return None
            elif flight.broken_at is not None:
                return None
            if spec.form != 8:
                return flight
            elapsed = time.perf_counter() - started + DEADLINE_MARGIN
            if meets_deadlines(instance, spec, flight, points, loop_start, speed, elapsed):
                return flight
            log.info("speed %.2f misses a deadline; trying faster", speed)
        return flight  # the oracle proved the deadlines reachable: fly the fastest plan

    # inputs ----------------------------------------------------------------------------
    def act(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, float)
        flight = self.flight
        if flight is None:
            return np.zeros(self.instance.n)
        k = self.k
        flight.extend(k + 1)
        if not flight.matches(x, k):
            k = self._resync(x, k)
            flight = self.flight
        if flight.broken_at is not None and k >= flight.broken_at:
            k = self._recover(x)
            flight = self.flight
        if flight.verified <= k:  # never apply an unverified row
            flight.verify(k + 1)
            if flight.broken_at is not None and k >= flight.broken_at:
                k = self._recover(x)
                flight = self.flight
        u = flight.inputs[k]
        self.k = k + 1
        flight.extend(self.k + LOOKAHEAD)
        flight.verify(self.k + LOOKAHEAD, max_chunks=1)
        return u

    def _resync(self, x: np.ndarray, k: int) -> int:
        flight = self.flight
        j = flight.find(x, k)
        if j is not None:
            self.resyncs["found"] += 1
            return j
        if flight.rejoin(x, k):
            self.resyncs["rejoined"] += 1
            return k
        return self._recover(x)

    def _recover(self, x: np.ndarray) -> int:
        """Brake to rest, then fly a new witness from the rest point (or hold there)."""
        inst = self.instance
        self.resyncs["recovered"] += 1
        n, m = inst.n, inst.m
        u = brake(inst, x)
        if u is None:
            log.error("recovery: no braking sequence within U; holding zero input")
            u = np.zeros((0, n))
        chain = Chain(n, m, inst.period)
        rest = np.asarray(x, float)
        for row in u:
            rest = chain.step(rest, row)
        at_rest = np.zeros(n * m)
        at_rest[:n] = rest[:n]
        extra = {k: v for k, v in inst.extra.items() if k != SPEC_KEY}
        answer = oracle_decide(replace(inst, Xinit=at_rest, extra=extra))
        if isinstance(answer, Realizable):
            w = answer.witness
            blocks = segment_inputs(inst, [np.asarray(p, float) for p in w.waypoints], w.loop_start, self.speed,
                                    blend=spec_of(inst).form == 7)
            log.warning("recovery: braking in %d steps, new witness from %s", len(u), rest[:n].tolist())
        else:
            blocks = itertools.repeat(np.zeros((CHUNK, n)))
            log.error("recovery: no witness from the rest point; holding")
        self.flight = Flight(inst, x, blocks, preamble=u)
        self.flight.verify(len(u) + CHUNK)
        if self.flight.broken_at == 0:  # nothing safe to do from here: apply the least violent brake
            self.flight.broken_at, self.flight.verified = None, max(len(u), 1)
        return 0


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


# -- in-process simulation with the runner's semantics ---------------------------------------
def simulate(instance: ProblemInstance, policy: ReferencePolicy, steps: int, decision_time: float = 0.0,
             late: frozenset[int] | set[int] = frozenset(),
             first: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fly ``policy`` (already decided True) on the exact dynamics as the runner does.

    The decision input (the answer to Xinit) is held over the first period; then
    the answer to each state is held over the next period.  The answer to state
    k in ``late`` misses its period: zero input is applied, and the late input
    stays pending for the period after unless the next answer replaces it
    (a real-time runner holds the latest input received).
    ``first``: the decision input if the caller already asked for it (to time it with the decision).
    Returns (times s after the trial start, inputs applied, states), one row per step.
    """
    chain = Chain(instance.n, instance.m, instance.period)
    x = instance.Xinit.copy()
    answer = policy.act(x.copy()) if first is None else first  # the decision: never late
    carry: np.ndarray | None = None  # a late answer waiting in the runner's input slot
    times, inputs, states = [], [], []
    for j in range(steps):  # step j+1 holds the answer to state j
        if j in late and j > 0:
            applied = carry if carry is not None else np.zeros(instance.n)
            carry = answer
        else:
            applied, carry = answer, None
        x = chain.step(x, applied)
        times.append(decision_time + (j + 1) * instance.period)
        inputs.append(applied)
        states.append(x)
        answer = policy.act(x.copy())
    return np.array(times), np.array(inputs).reshape(steps, instance.n), np.array(states).reshape(steps, -1)


# -- the process -------------------------------------------------------------------------------
class AbstainingClient(ChainsClient):
    """ChainsClient whose policy may abstain (decide -> None): no decision is sent; the trial runs
    out its duration.  The client's own empty input goes out only after the runner's empty state,
    when the runner ignores answers to the trial that just ended."""

    def __init__(self, bus: Bus, policy: ReferencePolicy, **kwargs):
        super().__init__(bus, _AbstainGate(policy, self), **kwargs)


class _AbstainGate:
    def __init__(self, policy: ReferencePolicy, client: ChainsClient):
        self.policy, self.client = policy, client

    def decide(self, instance: ProblemInstance) -> bool:
        verdict = self.policy.decide(instance)
        if verdict is None:
            self.client._trial_over.wait()  # noqa: SLF001  (the client's end-of-trial signal)
            return False
        return verdict

    def act(self, x: np.ndarray) -> np.ndarray:
        return self.policy.act(x)


def main(argv: list[str] | None = None) -> int:
    def add_args(p) -> None:
        p.add_argument("--speed", type=float, default=SPEED, help="fraction of U used by the nominal plan (0, 1]")

    def play(bus: Bus, args) -> int:
        if not 0 < args.speed <= 1:
            raise SystemExit("--speed must be in (0, 1]")
        oracle_decide(ProblemInstance.from_json(_WARMUP))  # imports and first-call costs before trial 1
        return AbstainingClient(bus, ReferencePolicy(args.speed)).run(args.trials)

    return controller_main("controller", play, description=__doc__.splitlines()[0], argv=argv, add_args=add_args)


_WARMUP = {"version": 0, "Xinit": [0.0, 0.0], "period": 0.05,
           "goals": [{"label": "goal_0", "H": [[-1.0], [1.0]], "K": [-1.0, 2.0]}],
           "obstacles": [{"label": "obstacle_0", "H": [[-1.0], [1.0]], "K": [-3.0, 4.0]}],
           "Y": {"H": [[-1.0], [1.0]], "K": [10.0, 10.0]}, "U": {"H": [[-1.0], [1.0]], "K": [1.0, 1.0]}}

if __name__ == "__main__":
    sys.exit(main())
