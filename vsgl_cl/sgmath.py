"""The device's own math, run elementwise on numpy float32 arrays (cl_kernels/probe.cl), so
tests and users probe exactly the code that shades. Each call validates its arguments."""
from __future__ import annotations

import numpy as np

from .device import Runtime

_RT: Runtime | None = None


def runtime() -> Runtime:
    """The shared probe runtime on the default device (built on first use)."""
    global _RT
    if _RT is None:
        _RT = Runtime()
    return _RT


def _vec3(name, a, n=None):
    a = np.asarray(a, np.float32)
    if a.ndim != 2 or a.shape[1] != 3 or (n is not None and len(a) != n):
        raise ValueError(f"{name}: must be (N, 3){'' if n is None else f' with N = {n}'}, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be finite")
    return np.ascontiguousarray(a)


def _col(name, a, n, lo=None, hi=None):
    a = np.broadcast_to(np.asarray(a, np.float32), (n,) + np.shape(a)[1:])
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be finite")
    if (lo is not None and np.any(a < lo)) or (hi is not None and np.any(a > hi)):
        raise ValueError(f"{name}: must be in [{lo}, {hi}]")
    return np.ascontiguousarray(a)


def brdf(normal, wi, wo, diffuse, specular, roughness, smith="correlated") -> np.ndarray:
    """Receiver BRDF f(wi, wo) (ggx.h brdf_eval) -> (N, 3) float32, 1/sr.

    normal, wi, wo: (N, 3) unit vectors, wi/wo pointing away from the surface. diffuse,
    specular: (3,) or (N, 3) in [0, 1]; roughness: scalar or (N,) perceptual in [0, 1];
    smith: "correlated" or "separable"."""
    n = _vec3("normal", normal)
    N = len(n)
    wi, wo = _vec3("wi", wi, N), _vec3("wo", wo, N)
    kd = _col("diffuse", np.reshape(diffuse, (-1, 3)), N, 0, 1)
    ks = _col("specular", np.reshape(specular, (-1, 3)), N, 0, 1)
    r = _col("roughness", np.reshape(roughness, (-1,)), N, 0, 1)
    if smith not in ("correlated", "separable"):
        raise ValueError(f"smith: must be 'correlated' or 'separable', got {smith!r}")
    if N == 0:   # no work-items, no buffers of 0 bytes
        return np.zeros((0, 3), np.float32)
    mats = np.zeros((N, 2, 4), np.float32)
    mats[:, 0, :3], mats[:, 0, 3] = kd, np.maximum(r * r, np.float32(2.0 ** -31))
    mats[:, 1, :3], mats[:, 1, 3] = ks, float(smith == "separable")
    rt = runtime()
    npad = rt.padded(N)
    ids = np.zeros(npad, np.int32)
    ids[:N] = np.arange(N)
    out = rt.buffer(nbytes=npad * 12)
    rt.run("probe", rt.kernel("probe", "probe_brdf"), (npad // rt.vw,), None, np.int32(npad),
           rt.buffer(rt.soa(n, npad)), rt.buffer(rt.soa(wi, npad)), rt.buffer(rt.soa(wo, npad)),
           rt.buffer(mats.reshape(-1, 4)), rt.buffer(ids), out, guarded=True)
    res = rt.unsoa(rt.read(out, (3 * npad,)), N)
    rt.events.clear()
    return res


# --------------------------------------------------------------------------- SG functions
_OPS = {"sg_integral": 0, "accurate": 1, "sg_cosine": 2, "hemisphere": 3, "vmf_hemisphere": 4,
        "to_axis_length": 5, "to_sharpness": 6, "expm1_over_x": 7, "emission": 8,
        "scaled_product": 9, "erfc_scaled": 10}   # the last two: sg.h's SG_PSI_SCALE helpers, for tests


def _scalar_op(op: str, a, b=None, names=("x", "y")):
    a = np.asarray(a, np.float32)
    b = np.zeros_like(a) if b is None else np.asarray(b, np.float32)
    try:
        a, b = np.broadcast_arrays(a, b)
    except ValueError:
        raise ValueError(f"{names[0]}, {names[1]}: shapes {a.shape} and {b.shape} do not broadcast") from None
    for name, v in zip(names, (a, b)):
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name}: must be finite")
    shape = a.shape
    if a.size == 0:
        return np.zeros(shape, np.float32)
    a, b = a.reshape(-1), b.reshape(-1)
    rt = runtime()
    n = len(a)
    npad = rt.padded(n)
    pa = np.zeros(npad, np.float32)
    pb = np.zeros(npad, np.float32)
    pa[:n], pb[:n] = a, b
    out = rt.buffer(nbytes=npad * 4)
    rt.run("probe", rt.kernel("probe", "probe_sg"), (npad // rt.vw,), None, np.int32(npad), np.int32(_OPS[op]),
           rt.buffer(pa), rt.buffer(pb), out, guarded=True)
    res = rt.read(out, (npad,))[:n].reshape(shape)
    rt.events.clear()
    return res


def _nonneg(name, lam):
    lam = np.asarray(lam, np.float32)
    if np.any(lam < 0):
        raise ValueError(f"{name}: must be >= 0")
    return lam


def _cos(name, z):
    z = np.asarray(z, np.float32)
    if np.any(np.abs(z) > 1):
        raise ValueError(f"{name}: must be in [-1, 1]")
    return z


def sg_integral(lam) -> np.ndarray:
    """Integral of G(w; xi, lam) over the sphere, 4 pi (1 - e^-2lam)/(2 lam) (VSGL_MATH.md §1.2)."""
    return _scalar_op("sg_integral", _nonneg("lam", lam), names=("lam", "lam"))


def sg_clamped_cosine_integral(cos_theta, lam, method: str = "accurate") -> np.ndarray:
    """(1/pi) int G(w; xi, lam) max(n.w, 0) dw with cos_theta = n.xi: "accurate" (Tokuyoshi 2024,
    §5.3c) or "sg_cosine" (the cheap cosine-SG product, §5.3a)."""
    if method not in ("accurate", "sg_cosine"):
        raise ValueError(f"method: must be 'accurate' or 'sg_cosine', got {method!r}")
    return _scalar_op(method, _cos("cos_theta", cos_theta), _nonneg("lam", lam), ("cos_theta", "lam"))


def sg_hemisphere_integral(cos_theta, lam) -> np.ndarray:
    """Integral of G over the hemisphere around n with cos_theta = n.xi (Tokuyoshi 2022, §1.6)."""
    return _scalar_op("hemisphere", _cos("cos_theta", cos_theta), _nonneg("lam", lam), ("cos_theta", "lam"))


def vmf_hemisphere_fraction(cos_theta, lam) -> np.ndarray:
    """Fraction of a vMF lobe above the horizon (§1.6)."""
    return _scalar_op("vmf_hemisphere", _cos("cos_theta", cos_theta), _nonneg("lam", lam), ("cos_theta", "lam"))


def vmf_sharpness_to_axis_length(lam) -> np.ndarray:
    """Exact inverse of Banerjee's estimator: the mean-vector length r of sharpness lam (§1.7)."""
    return _scalar_op("to_axis_length", _nonneg("lam", lam), names=("lam", "lam"))


def vmf_axis_length_to_sharpness(r) -> np.ndarray:
    """Banerjee et al. 2005: lam = r (3 - r^2)/(1 - r^2), r clamped to [0, 1], lam <= 2^41 (§1.7)."""
    return _scalar_op("to_sharpness", r, names=("r", "r"))


def diffuse_emission_ratio(cos_theta, lam) -> np.ndarray:
    """The horizon-clipped emission of a diffuse VSGL lobe of sharpness lam (option
    diffuse_emission="clamped_cosine", cl_kernels/sg.h sg_emission_at) over its vMF fit, at the
    emission cosine cos_theta = axis.e: the Lambert lobe max(n.e, 0)/pi averaged over the vMF of
    normals that lam implies (axis length Banerjee^-1(lam) / 0.5749), per unit flux, divided by
    G(e; axis, lam) / int G. 0 behind a flat reflector (lam = 2.2925, one texel), 1 as lam -> 0."""
    return _scalar_op("emission", _cos("cos_theta", cos_theta), _nonneg("lam", lam), ("cos_theta", "lam"))


def _two_lobes(axis1, lam1, axis2, lam2):
    """Validate two SG lobes and upload them as padded SoA device buffers (axis1, lam1, axis2, lam2)."""
    a1 = _vec3("axis1", axis1)
    n = len(a1)
    a2 = _vec3("axis2", axis2, n)
    l1 = _col("lam1", np.reshape(lam1, (-1,)), n, 0)
    l2 = _col("lam2", np.reshape(lam2, (-1,)), n, 0)
    if n == 0:
        return None, 0, 0, None
    rt = runtime()
    npad = rt.padded(n)
    pad1 = lambda v: rt.buffer(np.concatenate([v, np.zeros(npad - n, np.float32)]))
    return rt, n, npad, (rt.buffer(rt.soa(a1, npad)), pad1(l1), rt.buffer(rt.soa(a2, npad)), pad1(l2))


def sg_product(axis1, lam1, axis2, lam2):
    """G1 G2 = exp(log_amplitude) G(axis, lam) (§1.4) -> (axis (N,3), lam (N,), log_amplitude (N,))."""
    rt, n, npad, lobes = _two_lobes(axis1, lam1, axis2, lam2)
    if n == 0:
        return np.zeros((0, 3), np.float32), np.zeros(0, np.float32), np.zeros(0, np.float32)
    ax, lam, la = rt.buffer(nbytes=npad * 12), rt.buffer(nbytes=npad * 4), rt.buffer(nbytes=npad * 4)
    rt.run("probe", rt.kernel("probe", "probe_sg_product"), (npad // rt.vw,), None, np.int32(npad), *lobes, ax, lam, la,
           guarded=True)
    res = rt.unsoa(rt.read(ax, (3 * npad,)), n), rt.read(lam, (npad,))[:n], rt.read(la, (npad,))[:n]
    rt.events.clear()
    return res


def sg_product_integral(axis1, lam1, axis2, lam2, approximate: bool = False) -> np.ndarray:
    """Integral of G(w; axis1, lam1) G(w; axis2, lam2) over the sphere (§1.5): exact (default) or
    the Iwasaki et al. 2012 sharp-lobe approximation."""
    rt, n, npad, lobes = _two_lobes(axis1, lam1, axis2, lam2)
    if n == 0:
        return np.zeros(0, np.float32)
    out = rt.buffer(nbytes=npad * 4)
    rt.run("probe", rt.kernel("probe", "probe_sg_product_integral"), (npad // rt.vw,), None, np.int32(npad),
           np.int32(bool(approximate)), *lobes, out, guarded=True)
    res = rt.read(out, (npad,))[:n]
    rt.events.clear()
    return res


def shade_points(vsgls, positions, normals, view_dirs, diffuse, specular, roughness, *,
                 diffuse_method: str = "accurate", glossy_method: str = "ndf_filtering",
                 diffuse_emission: str = "clamped_cosine", smith: str = "correlated", split: bool = False):
    """Indirect radiance (N, 3) that `vsgls` (a VSGLSet) send toward `view_dirs` from arbitrary
    points, by the device's own shading kernel (cl_kernels/sg_shading.cl). view_dirs point from
    the surface toward the viewer (a view more than 1e-6 behind its normal, n.v < -1e-6, receives
    nothing); roughness is perceptual. With split=True returns (diffuse part, glossy part)."""
    from .generate import VSGLSet
    from .scene import DIFFUSE_EMISSIONS, DIFFUSE_METHODS, GLOSSY_METHODS
    from .shading import shading_defines

    if not isinstance(vsgls, VSGLSet):
        raise ValueError(f"vsgls: must be a vsgl_cl.VSGLSet, got {type(vsgls).__name__}")
    if diffuse_method not in DIFFUSE_METHODS:
        raise ValueError(f"diffuse_method: must be one of {DIFFUSE_METHODS}, got {diffuse_method!r}")
    if glossy_method not in GLOSSY_METHODS:
        raise ValueError(f"glossy_method: must be one of {GLOSSY_METHODS}, got {glossy_method!r}")
    if diffuse_emission not in DIFFUSE_EMISSIONS:
        raise ValueError(f"diffuse_emission: must be one of {DIFFUSE_EMISSIONS}, got {diffuse_emission!r}")
    if smith not in ("correlated", "separable"):
        raise ValueError(f"smith: must be 'correlated' or 'separable', got {smith!r}")
    x = _vec3("positions", positions)
    n = len(x)
    nrm, v = _vec3("normals", normals, n), _vec3("view_dirs", view_dirs, n)
    for name, a in (("normals", nrm), ("view_dirs", v)):
        if np.any(np.abs(np.linalg.norm(a, axis=1) - 1) > 1e-3):
            raise ValueError(f"{name}: must be unit vectors")
    kd = _col("diffuse", np.reshape(diffuse, (-1, 3)), n, 0, 1)
    ks = _col("specular", np.reshape(specular, (-1, 3)), n, 0, 1)
    r = _col("roughness", np.reshape(roughness, (-1,)), n, 0, 1)
    if n == 0:
        z = np.zeros((0, 3), np.float32)
        return (z, z.copy()) if split else z
    rt = runtime()
    npad = rt.padded(n)
    mats = np.zeros((n, 2, 4), np.float32)
    mats[:, 0, :3], mats[:, 0, 3] = kd, np.maximum(r * r, np.float32(2.0 ** -31))
    mats[:, 1, :3], mats[:, 1, 3] = ks, float(smith == "separable")
    ids = np.full(npad, -1, np.int32)
    ids[:n] = np.arange(n)
    gb = {"npad": npad, "position": rt.buffer(rt.soa(x, npad)), "normal": rt.buffer(rt.soa(nrm, npad)),
          "view": rt.buffer(rt.soa(v, npad)), "material": rt.buffer(ids)}
    from .shading import shade

    rec = vsgls.pack() if len(vsgls) else np.zeros((5, 4), np.float32)
    d, s = shade(rt, gb, rt.buffer(mats.reshape(-1, 4)), rt.buffer(rec),
                 len(vsgls), shading_defines({"diffuse_method": diffuse_method, "glossy_method": glossy_method,
                                  "diffuse_emission": diffuse_emission}))
    out_d = rt.unsoa(rt.read(d, (3 * npad,)), n)
    out_s = rt.unsoa(rt.read(s, (3 * npad,)), n)
    rt.events.clear()
    return (out_d, out_s) if split else out_d + out_s
