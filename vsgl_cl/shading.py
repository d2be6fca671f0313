"""SG shading on the device (cl_kernels/sg_shading.cl, VSGL_MATH.md §5): the indirect diffuse
and glossy light that all VSGLs send to every G-buffer pixel."""
from __future__ import annotations

import numpy as np

DIFFUSE_CODES = {"accurate": 0, "sg_cosine": 1}
GLOSSY_CODES = {"ndf_filtering": 0, "asg": 1}
EMISSION_CODES = {"vmf": 0, "clamped_cosine": 1}


def shading_defines(options: dict, effects=None) -> dict:
    d = {"DIFFUSE_METHOD": DIFFUSE_CODES[options["diffuse_method"]],
         "GLOSSY_METHOD": GLOSSY_CODES[options["glossy_method"]],
         "DIFFUSE_EMISSION": EMISSION_CODES[options["diffuse_emission"]]}
    if effects is not None:
        d.update(effects.defines())
    return d


def prepare_emission(rt, vsgl_buf, k: int, defines: dict):
    """Enqueue sg_emission_prepare (the per-VSGL factors of the horizon-clipped diffuse emission)
    where the build uses it; returns its device buffer (2 float4 per VSGL) or None."""
    if not (defines.get("DIFFUSE_EMISSION") and k):
        return None
    emission = rt.buffer(nbytes=k * 32)
    rt.run("sg_shading", rt.kernel("sg_shading", "sg_emission_prepare", {**defines, "VW": 1}), (k,), None,
           np.int32(k), vsgl_buf, emission, guarded=True)
    return emission


def shade(rt, gb: dict, materials_buf, vsgl_buf, k: int, defines: dict):
    """Enqueue sg_shade over the uploaded G-buffer; returns (diffuse, glossy) SoA device buffers,
    glossy None where glossy receivers are compiled out."""
    n = gb["npad"]
    emission = prepare_emission(rt, vsgl_buf, k, defines)
    out_d = rt.buffer(nbytes=n * 12)
    out_s = rt.buffer(nbytes=n * 12) if defines.get("HAVE_GLOSSY_RECEIVERS", 1) else None
    rt.run("sg_shading", rt.kernel("sg_shading", "sg_shade", defines), (n // rt.vw,), None, np.int32(n),
           np.int32(k), gb["position"], gb["normal"], gb["view"], gb["material"], materials_buf, vsgl_buf, emission, out_d, out_s,
           guarded=True)
    return out_d, out_s
