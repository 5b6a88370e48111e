"""Recovering: when the plan can be neither found nor rejoined (or its next chunk failed the exact
check), brake every derivative to zero with a brake the exact checker accepts (a braking LP inside
a free box around the output, then minimum-norm brakes; if none is safe, the least violating one
within U), ask the oracle for a new witness from the rest point and fly that, or hold there.
"""

from __future__ import annotations

import itertools
import logging
import math
from dataclasses import replace

import numpy as np

from fmrc.domains.integrator_chains.dynamics import Chain, chain_matrices
from fmrc.domains.integrator_chains.instance import ProblemInstance
from fmrc.domains.integrator_chains.oracle import Realizable, as_box
from fmrc.domains.integrator_chains.oracle import decide as oracle_decide
from fmrc.domains.integrator_chains.polytope import TOLERANCE
from fmrc.domains.integrator_chains.spec import SPEC_KEY, spec_of

from .fly import CHUNK, Flight, deadbeat, horizons, inputs_in_U, safety_violations
from .plan import region_boxes, segment_inputs

log = logging.getLogger("fmrc.controller.reference")


def free_box(instance: ProblemInstance, y: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """A box containing ``y``, inside Y, missing every (box) obstacle: Y cut, obstacle by obstacle,
    on the side that separates ``y`` from it by the widest margin.  None: not a box instance
    or ``y`` is not free."""
    boxes = region_boxes(instance)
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
            for r in range(k + 1):
                G[k, :, r] = powers[k - r] @ b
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
        AL, C, _ = deadbeat(m, h, L)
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
    return sum(abs(float(v.value or 0.0)) + 1e-12 for v in safety_violations(instance, x0, inputs, states))


def recover(instance: ProblemInstance, x: np.ndarray, speed: float) -> Flight:
    """The flight from ``x``: a brake (``brake``), then a new witness from the rest point flown at
    ``speed`` (or a hold there when the oracle has none)."""
    inst = instance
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
        blocks = segment_inputs(inst, [np.asarray(p, float) for p in w.waypoints], w.loop_start, speed,
                                blend=spec_of(inst).form == 7)
        log.warning("recovery: braking in %d steps, new witness from %s", len(u), rest[:n].tolist())
    else:
        blocks = itertools.repeat(np.zeros((CHUNK, n)))
        log.error("recovery: no witness from the rest point; holding")
    flight = Flight(inst, x, blocks, preamble=u)
    flight.verify(len(u) + CHUNK)
    if flight.broken_at == 0:  # nothing safe to do from here: apply the least violent brake
        flight.broken_at, flight.verified = None, max(len(u), 1)
    return flight
