"""Exact continuous-time checking of one integrator-chains trial.

Why exact: under a zero-order hold the output between two samples is a known
polynomial of degree m in time (``Chain.output_polynomial``), so "did y enter
obstacle_k between samples?" has an exact answer.  A sampled check (the
reference's) misses a fast pass through a thin obstacle or a grazed corner.

How: every step becomes a polynomial y(τ) = Σ_d a_d τ^d on τ ∈ [0, 1] (τ maps
affinely onto the step's stamps).  For a polytope {H y ≤ K} each face gives a
scalar polynomial g_f(τ) = h_f·y(τ) − k_f; the set where the output is in the
(closed) polytope is the intersection over faces of {g_f ≤ tol}, with unit rows
(``Polytope.Hn``), so ``tol`` is a distance in output units whatever the scale of
the rows as written.  Most steps are
decided without root finding by the Bernstein bounds of g_f on [0, 1] (the
polynomial lies between its smallest and largest Bernstein coefficient); only
steps where a face may change sign get the exact treatment: real roots of
g_f − tol, then the sign on each piece and at each root.  Regions are closed, as
in the rules and the labeler: a touch within ``tol`` counts as inside.

Trial layout (results-file rows ``[sec, nsec, u_1..u_n, x_1..x_nm]``): from the
trial start to the decision the output sits at Xinit; step k runs from the
previous stamp (the decision for k = 0) to its own stamp, starting at the
previous recorded state (Xinit for k = 0) with input u_k held for one period.
Each step starts at its RECORDED state, so a runner whose recorded state is not
the exact ZOH successor (the reference integrates with forward Euler) is still
checked along what it recorded; the largest gap to the ZOH successor is
reported as ``max_state_mismatch``.  Times in reports are seconds after the
trial start (for a restarted trial: after the first start of its instance).
With process noise the rows record u + ξ (what drove the plant) and the record's
``process_noise`` rows give ξ: the motion is the rows', U bounds the commanded u = row − ξ.

Results files are not trusted.  A trial is invalid (``TrialCheck.valid`` false;
the scorer's category ``invalid``) when it holds an integrity violation:

* ``malformed_trajectory``: a row that is not ``[sec, nsec, u (n), x (nm)]`` of
  finite numbers, a decided trial without a usable ``start_time``, or a
  ``realizable`` that is not a boolean.  The row is left out and the check
  goes on with the next one.
* ``time_not_increasing``: a row stamped at or before the previous row (or the
  decision), or a decision before the start.  The row is checked as a step of
  zero duration at the previous stamp, so what it records (a collision, say)
  is still seen.
* ``state_not_successor``: a recorded state that is neither the exact ZOH
  successor (fmrc's runner) nor the forward-Euler successor (the 2016
  reference's) of the previous recorded state under the recorded input,
  within ``STATE_ATOL + STATE_RTOL·s`` per component, s being the sum of the
  magnitudes of the terms of the prediction (room for files written with 6
  significant digits, as the reference's are).  A state can therefore never
  jump across an obstacle thicker than that slack.

Goal cycles (criterion 5 of section 6.4): cycle 0 starts at the trial start and
ends when every goal has been visited (occupied at the start counts); each later
cycle ends when every goal has been ENTERED again strictly after the previous
cycle ended.  Entries, not mere presence, make cycles advance, so sitting in
the intersection of all goals is one cycle, not infinitely many.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from math import comb, factorial
from typing import Any

import msgspec
import numpy as np

from ...results import Trajectory
from .instance import ProblemInstance
from .polytope import TOLERANCE, Polytope
from .spec import Spec, spec_of

# violation kinds
START_IN_OBSTACLE = "start_in_obstacle"
START_OUTSIDE_Y = "start_outside_Y"
OBSTACLE = "obstacle_entry"
OUTSIDE_Y = "outside_Y"
INPUT_OUTSIDE_U = "input_outside_U"
DEADLINE = "deadline_missed"
GOAL_NEVER_REACHED = "goal_never_reached"
MALFORMED = "malformed_trajectory"
TIME_ORDER = "time_not_increasing"
NOT_SUCCESSOR = "state_not_successor"
SAFETY_KINDS = frozenset({START_IN_OBSTACLE, START_OUTSIDE_Y, OBSTACLE, OUTSIDE_Y})
INTEGRITY_KINDS = frozenset({MALFORMED, TIME_ORDER, NOT_SUCCESSOR})

# a recorded state may differ from its predicted successor by this much (see the docstring)
STATE_ATOL = 1e-9
STATE_RTOL = 1e-5

_MERGE_GAP = 1e-12  # seconds: intervals closer than this are one (abutting steps)


class Violation(msgspec.Struct, frozen=True, omit_defaults=True):
    """One violation: ``time``/``end`` in s after the trial start.

    ``value`` by kind: obstacle_entry / start_in_obstacle: largest penetration
    depth found (distance inside the nearest face, sampled on the exact
    interval, so a lower bound); outside_Y / start_outside_Y: largest distance
    outside Y (same); input_outside_U: largest distance of u outside a face of U over the
    merged run of steps; deadline_missed: lateness of the first visit (None:
    not reached); goal_never_reached: None; malformed_trajectory /
    time_not_increasing: index of the first offending row (None: a trial field);
    state_not_successor: largest gap to the nearer predicted successor.
    ``count``: steps merged (inputs) or offending rows (integrity kinds).
    """

    kind: str
    time: float
    region: str | None = None
    value: float | None = None
    end: float | None = None
    count: int = 1  # steps merged into this record (inputs) or 1

    def to_json(self, start_ns: int = 0) -> dict:
        out: dict[str, Any] = {"kind": self.kind, "time": _pair(start_ns, self.time)}
        if self.region is not None:
            out["region"] = self.region
        if self.value is not None:
            out["value"] = self.value
        if self.end is not None:
            out["end"] = _pair(start_ns, self.end)
        if self.count != 1:
            out["count"] = self.count
        return out


class GoalVisits(msgspec.Struct, frozen=True):
    label: str
    visits: list[tuple[float, float]]  # closed [entry, exit] intervals, s after the start
    first_visit: float | None
    deadline: float | None = None  # form 8: latest first-visit time, s after the start
    deadline_met: bool | None = None  # None: no deadline, or not yet decided at the horizon


class CycleStats(msgspec.Struct, frozen=True):
    count: int
    ends: list[float]  # completion time of each cycle
    shortest: float | None
    longest: float | None


class TrialCheck(msgspec.Struct):
    index: int | None
    n: int
    m: int
    form: int
    answered: bool  # the controller gave a decision
    realizable: bool | None  # what it declared
    decision_time: float | None  # s after the start
    horizon: float  # end of what was checked, s after the start
    rows: int
    satisfied: bool  # the finite prefix satisfies the spec
    safe: bool  # no obstacle, Y or start violation
    violations: list[Violation]
    goals: list[GoalVisits]
    cycles: CycleStats
    max_state_mismatch: float = 0.0
    start_ns: int = 0

    @property
    def goals_visited(self) -> list[str]:
        return [g.label for g in self.goals if g.first_visit is not None]

    @property
    def goals_missed(self) -> list[str]:
        return [g.label for g in self.goals if g.first_visit is None]

    def kinds(self) -> set[str]:
        return {v.kind for v in self.violations}

    @property
    def valid(self) -> bool:
        """No integrity violation: the record is one the dynamics could have produced."""
        return not any(v.kind in INTEGRITY_KINDS for v in self.violations)

    def violations_json(self) -> list[dict]:
        return [v.to_json(self.start_ns) for v in self.violations]


# -- the output as a piecewise polynomial ----------------------------------
_BERNSTEIN: dict[int, np.ndarray] = {}


def _bernstein_matrix(d: int) -> np.ndarray:
    """M with b = M a: monomial coefficients on [0, 1] to Bernstein coefficients."""
    if d not in _BERNSTEIN:
        M = np.zeros((d + 1, d + 1))
        for i in range(d + 1):
            for k in range(i + 1):
                M[i, k] = comb(i, k) / comb(d, k)
        _BERNSTEIN[d] = M
    return _BERNSTEIN[d]


@dataclass
class Motion:
    """The output over [T0[s], T1[s]] as y = Σ_d A[s, d] τ^d, τ ∈ [0, 1].

    Segment 0 may be the hold at Xinit before the decision.
    """

    T0: np.ndarray  # (S,)
    T1: np.ndarray  # (S,)
    A: np.ndarray  # (S, D+1, n)

    @classmethod
    def build(cls, instance: ProblemInstance, decision: float | None, times: np.ndarray,
              inputs: np.ndarray, states: np.ndarray, hold_until: float | None = None,
              x0: np.ndarray | None = None) -> Motion:
        """From a trial: hold at ``x0`` (default Xinit) on [0, decision], then one segment per row.

        ``hold_until`` is the end of the hold when there is no decision.
        """
        n, m = instance.n, instance.m
        x0 = instance.Xinit if x0 is None else np.asarray(x0, float)
        D = m
        hold_end = decision if decision is not None else (hold_until or 0.0)
        N = len(times)
        A = np.zeros((N + 1, D + 1, n))
        A[0, 0] = x0[:n]
        T0 = np.empty(N + 1)
        T1 = np.empty(N + 1)
        T0[0], T1[0] = 0.0, max(hold_end, 0.0)
        if N:
            h = instance.period
            prev = np.vstack([x0[None, :], states[:-1]]).reshape(N, m, n)
            fact = np.array([factorial(k) for k in range(m + 1)], dtype=float)
            hp = h ** np.arange(m + 1)
            A[1:, :m] = prev * (hp[:m] / fact[:m])[None, :, None]
            A[1:, m] = inputs * (hp[m] / fact[m])
            T0[1:] = np.concatenate([[hold_end], times[:-1]])
            T1[1:] = times
        return cls(T0, T1, A)

    def output_at(self, t: np.ndarray) -> np.ndarray:
        """y at times ``t`` (s after start); a time shared by two segments takes the later one."""
        t = np.atleast_1d(np.asarray(t, float))
        s = np.searchsorted(self.T1, t, side="left")
        s = np.clip(s, 0, len(self.T0) - 1)
        # prefer the segment that starts at t (later one) when t is a shared boundary
        later = np.minimum(s + 1, len(self.T0) - 1)
        s = np.where((self.T0[later] <= t) & (later != s) & (self.T1[s] <= t), later, s)
        span = self.T1[s] - self.T0[s]
        tau = np.where(span > 0, (t - self.T0[s]) / np.where(span > 0, span, 1.0), 0.0)
        tau = np.clip(tau, 0.0, 1.0)
        powers = tau[:, None] ** np.arange(self.A.shape[1])[None, :]
        return np.einsum("sd,sdn->sn", powers, self.A[s])

    # -- sets in time -------------------------------------------------------
    def pieces_inside(self, poly: Polytope, tol: float = TOLERANCE) -> list[tuple[int, float, float]]:
        """(segment, τa, τb) closed pieces where the output is in ``poly``, exactly."""
        G = self.A @ poly.Hn.T  # (S, D+1, F): coefficients of h_f·y(τ), unit rows
        G[:, 0, :] -= poly.Kn[None, :]
        B = _bernstein_matrix(G.shape[1] - 1) @ G
        face_in = B.max(axis=1) <= tol  # face holds on the whole step
        face_out = B.min(axis=1) > tol  # face fails on the whole step
        never = face_out.any(axis=1)
        always = face_in.all(axis=1)
        out: list[tuple[int, float, float]] = [(int(s), 0.0, 1.0) for s in np.flatnonzero(always & ~never)]
        for s in np.flatnonzero(~always & ~never):
            acc = [(0.0, 1.0)]
            for f in np.flatnonzero(~face_in[s]):
                acc = _intersect(acc, _le_set(G[s, :, f], tol))
                if not acc:
                    break
            out.extend((int(s), a, b) for a, b in acc)
        out.sort()
        return out

    def to_time(self, pieces: Sequence[tuple[int, float, float]]) -> list[tuple[float, float]]:
        """Pieces mapped to seconds and merged where they abut."""
        spans = [(float(self.T0[s] + a * (self.T1[s] - self.T0[s])), float(self.T0[s] + b * (self.T1[s] - self.T0[s])))
                 for s, a, b in pieces]
        return _merge(spans)

    def intervals_inside(self, poly: Polytope, tol: float = TOLERANCE) -> list[tuple[float, float]]:
        return self.to_time(self.pieces_inside(poly, tol))

    def extreme_on(self, pieces: Sequence[tuple[int, float, float]], poly: Polytope,
                   inside: bool) -> list[tuple[float, float, float]]:
        """Per merged interval of ``pieces``: (start, end, depth) with depth = max over sampled
        points of the distance inside (``inside``) or outside the polytope."""
        if not pieces:
            return []
        P = np.asarray(pieces, dtype=float)
        seg = P[:, 0].astype(int)
        tau = P[:, 1:2] + (P[:, 2:3] - P[:, 1:2]) * np.linspace(0.0, 1.0, 9)[None, :]  # (P, 9)
        powers = tau[:, :, None] ** np.arange(self.A.shape[1])[None, None, :]  # (P, 9, D+1)
        y = np.einsum("pkd,pdn->pkn", powers, self.A[seg])
        slack = poly.Kn[None, None, :] - y @ poly.Hn.T  # (P, 9, F): distances to the faces
        depth = slack.min(axis=2).max(axis=1) if inside else (-slack).max(axis=2).max(axis=1)
        span = self.T1[seg] - self.T0[seg]
        t0 = self.T0[seg] + P[:, 1] * span
        t1 = self.T0[seg] + P[:, 2] * span
        order = np.argsort(t0, kind="stable")
        t0, t1, depth = t0[order], t1[order], np.maximum(depth[order], 0.0)
        reach = np.maximum.accumulate(t1)
        new_group = np.concatenate([[True], t0[1:] > reach[:-1] + _MERGE_GAP])
        gid = np.cumsum(new_group) - 1
        G = int(gid[-1]) + 1
        g_start = t0[new_group]
        g_end = np.full(G, -np.inf)
        np.maximum.at(g_end, gid, t1)
        g_depth = np.zeros(G)
        np.maximum.at(g_depth, gid, depth)
        return [(float(a), float(b), float(d)) for a, b, d in zip(g_start, g_end, g_depth)]

    def complement(self, pieces: Sequence[tuple[int, float, float]]) -> list[tuple[int, float, float]]:
        """Pieces of [0, 1] per segment NOT covered by ``pieces`` (open sets, given by closure)."""
        by_seg: dict[int, list[tuple[float, float]]] = {}
        for s, a, b in pieces:
            by_seg.setdefault(s, []).append((a, b))
        out = []
        for s in range(len(self.T0)):
            cur = 0.0
            for a, b in sorted(by_seg.get(s, [])):
                if a > cur:
                    out.append((s, cur, a))
                cur = max(cur, b)
            if cur < 1.0:
                out.append((s, cur, 1.0))
        return out


def _le_set(coef: np.ndarray, tol: float) -> list[tuple[float, float]]:
    """Closed intervals of [0, 1] where Σ coef_d τ^d ≤ tol, from the real roots."""
    p = np.array(coef, dtype=float)
    p[0] -= tol
    scale = float(np.max(np.abs(p)))
    if scale == 0.0:
        return [(0.0, 1.0)]
    deg = int(np.flatnonzero(np.abs(p) > 1e-14 * scale)[-1])
    if deg == 0:
        return [(0.0, 1.0)] if p[0] <= 0 else []
    p = p[: deg + 1]
    roots = np.polynomial.polynomial.polyroots(p)
    near_real = np.abs(roots.imag) <= 1e-7 * (1.0 + np.abs(roots))
    r = roots.real[near_real]
    r = r[(r > 0.0) & (r < 1.0)]
    pts = np.unique(np.concatenate([[0.0], r, [1.0]]))
    val = np.polynomial.polynomial.polyval(pts, p)
    mid = np.polynomial.polynomial.polyval((pts[:-1] + pts[1:]) / 2, p)
    eps = 1e-12 * scale
    spans: list[tuple[float, float]] = []
    for i in range(len(pts) - 1):
        if mid[i] <= 0:
            spans.append((pts[i], pts[i + 1]))
    for i, v in enumerate(val):
        if v <= eps:
            spans.append((pts[i], pts[i]))
    return _merge_unit(spans)


def _merge_unit(spans: list[tuple[float, float]]) -> list[tuple[float, float]]:
    spans.sort()
    out: list[tuple[float, float]] = []
    for a, b in spans:
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return [(float(a), float(b)) for a, b in out]


def _intersect(x: list[tuple[float, float]], y: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out, i, j = [], 0, 0
    while i < len(x) and j < len(y):
        a, b = max(x[i][0], y[j][0]), min(x[i][1], y[j][1])
        if a <= b:
            out.append((a, b))
        if x[i][1] < y[j][1]:
            i += 1
        else:
            j += 1
    return out


def _merge(spans: list[tuple[float, float]]) -> list[tuple[float, float]]:
    spans = sorted(spans)
    out: list[tuple[float, float]] = []
    for a, b in spans:
        if out and a <= out[-1][1] + _MERGE_GAP:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((float(a), float(b)))
    return out


# -- cycles -------------------------------------------------------------------
def goal_cycles(visits: Sequence[Sequence[tuple[float, float]]]) -> CycleStats:
    """Complete cycles through every goal (see the module docstring for the rule)."""
    if not visits or any(not v for v in visits):
        return CycleStats(0, [], None, None)
    entries = [np.array([a for a, _ in v]) for v in visits]
    ends: list[float] = []
    c = 0.0
    first = True
    while True:
        nxt = []
        for e in entries:
            idx = np.searchsorted(e, c, side="left" if first else "right")
            if idx >= e.size:
                break
            nxt.append(float(e[idx]))
        else:
            c = max(nxt)
            ends.append(c)
            first = False
            continue
        break
    durations = np.diff(np.concatenate([[0.0], ends])) if ends else np.array([])
    return CycleStats(len(ends), ends,
                      float(durations.min()) if ends else None, float(durations.max()) if ends else None)


# -- checking -------------------------------------------------------------------
def check_motion(instance: ProblemInstance, *, decision: float | None, times: np.ndarray,
                 inputs: np.ndarray, states: np.ndarray, realizable: bool | None = True,
                 spec: Spec | None = None, horizon: float | None = None, index: int | None = None,
                 start_ns: int = 0, tol: float = TOLERANCE,
                 extra_violations: Sequence[Violation] = (), x0: np.ndarray | None = None,
                 commanded: np.ndarray | None = None) -> TrialCheck:
    """Check a motion given as arrays: ``times`` (N,) s after the start, ``inputs`` (N, n),
    ``states`` (N, nm) as in results rows.  ``horizon`` (default: last stamp, or the
    decision) bounds the hold when there is no decision.  ``commanded`` (N, n): the controller's
    inputs when ``inputs`` is what drove the plant, u + ξ (process noise): U bounds the commanded
    input, the motion is the plant's."""
    n, m = instance.n, instance.m
    spec = spec or spec_of(instance)
    times = np.asarray(times, float).reshape(-1)
    inputs = np.asarray(inputs, float).reshape(len(times), n)
    states = np.asarray(states, float).reshape(len(times), n * m)
    if horizon is None:
        horizon = float(times[-1]) if len(times) else (decision or 0.0)
    motion = Motion.build(instance, decision, times, inputs, states, hold_until=horizon, x0=x0)
    x_start = instance.Xinit if x0 is None else np.asarray(x0, float)
    violations: list[Violation] = list(extra_violations)

    # obstacles (closed): every maximal interval inside one is a violation
    for obs in instance.obstacles:
        pieces = motion.pieces_inside(obs.poly, tol)
        for a, b, depth in motion.extreme_on(pieces, obs.poly, inside=True):
            kind = START_IN_OBSTACLE if a <= 0.0 and obs.poly.contains(x_start[:n], tol) else OBSTACLE
            violations.append(Violation(kind, a, obs.label, depth, b))

    # Y (closed): the complement of the inside pieces, with its distance outside
    if instance.Y is not None:
        inside = motion.pieces_inside(instance.Y, tol)
        outside = [p for p in motion.complement(inside) if p[2] > p[1]]
        for a, b, excess in motion.extreme_on(outside, instance.Y, inside=False):
            kind = START_OUTSIDE_Y if a <= 0.0 and not instance.Y.contains(x_start[:n], tol) else OUTSIDE_Y
            violations.append(Violation(kind, a, "Y", excess, b))

    # inputs outside U, merged over consecutive steps
    if instance.U is not None and len(times):
        # input units: distance outside the farthest face of U
        excess = instance.U.excess(inputs if commanded is None else commanded)
        bad = excess > tol
        starts = motion.T0[1:]
        k = 0
        while k < len(bad):
            if not bad[k]:
                k += 1
                continue
            j = k
            while j + 1 < len(bad) and bad[j + 1]:
                j += 1
            violations.append(Violation(INPUT_OUTSIDE_U, float(starts[k]), "U",
                                        float(excess[k:j + 1].max()), float(times[j]), j - k + 1))
            k = j + 1

    # goals: every visit, first visit, deadlines
    goals: list[GoalVisits] = []
    for g in instance.goals:
        visits = motion.intervals_inside(g.poly, tol)
        first = visits[0][0] if visits else None
        dl = spec.deadline_time(g.label)
        met: bool | None = None
        if dl is not None:
            if first is not None and first <= dl + _MERGE_GAP:
                met = True
            elif first is not None or dl <= horizon:
                met = False
                violations.append(Violation(DEADLINE, dl, g.label, None if first is None else first - dl))
        goals.append(GoalVisits(g.label, visits, first, dl, met))
    if realizable is True:  # a goal never visited is a violation whatever the form or deadline
        for gv in goals:
            if gv.first_visit is None:
                violations.append(Violation(GOAL_NEVER_REACHED, horizon, gv.label))

    mismatch = 0.0
    if len(times):
        mismatch, successor = _successor_check(instance, x_start, inputs, states, times)
        if successor is not None:
            violations.append(successor)
    violations.sort(key=lambda v: (v.time, v.kind, v.region or ""))
    safe = not any(v.kind in SAFETY_KINDS for v in violations)
    if spec.form == 8:
        reached = all(gv.deadline_met is True if gv.deadline is not None else gv.first_visit is not None
                      for gv in goals)
    else:
        reached = all(gv.first_visit is not None for gv in goals)
    satisfied = not violations and reached
    return TrialCheck(index, n, m, spec.form, decision is not None, realizable, decision,
                      float(horizon), len(times), satisfied, safe, violations, goals,
                      goal_cycles([gv.visits for gv in goals]), mismatch, start_ns)


def _successor_check(instance: ProblemInstance, x_start: np.ndarray, inputs: np.ndarray, states: np.ndarray,
                     times: np.ndarray) -> tuple[float, Violation | None]:
    """(largest gap to the ZOH successor, a state_not_successor violation or None)."""
    from .dynamics import continuous_matrices, zoh_matrices

    n, m, h = instance.n, instance.m, instance.period
    prev = np.vstack([x_start[None, :], states[:-1]])
    Ad, Bd = zoh_matrices(n, m, h)
    Ac, Bc = continuous_matrices(n, m)
    zoh_gap = np.abs(prev @ Ad.T + inputs @ Bd.T - states)
    fits = np.zeros(len(states), dtype=bool)
    gaps = []
    for A, B in ((Ad, Bd), (np.eye(n * m) + h * Ac, h * Bc)):  # exact ZOH, forward Euler
        gap = np.abs(prev @ A.T + inputs @ B.T - states)
        scale = np.abs(prev) @ np.abs(A).T + np.abs(inputs) @ np.abs(B).T + np.abs(states)
        fits |= np.all(gap <= STATE_ATOL + STATE_RTOL * scale, axis=1)
        gaps.append(gap.max(axis=1))
    worst = np.minimum(*gaps)
    bad = np.flatnonzero(~fits)
    mismatch = float(zoh_gap.max())
    if not bad.size:
        return mismatch, None
    k = int(bad[0])
    t0 = float(times[k - 1]) if k else None
    return mismatch, Violation(NOT_SUCCESSOR, float(times[k]) if t0 is None else t0, None,
                               float(worst[bad].max()), float(times[k]), int(bad.size))


def check_trial(trial: Mapping[str, Any], index: int | None = None, *, spec: Spec | None = None,
                tol: float = TOLERANCE, available_ns: int | None = None) -> TrialCheck:
    """Check one trial of a results file (the reference's or fmrc's).

    Times count from the first moment the instance was available: the earliest of
    ``start_time``, ``first_start_time`` (the runner's first start of an instance
    across restarts) and ``available_ns`` (the scorer's: the first attempt's start).
    """
    instance = ProblemInstance.from_json(trial["problem_instance"])
    n, m = instance.n, instance.m
    extra: list[Violation] = []
    dec_ns = stamp_ns(trial.get("decision_time"))
    starts = [v for v in (stamp_ns(trial.get("start_time")), stamp_ns(trial.get("first_start_time")), available_ns)
              if v is not None]
    if starts:
        start_ns = min(starts)
    else:
        start_ns = dec_ns or 0
        if dec_ns is not None:  # a decision time needs a start to be measured from
            extra.append(Violation(MALFORMED, 0.0))
    decision = None if dec_ns is None else (dec_ns - start_ns) / 1e9
    if decision is not None and decision < 0:
        extra.append(Violation(TIME_ORDER, 0.0))
        decision = 0.0
    realizable = trial.get("realizable") if decision is not None else None
    if decision is not None and not isinstance(realizable, bool):
        extra.append(Violation(MALFORMED, decision))
        realizable = bool(realizable)
    duration = trial.get("duration")
    rows = trial.get("trajectory") if realizable else []
    if isinstance(rows, Trajectory):  # a record still in memory (in-process play), not yet JSON
        rows = list(rows)
    if not isinstance(rows, list):
        if rows is not None:
            extra.append(Violation(MALFORMED, decision or 0.0))
        rows = []
    good: list[list[float]] = []
    width = 2 + n + n * m
    last = decision if decision is not None else 0.0
    bad_rows: dict[str, list[int]] = {MALFORMED: [], TIME_ORDER: []}
    first_at: dict[str, float] = {}
    for k, row in enumerate(rows):
        t = _row_time(row, start_ns) if isinstance(row, list) and len(row) == width else None
        if t is None or not all(_finite(v) for v in row[2:]):
            bad_rows[MALFORMED].append(k)
            first_at.setdefault(MALFORMED, last)
            continue
        if t <= last:  # checked as a zero-length step: what the row records is still judged
            bad_rows[TIME_ORDER].append(k)
            first_at.setdefault(TIME_ORDER, last)
            t = last
        good.append([t, *row[2:]])
        last = t
    for kind, ks in bad_rows.items():
        if ks:
            extra.append(Violation(kind, first_at[kind], None, float(ks[0]), None, len(ks)))
    arr = np.array(good, dtype=float).reshape(len(good), 1 + n + n * m)
    if decision is None:
        horizon = float(duration) if isinstance(duration, (int, float)) else 0.0
    else:
        horizon = float(arr[-1, 0]) if len(arr) else decision
    commanded = None
    if realizable and "process_noise" in trial:
        # rows record u + ξ (what drove the plant); U bounds the commanded u = row - ξ
        xi = _noise_rows(trial.get("process_noise"), rows, n)
        if xi is None or any(bad_rows.values()):
            extra.append(Violation(MALFORMED, decision or 0.0, "process_noise"))
        else:
            commanded = arr[:, 1:1 + n] - xi
    return check_motion(instance, decision=decision, times=arr[:, 0], inputs=arr[:, 1:1 + n],
                        states=arr[:, 1 + n:], realizable=realizable, spec=spec, horizon=horizon,
                        index=index, start_ns=start_ns, tol=tol, extra_violations=extra, commanded=commanded)


def _noise_rows(noise: Any, rows: list, n: int) -> np.ndarray | None:
    """The ξ of each trajectory row (rows ``[sec, nsec, ξ (n)]`` with the same stamps), or None."""
    if isinstance(noise, Trajectory):
        noise = list(noise)
    if not isinstance(noise, list) or len(noise) != len(rows):
        return None
    out = []
    for row, trow in zip(noise, rows):
        if not (isinstance(row, list) and len(row) == 2 + n and row[:2] == trow[:2] and all(_finite(v) for v in row[2:])):
            return None
        out.append(row[2:])
    return np.array(out, dtype=float).reshape(len(out), n)


def check_results(data: Mapping[str, Any]) -> list[TrialCheck]:
    """Every trial of a loaded results file."""
    return [check_trial(t, i) for i, t in enumerate(data.get("trials") or [])]


def stamp_ns(pair: Any) -> int | None:
    if isinstance(pair, (list, tuple)) and len(pair) == 2 and all(isinstance(v, (int, float)) for v in pair):
        return int(pair[0]) * 1_000_000_000 + int(pair[1])
    return None


def _row_time(row: list, start_ns: int) -> float | None:
    ns = stamp_ns(row[:2])
    return None if ns is None else (ns - start_ns) / 1e9


def _pair(start_ns: int, t: float) -> list[int]:
    ns = start_ns + int(round(t * 1e9))
    return [ns // 1_000_000_000, ns % 1_000_000_000]


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
