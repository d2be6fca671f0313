"""Float64 oracles for the spherical-Gaussian math (VSGL_MATH.md §1, §5.3), written from the
formulas and from quadrature of the definitions, never by calling the code under test.

G(w; xi, lam) = exp(lam (w.xi - 1)). With the normal n at the pole and the lobe axis xi at polar
angle theta_z (z = cos theta_z = n.xi), the azimuthal integral is closed:

    int_0^{2 pi} exp(lam (w.xi - 1)) dphi = 2 pi exp(lam (mu z - 1)) I0(lam sin(theta) sin(theta_z))
                                          = 2 pi exp(-2 lam sin^2((theta - theta_z)/2)) i0e(x),

x = lam sin(theta) sin(theta_z), mu = cos(theta), i0e(x) = exp(-x) I0(x). The second form has a
non-positive exponent and no cancellation for huge lam (mu z + sin sin_z - 1 = cos(dtheta) - 1
= -2 sin^2(dtheta/2)), so the remaining polar integral is done by scipy quad over
theta in [0, pi/2] with break points around the peak at theta_z (width 1/sqrt(lam)).
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy import integrate, special

LAMBDA_MAX = 2.0 ** 41          # SGLIGHT_SHARPNESS_MAX (VSGL_MATH.md §1.9)
BANERJEE_CUTOFF = 2.0 ** 25     # r = 1 above this sharpness (§1.7, §1.9)


# ------------------------------------------------------------------------------ §1.2
def expm1_over_x(x):
    """E(x) = (e^x - 1)/x, E(0) = 1 (§1.2), float64."""
    x = np.asarray(x, np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(x == 0, 1.0, np.expm1(x) / np.where(x == 0, 1.0, x))


def sg_integral(lam):
    """int_S2 G = 2 pi (1 - e^{-2 lam})/lam = 4 pi E(-2 lam) (§1.2), stable via expm1."""
    return 4.0 * np.pi * expm1_over_x(-2.0 * np.asarray(lam, np.float64))


# ------------------------------------------------------------------------------ §1.1, §1.4
def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def sg_log_eval(w, xi, lam):
    """ln G(w; xi, lam) = -lam |w - xi|^2 / 2 for unit w, xi (§1.1 chord form), float64."""
    d = np.asarray(w, np.float64) - np.asarray(xi, np.float64)
    return -0.5 * np.asarray(lam, np.float64) * np.sum(d * d, axis=-1)


def sg_product(xi1, lam1, xi2, lam2):
    """Exact product (§1.4) of G(xi1, lam1) G(xi2, lam2) for unit float64 axes:
    u = lam1 xi1 + lam2 xi2, lam = |u|, axis = u/lam, and both forms of ln A:
    naive lam - lam1 - lam2 (float64 keeps ~16 - log10(lam1 + lam2)/|ln A| digits) and the
    conjugate -lam1 lam2 |xi1 - xi2|^2 / (lam + lam1 + lam2) (no cancellation).
    Returns (axis, lam, log_a_conjugate, log_a_naive)."""
    xi1, xi2 = unit(xi1), unit(xi2)
    l1 = np.asarray(lam1, np.float64)
    l2 = np.asarray(lam2, np.float64)
    u = l1[..., None] * xi1 + l2[..., None] * xi2
    lm = np.linalg.norm(u, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        axis = u / lm[..., None]
    d = xi1 - xi2
    den = lm + l1 + l2
    with np.errstate(invalid="ignore", divide="ignore"):
        la = np.where(den > 0, -l1 * l2 * np.sum(d * d, -1) / np.where(den > 0, den, 1.0), 0.0)
    return axis, lm, la, lm - l1 - l2


# ------------------------------------------------------------------------------ §1.6, §5.3 by quadrature
def _theta_points(theta_z, lam):
    """Break points for quad on [0, pi/2]: the peak at theta_z and multiples of its width."""
    w = 1.0 / math.sqrt(max(lam, 1.0))
    pts = {theta_z + s * k * w for k in (0.0, 0.5, 1, 2, 4, 8, 16, 32) for s in (-1, 1)}
    return sorted(p for p in pts if 1e-300 < p < 0.5 * math.pi * (1 - 1e-15))


def _polar_integral(z, lam, weight):
    z = float(np.clip(z, -1.0, 1.0))
    lam = float(lam)
    tz = math.acos(z)
    sz = math.sqrt(max(0.0, (1.0 - z) * (1.0 + z)))

    def f(t):
        dt = 0.5 * (t - tz)
        s = math.sin(dt)
        return weight(t) * math.sin(t) * math.exp(-2.0 * lam * s * s) * special.i0e(lam * math.sin(t) * sz)

    pts = _theta_points(tz, lam)
    val, err = integrate.quad(f, 0.0, 0.5 * math.pi, points=pts or None, limit=1000,
                              epsabs=0.0, epsrel=1e-12)
    return val


@lru_cache(maxsize=None)
def hemisphere_integral_quad(z, lam):
    """int_{H(n)} G(w; xi, lam) dw with z = n.xi (§1.6), by quadrature:
    2 pi int_0^1 exp(lam (mu z - 1)) I0(lam sqrt(1 - mu^2) sqrt(1 - z^2)) dmu."""
    return 2.0 * math.pi * _polar_integral(z, lam, lambda t: 1.0)


@lru_cache(maxsize=None)
def clamped_cosine_quad(z, lam):
    """Psi(z, lam) = (1/pi) int G max(n.w, 0) dw (§5.3), by quadrature:
    2 int_0^1 mu exp(lam (mu z - 1)) I0(lam sqrt(1 - mu^2) sqrt(1 - z^2)) dmu."""
    return 2.0 * _polar_integral(z, lam, math.cos)


def vmf_hemisphere_fraction_quad(z, lam):
    """Fraction of the normalised lobe above the horizon: hemisphere integral / full integral."""
    return hemisphere_integral_quad(z, lam) / float(sg_integral(lam))


def vec(fn, z, lam):
    """fn over broadcast float64 arrays z, lam (fn takes python floats and is cached)."""
    z, lam = np.broadcast_arrays(np.asarray(z, np.float64), np.asarray(lam, np.float64))
    return np.array([fn(float(a), float(b)) for a, b in zip(z.ravel(), lam.ravel())]).reshape(z.shape)


# ------------------------------------------------------------------------------ closed-form extremes
def hemi_U0(lam):
    """int_H G with the axis at the pole (z = 1): 2 pi (1 - e^-lam)/lam = 2 pi E(-lam) (§1.6)."""
    return 2.0 * np.pi * expm1_over_x(-np.asarray(lam, np.float64))


def hemi_L0(lam):
    """The same with the axis at the antipode (z = -1): 2 pi e^-lam (1 - e^-lam)/lam (§1.6)."""
    lam = np.asarray(lam, np.float64)
    return 2.0 * np.pi * np.exp(-lam) * expm1_over_x(-lam)


def _series(lam, coef):
    lam = np.asarray(lam, np.float64)
    out = np.zeros_like(lam)
    for k in reversed(range(40)):
        out = out * (-lam) + coef(k)
    return out


def cos_U(lam):
    """U(lam) = int_0^1 mu e^{lam (mu - 1)} dmu = (1 - E(-lam))/lam (§5.3c): Psi(1, lam) = 2 U.
    Series sum_k (-lam)^k / (k! (k+1)(k+2)) below 1 (the closed form cancels there)."""
    lam = np.asarray(lam, np.float64)
    ser = _series(np.minimum(lam, 1.0), lambda k: 1.0 / (math.factorial(k) * (k + 1) * (k + 2)))
    with np.errstate(invalid="ignore", divide="ignore"):
        closed = (1.0 - expm1_over_x(-lam)) / lam
    return np.where(lam < 1.0, ser, closed)


def cos_L(lam):
    """L(lam) = int_0^1 mu e^{lam (-mu - 1)} dmu = e^-lam (E(-lam) - e^-lam)/lam (§5.3c):
    Psi(-1, lam) = 2 L. Series e^-lam sum_k (-lam)^k / (k! (k+2)) below 1."""
    lam = np.asarray(lam, np.float64)
    e = np.exp(-lam)
    ser = e * _series(np.minimum(lam, 1.0), lambda k: 1.0 / (math.factorial(k) * (k + 2)))
    with np.errstate(invalid="ignore", divide="ignore"):
        closed = e * (expm1_over_x(-lam) - e) / lam
    return np.where(lam < 1.0, ser, closed)


def clamped_cosine_asymptotic(z, lam):
    """Psi for lam >> 1 with the lobe well above the horizon (z sqrt(lam) >> 1): the unclamped
    integral (1/pi) int G (n.w) dw = 2 z [(1 + e^{-2 lam})/lam - (1 - e^{-2 lam})/lam^2]
    ~ 2 z (1/lam - 1/lam^2); the clamp changes it only by ~exp(-lam z^2 / 2)."""
    z = np.asarray(z, np.float64)
    lam = np.asarray(lam, np.float64)
    return 2.0 * z * ((1.0 + np.exp(-2 * lam)) / lam - (-np.expm1(-2 * lam)) / lam ** 2)


# ------------------------------------------------------------------------------ the approximations, in float64
def tokuyoshi2022_hemi_factor(z, lam):
    """s(z, lam) of §1.6 in float64 (limit (1 + z)/2 as tau -> 0)."""
    A, B, C = 0.6517328826907056, 1.3418280033141288, 7.2216687798956709
    z = np.asarray(z, np.float64)
    lam = np.asarray(lam, np.float64)
    tau = lam * np.sqrt((0.5 * lam + A) / ((lam + B) * lam + C))
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.clip(0.5 + 0.5 * special.erf(tau * z) / special.erf(tau), 0.0, 1.0)
    return np.where(tau < 1e-8, 0.5 * (1 + z), s)


def tokuyoshi2022_hemisphere(z, lam):
    """The §1.6 approximation 2 pi [e^-lam + (1 - e^-lam) s] E(-lam), float64."""
    lam = np.asarray(lam, np.float64)
    e = np.exp(-lam)
    return 2 * np.pi * (e - np.expm1(-lam) * tokuyoshi2022_hemi_factor(z, lam)) * expm1_over_x(-lam)


def tokuyoshi2022_vmf_fraction(z, lam):
    """V_H = [e^-lam + (1 - e^-lam) s] / (1 + e^-lam) (§1.6), float64."""
    lam = np.asarray(lam, np.float64)
    e = np.exp(-lam)
    return (e - np.expm1(-lam) * tokuyoshi2022_hemi_factor(z, lam)) / (1 + e)


def tokuyoshi2024_psi(z, lam):
    """Psi(z, lam) = 2 [L + (U - L) f(z, lam)] of §5.3c, float64 (exact U, L; t -> 0 limit)."""
    A, B, C, D, E = (2.7360831611272558, 17.021297781741875, 4.0100826728510421,
                     15.219156263147211, 76.087896272360737)
    z = np.asarray(z, np.float64)
    lam = np.asarray(lam, np.float64)
    t = lam * np.sqrt(0.5 * ((lam + A) * lam + B) / (((lam + C) * lam + D) * lam + E))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        f = (0.5 * (z * special.erfc(-t * z) + special.erfc(t))
             - np.exp(-t * t * z * z) * np.expm1(t * t * (z * z - 1)) / (2 * np.sqrt(np.pi) * t))
    f = np.where(t < 1e-8, 0.5 * (1 + z), np.clip(f, 0.0, 1.0))
    lo, up = cos_L(lam), cos_U(lam)
    return 2 * (lo + (up - lo) * f)


def sg_cosine_cheap(z, lam):
    """Cheap Psi (§5.3a): max(cos, 0) ~ G(w; n, 2), Iwasaki product integral:
    2 exp(2 lam/(2 + lam) (z - 1)) / (2 + lam), float64."""
    z = np.asarray(z, np.float64)
    lam = np.asarray(lam, np.float64)
    return 2.0 * np.exp(2.0 * lam / (2.0 + lam) * (z - 1.0)) / (2.0 + lam)


# ------------------------------------------------------------------------------ §1.7 Banerjee
def banerjee_sharpness(r):
    """lam = r (3 - r^2)/(1 - r^2) (Banerjee et al. 2005, §1.7), float64, for 0 <= r < 1."""
    r = np.asarray(r, np.float64)
    return r * (3.0 - r * r) / ((1.0 - r) * (1.0 + r))


def _banerjee_root(lam):
    if lam == 0.0:
        return 0.0, 1.0
    roots = np.roots([1.0, -lam, -3.0, lam])
    real = roots[np.abs(roots.imag) <= 1e-9 * max(1.0, lam)].real
    cand = real[(real >= -1e-9) & (real <= 1 + 1e-9)]
    assert len(cand) == 1, (lam, roots)
    r = min(max(float(cand[0]), 0.0), 1.0)
    if r < 0.5:
        # Newton on g(r) = r^3 - lam r^2 - 3r + lam from r = lam/3 (small roots: np.roots is only
        # accurate to ~1e-16 absolute there); g's rounding is ~eps lam, so r keeps ~eps relative.
        r = lam / 3.0 if lam < 1e-3 else r
        for _ in range(60):
            g = ((r - lam) * r - 3.0) * r + lam
            dg = (3.0 * r - 2.0 * lam) * r - 3.0
            step = g / dg
            r -= step
            if abs(step) <= 1e-17 * abs(r):
                break
        return r, 1.0 - r
    # Near 1: Newton on h(e) = lam e (2 - e) - (2 - 3 e^2 + e^3), the cubic with r = 1 - e: no
    # cancellation in e, so 1 - r keeps float64 relative precision for huge lam.
    e = 1.0 - r
    for _ in range(60):
        h = lam * e * (2.0 - e) - (2.0 - 3.0 * e * e + e ** 3)
        dh = lam * (2.0 - 2.0 * e) + 6.0 * e - 3.0 * e * e
        step = h / dh
        e -= step
        if abs(step) <= 1e-17 * abs(e):
            break
    return 1.0 - e, e


def banerjee_axis_length(lam):
    """The root r in [0, 1] of x^3 - lam x^2 - 3x + lam = 0 (exact inverse of Banerjee, §1.7),
    float64, via np.roots and a Newton polish. Returns (r, 1 - r) with 1 - r accurate too."""
    lam = np.asarray(lam, np.float64)
    out = [_banerjee_root(float(v)) for v in lam.ravel()]
    r = np.array([o[0] for o in out]).reshape(lam.shape)
    e = np.array([o[1] for o in out]).reshape(lam.shape)
    return r, e
