"""Subprocess side of test_oclgrind.py: render each configuration on the Oclgrind simulator and on
the default device, and print one JSON line per configuration.

Run with OCL_ICD_FILENAMES naming Oclgrind's ICD library (the ICD loader reads it before the
first OpenCL call, hence a process of its own). Before each configuration it writes the marker
`@@config <i>` to stderr, so the parent can attribute Oclgrind's reports (also on stderr) to it.

argv[1]: JSON list of {"scene": shipped scene name, "method": ..., "opts": {...}, "res": [w, h],
"i": index} (default 8 x 8, options over BASE, index = position in the list).
stdout: per configuration {"i": i, "aovs": {name: [finite, max |a - b| / max |b|]}}.
"""
import json
import sys

import numpy as np

from test_scenes import SCENE_FILES, SCENE_IDS, _small   # this script's folder is tests/

BASE = dict(rsm_resolution=8, vsgl_count=8, vpl_count=8, reference_spp=4)


def render(scene, device, method, opts):
    from vsgl_cl import Renderer

    with Renderer(scene, device=device, **{**BASE, **opts}) as r:
        f = r.render(method)
        return {"image": f.image, **f.aovs}, (r.runtime.vw, r.runtime.plain_math, r.runtime.simulator)


def main():
    for k, c in enumerate(json.loads(sys.argv[1])):
        i = c.get("i", k)
        print(f"@@config {i}", file=sys.stderr, flush=True)
        from vsgl_cl import load_scene

        scene = load_scene(_small(SCENE_FILES[SCENE_IDS.index(c["scene"])], *c.get("res", (8, 8))))
        a, build = render(scene, "oclgrind", c["method"], c.get("opts", {}))
        b, _ = render(scene, None, c["method"], c.get("opts", {}))
        aovs = {}
        for name in b:
            x, y = a[name].astype(np.float64), b[name].astype(np.float64)
            aovs[name] = [bool(np.isfinite(x).all()), float(np.max(np.abs(x - y)) / max(np.max(np.abs(y)), 1e-30))]
        print(json.dumps({"i": i, "build": build, "aovs": aovs}), flush=True)
    print("@@done", file=sys.stderr, flush=True)


if __name__ == "__main__":
    main()
