"""The RSM moment pyramid on the device (cl_kernels/rsm_mip.cl, VSGL_MATH.md §3.1-3.2).

`upload_vpls` packs every RSM face's texels into one device buffer of VPL records (shared by the
pyramid and the VPL gather); `build_pyramid` computes the level-0 moments relative to each face's
local origin and reduces them down to 1x1, all on the device."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

VPL_STRIDE = 5      # float4 per VPL record (rsm_mip.cl)
MOMENT_BLOCK = 3    # float4 per lobe kind in a moment record (moments.h)


@dataclass
class VPLs:
    """All RSM faces' texels on the device: `count` = faces * N^2 records."""
    buffer: object
    count: int
    resolution: int
    nfaces: int
    origins: object        # device buffer, (nfaces, 4) float32
    origins_host: np.ndarray
    light_faces: np.ndarray  # (L, 2) int32: first face and face count of each light
    total_flux: np.ndarray   # (2, 3) float64: reflected diffuse and specular flux of all texels
    records: np.ndarray = None  # (count, 5, 4) float32 host copy of the records


def pack_vpls(rsms, scene) -> np.ndarray:
    """(F*N*N, 5, 4) float32 records (y, A_p) (n, alpha) (w_l, separable) (P_d, 0) (P_s, 0).
    alpha = roughness^2 (the kernel floors it at ALPHA_MIN); separable: the texel material's Smith
    form (scene.materials), 0 for an empty texel.

    Filled one component at a time from the RSMs' (3, n) planes (raycast keeps its fields as views
    of them): a copy of (n, 3) rows into the records runs numpy's inner loop over 3 values, ~4x
    slower (~1 ms a 128^2 face instead of ~0.25 ms)."""
    sizes = [r.resolution * r.resolution for r in rsms]
    recs = np.zeros((sum(sizes), VPL_STRIDE, 4), np.float32)
    a = 0
    for r, n in zip(rsms, sizes):
        rec = recs[a:a + n]
        a += n
        for k, field in ((0, r.position), (1, r.normal), (2, r.to_light), (3, r.flux_diffuse), (4, r.flux_specular)):
            planes = field.reshape(n, 3).T
            for j in range(3):
                rec[:, k, j] = planes[j]
        rec[:, 0, 3], rec[:, 1, 3] = r.footprint.reshape(n), r.roughness.reshape(n) ** 2
    sep = np.append(scene.material_arrays()["separable"], 0).astype(np.float32)   # -1 (empty): 0
    mats = np.concatenate([r.material.reshape(-1) for r in rsms]).astype(np.intp)
    recs[:, 2, 3] = np.take(sep, mats, mode="wrap")
    return recs


def upload_vpls(rt, scene, rsms, footprint: bool = True) -> VPLs:
    """All faces' VPL records on the device. footprint=False zeroes A_p: the VPL gather then sums
    raw point lights (1/d^2, singular at d = 0) and the moments get no footprint variance."""
    recs = pack_vpls(rsms, scene)
    if not footprint:
        recs[:, 0, 3] = 0.0
    origins = np.zeros((len(rsms), 4), np.float32)
    origins[:, :3] = [r.moment_origin for r in rsms]
    faces = []
    for i in range(len(scene.lights)):
        idx = [k for k, r in enumerate(rsms) if r.light == i]
        faces.append((idx[0], len(idx)))
    total = np.array([sum(r.flux_diffuse.astype(np.float64).sum(axis=(0, 1)) for r in rsms),
                      sum(r.flux_specular.astype(np.float64).sum(axis=(0, 1)) for r in rsms)])
    return VPLs(rt.buffer(recs.reshape(-1, 4)), len(recs), rsms[0].resolution, len(rsms),
                rt.buffer(origins), origins, np.array(faces, np.int32), total, recs)


@dataclass
class Pyramid:
    buffer: object
    defines: dict            # HAVE_DIFFUSE_LOBES / HAVE_SPECULAR_LOBES of its layout (moments.h)
    resolution: int
    levels: int              # L + 1 for N = 2^L
    nfaces: int
    face_stride: int         # texels per face over all levels
    offsets: np.ndarray      # (levels,) int32: first texel of each level within a face
    offsets_buffer: object
    weight_scale: float = 1.0  # s: a texel's weight is s (P.r + P.g + P.b) (moments.h)

    def level_size(self, level: int) -> int:
        return self.resolution >> level

    @property
    def lobes(self) -> tuple:
        return tuple(k for k in ("diffuse", "specular") if self.defines[f"HAVE_{k.upper()}_LOBES"])

    @property
    def stride(self) -> int:
        return MOMENT_BLOCK * len(self.lobes)


def level_offsets(n: int) -> np.ndarray:
    sizes = [(n >> l) ** 2 for l in range(int(np.log2(n)) + 1)]
    return np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int32), int(sum(sizes))


def reduce_plan(levels: int) -> list:
    """(first level, depth) of each mip_reduce launch (rsm_mip.cl) for a pyramid of `levels`
    reductions: as few launches as 3 levels each allow (an 8x8 block per work-item at most), the
    lower launches 2 levels deep where fewer are needed (128^2: 2, 2, 3). At RSM 64^2-128^2 the
    levels above the second are a few microseconds of work each, less than a launch costs
    (measured: bench/results, issue #7). No 4-level launch: its 85 inlined merges took ~7 s of
    mip_reduce's first build on PoCL, for a launch saved only at 512^2 and above."""
    k = -(-levels // 3)                    # launches
    depths = [3] * k if k > 1 else [levels] * k
    for i in range(3 * k - levels if k > 1 else 0):   # 0-2 levels too many: the lowest launches get 2
        depths[i] = 2
    plan, l = [], 0
    for d in depths:
        plan.append((l, d))
        l += d
    return plan


def build_pyramid(rt, vpls: VPLs, lobes=("diffuse", "specular")) -> Pyramid:
    """Level-0 moments of every texel, then 2x2 merges down to 1x1 (1-3 levels per launch,
    reduce_plan). Only the lobe kinds in `lobes` get pyramid channels (vsgl_cl.effects)."""
    n, f = vpls.resolution, vpls.nfaces
    defines = {"HAVE_DIFFUSE_LOBES": int("diffuse" in lobes), "HAVE_SPECULAR_LOBES": int("specular" in lobes)}
    if not any(defines.values()):
        raise ValueError("lobes: a moment pyramid needs 'diffuse' and/or 'specular'")
    offs, stride = level_offsets(n)
    words = MOMENT_BLOCK * sum(defines.values())
    buf = rt.buffer(nbytes=f * stride * words * 16)
    s = weight_scale(vpls.total_flux)
    # rsm_moments: rt.vw texels per work-item (SIMD lanes on CPUs, one texel on GPUs)
    rt.run("mip_moments", rt.kernel("rsm_mip", "rsm_moments", defines), (-(-n * n // rt.vw) * f,), None,
           np.int32(n * n), np.int32(stride), np.float32(s), vpls.buffer, vpls.origins, buf)
    reduce = rt.kernel("rsm_mip", "mip_reduce", defines)
    for l, d in reduce_plan(len(offs) - 1):
        m = n >> (l + d)
        o = [offs[min(l + j, l + d)] for j in range(4)]
        rt.run("mip_reduce", reduce, (m * m * f,), None, np.int32(n >> l), np.int32(d), np.int32(m.bit_length() - 1),
               np.int32(stride), *map(np.int32, o), buf)
    return Pyramid(buf, defines, n, len(offs), f, stride, offs, rt.buffer(offs), s)


def weight_scale(total_flux) -> float:
    """The power of two s that brings the texels' total weight s sum(P) near 1 (moments.h): a dim
    light's weights stay normal floats (1e-36 W/sr gave subnormal ones) and a bright, large scene's
    second moments far below FLT_MAX. 1 without flux."""
    t = float(np.sum(total_flux))
    if not (t > 0 and np.isfinite(t)):
        return 1.0
    return float(2.0 ** min(max(-math.frexp(t)[1], -126), 126))


def read_level(rt, pyr: Pyramid, level: int) -> dict:
    """One level's moments (moments.h) as a dict of (F, n, n, k) arrays (for tests): per lobe kind,
    flux (RGB sum), m2 (central second moment), dir (weighted direction sum), weight (the last three
    with the weight scale taken out) and mean (weighted mean position relative to the moment
    origin); lobe kinds without channels read as zeros."""
    raw = rt.read(pyr.buffer, (pyr.nfaces, pyr.face_stride, pyr.stride, 4))
    m = pyr.level_size(level)
    a = raw[:, pyr.offsets[level]: pyr.offsets[level] + m * m].reshape(pyr.nfaces, m, m, pyr.stride, 4)
    out = {}
    unscale = 1.0 / pyr.weight_scale   # a power of two: exact
    for lobe in ("diffuse", "specular"):
        if lobe in pyr.lobes:
            b = a[..., MOMENT_BLOCK * pyr.lobes.index(lobe):, :]
        else:
            b = np.zeros(a.shape[:3] + (MOMENT_BLOCK, 4), np.float32)
        out.update({f"flux_{lobe}": b[..., 0, :3], f"m2_{lobe}": b[..., 0, 3] * unscale,
                    f"dir_{lobe}": b[..., 1, :3] * unscale, f"weight_{lobe}": b[..., 1, 3] * unscale,
                    f"mean_{lobe}": b[..., 2, :3]})
    return out
