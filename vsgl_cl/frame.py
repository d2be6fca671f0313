"""The result of one render: image, AOVs, timings, effects."""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import io


@dataclass
class Frame:
    """image: (H, W, 3) float32 linear radiance, direct + indirect.
    aovs: {"direct", "indirect", "indirect_diffuse", "indirect_glossy", ...} -> (H, W, 3) float32.
    timings: {stage: ms}; device stages from OpenCL profiling events, host stages (Embree) from
    the wall clock. effects: what was simulated and what was skipped (vsgl_cl.effects)."""
    image: np.ndarray
    aovs: dict
    timings: dict
    effects: Any = None
    method: str = "direct"
    options: dict = field(default_factory=dict)
    device: dict = field(default_factory=dict)
    vsgls: Any = None

    def save(self, path: str, png: bool = False):
        """Write `path`: .exr (image + one layer per AOV) or .png (tone-mapped preview).
        With png=True an .exr also gets a preview beside it. Written atomically: neither file is
        replaced unless both are written."""
        path = os.fspath(path)
        ext = os.path.splitext(path)[1].lower()
        if ext == ".exr":
            meta = {"vsgl_method": self.method, "vsgl_device": self.device.get("name", "")}
            io.write_exr(path, self.image, self.aovs, meta,
                         preview=os.path.splitext(path)[0] + ".png" if png else None)
        elif ext == ".png":
            io.write_png(path, self.image)
        else:
            raise ValueError(f"output: must end in .exr or .png, got {path!r}")
