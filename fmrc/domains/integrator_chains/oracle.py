"""Ground truth for "is this instance realizable?": Realizable(witness), Unrealizable(reason) or Unknown.

The oracle never guesses: it answers Realizable only with a witness that
``verify_witness`` re-checks, Unrealizable only with a reason that holds
exactly, and Unknown otherwise.

Why connectivity decides form (7)
---------------------------------
Let F = Y \\ Obs, with Y and every obstacle closed (as in the rules and the
checker: touching an obstacle's boundary is a collision).  F is open relative
to Y.  Suppose Xinit has zero derivatives and 0 is in the interior of U (true
of every generated instance).  Then (7) is realizable iff y0 ∈ F and every goal
meets the connected component C of F that contains y0:

* Necessary.  y(t) is continuous whatever the input, so it stays in one
  component of F; y0 ∉ F is a violation at t = 0 (y0 on an obstacle's boundary
  is inside the closed obstacle, hence unrealizable); a goal missing C is
  never visited.
* Sufficient.  C is open in Y and connected, hence connected by polylines.
  Along a straight segment from a to b, y(t) = a + (b − a)·s(t) with s the
  integral of an (m−1)-fold B-spline: s' = (1/w)1[0,w] * … * (1/w)1[0,w]
  (m factors) is ≥ 0, so s rises monotonically from 0 to 1 and y never leaves
  the segment; s^(m) is piecewise constant on intervals of length w with
  values ±C(m−1, k)/w^m, so with w a multiple of the period it is exactly a
  zero-order-hold input, and the input (b − a)·s^(m) lies in any neighbourhood
  of 0 for w large.  All derivatives vanish at both ends (rest to rest), so
  segments chain.  Visiting the goals g_0 … g_{k−1} and returning to g_0,
  forever, satisfies □¬Obs ∧ ⋀ □◇goal_i.  Slowness is free: form (7) has no
  time bound.
* Boundary cases.  A start on Y's boundary is fine (Y is closed).  A goal that
  meets F only in a set with empty interior (a flat goal, or a goal touching Y
  from outside) is still visitable: its free point p has a free ball B, B ∩ Y
  is convex, and the segment from a point of B ∩ C to p stays in B ∩ Y.
  Touching obstacles block (their common boundary is in Obs); a gap of any
  positive width lets the output through, arbitrarily slowly.
* Nonzero initial derivatives or 0 on the boundary of U: the motion cannot
  always be slowed down enough, so the oracle answers only the unrealizable
  reasons, which hold for any dynamics, and Unknown otherwise.

Box obstacles and goals (every generated instance): exact cell decomposition
-----------------------------------------------------------------------------
Per axis, the faces of Y and of the obstacles give breakpoints b_0 < … < b_p.
The "doubled" grid has one cell per breakpoint (a point) and one per open gap
between consecutive breakpoints; products of these are relatively open cells,
each wholly inside or outside every obstacle, so F is a union of cells, lower
dimensional ones included (a slit between two boxes that almost touch is a
full cell; a face they share is an obstacle cell).  Two free cells are adjacent
when one lies in the other's closure; because obstacles are closed, every cell
between a face and a cell it bounds is free too, so face adjacency in the
doubled grid (scipy.ndimage.label, connectivity 1) gives F's components
exactly.  A goal box is reachable iff it meets a free cell of the start's
component (per axis: the points and gaps its closed interval meets); the
witness goes to a point of goal ∩ cell, which is convex.  Breakpoints closer
than 2·tol are merged, matching the checker's "within tol of a face is inside".

Size: the grid has Π_j (2 p_j − 1) <= (4·#obstacles + 3)^n cells; goals add
none.  For the reference's defaults (n <= 3, <= 10 goals, <= 4 obstacles) that
is at most 19³ = 6859 cells: median 0.5 ms, p95 3 ms, worst (n = 3, 10 goals,
4 obstacles) median 5 ms.  It stays exact up to ``max_cells`` (default 4·10⁶:
n = 3 with ~40 obstacles, n = 4 with ~10 (about 2 s), n = 5 with ~4, n = 6 with 2); above
that it tries a direct polyline witness (any n), then answers Unknown.  The
unrealizable reasons from the start state are found in any n.

General H-polytopes
-------------------
In 1-D every polytope is an interval, so the box method is exact.  For n ≥ 2
with a non-box obstacle or goal the oracle decides start and goal-emptiness
reasons exactly, answers Realizable when the straight polyline through chosen
goal points (Chebyshev centres of goal ∩ Y) is free, and otherwise Unknown.

Form (8) deadlines
------------------
Unrealizable when a goal's deadline is earlier than a lower bound on the time
to reach it from rest under box U ignoring obstacles: per axis, displacement d
from rest with |u_j| ≤ a_j takes at least (m!·d/a_j)^(1/m) (full throttle
maximises displacement).  Realizable when the witness polyline, flown
segment by segment with the rest-to-rest profile above (w rounded up to a
multiple of the period, decision at t = 0), reaches every goal by its deadline
in earliest-deadline order; the slack left is reported.  Otherwise Unknown.

Noise (rules (5)-(6), the instance's ``noise`` key): robust realizability
-------------------------------------------------------------------------
"Realizable" then means: one controller, acting on the measured state, satisfies the spec for
EVERY admissible ξ and η.  The oracle answers (``_decide_noisy``; docs/integrator_chains.md
gives the argument in full):

* Unrealizable only for reasons that hold whatever the disturbance: the start and goal reasons
  (y is continuous whatever drives it) and, for form (8), the deadline bound computed with U
  enlarged by ξ's bounding box (u + ξ can push no harder than that).
* Realizable when, for a tube of ``robust.tubes`` (bounded noise only), the TIGHTENED noiseless
  instance (Y and goals shrunk by the margin E, obstacles grown by E, U shrunk by the correction
  C) is Realizable: its witness, flown nominally and tracked by the tube's feedback, keeps the
  true output within E of the nominal one at every instant.  The answer carries the tube.
* Unknown otherwise, and always on the realizable side for Gaussian noise (unbounded: no
  margin holds surely).  It never guesses.
"""

from __future__ import annotations

import math
from dataclasses import replace
from math import comb, factorial

import msgspec
import numpy as np
from scipy import ndimage
from scipy.optimize import linprog
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order

from .instance import NOISE_KEY, ProblemInstance, noise_of
from .polytope import TOLERANCE, Polytope
from .robust import Tube, bounding_box, is_bounded, noise_bounds, tubes
from .spec import Spec, spec_of

MAX_CELLS = 4_000_000

# reasons
START_IN_OBSTACLE = "start_in_obstacle"
START_OUTSIDE_Y = "start_outside_Y"
GOAL_EMPTY = "goal_empty"
GOAL_OUTSIDE_Y = "goal_outside_Y"
GOAL_IN_OBSTACLES = "goal_in_obstacles"
GOAL_DISCONNECTED = "goal_disconnected"
DEADLINE_TOO_SHORT = "deadline_too_short"


class Witness(msgspec.Struct, frozen=True):
    """A polyline in free space from y0 through every goal, ending where its loop starts.

    ``waypoints[loop_start:]`` is a closed loop (its last point equals
    ``waypoints[loop_start]``) visiting every goal; ``visits`` gives
    (goal label, waypoint index).  ``arrival`` (form 8): time of each waypoint
    under rest-to-rest flight from t = 0; ``slack``: min over deadlines of
    deadline − arrival.
    """

    waypoints: list[list[float]]
    visits: list[tuple[str, int]]
    loop_start: int
    arrival: list[float] | None = None
    slack: float | None = None


class Reason(msgspec.Struct, frozen=True):
    kind: str
    region: str | None = None
    detail: str = ""
    value: float | None = None


class Realizable(msgspec.Struct, frozen=True, tag="realizable"):
    witness: Witness
    method: str
    tube: Tube | None = None  # noisy instances: the witness is of the instance tightened by this tube


class Unrealizable(msgspec.Struct, frozen=True, tag="unrealizable"):
    reason: Reason
    method: str


class Unknown(msgspec.Struct, frozen=True, tag="unknown"):
    why: str


Answer = Realizable | Unrealizable | Unknown


def is_realizable(answer: Answer) -> bool | None:
    """True, False, or None for Unknown."""
    if isinstance(answer, Realizable):
        return True
    if isinstance(answer, Unrealizable):
        return False
    return None


# -- boxes ---------------------------------------------------------------------
Box = tuple[np.ndarray, np.ndarray]


def as_box(poly: Polytope) -> Box | None:
    """(lo, hi) if every row of H has at most one nonzero (any scale); None otherwise.

    An all-zero row 0 <= k is vacuous for k >= 0 and makes the set empty for
    k < 0 (then lo > hi on axis 0).  Empty boxes come back with lo > hi.
    """
    return poly.box_bounds()


def _box_empty(b: Box, tol: float = 0.0) -> bool:
    return bool(np.any(b[0] > b[1] + tol))


# -- segments against polytopes (exact, any H) ---------------------------------------
def segment_hits(p: np.ndarray, q: np.ndarray, poly: Polytope, inflate: float = 0.0) -> bool:
    """Does the closed segment [p, q] meet {H y <= K + inflate·|h|}?"""
    d = q - p
    Hp = poly.Hn @ p
    Hd = poly.Hn @ d
    K = poly.Kn + inflate
    lo, hi = 0.0, 1.0
    for a, b, k in zip(Hp, Hd, K):
        if b == 0.0:
            if a > k:
                return False
            continue
        t = (k - a) / b
        if b > 0:
            hi = min(hi, t)
        else:
            lo = max(lo, t)
        if lo > hi:
            return False
    return lo <= hi


def verify_witness(instance: ProblemInstance, witness: Witness, tol: float = TOLERANCE) -> bool:
    """Re-check a witness: starts at y0, stays in Y, misses every closed obstacle (with a
    margin of 2·tol), visits every goal, and its loop is closed."""
    n = instance.n
    pts = [np.asarray(w, float) for w in witness.waypoints]
    if not pts or pts[0].shape != (n,) or not np.allclose(pts[0], instance.Xinit[:n], atol=tol):
        return False
    if instance.Y is not None and not all(instance.Y.contains(p, tol) for p in pts):
        return False
    for a, b in zip(pts[:-1], pts[1:]):
        if any(segment_hits(a, b, o.poly, 2 * tol) for o in instance.obstacles):
            return False
    if len(pts) == 1 and any(o.poly.contains(pts[0], 2 * tol) for o in instance.obstacles):
        return False
    if not 0 <= witness.loop_start < len(pts) or not np.allclose(pts[-1], pts[witness.loop_start]):
        return False
    seen = set()
    for label, idx in witness.visits:
        goal = next((g for g in instance.goals if g.label == label), None)
        if goal is None or not 0 <= idx < len(pts) or not goal.poly.contains(pts[idx], tol):
            return False
        if idx >= witness.loop_start:
            seen.add(label)
    return seen == {g.label for g in instance.goals}


# -- the decision ------------------------------------------------------------------
def decide(instance: ProblemInstance, spec: Spec | None = None, *, max_cells: int = MAX_CELLS,
           tol: float = TOLERANCE) -> Answer:
    spec = spec or spec_of(instance)
    if noise_of(instance) is not None:
        return _decide_noisy(instance, spec, max_cells, tol)
    return _decide_nominal(instance, spec, max_cells, tol)


def _decide_nominal(instance: ProblemInstance, spec: Spec, max_cells: int, tol: float) -> Answer:
    n = instance.n
    y0 = instance.Xinit[:n]
    if instance.Y is not None and not instance.Y.contains(y0, tol):
        return Unrealizable(Reason(START_OUTSIDE_Y, "Y", "the initial output is outside Y"), "start")
    for o in instance.obstacles:
        if o.poly.contains(y0, tol):
            return Unrealizable(Reason(START_IN_OBSTACLE, o.label,
                                       "the initial output is in the closed obstacle"), "start")
    boxes = _all_boxes(instance)
    if boxes is not None:
        answer = _decide_boxes(instance, boxes, max_cells, tol)
    else:
        for g in instance.goals:
            reason = _goal_reason_any_n(instance, g, tol)
            if reason is not None:
                return Unrealizable(reason, "goal LPs")
        answer = _decide_general(instance, tol)
    if isinstance(answer, Unrealizable):
        return answer
    dyn = _dynamics_ok(instance)
    if spec.form == 8 and not np.any(instance.Xinit[n:]):
        lb = _deadline_lower_bounds(instance, spec)
        if lb is not None:
            return lb
    if not isinstance(answer, Realizable):
        return answer
    if dyn is not None:
        return Unknown(dyn)
    if spec.form == 8:
        return _timed(instance, spec, answer)
    return answer


# -- noise: robust realizability ---------------------------------------------------------
def without_noise(instance: ProblemInstance) -> ProblemInstance:
    return replace(instance, extra={k: v for k, v in instance.extra.items() if k != NOISE_KEY})


def tightened(instance: ProblemInstance, tube: Tube) -> ProblemInstance | None:
    """The noiseless instance whose nominal motions the tube keeps safe: Y and goals eroded by
    the box of half-widths E (exact: h·y + |h|·E <= k), obstacles grown by it (a superset of the
    Minkowski sum, exact for boxes), U a box shrunk by C.  None when U is not a box."""
    E, C = np.asarray(tube.margin), np.asarray(tube.correction)
    ub = _u_bounds(instance)
    if ub is None:
        return None

    def grow(p: Polytope, sign: float) -> Polytope:
        return Polytope(p.H, p.K + sign * (np.abs(p.H) @ E))

    U = Polytope.box(ub[0] + C, ub[1] - C)
    Y = None if instance.Y is None else grow(instance.Y, -1.0)
    goals = [replace(g, poly=grow(g.poly, -1.0)) for g in instance.goals]
    obstacles = [replace(o, poly=grow(o.poly, 1.0)) for o in instance.obstacles]
    return replace(without_noise(instance), goals=goals, obstacles=obstacles, Y=Y, U=U)


def _decide_noisy(instance: ProblemInstance, spec: Spec, max_cells: int, tol: float) -> Answer:
    n, m = instance.n, instance.m
    noise = noise_of(instance)
    nominal = without_noise(instance)
    base = _decide_nominal(nominal, spec, max_cells, tol)
    if isinstance(base, Unrealizable) and base.reason.kind != DEADLINE_TOO_SHORT:
        return Unrealizable(base.reason, base.method + " (holds under any disturbance)")
    if spec.form == 8 and not np.any(instance.Xinit[n:]):
        bounds = noise_bounds(noise, n, m)
        ub = _u_bounds(instance)
        if bounds is not None and ub is not None:  # u + ξ can push no harder than U grown by ξ's box
            r_xi = bounds[0]
            relaxed = replace(nominal, U=Polytope.box(ub[0] - r_xi, ub[1] + r_xi))
            lb = _deadline_lower_bounds(relaxed, spec)
            if lb is not None:
                return Unrealizable(lb.reason, "deadline bound with U grown by the process noise")
    if not is_bounded(noise):
        return Unknown("stochastic (Gaussian) noise is unbounded: no margin holds surely")
    if isinstance(base, Unknown):
        return Unknown(f"the noiseless instance is already undecided ({base.why})")
    for t in robust_tubes(instance):
        tight = tightened(instance, t)
        if tight is None:
            return Unknown("robust realizability needs a box U")
        answer = _decide_nominal(tight, spec, max_cells, tol)
        if isinstance(answer, Realizable):
            return Realizable(answer.witness, f"{answer.method} on the instance tightened by a tube of block "
                                              f"{t.block} (margin {max(t.margin):.3g})", t)
    return Unknown("no error tube leaves a tightened instance the noiseless oracle proves realizable")


def robust_tubes(instance: ProblemInstance, sigmas: float | None = None) -> list[Tube]:
    """The tubes that fit U for the instance's noise (narrowest margin first); [] when U is not a
    box or the noise is unbounded (and ``sigmas`` is None)."""
    noise = noise_of(instance)
    ub = _u_bounds(instance)
    bounds = None if noise is None else noise_bounds(noise, instance.n, instance.m, sigmas)
    if bounds is None or ub is None or np.any(instance.Xinit[instance.n:]):
        return []
    return tubes(instance.m, instance.period, np.minimum(-ub[0], ub[1]), *bounds)


def _dynamics_ok(instance: ProblemInstance) -> str | None:
    n = instance.n
    if np.any(instance.Xinit[n:] != 0.0):
        return "Xinit has nonzero derivatives: braking is not analysed"
    U = instance.U
    if U is not None and not np.all(U.K > 0):
        return "0 is not in the interior of U: slow motion along a path is not guaranteed"
    return None


def _goal_reason_any_n(instance: ProblemInstance, goal, tol: float) -> Reason | None:
    """Emptiness, outside Y, or covered by ONE obstacle, decided by LPs (any n, any H)."""
    n = instance.n
    H, K = goal.poly.Hn, goal.poly.Kn  # unit rows: tol in output units
    if instance.Y is not None:
        H2, K2 = np.vstack([H, instance.Y.Hn]), np.concatenate([K, instance.Y.Kn])
    else:
        H2, K2 = H, K
    if _lp_point(H, K + tol) is None:
        return Reason(GOAL_EMPTY, goal.label, "the goal polytope is empty")
    if _lp_point(H2, K2 + tol) is None:
        return Reason(GOAL_OUTSIDE_Y, goal.label, "the goal does not meet Y")
    for o in instance.obstacles:
        # goal ∩ Y ⊂ obstacle iff max over goal ∩ Y of (h·y − k) <= 0 for every obstacle face
        inside = True
        for h, k in zip(o.poly.Hn, o.poly.Kn):
            res = linprog(-h, A_ub=H2, b_ub=K2, bounds=[(None, None)] * n, method="highs")
            if res.status != 0 or -res.fun - k > -tol:  # unbounded or sticks out
                inside = False
                break
        if inside:
            return Reason(GOAL_IN_OBSTACLES, goal.label, f"goal ∩ Y lies inside {o.label}")
    return None


def _lp_point(H: np.ndarray, K: np.ndarray) -> np.ndarray | None:
    n = H.shape[1]
    res = linprog(np.zeros(n), A_ub=H, b_ub=K, bounds=[(None, None)] * n, method="highs")
    return res.x if res.status == 0 else None


def _all_boxes(instance: ProblemInstance):
    regions = [instance.Y] if instance.Y is not None else []
    regions += [r.poly for r in instance.obstacles + instance.goals]
    boxes = [as_box(p) for p in regions]
    if any(b is None for b in boxes):
        return None
    return boxes


def _decide_boxes(instance: ProblemInstance, boxes, max_cells: int, tol: float) -> Answer:
    n = instance.n
    y0 = instance.Xinit[:n]
    k = 1 if instance.Y is not None else 0
    obst = boxes[k:k + len(instance.obstacles)]
    goals = boxes[k + len(instance.obstacles):]
    for g, b in zip(instance.goals, goals):
        if _box_empty(b, tol):
            return Unrealizable(Reason(GOAL_EMPTY, g.label, "the goal polytope is empty"), "boxes")
    if instance.Y is not None:
        ylo, yhi = boxes[0]
    else:  # R^n: a box strictly containing everything finite; its outer shell is free and connected
        pts = np.vstack([y0] + [np.where(np.isfinite(v), v, y0) for b in obst + goals for v in b])
        ylo, yhi = pts.min(axis=0) - 1.0, pts.max(axis=0) + 1.0
    obst = [(np.maximum(lo, ylo), np.minimum(hi, yhi)) for lo, hi in obst]
    obst = [b for b in obst if not _box_empty(b, tol)]
    goals = [(np.maximum(lo, ylo), np.minimum(hi, yhi)) for lo, hi in goals]
    for g, b in zip(instance.goals, goals):
        if _box_empty(b, tol):
            return Unrealizable(Reason(GOAL_OUTSIDE_Y, g.label, "the goal does not meet Y"), "boxes")

    # breakpoints per axis from Y and the obstacles, merged within 2·tol
    axes = [_merge_breaks(np.array([ylo[j], yhi[j]] + [v[j] for b in obst for v in b]), 2 * tol)
            for j in range(n)]
    shape = tuple(2 * len(a) - 1 for a in axes)
    if math.prod(shape) > max_cells:
        direct = _direct_witness(instance, tol)
        if direct is not None:
            return Realizable(direct, "direct polyline")
        return Unknown(f"cell grid {shape} exceeds max_cells={max_cells}")
    free = np.ones(shape, dtype=bool)
    for lo, hi in obst:
        free[tuple(slice(2 * _index(axes[j], lo[j]), 2 * _index(axes[j], hi[j]) + 1) for j in range(n))] = False
    start = tuple(_locate(axes[j], y0[j], tol) for j in range(n))
    if not free[start]:
        return Unknown("the start's cell is not free within the tolerance (a face within tol)")
    labels, _ = ndimage.label(free)
    comp = labels[start]
    goal_cells, goal_points = [], []
    for g, (lo, hi) in zip(instance.goals, goals):
        sl = tuple(_meeting(axes[j], lo[j], hi[j]) for j in range(n))
        block = labels[sl]
        if not np.any(block):
            return Unrealizable(Reason(GOAL_IN_OBSTACLES, g.label, "goal ∩ Y is covered by the obstacles"),
                                "cells")
        hit = np.argwhere(block == comp)
        if hit.size == 0:
            return Unrealizable(Reason(GOAL_DISCONNECTED, g.label,
                                       "the goal's free part is in another component of the free space"),
                                "cells")
        # prefer a full-dimensional cell (all indices odd): robust witness points
        odd = (np.asarray([s.start for s in sl])[None, :] + hit) % 2
        cell = tuple(int(s.start + i) for s, i in zip(sl, hit[np.argmax(odd.sum(axis=1))]))
        goal_cells.append(cell)
        goal_points.append(_point_in(axes, cell, lo, hi))
    witness = _grid_witness(instance, axes, labels == comp, start, goal_cells, goal_points, tol)
    if witness is None:
        return Unknown("the witness polyline failed its re-check (tolerance)")
    return Realizable(witness, "cells")


def _meeting(axis: np.ndarray, lo: float, hi: float) -> slice:
    """Doubled-grid indices of the elementary sets (points b_i, gaps (b_i, b_i+1)) meeting [lo, hi]."""
    idx = [2 * i for i, b in enumerate(axis) if lo <= b <= hi]
    idx += [2 * i + 1 for i in range(len(axis) - 1) if lo < axis[i + 1] and hi > axis[i]]
    if not idx:
        return slice(0, 0)
    return slice(min(idx), max(idx) + 1)  # contiguous: [lo, hi] is an interval


def _point_in(axes: list[np.ndarray], cell: tuple[int, ...], lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """A point of cell ∩ [lo, hi] (nonempty by construction), central where it can be."""
    out = np.empty(len(axes))
    for j, c in enumerate(cell):
        if c % 2 == 0:
            out[j] = axes[j][c // 2]
        else:
            a = max(lo[j], axes[j][c // 2])
            b = min(hi[j], axes[j][c // 2 + 1])
            out[j] = (a + b) / 2
    return out


def _merge_breaks(vals: np.ndarray, gap: float) -> np.ndarray:
    vals = np.sort(vals[np.isfinite(vals)])
    out = [vals[0]]
    for v in vals[1:]:
        if v - out[-1] > gap:
            out.append(v)
    return np.array(out)


def _index(axis: np.ndarray, v: float) -> int:
    """Index of the (merged) breakpoint nearest to v."""
    return int(np.argmin(np.abs(axis - v)))


def _locate(axis: np.ndarray, v: float, tol: float) -> int:
    """Doubled-grid index of the cell containing coordinate v."""
    i = int(np.argmin(np.abs(axis - v)))
    if abs(axis[i] - v) <= tol:
        return 2 * i
    return 2 * int(np.searchsorted(axis, v) - 1) + 1


def _centre(axes: list[np.ndarray], cell: tuple[int, ...]) -> np.ndarray:
    out = np.empty(len(axes))
    for j, c in enumerate(cell):
        out[j] = axes[j][c // 2] if c % 2 == 0 else (axes[j][c // 2] + axes[j][c // 2 + 1]) / 2
    return out


def _grid_witness(instance: ProblemInstance, axes, region: np.ndarray, start, goal_cells, goal_points,
                  tol) -> Witness | None:
    """start → g_0 → … → g_{k−1} → g_0 through ``region``, shortcut, re-checked.

    The straight polyline through the goal points is tried first (most
    instances are open enough); otherwise breadth-first paths over the cells,
    through cell centres, each ending with the step from the goal cell's
    centre to the goal point inside that (convex) cell.
    """
    goals = instance.goals
    y0 = instance.Xinit[: instance.n].astype(float)
    if goals:
        pts = [y0] + list(goal_points) + [goal_points[0]]
        visits = [(g.label, i + 1) for i, g in enumerate(goals)] + [(goals[0].label, len(pts) - 1)]
        direct = Witness([p.tolist() for p in pts], visits, 1)
        if verify_witness(instance, direct, tol):
            return direct
    shape = region.shape
    flat = np.flatnonzero(region.reshape(-1))
    index = -np.ones(region.size, dtype=np.int64)
    index[flat] = np.arange(flat.size)
    strides = np.array([int(np.prod(shape[j + 1:])) for j in range(len(shape))])
    coords = np.array(np.unravel_index(flat, shape)).T
    rows, cols = [], []
    for j in range(len(shape)):
        ok = coords[:, j] + 1 < shape[j]
        nb = flat[ok] + strides[j]
        good = region.reshape(-1)[nb]
        rows.append(index[flat[ok][good]])
        cols.append(index[nb[good]])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(r.size), (r, c)), shape=(flat.size, flat.size)).tocsr()
    graph = (graph + graph.T).tocsr()

    def node(cell) -> int:
        return int(index[np.ravel_multi_index(cell, shape)])

    seq = [start] + list(goal_cells) + ([goal_cells[0]] if goal_cells else [])
    targets = list(goal_points) + ([goal_points[0]] if goal_points else [])
    pts = [y0]
    marks: list[int] = []
    for a, b, target in zip(seq[:-1], seq[1:], targets):
        src, dst = node(a), node(b)
        if src != dst:
            _, pred = breadth_first_order(graph, src, directed=True, return_predecessors=True)
            path = [dst]
            while path[-1] != src:
                path.append(int(pred[path[-1]]))
            pts.extend(_centre(axes, tuple(int(v) for v in coords[i])) for i in path[-2::-1])
        pts.append(np.asarray(target, float))
        marks.append(len(pts) - 1)
    keep = _shortcut(instance, pts, set(marks), tol)
    new_index = {old: new for new, old in enumerate(keep)}
    waypoints = [pts[i].tolist() for i in keep]
    visits = [(goals[i].label, new_index[mk]) for i, mk in enumerate(marks[:-1])]
    if goals:
        visits.append((goals[0].label, new_index[marks[-1]]))
    w = Witness(waypoints, visits, new_index[marks[0]] if goals else 0)
    return w if verify_witness(instance, w, tol) else None


def _shortcut(instance: ProblemInstance, pts: list[np.ndarray], must_keep: set[int], tol: float) -> list[int]:
    """Greedy: from each kept point jump to the farthest later point reachable by a free segment,
    never skipping a goal visit."""
    keep = [0]
    i = 0
    while i < len(pts) - 1:
        limit = min([m for m in must_keep if m > i], default=len(pts) - 1)
        j = limit
        while j > i + 1 and not _segment_free(instance, pts[i], pts[j], tol):
            j -= 1
        keep.append(j)
        i = j
    return keep


def _segment_free(instance: ProblemInstance, a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    return not any(segment_hits(a, b, o.poly, 2 * tol) for o in instance.obstacles)


def _chebyshev_point(H: np.ndarray, K: np.ndarray) -> np.ndarray | None:
    """Centre of the largest ball in {H y <= K}; H has unit rows (the LP is in output units)."""
    n = H.shape[1]
    c = np.zeros(n + 1)
    c[-1] = -1.0
    res = linprog(c, A_ub=np.hstack([H, np.ones((H.shape[0], 1))]), b_ub=K,
                  bounds=[(None, None)] * n + [(0, 1e6)], method="highs")
    return res.x[:n] if res.status == 0 else None


def _direct_witness(instance: ProblemInstance, tol: float) -> Witness | None:
    """y0 → centre of each goal ∩ Y → back to the first: Realizable if that polyline is free."""
    pts = [instance.Xinit[: instance.n].astype(float)]
    for g in instance.goals:
        H, K = g.poly.Hn, g.poly.Kn
        if instance.Y is not None:
            H, K = np.vstack([H, instance.Y.Hn]), np.concatenate([K, instance.Y.Kn])
        p = _chebyshev_point(H, K + tol)  # closed with the slack, as the checker judges a visit
        if p is None:
            return None
        pts.append(p)
    visits = [(g.label, i + 1) for i, g in enumerate(instance.goals)]
    if instance.goals:
        pts.append(pts[1])
        visits.append((instance.goals[0].label, len(pts) - 1))
    w = Witness([p.tolist() for p in pts], visits, 1 if instance.goals else 0)
    return w if verify_witness(instance, w, tol) else None


def _decide_general(instance: ProblemInstance, tol: float) -> Answer:
    direct = _direct_witness(instance, tol)
    if direct is not None:
        return Realizable(direct, "direct polyline")
    return Unknown("non-box polytopes in n >= 2 and the direct polyline is blocked")


# -- form (8) ----------------------------------------------------------------------------
def _u_bounds(instance: ProblemInstance) -> tuple[np.ndarray, np.ndarray] | None:
    if instance.U is None:
        return None
    return as_box(instance.U)


def min_reach_time(instance: ProblemInstance, goal_poly: Polytope) -> float:
    """Lower bound on the time from rest at y0 to the goal under box U, ignoring obstacles."""
    n, m = instance.n, instance.m
    ub = _u_bounds(instance)
    if ub is None:
        return 0.0
    box = as_box(goal_poly)
    if box is None:
        box = bounding_box(goal_poly)
    lo, hi = box
    y0 = instance.Xinit[:n]
    t = 0.0
    for j in range(n):
        if y0[j] < lo[j]:
            d, a = lo[j] - y0[j], ub[1][j]
        elif y0[j] > hi[j]:
            d, a = y0[j] - hi[j], -ub[0][j]
        else:
            continue
        if a <= 0:
            return math.inf
        t = max(t, (factorial(m) * d / a) ** (1.0 / m))
    return t


def _deadline_lower_bounds(instance: ProblemInstance, spec: Spec) -> Unrealizable | None:
    for g in instance.goals:
        dl = spec.deadline_time(g.label)
        if dl is None:
            continue
        t = min_reach_time(instance, g.poly)
        if t > dl:
            return Unrealizable(Reason(DEADLINE_TOO_SHORT, g.label,
                                       f"reaching it from rest under U takes at least {t:.6g} s, "
                                       f"the deadline is {dl:.6g} s after the start", t), "deadline bound")
    return None


def rest_to_rest_width(m: int, delta: np.ndarray, u_abs: np.ndarray, period: float) -> float:
    """Piece width w (a multiple of the period) of the B-spline rest-to-rest move by ``delta``
    with |u_j| <= u_abs_j; the move takes m·w."""
    cmax = comb(m - 1, (m - 1) // 2)
    ratio = float(np.max(np.abs(delta) / u_abs)) if np.any(delta) else 0.0
    if ratio == 0.0:
        return 0.0
    w = (cmax * ratio) ** (1.0 / m)
    return math.ceil(w / period - 1e-9) * period


def witness_inputs(instance: ProblemInstance, witness: Witness, laps: int = 1) -> np.ndarray:
    """ZOH inputs (one row per period) flying the witness: prefix, then ``laps`` loops.

    Each straight segment is the rest-to-rest B-spline move of the module
    docstring, so the exact output stays on the segment and every input is in U.
    """
    n, m, h = instance.n, instance.m, instance.period
    ub = _u_bounds(instance)
    u_abs = np.full(n, 1.0) if ub is None else np.minimum(-ub[0], ub[1])
    pts = [np.asarray(p, float) for p in witness.waypoints]
    path = pts + pts[witness.loop_start + 1:] * (laps - 1)
    rows: list[np.ndarray] = []
    for a, b in zip(path[:-1], path[1:]):
        w = rest_to_rest_width(m, b - a, u_abs, h)
        if w == 0.0:
            continue
        steps = int(round(w / h))
        for k in range(m):
            value = (b - a) * ((-1) ** k) * comb(m - 1, k) / w**m
            rows.extend([value] * steps)
    return np.array(rows).reshape(len(rows), n)


def _timed(instance: ProblemInstance, spec: Spec, answer: Realizable) -> Answer:
    """Earliest-deadline-first tour with rest-to-rest segments; Realizable if every deadline holds."""
    n, m = instance.n, instance.m
    ub = _u_bounds(instance)
    if instance.U is not None and ub is None:
        return Unknown("form 8 timing needs a box U")
    u_abs = np.full(n, math.inf) if ub is None else np.minimum(-ub[0], ub[1])
    order = sorted(instance.goals, key=lambda g: (spec.deadline_time(g.label) is None,
                                                  spec.deadline_time(g.label) or 0.0))
    reordered = ProblemInstance(instance.Xinit, order, instance.obstacles, instance.Y, instance.U,
                                instance.period, instance.extra)
    base = _decide_boxes(reordered, _all_boxes(reordered), MAX_CELLS, TOLERANCE) \
        if _all_boxes(reordered) is not None else _decide_general(reordered, TOLERANCE)
    if not isinstance(base, Realizable):
        return Unknown("no deadline-ordered witness")
    w = base.witness
    pts = np.array(w.waypoints)
    arrival = [0.0]
    for a, b in zip(pts[:-1], pts[1:]):
        arrival.append(arrival[-1] + m * rest_to_rest_width(m, b - a, u_abs, instance.period))
    slack = math.inf
    first: dict[str, float] = {}
    for label, idx in w.visits:
        first.setdefault(label, arrival[idx])
    for g in instance.goals:
        dl = spec.deadline_time(g.label)
        if dl is not None:
            slack = min(slack, dl - first[g.label])
    if slack < 0:
        return Unknown(f"the rest-to-rest tour misses a deadline by {-slack:.6g} s and no bound excludes it")
    timed = Witness(w.waypoints, w.visits, w.loop_start, arrival, None if math.isinf(slack) else slack)
    return Realizable(timed, base.method + " + timed rest-to-rest tour")
