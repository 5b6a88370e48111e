"""The error tube of the bounded-noise oracle and of the reference controller's noisy flight.

A nominal motion x_nom (noise-free, input v) is tracked by the correction
c_j = K·(x̂ − x_nom) per output axis, computed from the MEASURED state x̂ = x + η at the start
of every block of M periods and held over the block; the plant gets u = v + c and is driven by
u + ξ.  Per axis the block error e_j = x − x_nom at block starts obeys

    e_{j+1} = F e_j + b_M K η_j + G ξ_j,    F = A^M + b_M K,

with (A^M, b_M, G) of ``dynamics.block_matrices`` and K the deadbeat gain (F^m = 0, Ackermann's
formula).  From e_0 = 0 (Xinit is known exactly), e_j = Σ_{i<m} F^i (b_M K η + G ξ) over the last
m blocks only: the error never depends on more than m blocks of noise, so its bound holds for the
whole trial, however long the hidden duration.  With |ξ_l| <= r_ξ and |η| <= r_η componentwise:

* state error at block starts: Ē = Σ_i |F^i b_M K| r_η + Σ_i Σ_l |F^i G_l| r_ξ (exact support);
* correction: |c| = |K e + K η| <= Σ_i |K F^i b_M K| r_η + Σ_i Σ_l |K F^i G_l| r_ξ + |K| r_η = C;
* output between block starts, s in [0, M·h]: e_0(s) = Σ_k s^k/k! e_k + s^m/m! (c + ξ̄) with every
  coefficient nonnegative and increasing in s, so |y − y_nom| <= E = Σ_k (Mh)^k/k! Ē_k + (Mh)^m/m! (C + r_ξ)
  at every instant, between samples included.

So if the nominal motion keeps its output at distance E (per axis, a box) from every obstacle
and from Y's boundary, reaches every goal shrunk by E, and uses inputs in U shrunk by C, the true
output satisfies the same specification for every admissible noise.  ``tubes`` lists the blocks M
whose C fits in U, tightest margin first; the oracle (``oracle.decide``) and the controller use them.
"""

from __future__ import annotations

import math
from functools import lru_cache

import msgspec
import numpy as np

from .dynamics import block_matrices
from .instance import BoundedNoise, GaussianNoise, NoiseFile, NoNoise
from .polytope import Polytope

BLOCKS = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128)
MAX_BLOCK_SECONDS = 4.0  # longer blocks only widen the tube (the ξ term grows as (M h)^m)
STOCHASTIC_SIGMAS = 3.0  # the controller's bounded stand-in for Gaussian noise: ±3σ per component


class Tube(msgspec.Struct, frozen=True):
    """The feedback the robust proof assumes and the margins it proves (see the module docstring)."""

    block: int  # M: periods per correction
    gain: list[float]  # K (m,): c = K·(x̂ − x_nom) on each axis's m components
    margin: list[float]  # E (n,): |y − y_nom| <= E at every instant
    correction: list[float]  # C (n,): |c| <= C
    state_error: list[list[float]]  # Ē (m, n): |x − x_nom| at block starts


def deadbeat_gain(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """K with (A + b K)^m = 0 (Ackermann's formula for the characteristic polynomial z^m)."""
    m = len(b)
    ctrb = np.column_stack([np.linalg.matrix_power(A, i) @ b for i in range(m)])
    last = np.linalg.solve(ctrb.T, np.eye(m)[-1])  # e_m^T ctrb^{-1}
    return -last @ np.linalg.matrix_power(A, m)


@lru_cache(maxsize=1024)
def _gains(m: int, period: float, block: int) -> tuple[np.ndarray, ...]:
    """K and the per-unit-noise bounds of the module docstring: |F^i b_M K| summed (m x m),
    Σ_l |F^i G_l| summed (m,), and the same seen through K (for the correction)."""
    AM, bM, G = block_matrices(m, period, block)
    K = deadbeat_gain(AM, bM)
    F = AM + np.outer(bM, K)
    powers = [np.eye(m)]
    for _ in range(m - 1):
        powers.append(F @ powers[-1])
    eta_to_e = sum(np.abs(P @ np.outer(bM, K)) for P in powers)
    xi_to_e = sum(np.abs(P @ G).sum(axis=1) for P in powers)
    eta_to_c = sum(np.abs(K @ P @ np.outer(bM, K)) for P in powers) + np.abs(K)
    xi_to_c = sum(float(np.abs(K @ P @ G).sum()) for P in powers)
    return K, eta_to_e, xi_to_e, eta_to_c, xi_to_c


def tube(m: int, period: float, block: int, r_xi: np.ndarray, r_eta: np.ndarray) -> Tube:
    """The tube of block M for noise bounds r_xi (n,) and r_eta (m, n) (row k: the k-th derivative)."""
    K, eta_to_e, xi_to_e, eta_to_c, xi_to_c = _gains(m, float(period), block)
    Ebar = eta_to_e @ r_eta + np.outer(xi_to_e, r_xi)  # (m, n)
    C = eta_to_c @ r_eta + xi_to_c * r_xi  # (n,)
    T = block * period
    weights = np.array([T**k / math.factorial(k) for k in range(m)])
    E = weights @ Ebar + T**m / math.factorial(m) * (C + r_xi)
    return Tube(block, K.tolist(), E.tolist(), C.tolist(), Ebar.tolist())


def _half_widths(model, dim: int, sigmas: float | None) -> np.ndarray | None:
    """|w| <= r componentwise for every w the model can draw; None if unbounded (Gaussian) and
    ``sigmas`` is None."""
    if isinstance(model, NoNoise):
        return np.zeros(dim)
    if isinstance(model, GaussianNoise):
        if sigmas is None:
            return None
        return sigmas * np.sqrt(np.maximum(np.diag(np.asarray(model.cov, float)), 0.0))
    poly = model.polytope("noise")
    box = poly.box_bounds()
    if box is None:
        box = bounding_box(poly)
    return np.maximum(np.abs(box[0]), np.abs(box[1]))


def bounding_box(poly: Polytope) -> tuple[np.ndarray, np.ndarray]:
    """Per axis the polytope's extent (±inf where it is unbounded), by 2·dim linear programmes."""
    from scipy.optimize import linprog

    lo, hi = np.full(poly.dim, -np.inf), np.full(poly.dim, np.inf)
    for j in range(poly.dim):
        for sign in (1.0, -1.0):
            c = np.zeros(poly.dim)
            c[j] = sign
            res = linprog(c, A_ub=poly.H, b_ub=poly.K, bounds=[(None, None)] * poly.dim, method="highs")
            if res.status == 0:
                if sign > 0:
                    lo[j] = res.fun
                else:
                    hi[j] = -res.fun
    return lo, hi


def noise_bounds(noise: NoiseFile, n: int, m: int, sigmas: float | None = None
                 ) -> tuple[np.ndarray, np.ndarray] | None:
    """(r_xi (n,), r_eta (m, n)) or None when a part is Gaussian (unbounded) and ``sigmas`` is None.
    The sensor's component i*n + j is derivative i of axis j (the state's interleaved order)."""
    r_xi = _half_widths(noise.process, n, sigmas)
    r_eta = _half_widths(noise.sensor, n * m, sigmas)
    if r_xi is None or r_eta is None:
        return None
    return r_xi, r_eta.reshape(m, n)


def is_stochastic(noise: NoiseFile) -> bool:
    return isinstance(noise.process, GaussianNoise) or isinstance(noise.sensor, GaussianNoise)


def is_bounded(noise: NoiseFile) -> bool:
    return all(isinstance(p, (NoNoise, BoundedNoise)) for p in (noise.process, noise.sensor))


def tubes(m: int, period: float, u_half: np.ndarray, r_xi: np.ndarray, r_eta: np.ndarray,
          keep: float = 0.05) -> list[Tube]:
    """Tubes whose correction leaves at least the fraction ``keep`` of U's half-width to the
    nominal input, narrowest margin first."""
    out = []
    for M in BLOCKS:
        if M > 1 and M * period > MAX_BLOCK_SECONDS:
            break
        t = tube(m, period, M, r_xi, r_eta)
        if np.all(np.isfinite(t.margin)) and np.all(np.asarray(t.correction) <= (1.0 - keep) * u_half):
            out.append(t)
    return sorted(out, key=lambda t: max(t.margin))
