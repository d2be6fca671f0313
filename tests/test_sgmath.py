"""vsgl_cl.sgmath (the device's own SG functions, cl_kernels/sg.h) against float64 oracles
(tests/sg_oracles.py: closed forms and scipy quadrature written from VSGL_MATH.md).

Two kinds of bound, kept apart so a failure says which one broke:
- *device vs the same formula in float64*: float32 epsilon x the formula's condition. These catch
  float32 bugs (cancellation, overflow, wrong branch) at every lam, including where the
  approximation itself is poor.
- *device vs the exact integral (quadrature)*: the published accuracy of the approximation
  (VSGL_MATH.md §1.6, §5.3c), quoted beside each bound, or, where §1.6/§5.3c give no number,
  the approximation's own float64 error measured here, with a margin.

EPS = FLT_EPSILON = 2^-23 throughout.
"""
from __future__ import annotations

import math
import os
import re

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import sg_oracles as O
from vsgl_cl import sgmath

EPS = float(np.finfo(np.float32).eps)      # 2^-23
FLT_MIN = float(np.finfo(np.float32).tiny)
LAM_MAX = 2.0 ** 41
# OpenCL 1.2 allows erf/erfc 16 ulp; every erf-based formula gets 16 EPS for them, times the
# condition stated where it is used.
ERF_ULP = 16 * EPS

HYPOTHESIS_EXAMPLES = int(os.environ.get("VSGL_HYPOTHESIS_EXAMPLES", "300"))

f32 = np.float32


def _lam_id(lam):
    if lam == LAM_MAX:
        return "lam=2^41"
    if lam == 2.0 ** 25:
        return "lam=2^25"
    short = f"{lam:g}"
    return f"lam={short if float(short) == lam else f'{lam:.9g}'}"


# The sharpness grid of the brief, with both sides of the Taylor switch at 0.5 (§1.9, §5.3c).
LAMS = [0.0, 1e-30, 1e-8, 1e-4, 0.01, 0.49, 0.5, 0.51, 1.0, 2.0, 5.0, 10.0, 30.0, 100.0, 1e3,
        1e5, 1e7, LAM_MAX]
LAM_PARAMS = [pytest.param(v, id=_lam_id(v)) for v in LAMS]

# Cosines: +-1, 0, +-1e-8, the horizon neighbourhood and a uniform grid, rounded to float32 (the
# oracles are evaluated at the float32 value, so input rounding is not counted as error).
Z32 = np.unique(np.concatenate([np.linspace(-1, 1, 41),
                                [-1e-8, 1e-8, -1e-3, 1e-3, -0.05, 0.05, -0.999, 0.999]]).astype(f32))
Z64 = Z32.astype(np.float64)


def _lam32(lam):
    v = f32(lam)
    return v, float(v)


def _fail_report(what, mask, err, bound, **cols):
    """An assertion message naming the worst offending inputs."""
    idx = np.flatnonzero(mask)
    worst = idx[np.argsort(-(err[idx] / np.maximum(bound[idx], 1e-300)))][:6]
    lines = [f"{what}: {len(idx)} of {mask.size} cases outside the bound; worst:"]
    for i in worst:
        parts = ", ".join(f"{k}={np.ravel(v)[i]:.9g}" for k, v in cols.items())
        lines.append(f"  {parts}, err={err[i]:.3e}, bound={bound[i]:.3e}")
    return "\n".join(lines)


def _assert_within(what, got, want, bound, **cols):
    got = np.asarray(got, np.float64)
    want = np.broadcast_to(np.asarray(want, np.float64), got.shape)
    bound = np.broadcast_to(np.asarray(bound, np.float64), got.shape)
    err = np.abs(got - want)
    bad = ~(err <= bound)
    assert not bad.any(), _fail_report(what, bad, err, bound, got=got, want=want, **cols)


# =========================================================================================== §1.2
@pytest.mark.parametrize("lam", LAM_PARAMS + [pytest.param(1e-38, id="lam=1e-38"),
                                              pytest.param(0.1, id="lam=0.1"),
                                              pytest.param(2.0 ** 25, id="lam=2^25")])
def test_sg_integral(lam):
    """4 pi E(-2 lam) vs 2 pi (1 - e^{-2 lam})/lam in float64 (expm1). Bound 4 EPS relative:
    E(x) = expm1(x)/x has condition <= 1 in x (expm1 keeps relative accuracy), so the error is the
    rounding of expm1, one divide and the 4 pi scale; measured <= 1e-7 (0.8 EPS) on PoCL. A
    naive 1 - exp(-2 lam) would be off by ~EPS/(4 lam) relative (25 EPS at 0.01, 100% at 1e-8)."""
    l32, l64 = _lam32(lam)
    got = sgmath.sg_integral(np.array([l32]))
    want = O.sg_integral(l64)
    _assert_within("sg_integral", got, want, 4 * EPS * want, lam=np.array([l64]))
    assert got.dtype == np.float32


# =========================================================================================== §1.4
def _tilt(theta, phi=0.3):
    return np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])


POLE = np.array([0.0, 0.0, 1.0])

# (lam1, lam2, axis2 angle from axis1 = pole): the §1.4 table, lam1/lam2 = 1e5 both ways with
# axes 1e-3 rad apart, wide x sharp, tiny sharpnesses, a zero sharpness and near-opposite axes.
PRODUCT_CASES = [
    pytest.param(1e4, 1e4, 1e-3, id="table-1e4-1e4-theta1e-3"),
    pytest.param(1e6, 10.0, 1e-2, id="table-1e6-10-theta1e-2"),
    pytest.param(1e5, 1.0, 1e-3, id="ratio1e5-theta1e-3"),
    pytest.param(1.0, 1e5, 1e-3, id="ratio1e-5-theta1e-3"),
    pytest.param(1e5, 1.0, 1.0, id="ratio1e5-theta1"),
    pytest.param(3.0, 7.0, 2.0, id="moderate-theta2"),
    pytest.param(0.01, 1e3, 0.5 * math.pi, id="wide-x-sharp-orthogonal"),
    pytest.param(1e-8, 1e-3, 1.0, id="tiny-lams"),
    pytest.param(0.0, 5.0, 1.0, id="lam1=0"),
    pytest.param(1.0, 1.0, math.pi, id="opposite-lam1"),
    pytest.param(2.0, 2.0, math.pi - 1e-4, id="near-opposite-lam2"),
    pytest.param(1e3, 1e3, math.pi - 1e-4, id="near-opposite-lam1e3"),
    pytest.param(2.0 ** 41, 1.0, 1e-3, id="lam1=2^41"),
]


# A fixed generic rotation: with axis1 at the pole the float32 axes are unusually precise (their
# small components carry tiny absolute errors), so every case also runs in a generic orientation.
_ROT = np.linalg.qr(np.random.default_rng(2024).normal(size=(3, 3)))[0]
ORIENTS = [pytest.param(False, id="pole"), pytest.param(True, id="generic")]


def _product_inputs(lam1, lam2, theta, generic=False, phi=0.3):
    rot = _ROT if generic else np.eye(3)
    a1 = (rot @ POLE)[None].astype(f32)
    a2 = (rot @ _tilt(theta, phi))[None].astype(f32)
    l1, l2 = f32([lam1]), f32([lam2])
    return a1, l1, a2, l2


def _product_bounds(a1, l1, a2, l2, lam_m, la_exact):
    """Bounds for (lam, log_a, axis) of a product of float32 inputs.
    - lam = |lam1 xi1 + lam2 xi2|: a few roundings, plus the cancellation of |u| when the lobes
      oppose: float32 axes carry ~EPS each, so |u| is known to ~EPS (lam1 + lam2) absolute.
      Bound 4 EPS (lam + lam1 + lam2).
    - log_a = -lam1 lam2 |xi1 - xi2|^2 / (lam + lam1 + lam2) has no cancellation: ~6 roundings,
      bound 8 EPS relative; plus (2 EPS/|xi1 - xi2|)^2 relative, the ambiguity of |d|^2 between
      the float32 (not exactly unit) inputs the device sees and their float64 normalisation.
    - axis direction: 4 EPS (1 + (lam1 + lam2)/lam), the condition of u/|u| under the inputs'
      rounding (large when the lobes nearly cancel).
    - lam and log_a also get EPS absolute: an error d in either changes G1 G2 by at most 2d
      relative, so d < EPS is below float32 resolution. It covers lam1 lam2 and |u|^2
      underflowing to 0 for sharpnesses below ~1e-19 (e.g. log_a = 0 for lam1 = lam2 = 1e-30
      instead of -2e-30)."""
    s = l1.astype(np.float64) + l2.astype(np.float64)
    d = O.unit(a1) - O.unit(a2)
    d2 = np.sum(d * d, -1)
    with np.errstate(divide="ignore"):
        la_rtol = 8 * EPS + np.where(d2 > 0, 4 * EPS ** 2 / np.where(d2 > 0, d2, 1.0), 0.0)
    lam_tol = 4 * EPS * (lam_m + s) + EPS
    with np.errstate(divide="ignore", invalid="ignore"):
        ang_tol = 4 * EPS * (1 + np.where(lam_m > 0, s / lam_m, np.inf))
    return lam_tol, la_rtol * np.abs(la_exact) + EPS, ang_tol


def _angle(u, v):
    u, v = np.asarray(u, np.float64), np.asarray(v, np.float64)
    return np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.sum(u * v, -1))


def _check_product_exact(a1, l1, a2, l2, what):
    """sg_product against the float64 product of its inputs clamped to LAM_MAX (sg.h clamps them)."""
    ax, lam, la = sgmath.sg_product(a1, l1, a2, l2)
    l1, l2 = np.minimum(l1, f32(LAM_MAX)), np.minimum(l2, f32(LAM_MAX))
    oax, olam, ola, onaive = O.sg_product(a1, l1.astype(np.float64), a2, l2.astype(np.float64))
    lam_tol, la_tol, ang_tol = _product_bounds(a1, l1, a2, l2, olam, ola)
    cols = dict(lam1=l1, lam2=l2, theta=_angle(a1, a2))
    _assert_within(f"{what}: lam", lam, olam, lam_tol, **cols)
    _assert_within(f"{what}: log_a", la, ola, la_tol, **cols)
    assert np.all(la <= 0), f"{what}: log_a > 0: {la[la > 0]}"
    ok = olam > 1e-19   # below, |u|^2 underflows and the axis is the fallback (lam ~ 0: irrelevant)
    _assert_within(f"{what}: axis angle", _angle(ax, oax)[ok], 0.0, ang_tol[ok],
                   **{k: v[ok] for k, v in cols.items()})
    _assert_within(f"{what}: |axis| - 1", np.linalg.norm(ax.astype(np.float64), axis=-1), 1.0, 4 * EPS, **cols)
    return ax, lam, la, olam


@pytest.mark.parametrize("generic", ORIENTS)
@pytest.mark.parametrize("lam1, lam2, theta", PRODUCT_CASES)
def test_sg_product_matches_exact(lam1, lam2, theta, generic):
    """lam, log_a and axis vs the exact float64 product (§1.4) of the normalised float32 inputs,
    bounds in _product_bounds (float32 EPS x condition)."""
    _check_product_exact(*_product_inputs(lam1, lam2, theta, generic), "sg_product")


@pytest.mark.parametrize("lam1, lam2, theta, doc_value", [
    pytest.param(1e4, 1e4, 1e-3, -0.00250, id="lam1e4-lam1e4-theta1e-3"),
    pytest.param(1e6, 10.0, 1e-2, -5.0e-4, id="lam1e6-lam10-theta1e-2"),
])
def test_sg_product_log_amplitude_table(lam1, lam2, theta, doc_value):
    """The §1.4 float32 table: the stable log-amplitude is the exact one (the naive float32
    lam - lam1 - lam2 gives -0.00195 and 0.0). Against the float64 exact value lam_m - lam1 - lam2
    (float64 keeps ~16 - log10((lam1 + lam2)/|ln A|) ~ 9 digits of it here, checked against the
    conjugate form too): 8 EPS relative; against the table's printed digits: 0.5%."""
    a1, l1, a2, l2 = _product_inputs(lam1, lam2, theta)
    _, _, la = sgmath.sg_product(a1, l1, a2, l2)
    _, _, ola, onaive = O.sg_product(a1, l1.astype(np.float64), a2, l2.astype(np.float64))
    s = float(l1[0]) + float(l2[0])
    np.testing.assert_allclose(onaive, ola, rtol=0, atol=8 * np.finfo(np.float64).eps * s)  # oracle self-check
    _assert_within("log_a vs float64 lam_m - lam1 - lam2", la, onaive, 8 * EPS * abs(onaive[0]) + 8e-16 * s)
    np.testing.assert_allclose(la, doc_value, rtol=5e-3)


# Cases where G1 G2 is a normal float32 somewhere (not ln A = -2000).
IDENTITY_CASES = [p for p in PRODUCT_CASES if p.id != "near-opposite-lam1e3"]


@pytest.mark.parametrize("generic", ORIENTS)
@pytest.mark.parametrize("lam1, lam2, theta", IDENTITY_CASES)
def test_sg_product_pointwise_identity(lam1, lam2, theta, generic):
    """G1(w) G2(w) = exp(log_a) G(w; axis, lam) at random w (§9 oracle 2), in the log domain, where
    G1 G2 >= e^-80 (a normal float32). Each output is a float32 with its own rounding, so the
    exponent is known to 4 EPS (1 + |log_a| + |ln G(w; axis, lam)| + (lam1 + lam2) |w - axis|):
    relative EPS on lam and log_a, EPS on the axis direction amplified by lam |w - axis|, with
    lam1 + lam2 covering the direction's condition when the lobes cancel. That is ~1e-5 relative
    for moderate exponents; the measured ratio err/bound is printed on failure."""
    a1, l1, a2, l2 = _product_inputs(lam1, lam2, theta, generic)
    ax, lam, la = sgmath.sg_product(a1, l1, a2, l2)
    xi1, xi2 = O.unit(a1)[0], O.unit(a2)[0]
    axis = O.unit(ax.astype(np.float64))[0]
    lm = float(lam[0])
    rng = np.random.default_rng(7)
    w = rng.normal(size=(4000, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    # half of the samples within a few widths of the product's peak, where G is not underflowed
    k = max(lm, 1.0)
    t = rng.normal(size=(2000, 3)) * (rng.uniform(0, 8, size=(2000, 1)) / math.sqrt(k))
    w[:2000] = O.unit(axis + t - np.outer(t @ axis, axis))
    lhs = O.sg_log_eval(w, xi1, float(l1[0])) + O.sg_log_eval(w, xi2, float(l2[0]))
    lng = O.sg_log_eval(w, axis, lm)
    rhs = float(la[0]) + lng
    keep = lhs >= -80
    assert keep.sum() > 100
    dist = np.linalg.norm(w - axis, axis=1)
    _, la_tol, _ = _product_bounds(a1, l1, a2, l2, np.float64(lm), np.float64(la[0]))
    tol = 4 * EPS * (1 + abs(float(la[0])) + np.abs(lng) + (float(l1[0]) + float(l2[0])) * dist) + la_tol
    err = np.abs(np.expm1(rhs[keep] - lhs[keep]))      # relative error of the value
    _assert_within("G1 G2 vs exp(log_a) G(axis, lam): relative", err, 0.0, tol[keep], lnG1G2=lhs[keep])


def test_sg_product_random():
    """2000 random products: lam log-uniform in [1e-6, 1e8], axes uniform or 1e-5..1 rad apart;
    the same bounds as test_sg_product_matches_exact."""
    rng = np.random.default_rng(3)
    n = 2000
    a1 = rng.normal(size=(n, 3))
    a1 /= np.linalg.norm(a1, axis=1, keepdims=True)
    a2 = rng.normal(size=(n, 3))
    a2 /= np.linalg.norm(a2, axis=1, keepdims=True)
    # second half: a2 = a1 rotated by 10^U(-5, 0) rad about a random perpendicular
    h = n // 2
    perp = np.cross(a1[h:], rng.normal(size=(n - h, 3)))
    perp /= np.linalg.norm(perp, axis=1, keepdims=True)
    ang = 10.0 ** rng.uniform(-5, 0, size=(n - h, 1))
    a2[h:] = a1[h:] * np.cos(ang) + perp * np.sin(ang)
    l1 = f32(10.0 ** rng.uniform(-6, 8, n))
    l2 = f32(10.0 ** rng.uniform(-6, 8, n))
    _check_product_exact(a1.astype(f32), l1, a2.astype(f32), l2, "sg_product random")


@pytest.mark.parametrize("lam", [pytest.param(v, id=_lam_id(v)) for v in
                                 [0.0, 1e-30, 1e-4, 1.0, 1e3, 1e7, LAM_MAX]])
@pytest.mark.parametrize("eps_angle", [0.0, 1e-7, 1e-4], ids=["exact", "1e-7", "1e-4"])
@pytest.mark.parametrize("ratio", [1.0, 1.0 + 1e-6], ids=["equal", "1+1e-6"])
def test_sg_product_near_opposite(lam, eps_angle, ratio):
    """xi2 ~ -xi1, lam1 ~ lam2 (§1.4, §7 #5): u cancels, the axis is arbitrary; outputs must be
    finite (no NaN from 0/0), log_a <= 0 and ~ -2 lam (8 EPS relative: no cancellation in the
    conjugate form), lam >= 0 within the cancellation bound of _product_bounds, |axis| = 1."""
    rng = np.random.default_rng(11)
    a1 = rng.normal(size=(16, 3))
    a1 /= np.linalg.norm(a1, axis=1, keepdims=True)
    perp = np.cross(a1, rng.normal(size=(16, 3)))
    perp /= np.linalg.norm(perp, axis=1, keepdims=True)
    a2 = -a1 * math.cos(eps_angle) + perp * math.sin(eps_angle)
    a1, a2 = a1.astype(f32), a2.astype(f32)
    l1 = np.full(16, lam, f32)
    l2 = np.full(16, lam * ratio, f32)
    ax, lm, la = sgmath.sg_product(a1, l1, a2, l2)
    assert np.all(np.isfinite(ax)) and np.all(np.isfinite(lm)) and np.all(np.isfinite(la))
    assert np.all(la <= 0) and np.all(lm >= 0)
    _check_product_exact(a1, l1, a2, l2, "near-opposite")


def test_sg_product_of_capped_lobes():
    """Aligned lobes at the 2^41 cap (§1.9): the product is exactly lam = 2^42 (no cap is applied
    to products: lam <= lam1 + lam2), log_a = 0, the axis exact, nothing overflows."""
    a = np.tile(POLE, (1, 1)).astype(f32)
    ax, lam, la = sgmath.sg_product(a, f32([LAM_MAX]), a, f32([LAM_MAX]))
    assert lam[0] == f32(2.0 ** 42) and la[0] == 0.0 and np.array_equal(ax, a)


# =========================================================================================== §1.6
def _hemi_bound(lam):
    """(rtol, atol/peak) for the §1.6 approximation vs the exact hemispherical integral.
    atol = 0 means the relative bound holds for every z; otherwise relative holds for z >= 0 and
    rtol |exact| + atol peak everywhere (peak = value at z = 1)."""
    if lam <= 0.01:
        return 1e-6, 0.0    # the fit is exact as lam -> 0 (float64: 2e-9 at 0.01); float32 ~1e-7
    if lam <= 1:
        return 2e-4, 0.0    # §1.6 "about 1e-4 relative for lam <= 1"; float64 1.43e-4 (lam = 1, z < -0.5)
    if lam <= 2:
        return 3.5e-3, 0.0  # §1.6 "up to 3e-3 at lam = 2"; float64 3.28e-3 (z <= -0.5)
    if lam <= 30:
        # §1.6 gives no number for 2 < lam < 30. Measured in float64, z >= 0: 3.4e-3 (5),
        # 4.5e-3 (10), 1.9e-3 (30); |err|/peak: 3.2e-3, 4.4e-3, 1.4e-3.
        return 5e-3, 5e-3
    if lam <= 1e3:
        # §1.6 "for lam >= 30 relative error large only where the absolute value is tiny";
        # float64 z >= 0: 7.4e-4 (100), 8.1e-5 (1e3); |err|/peak 5.7e-4, 6.3e-5.
        return 1e-3, 1e-3
    return 2e-6, 2e-6       # the fit becomes exact; float64 6.6e-7 at 1e5 (z = 1e-3), float32 ~1e-7


def _check_vs_exact(what, got, exact, peak, rtol, atol, z):
    got = np.asarray(got, np.float64)
    above = z >= 0 if atol > 0 else np.ones_like(z, bool)
    _assert_within(f"{what} (relative{', z >= 0' if atol > 0 else ''})", got[above], exact[above],
                   rtol * np.abs(exact[above]), z=z[above])
    if atol > 0:
        _assert_within(f"{what} (rtol |exact| + atol peak, all z)", got, exact,
                       rtol * np.abs(exact) + atol * peak, z=z)


@pytest.mark.parametrize("lam", LAM_PARAMS)
def test_sg_hemisphere_integral_vs_quadrature(lam):
    """int_H G vs 2 pi int_0^1 exp(lam (mu z - 1)) I0(lam sqrt(1-mu^2) sqrt(1-z^2)) dmu; bounds
    in _hemi_bound (published §1.6 accuracy where there is one)."""
    l32, l64 = _lam32(lam)
    rtol, atol = _hemi_bound(l64)
    got = sgmath.sg_hemisphere_integral(Z32, np.full_like(Z32, l32))
    exact = O.vec(O.hemisphere_integral_quad, Z64, l64)
    _check_vs_exact(f"sg_hemisphere_integral {_lam_id(lam)}", got, exact, float(O.hemi_U0(l64)), rtol, atol, Z64)


@pytest.mark.parametrize("lam", LAM_PARAMS)
def test_vmf_hemisphere_fraction_vs_quadrature(lam):
    """Fraction of the normalised lobe above the horizon vs quadrature / (2 pi (1 - e^{-2 lam})/lam);
    same bounds as the integral (the normalisation is exact); peak = 1/(1 + e^-lam)."""
    l32, l64 = _lam32(lam)
    rtol, atol = _hemi_bound(l64)
    got = sgmath.vmf_hemisphere_fraction(Z32, np.full_like(Z32, l32))
    exact = O.vec(O.vmf_hemisphere_fraction_quad, Z64, l64)
    _check_vs_exact(f"vmf_hemisphere_fraction {_lam_id(lam)}", got, exact, 1 / (1 + math.exp(-l64)), rtol, atol, Z64)


@pytest.mark.parametrize("lam", LAM_PARAMS)
def test_hemisphere_functions_vs_float64_formula(lam):
    """Device vs the §1.6 formula in float64 at the same float32 inputs: 16 EPS (|value| + peak).
    16 EPS: OpenCL's 16-ulp erf, condition ~1 in tau z. The peak term: below the horizon
    s = 1/2 + erf(tau z)/(2 erf(tau)) cancels toward 0, so the error there is absolute."""
    l32, l64 = _lam32(lam)
    lv = np.full_like(Z32, l32)
    want = O.tokuyoshi2022_hemisphere(Z64, l64)
    peak = float(O.hemi_U0(l64))
    _assert_within(f"sg_hemisphere_integral vs float64 formula {_lam_id(lam)}",
                   sgmath.sg_hemisphere_integral(Z32, lv), want, ERF_ULP * (np.abs(want) + peak), z=Z64)
    want = O.tokuyoshi2022_vmf_fraction(Z64, l64)
    _assert_within(f"vmf_hemisphere_fraction vs float64 formula {_lam_id(lam)}",
                   sgmath.vmf_hemisphere_fraction(Z32, lv), want, ERF_ULP * (np.abs(want) + 1), z=Z64)


EXTREME_LAMS = LAMS + [0.1, 3.0, 50.0, 87.0, 100.0, 104.0, 2.0 ** 25,
                       float(np.nextafter(f32(0.5), f32(0))), float(np.nextafter(f32(0.5), f32(1)))]


@pytest.mark.parametrize("lam", [pytest.param(v, id=_lam_id(v)) for v in sorted(set(EXTREME_LAMS))])
def test_hemisphere_exact_at_poles(lam):
    """z = 1: U0 = 2 pi E(-lam); z = -1: L0 = 2 pi e^-lam E(-lam) (§1.6), exact forms, so 4 EPS
    relative (s is exactly 1 or 0 there), plus FLT_MIN absolute where e^-lam is subnormal
    (87 < lam < 104) and loses its relative precision. The vMF fraction: 1/(1 + e^-lam) and
    e^-lam/(1 + e^-lam)."""
    l32, l64 = _lam32(lam)
    z = f32([1.0, -1.0])
    lv = np.full(2, l32)
    want = np.array([O.hemi_U0(l64), O.hemi_L0(l64)])
    _assert_within(f"hemisphere at z = +-1 {_lam_id(lam)}", sgmath.sg_hemisphere_integral(z, lv), want,
                   4 * EPS * want + FLT_MIN, z=z)
    e = math.exp(-l64)
    want = np.array([1 / (1 + e), e / (1 + e)])
    _assert_within(f"vmf fraction at z = +-1 {_lam_id(lam)}", sgmath.vmf_hemisphere_fraction(z, lv), want,
                   4 * EPS * want + FLT_MIN, z=z)


# =========================================================================================== §5.3c
Z_NEAR = 0.2   # "near z ~ 0" of §5.3c: measured, the z >= 0 errors above 3e-3 all lie in z < 0.2


def _psi_bound(lam, z):
    """(rtol per z, atol/peak) of the §5.3c accurate formula vs the exact Psi; atol = 0 means
    relative for every z. Published numbers: <= 1e-5 for lam <= 0.5, <= 3e-4 at lam = 1,
    lam = 2..30 above the horizon <= 3e-3 and up to 6.4e-3 near z ~ 0, below-horizon tails
    'relatively wrong but absolutely tiny'."""
    one = np.ones_like(z)
    if lam <= 0.01:
        return 1e-6 * one, 0.0         # exact as lam -> 0; float64 7.7e-8 at 0.01; float32 ~1e-7
    if lam <= 0.51:
        # §5.3c "<= 1e-5 for lam <= 0.5": measured 1.36e-5 at lam = 0.49 near z = 0 in float64 as
        # well as on the device (the fit's own error; 2.2e-5 at lam = 0.3), so 1.5e-5.
        return 1.5e-5 * one, 0.0
    if lam <= 1:
        return 3e-4 * one, 0.0         # §5.3c "<= 3e-4 for lam = 1"; float64 2.46e-4 (z <= -0.5)
    if lam <= 1e3:
        # §5.3c, lam = 2..30 (and held to the same at 100 and 1e3, where float64 gives 2.5e-4 and
        # 3e-5): 3e-3 for z >= 0.2, 6.5e-3 (the quoted 6.4e-3, rounded) for 0 <= z < 0.2; below
        # the horizon the absolute error <= the above-horizon bound x peak (float64 |err|/peak:
        # 3.7e-4, 1.5e-3, 9.7e-4, 1.8e-4 at lam = 2, 5, 10, 30).
        return np.where(z >= Z_NEAR, 3e-3, 6.5e-3), 3e-3
    return 1e-5 * one, 1e-6            # exact asymptotically; float64 1.6e-7 at 1e5; float32 1e-7


@pytest.mark.parametrize("lam", LAM_PARAMS)
def test_clamped_cosine_accurate_vs_quadrature(lam):
    """Psi = (1/pi) int G max(cos, 0) vs 2 int_0^1 mu exp(lam (mu z - 1)) I0(...) dmu; bounds in
    _psi_bound; peak = Psi(1, lam) = 2 U(lam)."""
    l32, l64 = _lam32(lam)
    rtol, atol = _psi_bound(l64, Z64)
    got = sgmath.sg_clamped_cosine_integral(Z32, np.full_like(Z32, l32), method="accurate")
    exact = O.vec(O.clamped_cosine_quad, Z64, l64)
    peak = 2 * float(O.cos_U(l64))
    got = got.astype(np.float64)
    above = Z64 >= 0 if atol > 0 else np.ones_like(Z64, bool)
    _assert_within(f"Psi accurate {_lam_id(lam)} (relative{', z >= 0' if atol > 0 else ''})", got[above],
                   exact[above], rtol[above] * np.abs(exact[above]), z=Z64[above])
    if atol > 0:
        _assert_within(f"Psi accurate {_lam_id(lam)} (all z, atol {atol:g} x peak)", got, exact,
                       np.where(above, rtol * np.abs(exact), 0) + atol * peak, z=Z64)


@pytest.mark.parametrize("lam", LAM_PARAMS)
def test_clamped_cosine_accurate_vs_float64_formula(lam):
    """Device vs the §5.3c formula in float64 (exact U, L) at the same float32 inputs:
    16 EPS (|value| + peak): OpenCL's 16-ulp erfc, condition ~1 in t z; the peak term covers the
    cancellation of f toward 0 below the horizon. U and L at the Taylor switch are exercised on
    both sides (0.49 / 0.5 / 0.51)."""
    l32, l64 = _lam32(lam)
    got = sgmath.sg_clamped_cosine_integral(Z32, np.full_like(Z32, l32))
    want = O.tokuyoshi2024_psi(Z64, l64)
    peak = 2 * float(O.cos_U(l64))
    _assert_within(f"Psi accurate vs float64 formula {_lam_id(lam)}", got, want,
                   ERF_ULP * (np.abs(want) + peak), z=Z64)


@pytest.mark.parametrize("lam", [pytest.param(v, id=_lam_id(v)) for v in sorted(set(EXTREME_LAMS))])
def test_clamped_cosine_exact_at_poles(lam):
    """Psi(1) = 2 U, Psi(-1) = 2 L (§5.3c: 'exact to rounding at z = +-1'): f is exactly 1 or 0
    there. U, L from series/closed forms in float64. Bound 1e-6 relative (~8 EPS): just above
    the Taylor switch the closed form 1 - E(-lam) cancels by a factor ~4 (lam = 0.51), plus
    FLT_MIN absolute where e^-lam is subnormal."""
    l32, l64 = _lam32(lam)
    z = f32([1.0, -1.0])
    want = 2 * np.array([O.cos_U(l64), O.cos_L(l64)])
    got = sgmath.sg_clamped_cosine_integral(z, np.full(2, l32))
    _assert_within(f"Psi at z = +-1 {_lam_id(lam)}", got, want, 1e-6 * want + FLT_MIN, z=z)


LARGE_LAMS = [pytest.param(v, id=_lam_id(v)) for v in [1e3, 1e5, 1e7, LAM_MAX]]


@pytest.mark.parametrize("lam", LARGE_LAMS)
def test_clamped_cosine_large_lambda_asymptotic(lam):
    """Sharp lobes, independent of the quadrature: for z sqrt(lam) >= 6 the clamp cuts off less
    than e^-18 of the lobe, so Psi = (1/pi) int G cos = 2 z ((1 + e^{-2 lam})/lam - (1 - e^{-2 lam})/lam^2)
    ~ 2 z/lam; the §5.3c formula tends to it (f -> z, L -> 0). Bound 3e-6 relative (16-ulp erfc
    + a few roundings). For z sqrt(lam) <= -6 the exact Psi < 1e-9 peak: the device must give
    ~0, <= 16 EPS x peak (f's cancellation is absolute)."""
    l32, l64 = _lam32(lam)
    z = np.unique(np.concatenate([Z32, f32([6.5 / math.sqrt(l64), -6.5 / math.sqrt(l64), 1e-2, -1e-2])]))
    z64 = z.astype(np.float64)
    got = sgmath.sg_clamped_cosine_integral(z, np.full_like(z, l32)).astype(np.float64)
    s = z64 * math.sqrt(l64)
    up = s >= 6
    want = O.clamped_cosine_asymptotic(z64[up], l64)
    _assert_within(f"Psi ~ 2z/lam {_lam_id(lam)}", got[up], want, 3e-6 * want, z=z64[up])
    down = s <= -6
    peak = 2 / l64
    _assert_within(f"Psi ~ 0 below the horizon {_lam_id(lam)}", got[down], 0.0, ERF_ULP * peak, z=z64[down])


# ---------------------------------------------------------------------------------- §5.3a cheap
@pytest.mark.parametrize("lam", LAM_PARAMS)
def test_sg_cosine_matches_its_closed_form(lam):
    """'sg_cosine' = 2 exp(2 lam/(2 + lam) (z - 1))/(2 + lam) (§5.3a) in float64. The exponent is
    in [-4, 0], so exp's condition is <= 4: bound 8 EPS relative."""
    l32, l64 = _lam32(lam)
    got = sgmath.sg_clamped_cosine_integral(Z32, np.full_like(Z32, l32), method="sg_cosine")
    want = O.sg_cosine_cheap(Z64, l64)
    _assert_within(f"sg_cosine closed form {_lam_id(lam)}", got, want, 8 * EPS * want, z=Z64)


@pytest.mark.parametrize("lam", [pytest.param(v, id=_lam_id(v)) for v in [0.1, 0.49, 0.5, 0.51, 1, 2, 5, 10]])
def test_sg_cosine_approximation_error(lam):
    """A documented approximation, not an accurate one: §5.3a says 10-20% well above the horizon.
    Bound: within 25% of the exact Psi for z >= 0.5, lam in [0.1, 10] (measured: 11% at 0.5,
    15% at 1, 18% at 2, 20% at 5, 21% at 10)."""
    l32, l64 = _lam32(lam)
    z = Z32[Z32 >= 0.5]
    got = sgmath.sg_clamped_cosine_integral(z, np.full_like(z, l32), method="sg_cosine")
    exact = O.vec(O.clamped_cosine_quad, z.astype(np.float64), l64)
    _assert_within(f"sg_cosine vs exact {_lam_id(lam)}", got, exact, 0.25 * exact, z=z)


def test_sg_cosine_doc_leak_examples():
    """§5.3a quotes int G max(cos, 0) (pi x Psi) at lam = 100: z = -1 exact 2e-47 vs ~1e-3 from the
    cosine-SG (it leaks below the horizon); z = 0: 8.7e-3 vs exact 2.5e-3. 2% on the quoted digits
    (z = -1: the cheap value is 1.2e-3, 'about 1e-3')."""
    z = f32([-1.0, 0.0])
    cheap = math.pi * sgmath.sg_clamped_cosine_integral(z, f32([100, 100]), method="sg_cosine")
    acc = math.pi * sgmath.sg_clamped_cosine_integral(z, f32([100, 100]))
    exact = math.pi * O.vec(O.clamped_cosine_quad, z.astype(np.float64), 100.0)
    np.testing.assert_allclose(exact, [2e-47, 2.5e-3], rtol=0.2)
    assert 0.5e-3 < cheap[0] < 2e-3
    np.testing.assert_allclose(cheap[1], 8.7e-3, rtol=2e-2)
    np.testing.assert_allclose(acc[1], 2.5e-3, rtol=2e-2)
    assert acc[0] < 1e-30


# =========================================================================================== §1.7
def test_banerjee_oracle_self_check():
    """The float64 cubic root against §1.7: the check values to 10 digits, the table to its
    printed digits, and the float64 round trip (~1e-12, §9.3) over [1e-4, 1e7]."""
    r, _ = O.banerjee_axis_length(np.array([2.0, 2.292504]))
    np.testing.assert_allclose(r, [0.5293165801, 0.5749255544], rtol=0, atol=1e-10)
    r, _ = O.banerjee_axis_length(np.array([0.1, 1, 2, 10, 100]))
    np.testing.assert_allclose(r, [0.0333, 0.3111, 0.5293, 0.8962, 0.99000], rtol=0, atol=6e-5)
    lam = np.logspace(-4, 7, 50)
    r, e = O.banerjee_axis_length(lam)
    back = r * (3 - r * r) / (e * (1 + r))
    np.testing.assert_allclose(back, lam, rtol=1e-12)


BANERJEE_LAMS = LAMS + [1e-38, 0.1, 2.292504, 8.0, float(np.nextafter(f32(8), f32(0))),
                        float(np.nextafter(f32(8), f32(9))), 1e4, 1e6, 3e7, 2.0 ** 25,
                        float(np.nextafter(f32(2 ** 25), f32(2 ** 26))), 1e8]


@pytest.mark.parametrize("lam", [pytest.param(v, id=_lam_id(v)) for v in sorted(set(BANERJEE_LAMS))])
def test_vmf_sharpness_to_axis_length(lam):
    """r = the root in [0, 1] of x^3 - lam x^2 - 3x + lam = 0 (§1.7), float64 oracle by np.roots +
    Newton. The result is a float32, so the best possible is r correctly rounded.
    - r >= 0.5: |dr| <= 1e-7 absolute ('a few 1e-8': 1.7 ulp of 2^-24; measured 6.4e-8);
    - r < 0.5: 3 ulp relative (trig solve + one Newton step, whose residual
      r (r^2 - 3) + lam (1 - r^2) cancels ~1 ulp; measured 2.5 ulp);
    - lam >= 8 (the 1 - r = e branch): |(1 - r) - e| <= 0.75 ulp(1) = 0.75 * 2^-24, i.e. 1 - r is
      as accurate as a float32 r allows (measured 0.67 ulp);
    - lam > 2^25: exactly 1 (§1.7 step 6)."""
    l32, l64 = _lam32(lam)
    got = float(sgmath.vmf_sharpness_to_axis_length(np.array([l32]))[0])
    if l64 > 2.0 ** 25:
        assert got == 1.0
        return
    r, e = O.banerjee_axis_length(np.array([l64]))
    r, e = float(r[0]), float(e[0])
    assert 0.0 <= got <= 1.0
    if r >= 0.5:
        assert abs(got - r) <= 1e-7, (got, r, got - r)
    else:
        ulp = float(np.spacing(f32(r))) if r > 0 else 2.0 ** -149
        assert abs(got - r) <= 3 * ulp + 2.0 ** -149, (got, r, (got - r) / ulp)
    if l64 >= 8:
        assert abs((1.0 - got) - e) <= 0.75 * 2.0 ** -24, (got, 1 - got, e, ((1 - got) - e) / 2.0 ** -24)


def test_vmf_sharpness_to_axis_length_check_values():
    """§1.7: lam = 2 -> 0.5293165801, lam = 2.292504 -> 0.5749255544 (to 1e-7: float32 r)."""
    got = sgmath.vmf_sharpness_to_axis_length(f32([2.0, 2.292504]))
    np.testing.assert_allclose(got, [0.5293165801, 0.5749255544], rtol=0, atol=1e-7)


def test_vmf_sharpness_to_axis_length_monotone():
    """r(lam) is increasing; in float32 non-decreasing over 6000 sorted sharpnesses in
    [1e-38, 2^41], across the lam = 8 branch switch and the 2^25 cut-off."""
    lam = np.sort(np.concatenate([f32(10.0 ** np.linspace(-38, math.log10(LAM_MAX), 5000)),
                                  f32(np.linspace(7.9, 8.1, 500)), f32(np.linspace(3.3e7, 3.4e7, 500))]))
    r = sgmath.vmf_sharpness_to_axis_length(lam)
    bad = np.flatnonzero(np.diff(r) < 0)
    assert bad.size == 0, [(float(lam[i]), float(lam[i + 1]), float(r[i]), float(r[i + 1])) for i in bad[:5]]


RS = [0.0, 1e-30, 1e-8, 1e-4, 0.01, 0.1, 0.3, 0.5, 0.5293165801, 0.5749255544, 0.7, 0.9, 0.99,
      0.999, 0.9999, 0.99999, 0.999999, 1 - 2.0 ** -24]


@pytest.mark.parametrize("r", [pytest.param(v, id=f"r={v:.10g}") for v in RS])
def test_vmf_axis_length_to_sharpness(r):
    """lam = r (3 - r^2)/((1 - r)(1 + r)) in float64 (§1.7). 1 - r is exact in float32 (Sterbenz)
    so ~6 roundings remain: 4 EPS relative (measured 1.2e-7 at r = 0.999999)."""
    r32 = f32(r)
    got = sgmath.vmf_axis_length_to_sharpness(np.array([r32]))
    want = O.banerjee_sharpness(float(r32))
    _assert_within(f"vmf_axis_length_to_sharpness r={r}", got, want, 4 * EPS * want + 1e-45, r=np.array([r]))


@pytest.mark.parametrize("r, want", [
    pytest.param(-1.0, 0.0, id="r=-1"), pytest.param(-1e-30, 0.0, id="r=-1e-30"),
    pytest.param(-0.5, 0.0, id="r=-0.5"), pytest.param(1.0, LAM_MAX, id="r=1"),
    pytest.param(1 + 1e-7, LAM_MAX, id="r=1+1e-7"), pytest.param(1.5, LAM_MAX, id="r=1.5"),
    pytest.param(2.0, LAM_MAX, id="r=2"), pytest.param(1e30, LAM_MAX, id="r=1e30"),
])
def test_vmf_axis_length_to_sharpness_clamps(r, want):
    """§1.7, §7 #6: r is clamped to [0, 1] (rounding can give r > 1), lam <= 2^41: r < 0 -> 0,
    r >= 1 -> exactly 2^41; never NaN/Inf or negative."""
    got = sgmath.vmf_axis_length_to_sharpness(f32([r]))
    assert np.isfinite(got[0]) and got[0] == f32(want), (r, got[0])


# §9.3 float32 round trip table (measured ~1e-7, 2.5e-5, 1.4e-3, 1.3e-2, 0.16) with the brief's
# bounds. Between the table's points: r near 1 is quantised in steps of 2^-24, so 1 - r ~ 1/lam
# is known to 2^-25 absolute, i.e. lam to ~lam 2^-25 relative (3e-6 at 100, 3e-4 at 1e4).
ROUND_TRIP = [(1e-38, 1e-6), (1e-30, 1e-6), (1e-8, 1e-6), (1e-4, 1e-6), (0.01, 1e-6), (0.49, 1e-6),
              (0.5, 1e-6), (0.51, 1e-6), (1, 1e-6), (2, 1e-6), (2.292504, 1e-6), (5, 1e-6), (8, 1e-6),
              (10, 1e-6), (30, 2e-6), (100, 5e-6), (1e3, 5e-5), (1e4, 5e-4), (1e5, 3e-3), (1e6, 3e-2),
              (1e7, 0.3)]


@pytest.mark.parametrize("lam, bound", [pytest.param(l, b, id=_lam_id(l)) for l, b in ROUND_TRIP])
def test_banerjee_round_trip_float32(lam, bound):
    """lam -> r (float32) -> lam within §9.3's table (the error ~lam EPS is inherent to storing r)."""
    l32, l64 = _lam32(lam)
    back = float(sgmath.vmf_axis_length_to_sharpness(sgmath.vmf_sharpness_to_axis_length(np.array([l32])))[0])
    err = abs(back - l64) / l64 if l64 > 0 else abs(back)
    assert err <= bound, (l64, back, err, bound)


@pytest.mark.parametrize("lam", [pytest.param(v, id=_lam_id(v)) for v in [3.4e7, 1e8, 1e10, LAM_MAX]])
def test_banerjee_round_trip_above_cutoff(lam):
    """lam > 2^25 -> r = 1 -> the 2^41 cap: finite, and no smaller than the input."""
    back = sgmath.vmf_axis_length_to_sharpness(sgmath.vmf_sharpness_to_axis_length(f32([lam])))
    assert back[0] == f32(LAM_MAX)


# =========================================================================================== §9.9 sweep
SWEEP_LAMS = [0.0, 1e-38, 1e-30, 1e-8, 1e-4, 0.01, 0.49, 0.5, 0.51, 1, 2, 5, 10, 30, 100, 1e3,
              1e5, 1e7, 2.0 ** 25, LAM_MAX]
SWEEP_Z = [-1.0, -1e-8, 0.0, 1e-8, 1.0]


def _sweep_grid():
    rng = np.random.default_rng(5)
    lams = np.concatenate([SWEEP_LAMS, 10.0 ** rng.uniform(-38, math.log10(LAM_MAX), 200)]).astype(f32)
    zs = np.concatenate([SWEEP_Z, rng.uniform(-1, 1, 50)]).astype(f32)
    Z, L = np.meshgrid(zs, lams)
    return Z.ravel(), L.ravel()


def test_sweep_finite_and_in_range():
    """Every scalar function over lam x z (the §9 #9 grid plus random values): finite, and in the
    range the math gives (4 EPS slack for rounding): 0 < int G <= 4 pi; 0 <= int_H G <= int G;
    0 <= V_H <= 1; 0 <= Psi <= 1 (both methods; Psi <= 2 U(0) = 1); 0 <= r <= 1;
    0 <= lam(r) <= 2^41."""
    z, lam = _sweep_grid()
    full = sgmath.sg_integral(lam)
    hemi = sgmath.sg_hemisphere_integral(z, lam)
    frac = sgmath.vmf_hemisphere_fraction(z, lam)
    acc = sgmath.sg_clamped_cosine_integral(z, lam)
    cheap = sgmath.sg_clamped_cosine_integral(z, lam, method="sg_cosine")
    r = sgmath.vmf_sharpness_to_axis_length(lam)
    back = sgmath.vmf_axis_length_to_sharpness(r)
    slack = 1 + 4 * EPS
    checks = {
        "sg_integral": (full, full > 0) , "hemisphere": (hemi, (hemi >= 0) & (hemi <= full * slack)),
        "vmf_fraction": (frac, (frac >= 0) & (frac <= slack)), "Psi accurate": (acc, (acc >= 0) & (acc <= slack)),
        "Psi sg_cosine": (cheap, (cheap >= 0) & (cheap <= slack)), "axis length": (r, (r >= 0) & (r <= 1)),
        "sharpness": (back, (back >= 0) & (back <= f32(LAM_MAX))),
    }
    for name, (v, ok) in checks.items():
        bad = ~(np.isfinite(v) & ok)
        assert not bad.any(), (name, list(zip(z[bad][:5].tolist(), lam[bad][:5].tolist(), v[bad][:5].tolist())))
    assert np.all(full <= f32(4 * math.pi) * slack)


def test_sweep_product_finite():
    """sg_product over lam1 x lam2 in the sweep sharpnesses, axes equal, 1e-3 apart, orthogonal,
    near-opposite (1e-4) and opposite: finite, log_a <= 0, lam >= 0, |axis| = 1."""
    lams = np.array(SWEEP_LAMS, f32)
    L1, L2 = (g.ravel() for g in np.meshgrid(lams, lams))
    for theta in [0.0, 1e-3, 0.5 * math.pi, math.pi - 1e-4, math.pi]:
        a1 = np.tile(POLE, (len(L1), 1)).astype(f32)
        a2 = np.tile(_tilt(theta), (len(L1), 1)).astype(f32)
        ax, lam, la = sgmath.sg_product(a1, L1, a2, L2)
        ok = (np.all(np.isfinite(ax), axis=1) & np.isfinite(lam) & np.isfinite(la) & (la <= 0) & (lam >= 0)
              & (np.abs(np.linalg.norm(ax.astype(np.float64), axis=1) - 1) <= 4 * EPS))
        assert ok.all(), (theta, list(zip(L1[~ok][:5].tolist(), L2[~ok][:5].tolist(), la[~ok][:5].tolist())))


# =========================================================================================== validation
def _raises(name, fn, *args, **kw):
    with pytest.raises(ValueError, match=rf"^{re.escape(name)}:"):
        fn(*args, **kw)


NAN = float("nan")


@pytest.mark.parametrize("fn", [sgmath.sg_integral, sgmath.vmf_sharpness_to_axis_length],
                         ids=["sg_integral", "vmf_sharpness_to_axis_length"])
@pytest.mark.parametrize("bad", [NAN, -1.0, -1e-30, float("inf")], ids=["nan", "-1", "-1e-30", "inf"])
def test_validation_lam_only(fn, bad):
    _raises("lam", fn, [1.0, bad])


@pytest.mark.parametrize("fn", [lambda z, l: sgmath.sg_clamped_cosine_integral(z, l),
                                lambda z, l: sgmath.sg_clamped_cosine_integral(z, l, method="sg_cosine"),
                                sgmath.sg_hemisphere_integral, sgmath.vmf_hemisphere_fraction],
                         ids=["accurate", "sg_cosine", "hemisphere", "vmf_fraction"])
@pytest.mark.parametrize("arg, bad", [
    pytest.param("cos_theta", NAN, id="cos=nan"), pytest.param("cos_theta", 1.5, id="cos=1.5"),
    pytest.param("cos_theta", -1.0001, id="cos=-1.0001"), pytest.param("cos_theta", 1 + 2e-7, id="cos=1+2e-7"),
    pytest.param("cos_theta", float("inf"), id="cos=inf"),
    pytest.param("lam", NAN, id="lam=nan"), pytest.param("lam", -1.0, id="lam=-1"),
    pytest.param("lam", float("inf"), id="lam=inf"),
])
def test_validation_cos_lam(fn, arg, bad):
    z, lam = [0.5, 0.5], [1.0, 1.0]
    (z if arg == "cos_theta" else lam)[1] = bad
    _raises(arg, fn, z, lam)


def test_validation_method_and_r():
    _raises("method", sgmath.sg_clamped_cosine_integral, [0.5], [1.0], method="wang")
    _raises("r", sgmath.vmf_axis_length_to_sharpness, [0.5, NAN])
    _raises("r", sgmath.vmf_axis_length_to_sharpness, [float("inf")])


@pytest.mark.parametrize("arg, bad", [
    pytest.param("axis1", "nan", id="axis1=nan"), pytest.param("axis2", "nan", id="axis2=nan"),
    pytest.param("axis1", "inf", id="axis1=inf"), pytest.param("axis2", "shape", id="axis2=shape"),
    pytest.param("lam1", "nan", id="lam1=nan"), pytest.param("lam2", "nan", id="lam2=nan"),
    pytest.param("lam1", "negative", id="lam1=-1"), pytest.param("lam2", "negative", id="lam2=-1"),
])
def test_validation_product(arg, bad):
    args = {"axis1": np.array([[0, 0, 1.0]]), "lam1": [1.0], "axis2": np.array([[0, 1.0, 0]]), "lam2": [2.0]}
    if arg.startswith("axis"):
        args[arg] = {"nan": np.array([[0, NAN, 1.0]]), "inf": np.array([[0, float("inf"), 1.0]]),
                     "shape": np.array([[0, 1.0, 0], [1.0, 0, 0]])}[bad]
    else:
        args[arg] = [NAN] if bad == "nan" else [-1.0]
    _raises(arg, sgmath.sg_product, args["axis1"], args["lam1"], args["axis2"], args["lam2"])


# =========================================================================================== properties
lam_st = st.one_of(
    st.sampled_from([0.0, 1e-38, 1e-30, 0.5, float(np.nextafter(f32(0.5), f32(1))), 8.0, 2.0 ** 25, LAM_MAX]),
    st.floats(0, LAM_MAX, width=32),
    st.floats(-38, math.log10(LAM_MAX)).map(lambda e: float(f32(10.0 ** e))),
)
z_st = st.one_of(st.sampled_from([-1.0, -1e-8, 0.0, 1e-8, 1.0]), st.floats(-1, 1, width=32))
prop = settings(max_examples=HYPOTHESIS_EXAMPLES, deadline=None)


@prop
@given(st.lists(st.tuples(z_st, lam_st), min_size=1, max_size=32))
def test_property_hemisphere_and_psi(cases):
    """For the device's own formulas (properties they satisfy exactly, up to rounding):
    - 0 <= int_H G(z) <= int G, and int_H G(z) + int_H G(-z) = int G (s(z) + s(-z) = 1 in §1.6);
    - V_H(z) + V_H(-z) = 1 and int_H G = V_H int G;
    - 2 L <= Psi <= 2 U (f is clamped to [0, 1]) and Psi <= (1/pi) int G.
    8 EPS relative slack for the roundings (16 EPS for the sums, with the erf 1/2 + q/2
    cancellation absolute against the peak)."""
    z = np.array([c[0] for c in cases], f32)
    lam = np.array([c[1] for c in cases], f32)
    full = sgmath.sg_integral(lam).astype(np.float64)
    h, hm = (sgmath.sg_hemisphere_integral(v, lam).astype(np.float64) for v in (z, -z))
    v, vm = (sgmath.vmf_hemisphere_fraction(q, lam).astype(np.float64) for q in (z, -z))
    psi = sgmath.sg_clamped_cosine_integral(z, lam).astype(np.float64)
    up = sgmath.sg_clamped_cosine_integral(np.ones_like(z), lam).astype(np.float64)
    lo = sgmath.sg_clamped_cosine_integral(-np.ones_like(z), lam).astype(np.float64)
    tol = 8 * EPS
    assert np.all(h >= 0) and np.all(h <= full * (1 + tol))
    _assert_within("H(z) + H(-z) = int G", h + hm, full, 2 * ERF_ULP * full, z=z, lam=lam)
    _assert_within("V(z) + V(-z) = 1", v + vm, 1.0, 2 * ERF_ULP, z=z, lam=lam)
    _assert_within("H = V int G", h, v * full, ERF_ULP * full, z=z, lam=lam)
    assert np.all(psi >= lo * (1 - tol)) and np.all(psi <= up * (1 + tol)), (z, lam, psi, lo, up)
    assert np.all(psi <= full / math.pi * (1 + tol))


@prop
@given(st.lists(st.tuples(lam_st, lam_st, st.floats(0, math.pi), st.floats(0, 2 * math.pi)),
                min_size=1, max_size=32))
def test_property_product(cases):
    """log_a <= 0; -2 min(lam1, lam2) <= log_a (ln A = lam - lam1 - lam2 >= |lam1 - lam2| - lam1 - lam2)
    within 8 EPS relative + EPS (lam1 lam2 goes subnormal below ~1e-19);
    |lam1 - lam2| <= lam <= lam1 + lam2 (triangle inequality) within 4 EPS (lam1 + lam2) + EPS
    (the absolute EPS of _product_bounds: |u|^2 underflows below lam ~ 1e-19); |axis| = 1."""
    l1 = np.array([c[0] for c in cases], f32)
    l2 = np.array([c[1] for c in cases], f32)
    a1 = np.tile(POLE, (len(cases), 1)).astype(f32)
    a2 = np.array([_tilt(c[2], c[3]) for c in cases]).astype(f32)
    ax, lam, la = sgmath.sg_product(a1, l1, a2, l2)
    L1, L2, LM, LA = (x.astype(np.float64) for x in (l1, l2, lam, la))
    s = L1 + L2
    assert np.all(np.isfinite(la)) and np.all(la <= 0)
    assert np.all(LA >= -2 * np.minimum(L1, L2) * (1 + 8 * EPS) - EPS), (l1, l2, la)
    assert np.all(LM <= s * (1 + 4 * EPS) + EPS), (l1, l2, lam)
    assert np.all(LM >= np.abs(L1 - L2) - 4 * EPS * s - EPS), (l1, l2, lam)
    assert np.all(np.abs(np.linalg.norm(ax.astype(np.float64), axis=1) - 1) <= 4 * EPS)


@prop
@given(st.lists(st.floats(0, 1e7, width=32), min_size=1, max_size=32))
def test_property_banerjee_round_trip(lams):
    """lam -> r -> lam for lam <= 1e7: relative error <= 1e-6 + d/(1 - d), d = 1.06 lam 2^-25 (the
    half-ulp quantisation of 1 - r ~ 1/lam in float32 r; 1.06 because 1 - r = 1/lam - 1/(2 lam^2)
    for lam >= 10). Measured: max err/(lam 2^-25) = 1.5 at lam ~ 1.1e7, i.e. d/(1 - d). Plus
    4 FLT_MIN absolute: r = lam/3 of a subnormal lam is subnormal (flushed on some devices)."""
    lam = np.array(lams, f32)
    back = sgmath.vmf_axis_length_to_sharpness(sgmath.vmf_sharpness_to_axis_length(lam)).astype(np.float64)
    L = lam.astype(np.float64)
    d = 1.06 * L * 2.0 ** -25
    bound = 1e-6 * L + L * d / (1 - d) + 4 * FLT_MIN
    _assert_within("Banerjee round trip", back, L, bound, lam=L)


# =========================================================================================== §2.4
# The horizon-clipped diffuse emission (sg.h sg_emission_at, option diffuse_emission).
LAMBERT_R = 0.5749255544   # SG_LAMBERT_AXIS_LENGTH: Banerjee^-1 of the one-texel lobe 2.292504
EMISSION_LAMS = [0.0, 1e-4, 0.05, 0.3, 1.0, 1.7, 2.0, 2.2, 2.292504]


def _emission_oracle(z, lam):
    """float64: (Psi(z, kappa) / int G(kappa)) / (G(z; lam) / int G(lam)) with kappa the sharpness
    of the normals (axis length r(lam) / LAMBERT_R), Psi by quadrature; kappa = inf (one texel, a
    plane) gives max(z, 0) / pi exactly."""
    r, _ = O.banerjee_axis_length(np.array([lam]))
    rn = min(float(r[0]) / LAMBERT_R, 1.0)
    vmf = np.exp(lam * (z - 1.0)) / float(O.sg_integral(lam))
    if rn >= 1.0 - 1e-9:
        return np.maximum(z, 0.0) / np.pi / vmf
    kappa = float(O.banerjee_sharpness(rn))
    return O.vec(O.clamped_cosine_quad, z, kappa) / float(O.sg_integral(kappa)) / vmf


@pytest.mark.parametrize("lam", EMISSION_LAMS)
def test_diffuse_emission_ratio_vs_quadrature(lam):
    """Device ratio vs the float64 oracle, as the intensity it gives per unit flux, I = R G / int G
    (the ratio itself divides Psi's below-horizon error by the small G there): Psi's §5.3c bound
    (3e-3 above the horizon, 6.5e-3 near it, _psi_bound) relative, plus 3e-3 of the peak intensity
    for the tails (Psi's absolute error below the horizon) and for the float32 kappa near r_n = 1
    (one texel: 1e7 or 2^41, a smoothing of max(z, 0) over ~3e-4)."""
    l32, l64 = _lam32(lam)
    got = sgmath.diffuse_emission_ratio(Z32, np.full_like(Z32, l32)).astype(np.float64)
    want = _emission_oracle(Z64, l64)
    assert np.all(np.isfinite(got)) and np.all(got >= 0)
    g = np.exp(l64 * (Z64 - 1.0)) / float(O.sg_integral(l64))
    _assert_within(f"emission intensity {_lam_id(lam)}", got * g, want * g,
                   6.5e-3 * want * g + 3e-3 * (want * g).max(), z=Z64)


def test_diffuse_emission_of_one_texel_is_its_lambert_lobe():
    """The lobe of one texel (lam 2.292504) emits nothing at or behind its horizon, where the
    vMF fit sends 10% and 1% of its peak (§2.4), and keeps its flux: 2 pi int R G / int G dz = 1
    (R = 1 is the vMF lobe; flux of the clipped lobe to the same 1e-3)."""
    lam = f32(2.292504)
    z = np.linspace(-1, 1, 20001)
    r = sgmath.diffuse_emission_ratio(z.astype(f32), np.full(z.shape, lam)).astype(np.float64)
    peak = r.max()
    assert np.all(r[z <= 0] <= 1e-5 * peak), r[z <= 0].max()   # 1.7e-6 at z = 0 (kappa ~ 1e7)
    np.testing.assert_allclose(r[z > 0.05], np.pi ** -1 * z[z > 0.05] * float(O.sg_integral(float(lam)))
                               / np.exp(float(lam) * (z[z > 0.05] - 1)), rtol=1e-5)
    for l in (lam, f32(1.0), f32(0.1)):
        r = sgmath.diffuse_emission_ratio(z.astype(f32), np.full(z.shape, l)).astype(np.float64)
        g = np.exp(float(l) * (z - 1)) / float(O.sg_integral(float(l)))
        flux = 2 * np.pi * np.trapezoid(r * g, z)
        assert abs(flux - 1) <= 1e-3 if l == lam else abs(flux - 1) <= 7e-3, (float(l), flux)


def test_diffuse_emission_ratio_is_finite_for_any_lobe():
    """User-built lobes may be sharper than a Lambert lobe (lam up to 2^41): they get one texel's
    ratio, so it stays finite, within [0, 1.4] and 0 behind the horizon."""
    lam = np.array([3.0, 10.0, 1e3, 2.0 ** 25, 2.0 ** 41], f32)
    z, l = np.meshgrid(Z32, lam)
    r = sgmath.diffuse_emission_ratio(z, l)
    one = sgmath.diffuse_emission_ratio(Z32, np.full_like(Z32, f32(2.292504)))
    assert np.all(np.isfinite(r)) and np.all(r >= 0) and r.max() <= 1.4
    np.testing.assert_array_equal(r, np.broadcast_to(one, r.shape))
    with pytest.raises(ValueError, match="lam"):
        sgmath.diffuse_emission_ratio([0.5], [-1.0])
    with pytest.raises(ValueError, match="cos_theta"):
        sgmath.diffuse_emission_ratio([1.5], [1.0])


def test_empty_inputs_give_empty_results():
    """No points: empty arrays of the documented shapes, not an error from a 0-byte buffer."""
    from vsgl_cl.generate import Lobe, VSGLSet

    z3, z = np.zeros((0, 3)), np.zeros(0)
    b = sgmath.brdf(z3, z3, z3, [0.5] * 3, [0.1] * 3, 0.5)
    assert b.shape == (0, 3) and b.dtype == np.float32
    assert sgmath.sg_integral(z).shape == (0,)
    assert sgmath.sg_clamped_cosine_integral(np.zeros((0, 2)), 1.0).shape == (0, 2)
    ax, lam, la = sgmath.sg_product(z3, z, z3, z)
    assert ax.shape == (0, 3) and lam.shape == la.shape == (0,)
    assert sgmath.sg_product_integral(z3, z, z3, z).shape == (0,)
    one = lambda: Lobe(np.array([[0, 0, 1.0]], np.float32), np.ones(1, np.float32), np.ones((1, 3), np.float32))
    vs = VSGLSet(np.zeros((1, 3), np.float32), np.full(1, 0.01, np.float32), one(), one())
    assert sgmath.shade_points(vs, z3, z3, z3, [0.5] * 3, [0.1] * 3, 0.5).shape == (0, 3)
    d, s = sgmath.shade_points(vs, z3, z3, z3, [0.5] * 3, [0.1] * 3, 0.5, split=True)
    assert d.shape == s.shape == (0, 3)
    with pytest.raises(ValueError, match="wi"):   # shapes are still checked
        sgmath.brdf(z3, np.zeros((1, 3)), z3, [0.5] * 3, [0.1] * 3, 0.5)
