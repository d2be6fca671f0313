"""sg.h product integrals (VSGL_MATH.md §1.5) against float64 closed forms."""
import numpy as np
import pytest

from vsgl_cl import sgmath


def _axes(theta):
    a = np.tile([0.0, 0.0, 1.0], (len(theta), 1))
    b = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], 1)
    return a, b


def _exact(l1, l2, theta):
    """2 pi (e^{lm - l1 - l2} - e^{-lm - l1 - l2}) / lm with lm = |l1 xi1 + l2 xi2| (float64), the
    exponent lm - l1 - l2 written as -l1 l2 |xi1 - xi2|^2 / (lm + l1 + l2), an identity that float64
    needs too once l ~ 2^41."""
    chord2 = 4 * np.sin(theta / 2) ** 2
    lm = np.sqrt(np.maximum((l1 + l2) ** 2 - l1 * l2 * chord2, 0))
    e = -l1 * l2 * chord2 / np.maximum(lm + l1 + l2, 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = 2 * np.pi * np.exp(e) * -np.expm1(-2 * lm) / lm
    return np.where(lm > 1e-12, v, 4 * np.pi * np.exp(e))


@pytest.mark.parametrize("l1,l2", [(0.0, 0.0), (1e-6, 1e-6), (0.5, 2.0), (10.0, 10.0), (100.0, 3.0), (1e4, 1e4),
                                   (1e6, 10.0), (2.0 ** 41, 2.0 ** 41)])
def test_exact_product_integral(l1, l2):
    theta = np.array([0.0, 1e-3, 0.01, 0.1, 0.5, 1.0, 2.0, 3.0, np.pi])
    a, b = _axes(theta)
    got = sgmath.sg_product_integral(a, np.full(len(theta), l1), b, np.full(len(theta), l2)).astype(np.float64)
    want = _exact(np.float64(np.float32(l1)), np.float64(np.float32(l2)), np.float64(np.arccos(np.float32(np.cos(theta)))))
    assert np.all(np.isfinite(got)) and np.all(got >= 0)
    # conjugate log-amplitude (~1e-6) times exp: relative 1e-4 where the value is representable,
    # and the exponent's float32 rounding where it is tiny (absolute 1e-30).
    mask = want > 1e-30
    tol = 2e-4 + 1e-6 * np.abs(np.log(want[mask]))
    assert np.all(np.abs(got[mask] - want[mask]) <= tol * want[mask]), (got, want)
    assert np.all(got[~mask] <= 1e-28)


@pytest.mark.parametrize("l1,l2", [(50.0, 50.0), (200.0, 20.0), (1e3, 1e3)])
def test_iwasaki_approximation_is_close_for_sharp_lobes(l1, l2):
    theta = np.array([0.0, 0.05, 0.1])
    a, b = _axes(theta)
    got = sgmath.sg_product_integral(a, np.full(3, l1), b, np.full(3, l2), approximate=True)
    # The approximation replaces the sphere by its tangent plane: exact to O(1/lam) for sharp lobes.
    np.testing.assert_allclose(got, _exact(l1, l2, theta), rtol=5.0 / min(l1, l2) + 1e-4)
