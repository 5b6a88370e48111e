"""Exact zero-order hold against the matrix exponential of the augmented system."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from fmrc.domains.integrator_chains.dynamics import Chain, continuous_matrices, zoh_matrices


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("m", [1, 2, 3, 4, 5, 6])
def test_zoh_equals_expm_of_augmented_matrix(n, m):
    dt = 0.037
    A, B = continuous_matrices(n, m)
    N = n * m
    M = np.zeros((N + n, N + n))
    M[:N, :N], M[:N, N:] = A, B
    E = expm(M * dt)
    Ad, Bd = zoh_matrices(n, m, dt)
    np.testing.assert_allclose(Ad, E[:N, :N], atol=1e-13)
    np.testing.assert_allclose(Bd, E[:N, N:], atol=1e-13)
    rng = np.random.default_rng(n * 10 + m)
    x, u = rng.normal(size=N), rng.normal(size=n)
    np.testing.assert_allclose(Chain(n, m, dt).step(x, u), E[:N, :N] @ x + E[:N, N:] @ u, atol=1e-12)


def test_interleaved_order_input_drives_the_last_derivative():
    n, m = 2, 3
    x = Chain(n, m, 0.1).step(np.zeros(6), np.array([1.0, 0.0]))
    # axis 0: position dt^3/6, velocity dt^2/2, acceleration dt; axis 1 untouched
    np.testing.assert_allclose(x, [0.1 ** 3 / 6, 0, 0.1 ** 2 / 2, 0, 0.1, 0], atol=1e-15)


def test_forward_euler_would_differ():
    # the reference's Euler step leaves position unchanged at rest for m = 2; the exact one does not
    x = Chain(1, 2, 0.05).step(np.zeros(2), np.array([1.0]))
    assert x[0] == pytest.approx(0.05 ** 2 / 2)


def test_output_polynomial_matches_the_step():
    n, m, dt = 2, 3, 0.04
    chain = Chain(n, m, dt)
    rng = np.random.default_rng(3)
    x, u = rng.normal(size=n * m), rng.normal(size=n)
    c = chain.output_polynomial(x, u)
    y_end = sum(c[k] * dt ** k for k in range(m + 1))
    np.testing.assert_allclose(y_end, chain.step(x, u)[:n], atol=1e-14)
