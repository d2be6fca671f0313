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
