"""VSGL generation on the device (cl_kernels/vsgl_generate.cl, VSGL_MATH.md §3.3-3.4, §4) and
the host-side `VSGLSet` that tests and users read or build."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from .pyramid import Pyramid, VPLs

VSGL_STRIDE = 5   # float4 per VSGL record (vsgl_generate.cl)
PARTS = {"diffuse": 1, "specular": 2, "both": 3}


@dataclass(frozen=True)
class Lobe:
    """An SG intensity lobe c G(w; axis, sharpness): axis (K,3) unit, the direction light leaves
    in; sharpness (K,) >= 0; intensity (K,3) peak radiant intensity c [W/sr] (0 switches it off)."""
    axis: np.ndarray
    sharpness: np.ndarray
    intensity: np.ndarray

    @property
    def flux(self) -> np.ndarray:
        """(K,3) float64 radiant flux c * int G = c 4 pi (1 - e^-2lam)/(2lam) of each lobe."""
        lam = self.sharpness.astype(np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            e = np.where(lam > 0, -np.expm1(-2 * lam) / (2 * lam), 1.0)
        return self.intensity.astype(np.float64) * (4 * np.pi * e)[:, None]


@dataclass(frozen=True)
class VSGLSet:
    """K VSGLs: a position Gaussian (mean (K,3), per-axis variance (K,)) with a diffuse and a
    specular SG lobe each (VSGL_MATH.md §3.4); it radiates c_d G(axis_d) + c_s G(axis_s)."""
    mean: np.ndarray
    variance: np.ndarray
    diffuse: Lobe
    specular: Lobe

    def __post_init__(self):
        mean = _arr("mean", self.mean, 3)
        k = len(mean)
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "variance", _arr("variance", self.variance, None, k, nonneg=True))
        for name in ("diffuse", "specular"):
            lobe = getattr(self, name)
            if isinstance(lobe, Mapping):
                missing = {"axis", "sharpness", "intensity"} - set(lobe)
                if missing:
                    raise ValueError(f"{name}: missing {', '.join(sorted(missing))}")
                lobe = Lobe(lobe["axis"], lobe["sharpness"], lobe["intensity"])
            axis = _arr(f"{name}.axis", lobe.axis, 3, k)
            norms = np.linalg.norm(axis, axis=1)
            if k and np.any(np.abs(norms - 1) > 1e-3):
                raise ValueError(f"{name}.axis: must be unit vectors (|axis| = {norms.min():g}..{norms.max():g})")
            lobe = Lobe(axis, _arr(f"{name}.sharpness", lobe.sharpness, None, k, nonneg=True),
                        _arr(f"{name}.intensity", lobe.intensity, 3, k, nonneg=True))
            object.__setattr__(self, name, lobe)

    def __len__(self):
        return len(self.mean)

    @property
    def flux(self) -> np.ndarray:
        """(K,3) float64 total flux of each VSGL (both lobes)."""
        return self.diffuse.flux + self.specular.flux

    def pack(self) -> np.ndarray:
        """(K*5, 4) float32 device records (vsgl_generate.cl layout)."""
        k = len(self)
        r = np.zeros((k, VSGL_STRIDE, 4), np.float32)
        r[:, 0, :3], r[:, 0, 3] = self.mean, self.variance
        r[:, 1, :3], r[:, 1, 3], r[:, 2, :3] = self.diffuse.axis, self.diffuse.sharpness, self.diffuse.intensity
        r[:, 3, :3], r[:, 3, 3], r[:, 4, :3] = self.specular.axis, self.specular.sharpness, self.specular.intensity
        return r.reshape(-1, 4)

    @classmethod
    def unpack(cls, rec: np.ndarray) -> "VSGLSet":
        r = np.asarray(rec, np.float32).reshape(-1, VSGL_STRIDE, 4)
        return cls(r[:, 0, :3].copy(), r[:, 0, 3].copy(), Lobe(r[:, 1, :3].copy(), r[:, 1, 3].copy(), r[:, 2, :3].copy()),
                   Lobe(r[:, 3, :3].copy(), r[:, 3, 3].copy(), r[:, 4, :3].copy()))


def _arr(name, a, width, k=None, nonneg=False):
    a = np.asarray(a, np.float32)
    want = (k if k is not None else "K",) + ((width,) if width else ())
    if (width and (a.ndim != 2 or a.shape[1] != width)) or (not width and a.ndim != 1) or (k is not None and len(a) != k):
        raise ValueError(f"{name}: must have shape ({', '.join(map(str, want))}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be finite")
    if nonneg and np.any(a < 0):
        raise ValueError(f"{name}: must be >= 0")
    return np.ascontiguousarray(a)


def mip_level_for(count: int, resolution: int, nfaces: int) -> int:
    """The finest level whose texels over all faces number at most `count` (at least the top)."""
    top = int(np.log2(resolution))
    for level in range(top + 1):
        if nfaces * (resolution >> level) ** 2 <= count:
            return level
    return top


def generate(rt, pyr: Pyramid, vpls: VPLs, mode: str, count: int, parts: int = 3):
    """Enqueue VSGL generation; returns (device buffer of K records, K)."""
    f = pyr.nfaces
    kd = {"VW": 1, **pyr.defines}
    if mode == "mip":
        level = mip_level_for(count, pyr.resolution, f)
        n = pyr.level_size(level)
        k = f * n * n
        out = rt.buffer(nbytes=k * VSGL_STRIDE * 16)
        rt.run("vsgl_generate", rt.kernel("vsgl_generate", "generate_mip", kd), (k,), None,
               np.int32(n), np.int32(pyr.face_stride), np.int32(pyr.offsets[level]), np.int32(parts),
               pyr.buffer, vpls.origins, out)
    elif mode == "two":
        k = 2 * len(vpls.light_faces)
        out = rt.buffer(nbytes=k * VSGL_STRIDE * 16)
        rt.run("vsgl_generate", rt.kernel("vsgl_generate", "generate_two", kd), (k,), None,
               np.int32(pyr.face_stride), np.int32(pyr.offsets[-1]), rt.buffer(vpls.light_faces.reshape(-1)),
               pyr.buffer, vpls.origins, out)
    elif mode in ("fis", "modified_fis"):
        k = int(count)
        out = rt.buffer(nbytes=k * VSGL_STRIDE * 16)
        rt.run("vsgl_generate", rt.kernel("vsgl_generate", "generate_fis", kd), (k,), None,
               np.int32(k), np.int32(mode == "modified_fis"), np.int32(pyr.levels), np.int32(f),
               np.int32(pyr.face_stride), pyr.offsets_buffer, np.int32(parts), pyr.buffer, vpls.origins, out,
               guarded=True)
    else:
        raise ValueError(f"vsgl_sampling: must be mip, fis, modified_fis or two, got {mode!r}")
    return out, k


def read_vsgls(rt, buf, k: int, origin=None) -> VSGLSet:
    """The device's VSGLs; means are moved from the frame origin back to world space."""
    rec = rt.read(buf, (k, VSGL_STRIDE, 4))
    if origin is not None:
        rec[:, 0, :3] = (rec[:, 0, :3].astype(np.float64) + origin).astype(np.float32)
    return VSGLSet.unpack(rec)
