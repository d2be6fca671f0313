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
           rt.buffer(mats.reshape(-1, 4)), rt.buffer(ids), out)
    res = rt.unsoa(rt.read(out, (3 * npad,)), N)
    rt.events.clear()
    return res
