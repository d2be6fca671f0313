"""Direct light stage: cl_kernels/direct.cl with Embree visibility (raycast.light_visibility)."""
from __future__ import annotations

import math

import numpy as np

from .scene import DirectionalLight, PointLight, Scene, SpotLight

LIGHT_CODES = {"spot": 0, "point": 1, "directional": 2}   # common.h LIGHT_*


def pack_lights(scene: Scene, origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(L*4, 4) float32 in the LIGHT_STRIDE layout of common.h, positions relative to `origin`
    (the frame origin of the G-buffer)."""
    out = np.zeros((len(scene.lights), 4, 4), np.float32)
    for i, L in enumerate(scene.lights):
        out[i, 0, 0] = LIGHT_CODES[L.kind]
        if isinstance(L, SpotLight):
            out[i, 0, 1:3] = math.radians(L.cutoff_deg), math.radians(L.beam_deg)
            out[i, 1, :3], out[i, 2, :3], out[i, 3, :3] = L.position - origin, L.direction, L.intensity
        elif isinstance(L, PointLight):
            out[i, 1, :3], out[i, 3, :3] = L.position - origin, L.intensity
        elif isinstance(L, DirectionalLight):
            out[i, 2, :3], out[i, 3, :3] = L.direction, L.irradiance
    return out.reshape(-1, 4)


def pack_materials(scene: Scene) -> np.ndarray:
    """(M*2, 4) float32 in the MATERIAL_STRIDE layout of common.h."""
    m = scene.material_arrays()
    out = np.zeros((len(scene.materials), 2, 4), np.float32)
    out[:, 0, :3], out[:, 0, 3] = m["diffuse"], m["alpha"]
    out[:, 1, :3], out[:, 1, 3] = m["specular"], m["separable"]
    return out.reshape(-1, 4)


def render_direct(rt, gb: dict, lights_buf, materials_buf, nlights: int, visibility: np.ndarray,
                  defines: dict | None = None):
    """Enqueue the direct-light kernel over the uploaded G-buffer `gb` (SoA planes of gb["npad"]
    floats); returns the output buffer (3 SoA planes on the device)."""
    npix = gb["npad"]
    vis = np.zeros((nlights, npix), np.float32)
    vis[:, : gb["npix"]] = np.asarray(visibility, np.float32).reshape(nlights, -1)
    vis = rt.buffer(vis)
    out = rt.buffer(nbytes=npix * 12)
    rt.run("direct", rt.kernel("direct", "direct_light", defines), (npix // rt.vw,), None, np.int32(npix), np.int32(nlights),
           gb["position"], gb["normal"], gb["view"], gb["material"], materials_buf, lights_buf, vis, out, guarded=True)
    return out
