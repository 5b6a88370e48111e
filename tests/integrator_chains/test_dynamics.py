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


@pytest.mark.parametrize("n,m", [(1, 1), (3, 1), (2, 3), (5, 2)])
def test_step_is_the_product_with_the_zoh_matrices_bit_for_bit(n, m):
    """The step's broadcasting form makes the very products and sums of ``A @ X + outer(b, u)``."""
    rng = np.random.default_rng(n * 10 + m)
    chain = Chain(n, m, 0.05)
    A, b = chain._A, chain._b
    for _ in range(300):
        x = rng.normal(size=n * m) * rng.choice([1e-6, 1.0, 1e6])
        u = rng.normal(size=n) * rng.choice([1e-3, 1.0, 1e3])
        expected = (A @ x.reshape(m, n) + np.outer(b, u)).reshape(-1)
        assert np.array_equal(chain.step(x, u), expected)


def test_box_membership_by_comparisons_gives_the_verdict_of_the_unit_rows_product():
    """`Polytope.contains` tests a box by comparing floats: the same verdict as Hn y <= Kn + tol,
    on faces (y exactly on a bound, or within the tolerance of it), off them, with rows scaled
    and with NaN or infinity in y."""
    from fmrc.domains.integrator_chains.polytope import Polytope

    rng = np.random.default_rng(7)
    for _ in range(400):
        d = int(rng.integers(1, 5))
        lo = rng.normal(size=d)
        hi = lo + rng.random(d) * rng.choice([0.0, 1e-9, 1.0, 5.0])
        box = Polytope.box(lo, hi)
        if rng.random() < 0.3:
            box = Polytope(box.H * rng.choice([2.0, 1e-3, 7.0]), box.K.copy())
        assert box._axis_faces is not None
        for _ in range(20):
            if rng.random() < 0.5:
                y = lo + (hi - lo) * rng.uniform(-0.2, 1.2, size=d)
            else:
                y = np.where(rng.random(d) < 0.5, lo, hi) + rng.choice([0.0, 1e-9, -1e-9, 1.5e-9, 2e-9])
            if rng.random() < 0.05:
                y[rng.integers(d)] = rng.choice([np.nan, np.inf, -np.inf])
            with np.errstate(invalid="ignore"):  # 0 * inf in the product
                expected = bool(np.all(box.Hn @ y <= box.Kn + 1e-9))
                assert box.contains(y) == expected and box.contains_values(y.tolist()) == expected
    slanted = Polytope(np.array([[1.0, 1.0], [-1.0, 0.0]]), np.array([1.0, 0.0]))
    assert slanted._axis_faces is None and slanted.contains(np.array([0.5, 0.5])) and \
        not slanted.contains_values([0.6, 0.5])
