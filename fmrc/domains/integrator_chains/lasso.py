"""Lasso trajectories and declared minimum execution times (section 9.2 of the rules).

Why: LTL is about infinite executions and a trial is finite.  Section 9.2 lets a
team either submit a lasso — a prefix and a loop, with a stated tolerance for
closing the loop — or declare how long it must run to demonstrate correctness.

Lasso semantics.  Rows are ``[t, u_1..u_n, x_1..x_nm]`` like results-file rows,
with t in seconds after the lasso's start (the decision), one row per period:
the state after the step and the input held over it.  The prefix starts at
Xinit; the loop starts at the prefix's last state x_p (Xinit if the prefix is
empty) and ends at x_L.  The lasso denotes the infinite execution
prefix · loop^ω in which every iteration restarts at x_p; closing means
‖x_L − x_p‖_∞ <= tolerance (the stated one, capped by the organiser's
``max_tolerance``).  Every row must be the exact zero-order-hold successor of
the previous one (``Chain.step``), so the lasso is a real execution of the
chain, not a drawing.  Then checking the prefix and ONE loop iteration exactly
(``checker.check_motion``, between samples too) decides the infinite spec:
□¬Obs (and staying in Y, inputs in U) holds on every repetition because each
repetition is the same continuous path; □◇goal_i holds iff the loop visits
goal_i; form (8)'s one-shot deadlines are met iff they are met by the end of
the first loop (later repetitions only revisit).  A passed lasso therefore
proves the specification, up to the stated closing tolerance.
"""

from __future__ import annotations

import math

import msgspec
import numpy as np

from ...msgs import Header
from . import checker as ck
from .dynamics import Chain
from .instance import ProblemInstance
from .spec import Spec, spec_of


class Lasso(msgspec.Struct, frozen=True, kw_only=True):
    prefix: list[list[float]]
    loop: list[list[float]]
    tolerance: float


class LassoStamped(msgspec.Struct, frozen=True):
    """A controller's lasso for the current trial (topic ``dynamaestro/lasso``)."""

    header: Header
    lasso: Lasso


class MinimumExecutionTime(msgspec.Struct, frozen=True):
    """A controller's declared minimum execution time, in seconds (topic ``dynamaestro/min_execution_time``)."""

    header: Header
    seconds: float


class LassoCheck(msgspec.Struct):
    proves_spec: bool
    closing_error: float | None
    tolerance: float
    problems: list[str]  # format, timing, dynamics, closing; empty when well formed
    violations: list[ck.Violation]  # of the prefix and one loop iteration
    loop_goals: list[str]  # goals the loop visits
    deadlines_met: bool | None  # form 8; None for form 7


def check_lasso(instance: ProblemInstance, lasso: Lasso, spec: Spec | None = None, *,
                max_tolerance: float | None = None, offset: float = 0.0,
                dynamics_tol: float = 1e-6) -> LassoCheck:
    """Check a lasso for ``instance``; ``offset`` is the decision time (s after the trial
    start), which form (8) deadlines count from the start."""
    spec = spec or spec_of(instance)
    n, m, h = instance.n, instance.m, instance.period
    tol = lasso.tolerance
    problems: list[str] = []
    width = 1 + n + n * m
    rows = [*lasso.prefix, *lasso.loop]
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol >= 0):
        problems.append(f"tolerance {tol!r} is not a non-negative number")
    if max_tolerance is not None and tol > max_tolerance:
        problems.append(f"tolerance {tol} exceeds the allowed {max_tolerance}")
    if not lasso.loop:
        problems.append("the loop is empty")
    if any(len(r) != width or not all(math.isfinite(v) for v in r) for r in rows):
        problems.append(f"every row must hold {width} finite numbers [t, u (n), x (n·m)]")
    if problems:
        return LassoCheck(False, None, float(tol) if _num(tol) else math.nan, problems, [], [], None)
    arr = np.array(rows, dtype=float)
    t, u, x = arr[:, 0], arr[:, 1:1 + n], arr[:, 1 + n:]
    expected = h * np.arange(1, len(rows) + 1)
    if np.max(np.abs(t - expected)) > 1e-6 * max(1.0, float(expected[-1])):
        problems.append("rows must be one period apart, starting one period after the lasso's start")
    chain = Chain(n, m, h)
    prev = instance.Xinit
    worst = 0.0
    for k in range(len(rows)):
        nxt = chain.step(prev, u[k])
        worst = max(worst, float(np.max(np.abs(nxt - x[k])) / max(1.0, float(np.max(np.abs(nxt))))))
        prev = x[k]
    if worst > dynamics_tol:
        problems.append(f"states are not the zero-order-hold successors of their inputs (error {worst:.3g})")
    P = len(lasso.prefix)
    x_p = x[P - 1] if P else instance.Xinit
    closing = float(np.max(np.abs(x[-1] - x_p)))
    if closing > tol:
        problems.append(f"the loop closes within {closing:.6g}, above the tolerance {tol}")

    whole = ck.check_motion(instance, decision=offset, times=offset + t, inputs=u, states=x, spec=spec)
    loop = ck.check_motion(instance, decision=offset + (t[P - 1] if P else 0.0), times=offset + t[P:],
                           inputs=u[P:], states=x[P:], spec=Spec(), x0=x_p, realizable=None)
    violations = [v for v in whole.violations if v.kind != ck.GOAL_NEVER_REACHED]
    # the loop check's hold segment is its start point, visited by the prefix: goals must be
    # visited at or after the loop's start
    loop_start = offset + (t[P - 1] if P else 0.0)
    loop_goals = [g.label for g in loop.goals if any(b >= loop_start for a, b in g.visits)]
    if spec.form == 8:
        met = all(g.deadline_met is True if g.deadline is not None else g.first_visit is not None
                  for g in whole.goals)
        live = met
    else:
        met = None
        live = set(loop_goals) == {g.label for g in instance.goals}
    proves = not problems and not violations and live
    return LassoCheck(proves, closing, float(tol), problems, violations, loop_goals, met)


def required_duration(drawn: int, declared: float | None, cap: float | None = None) -> int:
    """Trial duration honouring a declared minimum execution time (whole seconds, at least
    the drawn duration, at most ``cap`` when the organiser sets one)."""
    if declared is None or not _num(declared) or declared <= drawn:
        return drawn
    want = math.ceil(declared)
    return max(drawn, int(min(want, cap))) if cap is not None else want


def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
