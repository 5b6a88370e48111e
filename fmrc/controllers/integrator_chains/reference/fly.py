"""Flying: the planned rows (``Flight``), generated lazily ahead of the state received and checked
by the exact continuous-time checker in chunks before any row is applied; matching a received
state against the plan, finding it a few rows back (a rest point, or a lag after a dropped input)
or rejoining the plan L steps ahead with the minimum-norm (deadbeat) correction that the exact
checker accepts.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from functools import lru_cache

import numpy as np

from fmrc.domains.integrator_chains.checker import INPUT_OUTSIDE_U, SAFETY_KINDS, Violation, check_motion
from fmrc.domains.integrator_chains.dynamics import Chain, chain_matrices
from fmrc.domains.integrator_chains.instance import ProblemInstance
from fmrc.domains.integrator_chains.polytope import TOLERANCE, Polytope
from fmrc.domains.integrator_chains.spec import Spec

log = logging.getLogger("fmrc.controller.reference")

CHUNK = 64  # rows verified by the exact checker at a time
LOOKAHEAD = 1024  # rows planned (and verified) ahead of the state received; the longest correction
MATCH_TOL = 1e-10  # received vs planned state: beyond rounding, a real deviation
SEARCH_BACK = 8  # rows searched backwards for the received state (lag after a dropped input)


# -- exact checks of planned rows -------------------------------------------------------
def safety_violations(instance: ProblemInstance, x0: np.ndarray, inputs: np.ndarray,
                      states: np.ndarray) -> list[Violation]:
    """The exact checker's safety violations (Y, obstacles between samples too, U) of these rows
    flown from ``x0``, with no goal requirements."""
    times = instance.period * np.arange(1, len(inputs) + 1)
    check = check_motion(instance, decision=0.0, times=times, inputs=inputs, states=states,
                         realizable=False, spec=Spec(), x0=x0)
    return [v for v in check.violations if v.kind in SAFETY_KINDS or v.kind == INPUT_OUTSIDE_U]


def rows_safe(instance: ProblemInstance, x0: np.ndarray, inputs: np.ndarray, states: np.ndarray) -> bool:
    """Do these rows, flown from ``x0``, stay in Y, miss every obstacle between samples too, and
    keep the input in U?"""
    return not safety_violations(instance, x0, inputs, states)


def inputs_in_U(U: Polytope | None, inputs: np.ndarray) -> bool:
    return U is None or bool(np.all(inputs @ U.H.T <= U.K[None, :] + TOLERANCE))


@lru_cache(maxsize=256)
def deadbeat(m: int, period: float, L: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
            AL, _, P = deadbeat(m, h, L)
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
