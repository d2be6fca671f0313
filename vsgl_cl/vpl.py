"""The VPL baseline on the device (cl_kernels/vpl_gather.cl, VSGL_MATH.md §8.1): every RSM
texel is a point light with its exact reflected intensity, gathered without visibility.

Each texel's 1/d^2 is 1/(d^2 + A_p/pi), the on-axis irradiance factor of a disc with the
texel's footprint area A_p. It differs from 1/d^2 by less than 1% once d exceeds 10 patch radii
and removes the VPL singularity at d = 0 (VSGL_MATH.md §8.2)."""
from __future__ import annotations

import numpy as np

from .pyramid import VPLs


def gather(rt, gb: dict, materials_buf, vpls: VPLs):
    """Enqueue vpl_gather; returns (diffuse, glossy) SoA device buffers."""
    n = gb["npad"]
    out_d, out_s = rt.buffer(nbytes=n * 12), rt.buffer(nbytes=n * 12)
    rt.run("vpl_gather", rt.kernel("vpl_gather", "vpl_gather"), (n // rt.vw,), None, np.int32(n),
           np.int32(vpls.count), gb["position"], gb["normal"], gb["view"], gb["material"], materials_buf,
           vpls.buffer, out_d, out_s)
    return out_d, out_s
