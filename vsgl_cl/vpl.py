"""The VPL baselines on the device (cl_kernels/vpl_gather.cl, VSGL_MATH.md §8.1): every RSM
texel is a point light with its exact reflected intensity, gathered without visibility
("vpl") or with Embree visibility for every pixel-VPL pair ("vpl_visibility").

Each texel's 1/d^2 is 1/(d^2 + A_p/pi), the on-axis irradiance factor of a disc with the
texel's footprint area A_p: its bias against 1/d^2 is a factor 1/(1 + A_p/(pi d^2)), under 1%
once d exceeds 10 patch radii, and it removes the VPL singularity at d = 0 (VSGL_MATH.md §8.2)."""
from __future__ import annotations

import numpy as np

from . import raycast
from .pyramid import VPLs

# Pixel-VPL pairs whose visibility is held in memory at once (uint8): 64 MiB.
VISIBILITY_PAIRS = 1 << 26


def importance_subset(rt, vpls: VPLs, count: int, rng: np.random.Generator) -> VPLs:
    """`count` VPLs drawn with replacement with probability p ~ reflected flux, as real-time VPL
    methods re-draw them each frame; each carries flux / (count p) and keeps its texel's footprint,
    so the image is an unbiased estimate of the all-texel "vpl" image (spikes included: the
    baseline is not clamped). No lit texel: no VPL."""
    rec = vpls.records
    w = rec[:, 3, :3].sum(1).astype(np.float64) + rec[:, 4, :3].sum(1)
    total = w.sum()
    if not total > 0:
        pick, scale = np.zeros(0, np.int64), np.zeros(0)
    else:
        pick = rng.choice(len(w), size=count, p=w / total)
        scale = total / (count * w[pick])
    sub = rec[pick].copy()
    sub[:, 3, :3] *= scale[:, None]
    sub[:, 4, :3] *= scale[:, None]
    flat = sub.reshape(-1, 4) if len(sub) else np.zeros((5, 4), np.float32)
    return VPLs(rt.buffer(flat), len(sub), vpls.resolution, vpls.nfaces, vpls.origins, vpls.origins_host,
                vpls.light_faces, vpls.total_flux, sub)


def gather(rt, gb: dict, materials_buf, vpls: VPLs, visibility=None, defines: dict | None = None):
    """Enqueue vpl_gather; returns (diffuse, glossy) SoA device buffers, glossy None where
    glossy receivers are compiled out (`defines`, vsgl_cl.effects).

    visibility: None, or (tracer, gbuf, world positions (P,3), normals facing their light (P,3),
    unit directions toward it (P,3), active (P,) bool) of
    the VPLs, traced in chunks of VPLs so memory stays bounded; inactive (unlit) VPLs cost no ray."""
    n = gb["npad"]
    defines = dict(defines or {})
    out_d = rt.buffer(nbytes=n * 12)
    out_s = rt.buffer(nbytes=n * 12) if defines.get("HAVE_GLOSSY_RECEIVERS", 1) else None
    kernel = rt.kernel("vpl_gather", "vpl_gather", defines)
    args = (gb["position"], gb["normal"], gb["view"], gb["material"], materials_buf, vpls.buffer)
    if visibility is None:
        rt.run("vpl_gather", kernel, (n // rt.vw,), None, np.int32(n), np.int32(0), np.int32(vpls.count),
               np.int32(0), np.int32(0), *args, rt.buffer(np.zeros(4, np.uint8)), out_d, out_s, guarded=True)
        return out_d, out_s
    tracer, gbuf, points, normals, to_light, active = visibility
    chunk = max(1, VISIBILITY_PAIRS // n)
    first = True
    for p0 in range(0, vpls.count, chunk):
        p1 = min(p0 + chunk, vpls.count)
        vis = raycast.pair_visibility(tracer, gbuf, points[p0:p1], normals[p0:p1], to_light[p0:p1], n,
                                     active[p0:p1])
        rt.run("vpl_gather", kernel, (n // rt.vw,), None, np.int32(n), np.int32(p0), np.int32(p1), np.int32(1),
               np.int32(not first), *args, rt.buffer(vis), out_d, out_s, guarded=True)
        rt.queue.finish()   # the chunk's visibility buffer can go
        first = False
    return out_d, out_s
