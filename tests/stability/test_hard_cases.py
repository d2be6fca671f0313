"""Every device function (through vsgl_cl.sgmath) on each row of the VSGL_MATH.md §7 table that
applies to it, as named cases: lam -> 0 and lam up to 2^41 and beyond (#1-#4), near-equal and
opposite axes (#5), r -> 0, r -> 1 and r > 1 (#6, #7), zero variance and the shading point at the
mean (#8, #10), grazing view and light (#11-#13), alpha -> 0 and alpha = 1 (#14, #15), empty lobes
(#19), tiny and huge scene scales and positions far from the origin (#9). For each case: no NaN or
Inf, non-negative where the math says so, and the error against a float64 oracle (tests/sg_oracles.py,
tests/oracles.py, tests/stability/shading_oracle.py, or closed forms here) within a stated bound
wherever the true value is a normal float32.

Sharpnesses beyond the 2^41 cap (2^45, 1e20, 3e38, FLT_MAX) are valid inputs of sgmath (it accepts
any finite lam >= 0) and of VSGLSet; none of the scalar functions clamps lam, so they are checked
against the unclamped math. Only vmf_axis_length_to_sharpness clamps (r >= 1 gives exactly 2^41) and
shading clamps the positional sharpness lam_p = d^2/sigma^2 (sigma^2 >= d^2/2^41, >= 1e-30), whose
results are stated and checked.

Cases where the device breaks a property are kept and marked xfail(strict=True) with the exact
inputs and outputs in the reason (checks.KNOWN names the problem classes the property suite meets).

EPS = FLT_EPSILON = 2^-23; ERF_ULP = 16 EPS (OpenCL's erf/erfc accuracy). Scalar results are held to
FLT_MIN absolute besides their relative bound: below the normal range float32 has no relative
precision (a value < FLT_MIN is "not representable" in the sense of the brief). Every device call is padded
to a fixed size (PAD) so PoCL builds one launch configuration per kernel (0.3-0.4 s each otherwise).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import sg_oracles as O
from stability import checks as C
from stability import shading_oracle as SO
from vsgl_cl import sgmath

f32 = np.float32
EPS = C.EPS
ERF_ULP = C.ERF_ULP
FLT_MIN = C.FLT_MIN
FLT_MAX = C.FLT_MAX
DENORM = C.DENORM_MIN
LAM_MAX = C.LAM_MAX
PAD = 64


def _pad(*arrays):
    """Pad each array's first axis to PAD rows (repeating row 0); returns (padded..., n)."""
    n = len(arrays[0])
    assert n <= PAD
    out = []
    for a in arrays:
        a = np.asarray(a, np.float32)
        out.append(np.concatenate([a, np.repeat(a[:1], PAD - n, axis=0)]) if n < PAD else a)
    return (*out, n)


def call(fn, *arrays, **kw):
    """fn on arrays padded to PAD rows, results cut back."""
    *p, n = _pad(*arrays)
    res = fn(*p, **kw)
    return tuple(r[:n] for r in res) if isinstance(res, tuple) else res[:n]


def lam_id(v):
    named = {0.0: "0", DENORM: "2^-149", 2.0 ** 41: "2^41", 2.0 ** 45: "2^45", 2.0 ** 25: "2^25",
             float(f32(FLT_MAX)): "FLT_MAX"}
    return "lam=" + named.get(float(v), f"{v:g}")


def xfail(reason):
    return pytest.mark.xfail(strict=True, reason=reason)


# ============================================================================ #1, #3: lam -> 0 and huge
LAM_TINY = [0.0, DENORM, 1e-38, 1e-30, 1e-8]
LAM_HUGE = [2.0 ** 41, 2.0 ** 45, 1e20, 3e38, float(f32(FLT_MAX))]
LAM_HARD = LAM_TINY + LAM_HUGE



@pytest.mark.parametrize("lam", [pytest.param(v, id=lam_id(v)) for v in LAM_HARD])
def test_sg_integral_finite_and_in_range(lam):
    """Finite, 0 <= int G <= 4 pi (4 EPS slack), for every sharpness."""
    got = float(call(sgmath.sg_integral, [lam])[0])
    assert math.isfinite(got) and 0 <= got <= 4 * math.pi * (1 + 4 * EPS), got


@pytest.mark.parametrize("lam", [pytest.param(v, id=lam_id(v)) for v in LAM_HARD])
def test_sg_integral_accuracy(lam):
    """vs 2 pi (1 - e^{-2 lam})/lam in float64: 4 EPS relative (E(x) = expm1(x)/x has condition <= 1;
    the roundings of expm1, the divide and 4 pi), + FLT_MIN. No clamp: lam = 2^45 gives
    2 pi/2^45 = 1.7857887e-13, 3e38 gives 2.0943951e-38 (sg.h writes 2 pi (1 - e^{-2 lam})/lam,
    so -2 lam cannot overflow)."""
    got = float(call(sgmath.sg_integral, [lam])[0])
    want = float(O.sg_integral(float(f32(lam))))
    assert abs(got - want) <= 4 * EPS * want + 0.5 * FLT_MIN, (lam, got, want)


@pytest.mark.parametrize("lam", [pytest.param(v, id=lam_id(v)) for v in LAM_HARD])
def test_axis_length_hard(lam):
    """vmf_sharpness_to_axis_length: finite, in [0, 1]; lam -> 0: r = lam/3 - 2 lam^3/81 to 3 ulp
    (+ 2^-149: lam/3 of a subnormal rounds in the subnormal grid; 1e-45/3 rounds to 0 correctly);
    lam > 2^25: exactly 1 (§1.7 step 6), so 2^41, 2^45, 1e20, 3e38 and FLT_MAX all give 1."""
    got = float(call(sgmath.vmf_sharpness_to_axis_length, [lam])[0])
    assert math.isfinite(got) and 0 <= got <= 1
    l64 = float(f32(lam))
    if l64 > 2.0 ** 25:
        assert got == 1.0
        return
    r, _ = C.banerjee_axis_length64(np.array([l64]))
    ulp = float(np.spacing(f32(r[0]))) if r[0] > 0 else DENORM
    assert abs(got - r[0]) <= 3 * ulp + DENORM, (lam, got, r[0])




@pytest.mark.parametrize("lam", [0.02266483, 0.18687744])
def test_axis_length_within_3_ulp(lam):
    """The two sharpnesses where sg.h's former trigonometric root (Peters 2016 + one Newton step)
    was 3.02 and 3.04 ulp off; the Newton iteration from the rational guess is within 3."""
    got = float(call(sgmath.vmf_sharpness_to_axis_length, [lam])[0])
    r, _ = C.banerjee_axis_length64(np.array([float(f32(lam))]))
    assert abs(got - r[0]) <= 3 * float(np.spacing(f32(r[0]))), (lam, got, r[0])


# ============================================================================ #6, #7: r -> 0, r -> 1, r > 1
R_CASES = [(0.0, "0"), (DENORM, "2^-149"), (1e-38, "1e-38"), (1e-30, "1e-30"), (1e-8, "1e-8"), (0.5, "0.5"),
           (1 - 1e-7, "1-1e-7"), (1 - 2.0 ** -24, "1-2^-24"), (1.0, "1"), (1 + 1e-7, "1+1e-7"),
           (1.0000001, "1.0000001"), (1 + 2.0 ** -23, "1+2^-23"), (2.0, "2"), (3e38, "3e38"),
           (-1e-30, "-1e-30"), (-1.0, "-1")]


@pytest.mark.parametrize("r", [pytest.param(v, id=f"r={name}") for v, name in R_CASES])
def test_axis_length_to_sharpness_hard(r):
    """Banerjee lam = r (3 - r^2)/((1 - r)(1 + r)) (§1.7, §7 #6): finite, in [0, 2^41]; r <= 0 gives
    exactly 0; r >= 1 (rounding can give 1 + 2^-23 = 1.0000001) is clamped to 1 and the sharpness to
    exactly 2^41 = 2199023255552; 0 < r < 1 within 4 EPS + 2^-149 of the float64 formula at the
    float32 r (1 - r is exact in float32; r -> 0 gives 3 r, 1 - 2^-24 gives 33554431.5 -> 3.3554432e7)."""
    r32 = f32(r)
    got = float(call(sgmath.vmf_axis_length_to_sharpness, [r32])[0])
    assert math.isfinite(got) and 0 <= got <= LAM_MAX
    if r32 <= 0:
        assert got == 0.0
    elif r32 >= 1:
        assert got == LAM_MAX
    else:
        want = float(O.banerjee_sharpness(float(r32)))
        assert abs(got - want) <= 4 * EPS * want + DENORM, (r, got, want)


# ============================================================================ #1-#4, #16: hemisphere, Psi
Z_HARD = [(-1.0, "-1"), (-0.5, "-0.5"), (-1e-8, "-1e-8"), (0.0, "0"), (1e-8, "+1e-8"), (0.5, "0.5"), (1.0, "1")]


def _zl_params():
    return [pytest.param(z, lam, id=f"z={zn}-{lam_id(lam)}") for lam in LAM_HARD for z, zn in Z_HARD]


@pytest.mark.parametrize("z, lam", _zl_params())
def test_hemisphere_hard(z, lam):
    """sg_hemisphere_integral and vmf_hemisphere_fraction (§1.6): finite; 0 <= H <= int G; 0 <= V <= 1;
    vs the §1.6 formula in float64 at the float32 inputs: ERF_ULP (|value| + peak) + FLT_MIN
    (peak = the z = 1 value: the cancellation of s below the horizon is absolute).
    lam -> 0: H = 2 pi, V = 1/2 for every z."""
    zz, ll = f32([z]), f32([lam])
    H = float(call(sgmath.sg_hemisphere_integral, zz, ll)[0])
    V = float(call(sgmath.vmf_hemisphere_fraction, zz, ll)[0])
    l64 = float(ll[0])
    full = float(O.sg_integral(l64))
    assert math.isfinite(H) and math.isfinite(V), (H, V)
    assert 0 <= H <= full * (1 + 4 * EPS) + 4 * DENORM and 0 <= V <= 1 + 4 * EPS, (H, V, full)
    wantH = float(O.tokuyoshi2022_hemisphere(float(zz[0]), l64))
    wantV = float(O.tokuyoshi2022_vmf_fraction(float(zz[0]), l64))
    peak = float(O.hemi_U0(l64))
    assert abs(H - wantH) <= ERF_ULP * (abs(wantH) + peak) + FLT_MIN, (z, lam, H, wantH)
    assert abs(V - wantV) <= ERF_ULP * (abs(wantV) + 1), (z, lam, V, wantV)




@pytest.mark.parametrize("z, lam", _zl_params())
def test_clamped_cosine_accurate_hard(z, lam):
    """Psi accurate (§5.3c): finite; 0 <= Psi <= (1/pi) int G; vs the float64 formula (exact U, L):
    ERF_ULP (|value| + 2 U) + FLT_MIN; at z = +-1 the exact 2 U, 2 L to 1e-6 relative + FLT_MIN (§5.3c
    'exact to rounding at z = +-1'; U's closed form cancels by ~4 just above the Taylor switch)."""
    zz, ll = f32([z]), f32([lam])
    got = float(call(sgmath.sg_clamped_cosine_integral, zz, ll)[0])
    l64 = float(ll[0])
    assert math.isfinite(got) and 0 <= got <= float(O.sg_integral(l64)) / math.pi * (1 + 1e-6) + FLT_MIN, got
    up, lo = 2 * float(O.cos_U(l64)), 2 * float(O.cos_L(l64))
    want = float(O.tokuyoshi2024_psi(float(zz[0]), l64))
    assert abs(got - want) <= ERF_ULP * (abs(want) + up) + FLT_MIN, (z, lam, got, want)
    if abs(z) == 1:
        ref = up if z > 0 else lo
        assert abs(got - ref) <= 1e-6 * ref + FLT_MIN, (z, lam, got, ref)




@pytest.mark.parametrize("z, lam", _zl_params())
def test_clamped_cosine_sg_cosine_hard(z, lam):
    """Psi sg_cosine (§5.3a): finite, >= 0, vs 2 exp(2 lam/(2 + lam) (z - 1))/(2 + lam) in float64:
    8 EPS relative (exponent in [-4, 0]) + FLT_MIN."""
    zz, ll = f32([z]), f32([lam])
    got = float(call(sgmath.sg_clamped_cosine_integral, zz, ll, method="sg_cosine")[0])
    assert math.isfinite(got) and got >= 0, got
    want = float(O.sg_cosine_cheap(float(zz[0]), float(ll[0])))
    assert abs(got - want) <= 8 * EPS * want + FLT_MIN, (z, lam, got, want)


# ============================================================================ #3, #5: products
POLE = np.array([0.0, 0.0, 1.0])
ROT = np.linalg.qr(np.random.default_rng(2024).normal(size=(3, 3)))[0]   # a generic orientation


def _tilted(theta):
    return np.array([math.sin(theta) * math.cos(0.3), math.sin(theta) * math.sin(0.3), math.cos(theta)])


AXES = [("equal", 0.0), ("near-equal-1e-7", 1e-7), ("orthogonal", 0.5 * math.pi),
        ("near-opposite-1e-7", math.pi - 1e-7), ("opposite", math.pi)]
LAM_PAIRS = [(0.0, 0.0), (DENORM, DENORM), (1e-38, 1e-30), (1e-30, 1.0), (1e-8, 1e-8), (1.0, 1.0), (2.292504, 100.0),
             (LAM_MAX, LAM_MAX), (LAM_MAX, 1e-8), (LAM_MAX, 0.0), (2.0 ** 45, 2.0 ** 45), (1e20, 1.0), (3e38, 3e38)]


def _product_params():
    return [pytest.param(l1, l2, th, id=f"{lam_id(l1)},{lam_id(l2)[4:]}-{name}") for l1, l2 in LAM_PAIRS
            for name, th in AXES]


def _product_inputs(l1, l2, theta):
    a1 = (ROT @ POLE)[None].astype(f32)
    a2 = (ROT @ _tilted(theta))[None].astype(f32)
    return a1, f32([l1]), a2, f32([l2])


def _clamped(lam):
    """sg.h's products clamp each sharpness to 2^41 (§1.9): the oracle takes the clamped value."""
    return np.minimum(lam, f32(LAM_MAX))


@pytest.mark.parametrize("lam1, lam2, theta", _product_params())
def test_sg_product_hard(lam1, lam2, theta):
    """sg_product (§1.4): finite; log_a <= 0; |axis| = 1; vs the exact float64 product of the
    normalised float32 inputs within checks.product_bounds (float32 EPS x the condition; opposite
    equal lobes give lam = 0 within 4 EPS (lam1 + lam2) and an arbitrary unit axis)."""
    a1, l1, a2, l2 = _product_inputs(lam1, lam2, theta)
    ax, lam, la = call(sgmath.sg_product, a1, l1, a2, l2)
    l1, l2 = _clamped(l1), _clamped(l2)
    assert np.all(np.isfinite(ax)) and np.isfinite(lam[0]) and np.isfinite(la[0]), (ax, lam, la)
    assert la[0] <= 0 and abs(np.linalg.norm(ax[0].astype(np.float64)) - 1) <= 4 * EPS
    oax, olam, ola, _ = O.sg_product(a1.astype(np.float64), l1.astype(np.float64), a2.astype(np.float64),
                                     l2.astype(np.float64))
    lam_tol, la_tol, ang_tol = C.product_bounds(a1, l1, a2, l2, olam, ola)
    assert abs(float(lam[0]) - olam[0]) <= lam_tol[0], (lam, olam)
    assert abs(float(la[0]) - ola[0]) <= la_tol[0], (la, ola)
    if olam[0] > C.AXIS_LAM_MIN:
        assert C.angle(ax, oax)[0] <= ang_tol[0], (ax, oax)




@pytest.mark.parametrize("lam1, lam2, theta", _product_params())
def test_sg_product_integral_exact_hard(lam1, lam2, theta):
    """Exact product integral (§1.5): finite, >= 0, <= min(int G1, int G2) (8 EPS); vs
    e^{ln A} 4 pi E(-2 lam) in float64: relative la_tol + min(1, 1/lam) lam_tol + 8 EPS (the product
    bounds propagated), + FLT_MIN; opposite lobes of 2^41 give exactly 0 (ln A = -2^42)."""
    a1, l1, a2, l2 = _product_inputs(lam1, lam2, theta)
    got = float(call(sgmath.sg_product_integral, a1, l1, a2, l2)[0])
    l1, l2 = _clamped(l1), _clamped(l2)
    L1, L2 = float(l1[0]), float(l2[0])
    assert math.isfinite(got) and 0 <= got <= min(O.sg_integral(L1), O.sg_integral(L2)) * (1 + 8 * EPS) + FLT_MIN
    _, olam, ola, _ = O.sg_product(a1.astype(np.float64), np.array([L1]), a2.astype(np.float64), np.array([L2]))
    want = float(np.exp(ola[0]) * O.sg_integral(olam[0]))
    lam_tol, la_tol, _ = C.product_bounds(a1, l1, a2, l2, olam, ola)
    rel = la_tol[0] + min(1.0, 1 / max(olam[0], 1e-300)) * lam_tol[0] + 8 * EPS
    assert abs(got - want) <= rel * want + FLT_MIN, (got, want)


@pytest.mark.parametrize("lam1, lam2, theta", _product_params())
def test_sg_product_integral_iwasaki_hard(lam1, lam2, theta):
    """Iwasaki approximation (§1.5): finite, >= 0, vs min(2 pi G(xi1; xi2, lam1 lam2/(lam1 + lam2))/
    (lam1 + lam2), 4 pi) in float64 (sg.h caps it at 4 pi, the true integral's maximum, so lam -> 0
    gives 4 pi instead of overflowing; relative 8 EPS + 4 EPS |exponent| + the exponent's sensitivity
    to the axes' rounding) + FLT_MIN."""
    a1, l1, a2, l2 = _product_inputs(lam1, lam2, theta)
    got = float(call(sgmath.sg_product_integral, a1, l1, a2, l2, approximate=True)[0])
    assert math.isfinite(got) and got >= 0, got
    L1, L2 = float(_clamped(l1)[0]), float(_clamped(l2)[0])
    d = O.unit(a1.astype(np.float64))[0] - O.unit(a2.astype(np.float64))[0]
    d2 = float(d @ d)
    s = L1 + L2
    lr = L1 * L2 / s if s > 0 else 0.0
    want = min(2 * math.pi * math.exp(-0.5 * lr * d2) / max(s, FLT_MIN), 4 * math.pi)
    rel = 8 * EPS + 4 * EPS * 0.5 * lr * d2 + lr * 4 * EPS * math.sqrt(d2)
    assert abs(got - want) <= rel * want + FLT_MIN, (got, want)


# ============================================================================ #11, #14, #15: BRDF
ROUGH = [(0.0, "rough=0"), (1e-4, "rough=1e-4"), (0.5, "rough=0.5"), (1.0, "rough=1")]


def _dir(z, phi=0.7):
    z = float(z)
    s = math.sqrt(max(0.0, 1 - z * z))
    return np.array([s * math.cos(phi), s * math.sin(phi), z])


BRDF_GEOMS = [
    ("normal-normal", _dir(1.0), _dir(1.0)),
    ("mirror-45deg", _dir(math.cos(math.pi / 4), 0.7), _dir(math.cos(math.pi / 4), 0.7 + math.pi)),
    ("wi-grazing-0", _dir(0.0), _dir(1.0)), ("wi-grazing+1e-8", _dir(1e-8), _dir(0.6, 2.0)),
    ("wi-grazing-1e-8", _dir(-1e-8), _dir(0.6, 2.0)), ("both-grazing+1e-8-mirror", _dir(1e-8, 0.7), _dir(1e-8, 0.7 + math.pi)),
    ("wo-below", _dir(0.6), _dir(-0.3, 2.0)),
]


@pytest.mark.parametrize("smith", ["correlated", "separable"])
@pytest.mark.parametrize("rough", [pytest.param(r, id=i) for r, i in ROUGH])
@pytest.mark.parametrize("geom", [pytest.param(g, id=g[0]) for g in BRDF_GEOMS])
def test_brdf_hard(geom, rough, smith):
    """brdf (§5.2, §7 #14 alpha >= 2^-31, #15 alpha = 1): finite, >= 0; exactly 0 when a direction is
    on or below the horizon (n.w <= 0, here z = 0, -1e-8, -0.3); otherwise vs float64 GGX (checks.ggx64,
    the |n x h|^2 form) within 16 EPS + 2 rt(1 + rt) + 4 EPS (1/n.wi + 1/n.wo) relative (checks.check_brdf),
    or where that exceeds 1/2 (alpha below the half vector's resolution), at most the NDF peak value. At
    the peak with roughness 0, D = 1/(pi 2^-62) = 1.468e18: f = 3.67e17 at normal incidence, finite."""
    name, wi, wo = geom
    n = np.array([[0.0, 0.0, 1.0]], f32)
    wi32, wo32 = wi[None].astype(f32), wo[None].astype(f32)
    kd, ks = f32([[0.5, 0.4, 0.3]]), f32([[0.9, 0.8, 0.7]])
    got = call(sgmath.brdf, n, wi32, wo32, kd, ks, f32([rough]), smith=smith)[0].astype(np.float64)
    assert np.all(np.isfinite(got)) and np.all(got >= 0), got
    iz, oz = float(wi32[0, 2]), float(wo32[0, 2])
    if iz <= 0 or oz <= 0:
        assert np.all(got == 0), got
        return
    want, t, cross, _ = C.ggx64(n.astype(np.float64), wi32.astype(np.float64), wo32.astype(np.float64), kd, ks,
                                f32([rough]), smith == "separable")
    dh = 4 * EPS / np.linalg.norm(wi32[0].astype(np.float64) + wo32[0])
    rt = (2 * cross[0] * dh + dh * dh) / t[0]
    tol = 16 * EPS + 2 * rt * (1 + rt) + 4 * EPS / iz + 4 * EPS / oz
    if tol < 0.5:
        np.testing.assert_array_less(np.abs(got - want[0]), tol * want[0] + FLT_MIN)
    else:
        a2 = max(rough * rough, 2.0 ** -31) ** 2
        si, so = math.sqrt(a2 + (1 - a2) * iz * iz), math.sqrt(a2 + (1 - a2) * oz * oz)
        den = (iz + si) * (oz + so) if smith == "separable" else 2 * (si * oz + so * iz)
        peak = kd[0] / math.pi + ks[0] * min(1 / (math.pi * a2 * den), FLT_MAX)
        assert np.all(got <= 1.01 * peak), (got, peak)


# ============================================================================ shading (§5.1, §7 #8-#15, #19)
def _vsgl(mean, var, axis, lam, c, spec=None):
    """One VSGL: the diffuse lobe (axis, lam, c); specular lobe `spec` or off."""
    spec = spec or (np.array([0.0, 0, 1]), 0.0, np.zeros(3))
    return C.one_vsgl(np.asarray(mean, np.float64), var, [(np.asarray(axis, np.float64), lam, np.asarray(c, np.float64)),
                                                            (np.asarray(spec[0], np.float64), spec[1],
                                                             np.asarray(spec[2], np.float64))])


def shade(vs, x, n, v, rough, methods=("accurate", "ndf_filtering"), smith="correlated", kd=(0.8, 0.7, 0.6),
          ks=(0.9, 0.8, 0.7)):
    x, n, v = (np.atleast_2d(np.asarray(a, np.float64)).astype(f32) for a in (x, n, v))
    m = len(x)
    rough = np.broadcast_to(np.asarray(rough, f32), (m,))
    kd = np.broadcast_to(np.asarray(kd, f32), (m, 3))
    ks = np.broadcast_to(np.asarray(ks, f32), (m, 3))
    px, pn, pv, pr, pkd, pks, _ = _pad(x, n, v, rough, kd, ks)
    d, s = sgmath.shade_points(vs, px, pn, pv, pkd, pks, pr, diffuse_method=methods[0], glossy_method=methods[1],
                               smith=smith, split=True, diffuse_emission="vmf")   # the float64 model's emission
    return d[:m].astype(np.float64), s[:m].astype(np.float64), (x, n, v, rough, kd, ks)


def check_vs_model(vs, x, n, v, rough, methods=("accurate", "ndf_filtering"), smith="correlated", parts="ds",
                   strict_underflow=False):
    """Device vs the float64 model (checks.shading_model's bound) for the parts 'd' and/or 's';
    finite and >= 0 always. Receivers whose model has an intermediate below FLT_MIN while the result
    is a normal float (KNOWN "underflow-chain", strict-xfailed on its own in
    test_log_amplitude_chain_does_not_underflow) are held to finite and >= 0 only, unless
    strict_underflow. Returns (d, s, model)."""
    d, s, (x32, n32, v32, r32, kd, ks) = shade(vs, x, n, v, rough, methods, smith)
    assert np.all(np.isfinite(d)) and np.all(np.isfinite(s)), (d, s)
    assert np.all(d >= 0) and np.all(s >= 0), (d, s)
    M = C.shading_model(vs, x32, n32, v32, kd, ks, r32, methods, smith, np.random.default_rng(1), draws=8)
    want_d, want_s = C.pick_fallback(M, d, s)
    for part, got, want, bound, uf in (("d", d, want_d, M["bound_d"], M["uf_d"]), ("s", s, want_s, M["bound_s"], M["uf_s"])):
        if part not in parts:
            continue
        bad = np.any(np.abs(got - want) > bound, 1) & (strict_underflow | ~uf)
        assert not bad.any(), ("diffuse" if part == "d" else "glossy", got[bad], want[bad], bound[bad])
    return d, s, M


METHOD_PARAMS = [pytest.param(m, s, id=f"{m[0]}-{m[1]}-{s}") for m in C.METHODS for s in ("correlated", "separable")
                 if not (m[1] == "ndf_filtering" and s == "separable")]
LOBE_LAMS = [0.0, 2.292504, 1e3, LAM_MAX]
UP = np.array([0.0, 0.0, 1.0])
VIEW = _dir(0.8, 0.4)


def _receivers(center, k=6, seed=0):
    """k receivers at `center` with normals tilted up to 60 deg from +z and views in their upper
    hemisphere, the first exactly along its normal (normal incidence, §7 #13)."""
    rng = np.random.default_rng(seed)
    n = np.array([_dir(math.cos(t), p) for t, p in zip(rng.uniform(0, 1.0, k), rng.uniform(0, 6.28, k))])
    v = np.array([C.unit(0.6 * nn + 0.8 * C.unit(np.cross(nn, rng.normal(size=3)))) for nn in n])
    v[0] = n[0]
    return np.tile(center, (k, 1)), n, v


@pytest.mark.parametrize("methods, smith", METHOD_PARAMS)
@pytest.mark.parametrize("lam", [pytest.param(v, id=lam_id(v)) for v in LOBE_LAMS])
@pytest.mark.parametrize("rough", [pytest.param(r, id=i) for r, i in ROUGH])
def test_zero_footprint_vsgl_at_its_own_point(lam, rough, methods, smith):
    """var = 0, d = 0 (§7 #8 + #10): finite (no NaN from 0/0), >= 0, and the variance floor's value:
    sigma^2 = 1e-30, lam_p = 0, so L_d = kd c Psi(n.(-xi_v), lam_v)/(2 pi 1e-30), as the model."""
    x, n, v = _receivers(np.array([0.3, -0.2, 0.5]))
    vs = _vsgl([0.3, -0.2, 0.5], 0.0, C.unit([0.2, 0.1, -1.0]), lam, [1.0, 0.5, 0.25])
    d, s, M = check_vs_model(vs, x, n, v, rough, methods, smith)
    psi = SO.psi(np.sum(n * -C.unit([0.2, 0.1, -1.0]), -1), np.float64(f32(lam)), methods[0])
    want = np.array([0.8, 0.35, 0.15]) * (psi / (2 * math.pi * 1e-30))[:, None]
    np.testing.assert_allclose(d, want, rtol=1e-5)


@pytest.mark.parametrize("var, d, name", [(0.0, 1e-20, "var0-d1e-20"), (0.0, 1e-12, "var0-d1e-12"),
                                          (1e-2, 0.0, "var1e-2-d0"), (1e-2, 1e-20, "var1e-2-d1e-20")])
@pytest.mark.parametrize("methods, smith", METHOD_PARAMS)
def test_at_or_next_to_the_mean(var, d, name, methods, smith):
    """The shading point at / 1e-20 / 1e-12 from the mean (§7 #10: lam_p xi_p = d (mu - x)/sigma^2,
    no division by d), variance 0 (floored at 1e-30) or 1e-2: finite, >= 0, vs the model. With
    var = 1e-2 and d <= 1e-20 the result is c Psi(n.(-xi_v), lam_v)/(2 pi 1e-2), bounded (§5.1)."""
    x, n, v = _receivers(d * C.unit([0.3, -0.5, 0.8]))
    vs = _vsgl([0.0, 0.0, 0.0], var, C.unit([0.2, 0.1, -1.0]), 2.292504, [1.0, 1.0, 1.0])
    check_vs_model(vs, x, n, v, 0.5, methods, smith)


@pytest.mark.parametrize("sigma_over_d, rtol", [(0.0, 1e-5), (1e-4, 1e-5), (1e-3, 1e-4)],
                         ids=["var=0", "sigma/d=1e-4", "sigma/d=1e-3"])
def test_point_light_limit(sigma_over_d, rtol):
    """var -> 0 (§5.1, §7 #8): sigma^2 >= d^2/2^41 makes a zero-variance VSGL the VPL: L_d ->
    kd I(-xi_p) max(n.xi_p, 0)/(pi d^2) (tests/test_vsgl.py::_point_light). The SG position model is
    exact to O((sigma/d)^2) (§5.1 table) and Psi's §5.3c fit to ~1e-7 at lam_in >= 1e6 (float64,
    tests/test_sgmath.py), so rtol 1e-5 for var = 0 and sigma/d = 1e-4, 1e-4 for sigma/d = 1e-3
    (measured ~(sigma/d)^2 x 10); receivers lit at cos >= 0.1."""
    mean = np.array([0.7, -0.4, 3.0])
    rng = np.random.default_rng(4)
    x = np.c_[rng.uniform(-1, 1, (16, 2)), np.zeros(16)]
    n = np.tile(UP, (16, 1))
    v = np.array([_dir(0.7, p) for p in rng.uniform(0, 6.28, 16)])
    axis = C.unit([-0.2, 0.1, -1.0])
    d2 = np.sum((mean - x) ** 2, -1)
    var = float(sigma_over_d ** 2 * d2.min())
    vs = _vsgl(mean, var, axis, 2.292504, [2.0, 1.0, 0.5])
    d, s, _ = shade(vs, x, n, v, 1.0, kd=(1, 1, 1))
    want = SO.point_light(x, n, mean, axis, 2.292504, np.array([2.0, 1.0, 0.5]))
    np.testing.assert_allclose(d, want, rtol=rtol)


@pytest.mark.parametrize("wz, name", [(0.0, "0"), (1e-8, "+1e-8"), (-1e-8, "-1e-8")])
@pytest.mark.parametrize("rough", [pytest.param(r, id=i) for r, i in ROUGH])
@pytest.mark.parametrize("methods, smith", METHOD_PARAMS)
def test_grazing_view(wz, name, rough, methods, smith):
    """Views almost tangent (§7 #11, #12): n.v = 0, +1e-8, -1e-8 (a view just behind a shading
    normal, inside the 1e-6 band that still counts as in front: common.h VIEW_BEHIND_MAX). The
    glossy terms clamp w_z >= 1e-6 (sg.h SG_WZ_MIN; 1/(4 w_z^2) stays finite): finite, >= 0, vs
    the model (with the same documented clamp)."""
    x = np.zeros((4, 3))
    n = np.tile(UP, (4, 1))
    v = np.array([_dir(wz, p) for p in (0.0, 1.0, 2.5, 4.0)])
    vs = _vsgl([0.4, 0.3, 1.2], 0.01, C.unit([-0.3, -0.2, -1.0]), 2.292504, [1.0, 1.0, 1.0],
               spec=(C.unit([-0.1, 0.3, -1.0]), 500.0, [0.5, 0.5, 0.5]))
    check_vs_model(vs, x, n, v, rough, methods, smith)


@pytest.mark.parametrize("h, name", [(0.0, "0"), (1e-8, "+1e-8"), (-1e-8, "-1e-8")])
@pytest.mark.parametrize("var", [0.0, 1e-4, 1.0], ids=["var0", "var1e-4", "var1"])
@pytest.mark.parametrize("methods, smith", METHOD_PARAMS)
def test_vsgl_on_the_horizon(h, name, var, methods, smith):
    """The VSGL mean on the receiver's horizon plane (n.(mu - x) = h |mu - x|, h = 0, +-1e-8): Psi near
    z = 0 (erfc interpolant, §7 #2, #16), the glossy horizon factor V_H (§5.4c step 7): finite, >= 0,
    vs the model; with var = 0 (lam_in ~ 2^41) the diffuse part is the half-visible point light."""
    dirs = np.array([_dir(h, p) for p in (0.3, 1.9, 3.3, 5.0)])
    mean = np.array([0.0, 0.0, 0.0])
    x = mean - 1.5 * dirs
    n = np.tile(UP, (4, 1))
    v = np.array([_dir(0.6, p + 1.0) for p in (0.3, 1.9, 3.3, 5.0)])
    vs = _vsgl(mean, var, C.unit([0.0, 0.0, -1.0]), 2.292504, [1.0, 1.0, 1.0],
               spec=(C.unit([1.0, 0.0, -0.2]), 50.0, [0.5, 0.5, 0.5]))
    check_vs_model(vs, x, n, v, 0.3, methods, smith)


@pytest.mark.parametrize("toward", [True, False], ids=["lobe-toward-point", "lobe-away-from-point"])
@pytest.mark.parametrize("lam", [pytest.param(v, id=lam_id(v)) for v in LOBE_LAMS])
@pytest.mark.parametrize("lam_p", [pytest.param("equal", id="lam_p=lam_v"), pytest.param(LAM_MAX, id="lam_p=2^41")])
@pytest.mark.parametrize("methods, smith", METHOD_PARAMS)
def test_lobe_axis_toward_and_away(toward, lam, lam_p, methods, smith):
    """The VSGL lobe axis pointing at the receiver or away from it: equal or opposite axes in the
    product -xi_v x xi_p (§7 #5). With lam_p = lam_v and the lobe away, u cancels exactly (lam_in ~ 0,
    arbitrary axis, ln A = -2 lam); with lam_v = 2^41 away, ln A = -2^42 and the result is exactly 0.
    Finite, >= 0, vs the model."""
    x = np.array([[0.0, 0.0, 0.0]] * 4)
    n = np.array([_dir(math.cos(t), p) for t, p in ((0.0, 0), (0.3, 1.0), (0.6, 2.0), (0.9, 4.0))])
    v = np.array([C.unit(0.6 * nn + 0.8 * C.unit(np.cross(nn, [0.3, 0.9, 0.1]))) for nn in n])
    mean = np.array([0.3, 0.2, 1.5])
    dvec = mean - x[0]
    dist2 = float(dvec @ dvec)
    lp = max(float(f32(lam)), 1e-6) if lam_p == "equal" else LAM_MAX
    var = dist2 / lp
    axis = -C.unit(dvec) if toward else C.unit(dvec)
    vs = _vsgl(mean, var, axis, lam, [1.0, 1.0, 1.0])
    d, s, _ = check_vs_model(vs, x, n, v, 0.4, methods, smith)
    if not toward and lam == LAM_MAX:
        assert np.all(d == 0) and np.all(s == 0)


@pytest.mark.parametrize("methods, smith", METHOD_PARAMS)
def test_empty_lobes_contribute_exactly_zero(methods, smith):
    """Intensity 0 switches a lobe off (§7 #19): a set of empty VSGLs shades to exactly 0, and empty
    VSGLs interleaved with a lit one leave its result bit-identical, whatever their other parameters
    (zero variance at the point, 2^41 lobes, the receiver at the mean)."""
    x, n, v = _receivers(np.array([0.1, 0.2, 0.0]))
    z3 = np.zeros(3)
    empties = [([0.1, 0.2, 0.0], 0.0, UP, LAM_MAX), ([0.1, 0.2, 1.0], 1e-30, -UP, 0.0), ([5, 5, 5], 1e6, UP, 2.3)]
    lit = ([0.3, -0.2, 1.0], 0.01, C.unit([-0.2, 0.2, -1.0]), 2.292504)
    means = [e[0] for e in empties]
    zero_set = C.vsgl_set(means, [e[1] for e in empties],
                          ([e[2] for e in empties], [e[3] for e in empties], [z3] * 3),
                          ([e[2] for e in empties], [e[3] for e in empties], [z3] * 3))
    d, s, _ = shade(zero_set, x, n, v, 0.3, methods, smith)
    assert np.all(d == 0) and np.all(s == 0), (d, s)
    one = C.vsgl_set([lit[0]], [lit[1]], ([lit[2]], [lit[3]], [[1, 1, 1]]), ([UP], [50.0], [[0.5, 0.5, 0.5]]))
    mixed = C.vsgl_set([means[0], lit[0], means[1], means[2]], [empties[0][1], lit[1], empties[1][1], empties[2][1]],
                       ([UP, lit[2], -UP, UP], [LAM_MAX, lit[3], 0.0, 2.3], [z3, [1, 1, 1], z3, z3]),
                       ([UP, UP, -UP, UP], [LAM_MAX, 50.0, 0.0, 2.3], [z3, [0.5, 0.5, 0.5], z3, z3]))
    d1, s1, _ = shade(one, x, n, v, 0.3, methods, smith)
    d2, s2, _ = shade(mixed, x, n, v, 0.3, methods, smith)
    assert np.array_equal(d1, d2) and np.array_equal(s1, s2)
    assert np.all(d1 > 0)


SCALES = [1e-12, 1e-6, 1e-3, 1e3, 1e6, 1e12]


@pytest.mark.parametrize("methods, smith", METHOD_PARAMS)
@pytest.mark.parametrize("scale", SCALES, ids=[f"scale={s:g}" for s in SCALES])
def test_scale_law(scale, methods, smith):
    """Tiny and huge scenes (§7 #9): positions x scale, variance x scale^2, same intensity: lam_p is
    scale-free and the amplitude c/(2 pi sigma^2) goes as 1/scale^2, so out(scale) scale^2 = out(1).
    Bound: each side carries its own float32 error (the model bound of checks.shading_model) plus the
    model's change from rounding the scaled inputs to float32, which is all the float32 law can
    promise; the geometry is benign (distance ~ 1, moderate lobes), where that is below 2e-5 relative
    (stated and asserted too; measured <= 8e-7 diffuse, 1.7e-6 glossy over 1e-12..1e12)."""
    rng = np.random.default_rng(9)
    base_x = np.c_[rng.uniform(-1, 1, (8, 2)), np.zeros(8)]
    n = np.array([_dir(math.cos(t), p) for t, p in zip(rng.uniform(0, 0.8, 8), rng.uniform(0, 6.28, 8))])
    v = np.array([C.unit(0.7 * nn + 0.7 * C.unit(np.cross(nn, rng.normal(size=3)))) for nn in n])
    mean, var = np.array([0.3, -0.2, 1.4]), 0.05
    lobe_d = (C.unit([-0.2, 0.1, -1.0]), 2.292504, np.array([1.0, 0.7, 0.4]))
    lobe_s = (C.unit([0.3, 0.2, -1.0]), 80.0, np.array([0.5, 0.5, 0.5]))
    out = {}
    for sc in (1.0, scale):
        vs = C.one_vsgl(mean * sc, var * sc * sc, [lobe_d, lobe_s])
        d, s, (x32, n32, v32, r32, kd, ks) = shade(vs, base_x * sc, n, v, 0.4, methods, smith)
        M = C.shading_model(vs, x32, n32, v32, kd, ks, r32, methods, smith, np.random.default_rng(2), draws=8)
        out[sc] = (d * sc * sc, s * sc * sc, M["want_d"] * sc * sc, M["want_s"] * sc * sc,
                   M["bound_d"] * sc * sc, M["bound_s"] * sc * sc)
    a, b = out[1.0], out[scale]
    for i, part in ((0, "diffuse"), (1, "glossy")):
        bound = a[4 + i] + b[4 + i] + np.abs(a[2 + i] - b[2 + i])
        err = np.abs(a[i] - b[i])
        assert np.all(err <= bound), (part, err.max(), bound.min())
        assert np.all(err <= 2e-5 * np.abs(a[i])), (part, (err / np.abs(a[i])).max())


@pytest.mark.parametrize("methods, smith", METHOD_PARAMS)
@pytest.mark.parametrize("grid", [True, False], ids=["representable-offsets", "generic-offsets"])
def test_far_from_the_origin(grid, methods, smith):
    """A VSGL and its receivers 1e4 from the origin vs the same at the origin (§7 #9). With positions
    on the 2^-10 grid (exact in float32 at 1e4, so mu - x is computed exactly) the results are
    bit-identical. With generic positions the float32 inputs move by up to 2^-11 per coordinate at 1e4
    (ulp 2^-10): the two results must each be within their float32 bound of the model at the
    positions the device actually sees, and differ by no more than that plus the model's change;
    stated plainly: <= 10 |delta|/d relative with |delta| <= sqrt(3) 2^-10 (1.2% for the nearest
    receiver here, d = 1.46: 1/d^2 gives 2 |delta|/d, the lobe directions the rest; measured 0.09%
    diffuse, 0.19% glossy)."""
    rng = np.random.default_rng(11)
    off = np.array([1e4, -1e4, 1e4])
    x = np.c_[rng.uniform(-1, 1, (8, 2)), np.zeros(8)]
    mean = np.array([0.3, -0.2, 1.4])
    if grid:
        x = np.round(x * 1024) / 1024
        mean = np.round(mean * 1024) / 1024
    n = np.array([_dir(math.cos(t), p) for t, p in zip(rng.uniform(0, 0.8, 8), rng.uniform(0, 6.28, 8))])
    v = np.array([C.unit(0.7 * nn + 0.7 * C.unit(np.cross(nn, rng.normal(size=3)))) for nn in n])
    lobes = [(C.unit([-0.2, 0.1, -1.0]), 2.292504, np.array([1.0, 0.7, 0.4])),
             (C.unit([0.3, 0.2, -1.0]), 20.0, np.array([0.5, 0.5, 0.5]))]
    res = {}
    for o in (np.zeros(3), off):
        vs = C.one_vsgl(mean + o, 0.05, lobes)
        d, s, (x32, n32, v32, r32, kd, ks) = shade(vs, x + o, n, v, 0.4, methods, smith)
        M = C.shading_model(vs, x32, n32, v32, kd, ks, r32, methods, smith, np.random.default_rng(3), draws=8)
        res[bool(o.any())] = (d, s, M)
    (d0, s0, M0), (d1, s1, M1) = res[False], res[True]
    if grid:
        assert np.array_equal(d0, d1) and np.array_equal(s0, s1)
        return
    dist = np.linalg.norm(mean - x, axis=1)
    plain = 10 * math.sqrt(3) * 2.0 ** -10 / dist.min()
    for got0, got1, w0, w1, b0, b1 in ((d0, d1, M0["want_d"], M1["want_d"], M0["bound_d"], M1["bound_d"]),
                                       (s0, s1, M0["want_s"], M1["want_s"], M0["bound_s"], M1["bound_s"])):
        assert np.all(np.abs(got0 - w0) <= b0) and np.all(np.abs(got1 - w1) <= b1)
        assert np.all(np.abs(got1 - got0) <= b0 + b1 + np.abs(w1 - w0))
        assert np.all(np.abs(got1 - got0) <= plain * got0), (np.abs(got1 - got0) / got0).max()


# ---------------------------------------------------------------------------- lobe sharpness beyond the cap


@pytest.mark.parametrize("methods, smith", METHOD_PARAMS)
@pytest.mark.parametrize("lam", [pytest.param(2.0 ** 45, id="lam=2^45"),
                                 pytest.param(1e20, id="lam=1e20"), pytest.param(3e38, id="lam=3e38")])
def test_lobe_sharpness_beyond_the_cap_is_finite(lam, methods, smith):
    """Lobe sharpnesses above 2^41 are clamped to it in sg_product (§1.9, §7 #3): the result is
    finite, >= 0, and equal to that of a 2^41 lobe."""
    x, n, v = _receivers(np.array([0.0, 0.0, 0.0]))
    vs = _vsgl([0.2, 0.1, 1.0], 0.01, C.unit([-0.2, -0.1, -1.0]), lam, [1.0, 1.0, 1.0],
               spec=(C.unit([-0.2, -0.1, -1.0]), lam, [1.0, 1.0, 1.0]))
    d, s, _ = shade(vs, x, n, v, 0.3, methods, smith)
    assert np.all(np.isfinite(d)) and np.all(np.isfinite(s)) and np.all(d >= 0) and np.all(s >= 0), (d, s)
    cap = _vsgl([0.2, 0.1, 1.0], 0.01, C.unit([-0.2, -0.1, -1.0]), LAM_MAX, [1.0, 1.0, 1.0],
                spec=(C.unit([-0.2, -0.1, -1.0]), LAM_MAX, [1.0, 1.0, 1.0]))
    dc, sc, _ = shade(cap, x, n, v, 0.3, methods, smith)
    assert np.array_equal(d, dc) and np.array_equal(s, sc)


# ---------------------------------------------------------------------------- device problems, exact inputs
# (x, n = v, roughness, kd, ks, mean, variance, [(axis, lam, c) x 2]); inputs exact float32 values.
# "mirror-point" and "point" are two receivers of one zero-variance VSGL.
_POINT_VSGL = ([60.097328186035156, -157.76734924316406, -164.1128692626953], 0.0,
               [([-0.328351765871048, -0.18845641613006592, 0.9255642890930176], 9.591393671860068e-15,
                 [0.00354134663939476, 0.011639713309705257, 0.007645725272595882]),
                ([0.06644951552152634, -0.9970386624336243, 0.038708288222551346], 3703.83935546875,
                 [0.0008414970943704247, 0.0006971938419155777, 0.0010949837742373347])])
NORMAL_CASES = {
    "rough-lobe": ([-21.247261, 25.6329746, 0.7153216], [-0.525387108, -0.504041553, -0.685500145], 0.49431357,
                   (0.8, 0.7, 0.6), (0.9, 0.8, 0.7), [1.24896216, -0.986608207, 1.24393201], 1521.8284,
                   [([-0.822690308, -0.181986138, -0.538573802], 0.00032984314, [1.0, 1.0, 1.0]),
                    ([0.0, 0.0, 1.0], 0.0, [0.0, 0.0, 0.0])]),
    "mirror-point": ([60.09657287597656, -157.7678985595703, -164.10496520996094],
                     [-0.1798088103532791, -0.6706480979919434, -0.7196526527404785], 8.846785021887626e-06,
                     (0.4042167663574219, 0.7905986905097961, 0.8028020858764648),
                     (0.9611122012138367, 0.7737430334091187, 0.5946253538131714),
                     *_POINT_VSGL),
    "point": ([60.128597259521484, -157.76040649414062, -164.1171112060547],
              [-0.6376352310180664, -0.25630927085876465, -0.726448118686676], 0.24647220969200134,
              (0.7465539574623108, 0.18542495369911194, 0.9200341701507568),
              (0.7613479495048523, 0.4468523859977722, 0.9931671619415283),
              *_POINT_VSGL),
}


@pytest.mark.parametrize("gm", ["ndf_filtering", "asg"])
@pytest.mark.parametrize("case", list(NORMAL_CASES))
def test_glossy_at_exact_normal_incidence(case, gm):
    """v == n exactly (§7 #13): the glossy part must match the model within its bound (the model is
    continuous there: at a 1e-6 rad tilt the device agrees with it). Found by this suite: HEAD's
    frame (w_xy = sqrt(1 - w_z^2) = 3.45e-4 at v == n, e1 = normalize(v - n (n.v)) of rounding noise)
    was off x2.7 on 'rough-lobe'; 1ebad39's (e2 = normalize(n x v)) still had e2 not orthogonal to n,
    because n x n is FMA rounding noise (|c|^2 ~ 1e-16 > FLT_MIN): +0.24% on 'rough-lobe', x1300 on
    'mirror-point' (ndf_filtering), 0.0428 vs 8.8e-19 on 'point' (asg). The working-tree frame
    (e1 = normalize(c x n), e2 = n x e1) passes all six."""
    x, n, rough, kd, ks, mean, var, lobes = NORMAL_CASES[case]
    vs = C.one_vsgl(np.array(mean), var, [(np.array(a), lam, np.array(c)) for a, lam, c in lobes])
    d, s, (x32, n32, v32, r32, kd32, ks32) = shade(vs, np.array([x]), np.array([n]), np.array([n]), rough,
                                                    ("accurate", gm), "correlated", kd, ks)
    assert np.all(np.isfinite(s)) and np.all(s >= 0)
    M = C.shading_model(vs, x32, n32, v32, kd32, ks32, r32, ("accurate", gm), "correlated", np.random.default_rng(1),
                        draws=8)
    assert np.all(np.abs(s - M["want_s"]) <= M["bound_s"]), (s, M["want_s"], M["bound_s"])




def test_log_amplitude_chain_does_not_underflow():
    """§7 #18: a zero-variance VSGL 1e-12 from the receiver (sigma^2 floored at 1e-30, lam_p = 1e6)
    whose lobe (lam_v = 55) faces away: log_a = -110, and e^-110 = 1.7e-48 alone flushes to 0, but
    the diffuse result kd e^-110 1e30/(2 pi) Psi(1, 1e6) c = 4.30e-25 is a normal float32, so it
    must come out within the model bound, not 0 (sg_incoming_lobe exponentiates once there)."""
    x = np.array([[0.0, 0.0, 0.0]])
    n = np.array([[0.0, 0.0, 1.0]])
    v = np.array([_dir(0.8, 0.3)])
    mean = np.array([0.0, 0.0, 1e-12])
    vs = _vsgl(mean, 0.0, [0.0, 0.0, 1.0], 55.0, [1.0, 1.0, 1.0])
    d, s, M = check_vs_model(vs, x, n, v, 0.5, parts="d", strict_underflow=True)
    assert M["want_d"].min() > FLT_MIN




def test_radiance_beyond_flt_max_is_not_inf():
    """A radiance beyond FLT_MAX (valid inputs: a zero-variance VSGL at the receiver, sigma^2
    floored at 1e-30, amp = 1.59e29, lobe intensity 1e10: ~7e38) saturates at FLT_MAX instead of
    coming out as +inf (sg_shading.cl caps its sums)."""
    x = np.array([[0.3, -0.2, 0.5]])
    n = np.array([[0.0, 0.0, 1.0]])
    v = np.array([_dir(0.8, 0.3)])
    vs = _vsgl([0.3, -0.2, 0.5], 0.0, [0.0, 0.0, -1.0], 2.292504, [1e10, 1e10, 1e10])
    d, s, _ = shade(vs, x, n, v, 0.5)
    assert np.all(np.isfinite(d)) and np.all(np.isfinite(s)), (d, s)
    # kd = (0.8, 0.7, 0.6) (shade's default) times the saturated sum
    np.testing.assert_allclose(d[0], f32([0.8, 0.7, 0.6]).astype(np.float64) * FLT_MAX, rtol=4 * EPS)




def test_glossy_is_continuous_where_the_half_vector_vanishes():
    """The device against itself: at v = n with the light from exactly -n the glossy value must equal
    its limit (v tilted by 1e-7 and 1e-6 rad, which agree with each other to 1e-6) within 1e-5."""
    x = np.array([[0.952287018, -0.869914234, -0.255677015]])
    n = np.array([[-0.0, -0.0, -1.0]])
    vs = C.one_vsgl(np.array([0.952287018, -0.869914234, -0.254604816]), 5.5405224e-07,
                    [(np.array([0.0, 1.0, 0.0]), 5.817172e-38, np.array([0.0126372464, 0.00910446513, 0.0052301446])),
                     (np.array([0.0, -1.0, 0.0]), 0.49964613, np.array([0.00247342465, 0.00228418992, 0.00175437483]))])
    out = []
    for eps in (0.0, 1e-7, 1e-6):
        v = C.unit(n[0] + eps * np.array([1.0, 0.0, 0.0]))[None]
        out.append(shade(vs, x, n, v, 0.086553365, ("accurate", "ndf_filtering"), kd=(1, 1, 1), ks=(1, 1, 1))[1][0])
    assert np.allclose(out[1], out[2], rtol=1e-6)
    assert np.allclose(out[0], out[1], rtol=1e-5), out
