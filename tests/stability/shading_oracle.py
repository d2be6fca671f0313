"""Float64 oracles for VSGL shading (VSGL_MATH.md §5.1, §5.3, §5.4), written from the math, never by
calling the code under test. They model the same closed forms the device evaluates (the SG
incoming radiance of §5.1, Psi of §5.3a/c, the glossy lobes of §5.4b/c) with the documented clamps
(§1.9, §5.1, §7), so that device-vs-oracle differences are float32 effects, not approximation
error. Arrays broadcast over a leading batch axis; vectors are (..., 3).

Documented clamps modelled here (each named where it is used):
- sigma^2 >= d^2 / 2^41 (§5.1 "Variance clamp at shading"), so lam_p <= 2^41;
- sigma^2 >= 1e-30 (the variance floor of §7 #8, sg.h SG_VARIANCE_MIN): a zero-footprint VSGL shaded
  at its own mean gives c / (2 pi 1e-30) Psi instead of infinity;
- w_z = n.v >= 1e-6 in the glossy terms (§7 #11 "clamp w_z >= small", sg.h SG_WZ_MIN);
- alpha >= 2^-31 (§1.9 ALPHA_MIN) and, in the ASG path, alpha^2 >= 2^-41 (sg.h comment: keeps 1/alpha^2
  within the sharpness cap);
- lam_R = min((1 - a^2)/(2 a^2), 2^41) (§5.4c step 7 with the §1.9 cap);
- the ASG x SG integral pi/sqrt((lam_x + nu)(lam_y + nu)) capped at pi (sg.h: the integral of the
  smoothing term alone bounds it for wide lobes);
- where lam_in <= sqrt(FLT_MIN) the product's axis is the receiver normal, and the ASG's w* the mirror
  axis (§7 #5 "any unit axis"; sg.h's r3_normalize_or fallbacks). With lam_in ~ 0 the axis is NOT
  irrelevant in the ASG path (its smoothing term max(xi.z, 0) and k(w*) depend on it), so the model
  has to follow the device's choice there.
Not modelled: the device's FLT_MAX caps on the glossy factors (the check sorts results they change
into checks.KNOWN "overflow").
"""
from __future__ import annotations

import numpy as np

import sg_oracles as O

LAMBDA_MAX = 2.0 ** 41
INV_LAMBDA_MAX = 2.0 ** -41
VARIANCE_MIN = 1e-30
WZ_MIN = 1e-6
ALPHA_MIN = 2.0 ** -31
FLT_MIN = float(np.finfo(np.float32).tiny)
FLT_MAX = float(np.finfo(np.float32).max)


def _dot(a, b):
    return np.sum(np.asarray(a, np.float64) * np.asarray(b, np.float64), -1)


def _normalize_or(v, fallback, threshold=1e-300):
    """v/|v|, or `fallback` where |v| <= threshold."""
    v = np.asarray(v, np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = v / n
    return np.where(n > threshold, u, np.broadcast_to(fallback, v.shape))


def incoming(mean, variance, axis_v, lam_v, x):
    """L_in(x, w) ~ amp G(w; axis, lam) per unit lobe intensity (§5.1), float64:
    lam_p xi_p = d (mu - x)/sigma^2 with sigma^2 = max(var, d^2/2^41, 1e-30) (no division by d);
    the product of G(w; -xi_v, lam_v) and G(w; xi_p, lam_p) with the conjugate log-amplitude (§1.4);
    amp = exp(log_a) / (2 pi sigma^2). Returns dict(axis, lam, log_a, amp, var, d2, lam_p, xi_p)."""
    mu = np.asarray(mean, np.float64)
    x = np.asarray(x, np.float64)
    dv = mu - x
    d2 = _dot(dv, dv)
    d = np.sqrt(d2)
    var = np.maximum(np.maximum(np.asarray(variance, np.float64), d2 * INV_LAMBDA_MAX), VARIANCE_MIN)
    lam_p = np.minimum(d2 / var, LAMBDA_MAX)
    xi_p = np.where(d[..., None] > 0, dv / np.where(d > 0, d, 1.0)[..., None], 0.0)
    xv = O.unit(np.broadcast_to(np.asarray(axis_v, np.float64), dv.shape))
    lv = np.broadcast_to(np.asarray(lam_v, np.float64), d2.shape)
    u = -lv[..., None] * xv + lam_p[..., None] * xi_p
    lam = np.linalg.norm(u, axis=-1)
    s = xv + xi_p                     # |(-xi_v) - xi_p|^2 = |xi_v + xi_p|^2
    den = lam + lv + lam_p
    with np.errstate(invalid="ignore", divide="ignore"):
        log_a = np.where(den > 0, -lv * lam_p * _dot(s, s) / np.where(den > 0, den, 1.0), 0.0)
    return {"axis": u, "lam": lam, "log_a": log_a, "amp": np.exp(log_a) / (2 * np.pi * var), "var": var,
            "d2": d2, "lam_p": lam_p, "xi_p": xi_p}


EPS = float(np.finfo(np.float32).eps)


def _jit(a, rng, k=2.0, absolute=False):
    """a with a random float32-sized error: k EPS relative per entry, or k EPS absolute (vectors of
    length ~1). Identity when rng is None."""
    if rng is None:
        return a
    a = np.asarray(a, np.float64)
    u = rng.uniform(-1, 1, a.shape)
    return a + k * EPS * u if absolute else a * (1 + k * EPS * u)


def frame(n, v, jitter=None):
    """The receiver frame of §5.4c (e1 along the view's azimuth, e2 = n x e1, r = reflect(-v, n)),
    with w_z clamped to >= 1e-6 (§7 #11) and any tangent (Duff 2017) for v along n (§7 #13); n and v
    are taken as directions (normalised).
    jitter (a Generator): give each frame quantity a random float32-sized error (2 EPS absolute on
    n.v before the clamp, on the unit vectors and on w_xy), to measure the result's sensitivity to
    that rounding (the frame vectors are then orthonormal only to ~EPS, like the device's)."""
    n = O.unit(n)
    v = O.unit(v)
    j = jitter
    nv = _dot(n, v)
    wz = np.maximum(_jit(nv, j, absolute=True), WZ_MIN)
    vxy = v - n * nv[..., None]
    # |v_xy| = sin(theta_v): the tangential part's length, which is well conditioned at normal
    # incidence (sqrt(1 - w_z^2) is not: it cancels to sqrt(2 EPS) = 3.45e-4 there); where the view
    # is clamped (w_z = 1e-6) the device's sqrt(1 - w_z^2) = 1 is what the formula means
    wxy = np.where(nv < WZ_MIN, np.sqrt(1 - wz * wz), np.linalg.norm(vxy, axis=-1))
    s = np.where(n[..., 2] >= 0, 1.0, -1.0)
    a = -1.0 / (s + n[..., 2])
    b = n[..., 0] * n[..., 1] * a
    tangent = np.stack([1 + s * n[..., 0] ** 2 * a, s * b, -s * n[..., 0]], -1)
    # e1: the view's azimuth, re-orthogonalised (float64 rounding in v - n (n.v) is ~1e-16), or any
    # tangent within 1e-12 rad of normal incidence, where the azimuth is undefined and the isotropic
    # result does not depend on it
    vxy2 = vxy - n * _dot(n, vxy)[..., None]
    e1 = np.where((np.linalg.norm(vxy2, axis=-1) > 1e-12)[..., None], _normalize_or(vxy2, tangent), tangent)
    e2 = np.cross(n, e1)
    r = -wxy[..., None] * e1 + wz[..., None] * n
    return {"n": _jit(n, j, absolute=True), "e1": _jit(e1, j, absolute=True), "e2": _jit(e2, j, absolute=True),
            "r": _jit(r, j, absolute=True), "wz": wz, "wxy": _jit(wxy, j, absolute=True)}


def psi(z, lam, method="accurate"):
    """(1/pi) int G max(n.w, 0) dw: Tokuyoshi et al. 2024 (§5.3c) or the cosine-SG product (§5.3a)."""
    z = np.clip(z, -1, 1)
    return O.tokuyoshi2024_psi(z, lam) if method == "accurate" else O.sg_cosine_cheap(z, lam)


def device_alpha(roughness):
    """The GGX alpha the device receives: max(r^2, 2^-31) evaluated in float32 by vsgl_cl.sgmath
    (an input of the kernel, like the float32 positions)."""
    r = np.asarray(roughness, np.float32)
    return np.maximum(r * r, np.float32(ALPHA_MIN)).astype(np.float64)


def glossy_ndf(f, alpha, xi, lam, factors=False, jitter=None, h_peak=False, info=None):
    """int G(w; xi, lam) f_s(w, v) max(n.w, 0) dw / k_s by NDF filtering, isotropic alpha (§5.4c):
    Sigma = diag(at2 + 1/(2 lam), at2 + 1/(2 lam w_z^2)) in (e1, e2) (steps 1-3, M = J J^T with
    J = R_phi diag(1/2, 1/(2 w_z))), A = Sigma/(1 + Sigma) (step 5), p = D_A(h)/(4 sqrt(A_1 w_xy^2 + w_z^2))
    at h = normalize(v + xi) (symmetric GGX, step 6), V = V_H(n.q/|q|, |q|) with q = lam_R r + lam xi
    (step 7), result 4 pi E(-2 lam) p V (step 8). Not capped at FLT_MAX (sg.h caps it; the check
    tells results changed by that cap apart). h_peak: D at its peak (the value's upper bound over
    every h), for views where h = normalize(v + xi) is not determined by float32 inputs. info (a
    dict) receives hsens, the half vector's float32 direction error over the NDF's width."""
    a2 = np.minimum(_jit(np.asarray(alpha, np.float64) ** 2, jitter), 1.0)   # alpha <= 1: so is its square
    lam = np.asarray(lam, np.float64)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        at2 = a2 / np.maximum(1 - a2, FLT_MIN)
        s1 = at2 + 0.5 / lam                      # lam = 0: s = inf, A = 1 (the wide-lobe limit)
        s2 = at2 + 0.5 / (lam * f["wz"] ** 2)
        A1 = np.where(np.isfinite(s1), s1 / (1 + s1), 1.0)
        A2 = np.where(np.isfinite(s2), s2 / (1 + s2), 1.0)
    L1, L2, L3 = _dot(xi, f["e1"]), _dot(xi, f["e2"]), _dot(xi, f["n"])
    # v + xi = 0 (light exactly opposite the view): h is undefined; the device falls back to the
    # normal (h = (0, 0, 1) in the frame, r3_normalize_or below |h|^2 = FLT_MIN), and so does the model
    hv = np.stack([f["wxy"] + L1, L2, f["wz"] + L3], -1)
    h = _normalize_or(hv, np.array([0.0, 0.0, 1.0]), AXIS_FALLBACK_LAM)
    if info is not None:
        # the half vector's float32 direction error (~4 EPS/|v + xi|) over the filtered NDF's width
        with np.errstate(divide="ignore"):
            info["hsens"] = 4 * EPS / np.linalg.norm(hv, axis=-1) / np.sqrt(np.minimum(A1, A2))
    q = h[..., 0] ** 2 / A1 + h[..., 1] ** 2 / A2 + h[..., 2] ** 2
    if h_peak:                                # the NDF at its peak, the largest D over all h (A <= 1)
        q = np.ones_like(q)
    D = 1 / (np.pi * np.sqrt(A1 * A2) * q * q)
    p = D / (4 * np.sqrt(A1 * f["wxy"] ** 2 + f["wz"] ** 2))
    with np.errstate(divide="ignore"):
        lam_r = np.minimum((1 - a2) / (2 * a2), LAMBDA_MAX)
    qv = lam_r[..., None] * f["r"] + lam[..., None] * xi
    ql = np.linalg.norm(qv, axis=-1)
    zq = np.where(ql > 0, _dot(f["n"], qv) / np.where(ql > 0, ql, 1.0), 0.0)
    vis = O.tokuyoshi2022_vmf_fraction(np.clip(zq, -1, 1), ql)
    val = O.sg_integral(lam) * p * vis      # the device caps this at FLT_MAX; the math does not
    return (val, [vis, val]) if factors else val


def glossy_asg(f, alpha, xi, lam, separable=False, factors=False, cos_floor=0.0, fallback=True, jitter=None):
    """The same by the ASG of Xu et al. 2013 (§5.4b, §1.8): lam_x = (1/a^2 - 1)/(4 w_z^2) across the
    incidence plane (capped at 2^41), lam_y = (1/a^2 - 1)/4, nu = lam/2, the ASG x SG product integral
    pi/sqrt((lam_x + nu)(lam_y + nu)) A(xi; ...) with the smoothing term at xi, capped at pi (sg.h: the
    integral of the smoothing term alone), times k(w*) = f_s cos / (pi a^2 D) at
    w* = normalize(2 sqrt(lam_x lam_y) z + lam xi) (§5.4a) for the receiver's Smith form (§5.2).
    cos_floor > 0 adds that much to the two clamped cosines max(xi.z, 0) and max(n.w*, 0) that the
    value is linear in (for error scales: a cosine's float32 error is absolute). fallback: w* is the
    mirror axis z where |2 sqrt(lam_x lam_y) z + lam xi| <= sqrt(FLT_MIN), as the device's
    r3_normalize_or (only alpha = 1, lam_x = lam_y = 0, with lam <= 1.08e-19 gets there)."""
    a2 = np.clip(_jit(np.asarray(alpha, np.float64) ** 2, jitter), INV_LAMBDA_MAX, 1.0)
    lam = np.asarray(lam, np.float64)
    lh = 1 / a2 - 1
    lx = np.minimum(lh / (4 * f["wz"] ** 2), LAMBDA_MAX)
    ly = 0.25 * lh
    zz, xx = f["r"], f["e2"]
    yy = np.cross(zz, xx)
    nu = 0.5 * lam
    with np.errstate(invalid="ignore", divide="ignore"):
        lx2 = np.where(lx + nu > 0, lx * nu / np.where(lx + nu > 0, lx + nu, 1.0), 0.0)
        ly2 = np.where(ly + nu > 0, ly * nu / np.where(ly + nu > 0, ly + nu, 1.0), 0.0)
    xz, xxv, xyv = _dot(xi, zz), _dot(xi, xx), _dot(xi, yy)
    g = np.exp(-lx2 * xxv ** 2 - ly2 * xyv ** 2)
    asg = (np.maximum(xz, 0) + cos_floor) * g
    integral = np.pi / np.maximum(np.sqrt((lx + nu) * (ly + nu)), 1.0) * asg
    ws = _normalize_or(2 * np.sqrt(lx * ly)[..., None] * zz + lam[..., None] * xi, zz,
                       AXIS_FALLBACK_LAM if fallback else 1e-300)
    oz = np.maximum(_dot(f["n"], ws), 0)
    sv = np.sqrt(a2 + (1 - a2) * f["wz"] ** 2)
    sw = np.sqrt(a2 + (1 - a2) * oz ** 2)
    den = np.where(separable, (f["wz"] + sv) * (oz + sw), 2 * (sv * oz + sw * f["wz"]))
    k = (oz + cos_floor) / np.maximum(np.pi * a2 * den, FLT_MIN)
    val = k * integral                      # the device caps this at FLT_MAX; the math does not
    return (val, [g, asg, integral, val]) if factors else val


# Where |u|^2 = lam_in^2 is not a normal float32 (lam_in <= sqrt(FLT_MIN) ~ 1.08e-19) the device takes
# the receiver normal as the product's axis (§7 #5 "any unit axis", sg.h sg_incoming_lobe's fallback); the
# ASG path's w* falls back to the mirror axis the same way (r3_normalize_or).
AXIS_FALLBACK_LAM = float(np.sqrt(np.float64(FLT_MIN)))


def shade_one(mean, variance, lobes, x, n, v, kd, ks, roughness, diffuse_method="accurate",
              glossy_method="ndf_filtering", smith="correlated", fallback=None, jitter=None, trace=None,
              h_peak=False):
    """(diffuse (N,3), glossy (N,3)) float64 radiance from one VSGL at N receivers (§5.5).
    lobes: [(axis (3,), lam, intensity (3,))]; a lobe of zero intensity contributes exactly 0 (§7 #19).
    fallback: None uses the normal as the axis where lam_in <= AXIS_FALLBACK_LAM (as the device);
    True / False force it / never use it (for cases at the threshold). jitter (a Generator): random
    float32-sized errors in the intermediates (frame, lam_in, log_a, the light axis, alpha^2), see
    frame(). (alpha^2's rounding is amplified near alpha = 1 by the device's 1/alpha^2 - 1 and
    alpha^2/(1 - alpha^2), which cancel there.)
    trace (a dict): receives low_d / low_s, per receiver the smallest positive intermediate of the
    device's evaluation chain (e^{log_a}, amp, Psi or the glossy factors, x c), to tell results lost
    to an intermediate float32 underflow (§7 #18) from other errors, high, the largest
    intermediate (amp, glossy factor, a lobe's contribution), for those beyond FLT_MAX, and hsens
    (NDF filtering), the largest float32 direction error of h = normalize(v + xi) over the filtered
    NDF's width among the lit lobes."""
    x = np.asarray(x, np.float64)
    alpha = np.broadcast_to(device_alpha(roughness), x.shape[:-1])
    f = frame(n, v, jitter)
    out_d = np.zeros(x.shape)
    out_s = np.zeros(x.shape)
    low_d = np.full(x.shape[:-1], np.inf)
    low_s = np.full(x.shape[:-1], np.inf)
    high = np.zeros(x.shape[:-1])
    for axis, lam, c in lobes:
        c = np.asarray(c, np.float64)
        if not np.sum(c) > 0:
            continue
        L = incoming(mean, variance, axis, lam, x)
        if jitter is not None:
            L["lam"] = _jit(L["lam"], jitter, 4)
            L["amp"] = np.exp(_jit(L["log_a"], jitter, 8)) / (2 * np.pi * _jit(L["var"], jitter, 4))
            L["axis"] = _jit(L["axis"] / np.maximum(np.linalg.norm(L["axis"], axis=-1, keepdims=True), 1e-300),
                             jitter, absolute=True)
        use_fb = L["lam"] <= AXIS_FALLBACK_LAM if fallback is None else np.full(L["lam"].shape, bool(fallback))
        xi = np.where(use_fb[..., None], f["n"], _normalize_or(L["axis"], f["n"]))
        ps = psi(_dot(f["n"], xi), L["lam"], diffuse_method)
        if glossy_method == "ndf_filtering":
            info = {}
            gl, gf = glossy_ndf(f, alpha, xi, L["lam"], factors=True, jitter=jitter, h_peak=h_peak, info=info)
            if trace is not None:
                trace["hsens"] = np.maximum(trace.get("hsens", 0.0), np.where(np.sum(c) > 0, info["hsens"], 0.0))
        else:
            gl, gf = glossy_asg(f, alpha, xi, L["lam"], smith == "separable", factors=True,
                                fallback=True if fallback is None else bool(fallback), jitter=jitter)
        td, ts = L["amp"] * ps, L["amp"] * gl
        out_d += td[..., None] * c
        out_s += ts[..., None] * c
        if trace is not None:
            # the device's evaluation order: e^{log_a}, then x 1/(2 pi sigma^2), then x Psi or the
            # glossy factor (itself a product of the factors listed), then x c
            e = np.exp(L["log_a"])
            cmin = np.min(c[c > 0])
            chain_d = np.minimum.reduce([e, L["amp"], ps, td * cmin])
            chain_s = np.minimum.reduce([e, L["amp"], *gf, ts * cmin])
            low_d = np.minimum(low_d, np.where(td > 0, chain_d, np.inf))
            low_s = np.minimum(low_s, np.where(ts > 0, chain_s, np.inf))
            high = np.maximum.reduce([high, L["amp"], gl, np.abs(ts) * np.max(c), np.abs(td) * np.max(c)])
    if trace is not None:
        trace["low_d"], trace["low_s"], trace["high"] = low_d, low_s, high
        trace["hsens"] = np.broadcast_to(trace.get("hsens", 0.0), x.shape[:-1])
    return out_d * np.asarray(kd, np.float64), out_s * np.asarray(ks, np.float64)


def point_light(x, n, mean, axis, lam, c):
    """rho/pi I(-xi_p) max(n.xi_p, 0)/d^2 with rho = 1, I(w) = c G(w; axis, lam): the sigma -> 0 limit
    of a VSGL (§5.1, §8.3), as tests/test_vsgl.py::_point_light."""
    d = np.asarray(mean, np.float64) - np.asarray(x, np.float64)
    d2 = _dot(d, d)
    xi = d / np.sqrt(d2)[..., None]
    cos = np.clip(_dot(n, xi), 0, None)
    g = np.exp(O.sg_log_eval(-xi, O.unit(axis), lam))
    return np.asarray(c, np.float64) * (g * cos / d2 / np.pi)[..., None]
