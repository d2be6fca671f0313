"""Which effects a scene calls for, decided from the scene alone before anything is compiled
(ARCHITECTURE.md, "Effects"). Where the materials cannot settle a question, keep the effect."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scene import Scene

PROJECTIONS = {"spot": "perspective", "point": "cube", "directional": "orthographic"}


@dataclass(frozen=True)
class Effects:
    glossy_receivers: bool   # a surface with k_s > 0 exists (it may be seen by the camera)
    specular_lobes: bool     # a reflector with k_s > 0 exists (glossy-to-*, caustics)
    diffuse_lobes: bool      # a reflector with rho_d > 0 exists
    indirect: bool           # some light has power and some surface reflects
    light_kinds: tuple       # RSM projections present: "perspective", "cube", "orthographic"
    mode: str = "auto"       # "auto" (specialised) or "all" (every path kept, for comparison)
    ran: tuple = ()          # stages that ran in the last frame
    skipped: tuple = ()      # effects compiled out or stages not run, with the reason

    def defines(self) -> dict:
        """The -D switches of the kernels (1 keeps a path, 0 compiles it out)."""
        return {"HAVE_GLOSSY_RECEIVERS": int(self.glossy_receivers), "HAVE_DIFFUSE_LOBES": int(self.diffuse_lobes),
                "HAVE_SPECULAR_LOBES": int(self.specular_lobes)}

    def summary(self) -> str:
        on = [k for k in ("glossy_receivers", "specular_lobes", "diffuse_lobes", "indirect") if getattr(self, k)]
        s = f"effects ({self.mode}): {', '.join(on) or 'none'}; lights: {', '.join(self.light_kinds)}"
        if self.skipped:
            s += f"; skipped: {'; '.join(self.skipped)}"
        return s


def analyze(scene: Scene, mode: str = "auto") -> Effects:
    used = np.unique(scene.tri_material)
    mats = [scene.materials[i] for i in used]
    spec = any(float(np.max(m.specular)) > 0 for m in mats)
    diff = any(float(np.max(m.diffuse)) > 0 for m in mats)
    powered = any(float(np.max(getattr(L, "intensity", getattr(L, "irradiance", 0)))) > 0 for L in scene.lights)
    kinds = tuple(sorted({PROJECTIONS[L.kind] for L in scene.lights}))
    if mode == "all":
        return Effects(True, True, True, True, kinds, mode)
    skipped = []
    if not spec:
        skipped += ["glossy receivers: no material has k_s > 0", "specular lobes: no reflector has k_s > 0"]
    if not diff:
        skipped.append("diffuse lobes: no reflector has rho_d > 0")
    indirect = powered and (spec or diff)
    if not indirect:
        skipped.append("indirect: " + ("no light has power" if not powered else "no surface reflects"))
    missing = sorted(set(PROJECTIONS.values()) - set(kinds))
    skipped += [f"{p} RSMs: no such light" for p in missing]
    return Effects(spec, spec, diff, indirect, kinds, mode, skipped=tuple(skipped))
