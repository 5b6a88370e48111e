"""Exact zero-order-hold discretisation of the chain of integrators D^m q = u.

The reference integrated with forward Euler, which drops the dt^2/2·u, ... terms
for m >= 2.  Under a held input the chain's solution is a polynomial in time, so
the discrete system is exact: per axis, x_i(t+dt) = sum_{k>=i} dt^(k-i)/(k-i)! x_k(t)
+ dt^(m-i)/(m-i)! u.  Axes are independent, so the state is stepped as an (m, n)
array instead of multiplying an (nm x nm) matrix.

Process noise (rules (5)): a disturbance ξ held over the period like u enters where u does,
ẋ = A x + B (u + ξ), so its exact ZOH step is the same map with u + ξ (checked against expm of
the augmented matrix [[A, B, B], [0, 0, 0], [0, 0, 0]] in tests/integrator_chains/test_noise.py).
"""

from __future__ import annotations

from math import factorial

import numpy as np


def chain_matrices(m: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(A_c, b_c) of one axis: A_c (m x m), b_c (m,) with x+ = A_c x + b_c u."""
    A = np.zeros((m, m))
    for i in range(m):
        for k in range(i, m):
            A[i, k] = dt ** (k - i) / factorial(k - i)
    b = np.array([dt ** (m - i) / factorial(m - i) for i in range(m)])
    return A, b


def zoh_matrices(n: int, m: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Full (Ad, Bd) in the reference's interleaved state order (index i*n + j)."""
    A, b = chain_matrices(m, dt)
    return np.kron(A, np.eye(n)), np.kron(b.reshape(m, 1), np.eye(n))


def continuous_matrices(n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of x' = A x + B u in interleaved order, for checking against expm."""
    Ac = np.eye(m, k=1)
    bc = np.zeros((m, 1))
    bc[-1, 0] = 1.0
    return np.kron(Ac, np.eye(n)), np.kron(bc, np.eye(n))


def block_matrices(m: int, dt: float, M: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One axis over M periods: (A^M, b_M, G) with the state after M steps A^M x + b_M u for an
    input u held over all M, and G[:, l] the effect of a disturbance held over period l alone."""
    A, b = chain_matrices(m, dt)
    cols, AM = [b], np.eye(m)
    for _ in range(M - 1):
        cols.append(A @ cols[-1])
    for _ in range(M):
        AM = A @ AM
    G = np.column_stack(cols[::-1])  # column l: A^(M-1-l) b
    return AM, G.sum(axis=1), G


class Chain:
    """Steps the state of one instance; ``step`` is the runner's hot path."""

    def __init__(self, n: int, m: int, dt: float):
        self.n, self.m, self.dt = n, m, dt
        self._A, self._b = chain_matrices(m, dt)
        self._b_column = self._b.reshape(m, 1)  # b_i u_j by broadcasting: np.outer's products, without its overhead

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return (self._A @ x.reshape(self.m, self.n) + self._b_column * u).reshape(-1)

    def output_polynomial(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Coefficients c (m+1, n) with y(t0+s) = sum_k c_k s^k for s in [0, dt] (exact checks)."""
        X = x.reshape(self.m, self.n)
        c = np.zeros((self.m + 1, self.n))
        for k in range(self.m):
            c[k] = X[k] / factorial(k)
        c[self.m] = np.asarray(u) / factorial(self.m)
        return c
