"""Float64 numpy oracles, written from the math (VSGL_MATH.md, SCENE_FORMAT.md), never by calling
the code under test."""
import numpy as np


def ggx_brdf(n, wi, wo, kd, ks, roughness, smith="correlated"):
    """f = kd/pi + ks * D G2 / (4 |n.wi| |n.wo|), Fresnel 1, isotropic GGX (SCENE_FORMAT.md)."""
    with np.errstate(divide="ignore", invalid="ignore"):   # masked below the horizon
        return _ggx_brdf(n, wi, wo, kd, ks, roughness, smith)


def _ggx_brdf(n, wi, wo, kd, ks, roughness, smith):
    n, wi, wo = (np.asarray(a, np.float64) for a in (n, wi, wo))
    a = np.maximum(np.asarray(roughness, np.float64) ** 2, 2.0 ** -31)
    a2 = a * a
    iz = np.sum(n * wi, -1)
    oz = np.sum(n * wo, -1)
    h = wi + wo
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    c = np.sum(n * h, -1)
    D = a2 / (np.pi * (1 + (a2 - 1) * c * c) ** 2)

    def lam(z):
        t2 = (1 - z * z) / (z * z)
        return (-1 + np.sqrt(1 + a2 * t2)) / 2

    if smith == "correlated":
        G2 = 1 / (1 + lam(iz) + lam(oz))
    else:
        G2 = 1 / ((1 + lam(iz)) * (1 + lam(oz)))
    fs = D * G2 / (4 * iz * oz)
    f = np.asarray(kd, np.float64) / np.pi + np.asarray(ks, np.float64) * fs[..., None]
    return np.where(((iz > 0) & (oz > 0))[..., None], f, 0.0)


def spot_falloff(cos_theta, cutoff_deg, beam_deg):
    th = np.degrees(np.arccos(np.clip(cos_theta, -1, 1)))
    if cutoff_deg == beam_deg:
        return (th <= cutoff_deg).astype(float)
    return np.clip((cutoff_deg - th) / (cutoff_deg - beam_deg), 0, 1)


def spot_cone_flux(intensity, cutoff_deg, beam_deg):
    """Integral of I * falloff over the sphere, 2 pi I int_0^cutoff S(theta) sin(theta) dtheta."""
    from scipy.integrate import quad

    c, b = np.radians(cutoff_deg), np.radians(beam_deg)
    inner = 1 - np.cos(b)
    ramp = quad(lambda t: (c - t) / (c - b) * np.sin(t), b, c, epsabs=1e-14, epsrel=1e-12)[0] if c > b else 0.0
    return 2 * np.pi * np.asarray(intensity, float) * (inner + ramp)


# --------------------------------------------------------------------------- VSGL oracles
LAMBDA_MAX = 2.0 ** 41
LAMBERT_AXIS_LENGTH = 0.5749255544   # Banerjee^-1(2.292504), VSGL_MATH.md §2.4


def banerjee(r):
    """lam = r (3 - r^2) / (1 - r^2), r clamped to [0, 1], capped at 2^41 (§1.7)."""
    r = np.clip(np.asarray(r, np.float64), 0, 1)
    with np.errstate(divide="ignore"):
        lam = r * (3 - r * r) / ((1 - r) * (1 + r))
    return np.minimum(lam, LAMBDA_MAX)


def banerjee_inverse(lam):
    """The root in [0, 1] of x^3 - lam x^2 - 3x + lam = 0, by bisection in float64 (§1.7)."""
    lam = np.asarray(lam, np.float64)
    lo, hi = np.zeros_like(lam), np.ones_like(lam)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        g = mid ** 3 - 3 * mid + lam * (1 - mid) * (1 + mid)   # decreasing in x on [0, 1]
        lo, hi = np.where(g > 0, mid, lo), np.where(g > 0, hi, mid)
    return np.where(lam > 2.0 ** 25, 1.0, 0.5 * (lo + hi))


def specular_lobe(n, wi, alpha):
    """Specular VPL lobe of §2.4: axis reflect(-wi, m) about the dominant visible normal m and
    sharpness (2/alpha^2 - 2) m_z / (4 |wi.m|), capped at 2^41."""
    a2 = alpha[..., None] ** 2
    wz = np.sum(n * wi, -1, keepdims=True)
    wxy = wi - wz * n
    t = np.sqrt(a2 * np.sum(wxy * wxy, -1, keepdims=True) + wz * wz)
    m = a2 * wxy + (t + wz) * n
    m /= np.linalg.norm(m, axis=-1, keepdims=True)
    wm = np.sum(wi * m, -1, keepdims=True)
    axis = 2 * wm * m - wi
    lh = np.minimum(2 / a2[..., 0] - 2, LAMBDA_MAX)
    lam = np.minimum(lh * np.sum(m * n, -1) / (4 * np.abs(wm[..., 0])), LAMBDA_MAX)
    return axis, lam


def rsm_moments(rsm):
    """Level-0 raw moment sums of one RSM face in float64 (§3.1, §3.5), (N, N, k) arrays: flux_, q_
    (w (|y - o|^2 + A_p/6)), dir_ and pos_ (w (y - o)) per lobe kind; central_moments turns them
    (or reduce_moments' sums of them) into vsgl_cl.pyramid.read_level's form."""
    y = rsm.position.astype(np.float64) - rsm.moment_origin
    n = rsm.normal.astype(np.float64)
    pd, ps = rsm.flux_diffuse.astype(np.float64), rsm.flux_specular.astype(np.float64)
    wd, ws = pd.sum(-1), ps.sum(-1)
    alpha = np.maximum(rsm.roughness.astype(np.float64) ** 2, 2.0 ** -31)
    axis, lam = specular_lobe(n, rsm.to_light.astype(np.float64), alpha)
    q = np.sum(y * y, -1) + rsm.footprint.astype(np.float64) / 6
    return {"flux_diffuse": pd, "q_diffuse": wd * q, "flux_specular": ps, "q_specular": ws * q,
            "dir_diffuse": wd[..., None] * LAMBERT_AXIS_LENGTH * n,
            "dir_specular": (ws * banerjee_inverse(lam))[..., None] * axis,
            "pos_diffuse": wd[..., None] * y, "pos_specular": ws[..., None] * y}


def reduce_moments(m, level):
    """Sum 2^level x 2^level blocks of every moment field."""
    out = {}
    for k, a in m.items():
        n = a.shape[0] >> level
        b = 1 << level
        out[k] = a.reshape(n, b, n, b, *a.shape[2:]).sum(axis=(1, 3))
    return out


def central_moments(m):
    """Raw moment sums (rsm_moments, reduce_moments) -> the pyramid's form (pyramid.read_level):
    flux, m2 = q - |pos|^2 / w (central second moment), dir, weight w and mean = pos / w (0 where
    w = 0, where the device's mean is any finite point)."""
    out = {}
    for p in ("diffuse", "specular"):
        w = m[f"flux_{p}"].sum(-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            mean = np.where(w[..., None] > 0, m[f"pos_{p}"] / w[..., None], 0.0)
            m2 = np.where(w > 0, m[f"q_{p}"] - np.sum(m[f"pos_{p}"] ** 2, -1) / w, 0.0)
        out.update({f"flux_{p}": m[f"flux_{p}"], f"m2_{p}": m2, f"dir_{p}": m[f"dir_{p}"], f"weight_{p}": w,
                    f"mean_{p}": mean})
    return out


def vsgl_from_moments(m, origin, parts=("diffuse", "specular")):
    """VSGL parameters from moment sums (§3.3): mean, variance, and per lobe axis, lam, intensity."""
    w = sum(m[f"flux_{p}"].sum(-1) for p in parts)
    y = sum(m[f"pos_{p}"] for p in parts)
    q = sum(m[f"q_{p}"] for p in parts)
    with np.errstate(divide="ignore", invalid="ignore"):
        mu = y / w[..., None]
        var = np.maximum(0.5 * (q / w - np.sum(mu * mu, -1)), 0)
        out = {"mean": mu + origin, "variance": var}
        for p in ("diffuse", "specular"):
            P = m[f"flux_{p}"] if p in parts else np.zeros_like(m[f"flux_{p}"])
            wl = P.sum(-1)
            v = m[f"dir_{p}"] / wl[..., None]
            r = np.linalg.norm(v, axis=-1)
            lam = banerjee(r)
            integral = 4 * np.pi * np.where(lam > 0, -np.expm1(-2 * lam) / (2 * lam), 1.0)
            out[p] = {"axis": v / r[..., None], "sharpness": lam, "intensity": P / integral[..., None],
                      "axis_length": r, "weight": wl}
    return out


def sg(w, xi, lam):
    """G(w; xi, lam) = exp(lam (w.xi - 1))."""
    return np.exp(lam * (np.sum(w * xi, -1) - 1))
