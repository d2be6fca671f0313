#!/usr/bin/env python3
"""docs/emission.png: what the diffuse VSGL lobe's emission does to a lit plane.

Three panels of one scene's indirect light at one exposure: the VPL image (every RSM texel a
point light with its exact lobes, no visibility), VSGLs with the paper's vMF diffuse lobe
(diffuse_emission="vmf", VSGL_MATH.md §2.4: 10% of its peak along its horizon, so a lit floor
lights itself), and VSGLs with the default horizon-clipped lobe ("clamped_cosine", cl_kernels/
sg.h sg_emission_at). Every texel is a VSGL (vsgl_sampling="mip"), so what differs is the lobe.

    python bench/emission_figure.py [--scene caustic_ring] [--res 192] [--rsm 64] [-o docs/emission.png]
"""
from __future__ import annotations

import argparse
import json
import os

import numpy as np
from PIL import Image, ImageDraw

import vsgl_cl
from vsgl_cl.io import atomic_path, tonemap

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def panels(scene: str, res: int, rsm: int):
    """[(label, indirect (res, res, 3))] for the VPL image and both emissions."""
    path = os.path.join(ROOT, "scenes", f"{scene}.json")
    with open(path, encoding="utf-8") as fh:
        d = json.load(fh)
    d["camera"]["resolution"] = [res, res]
    for o in d["objects"]:
        if o["type"] == "mesh":
            o["path"] = os.path.join(ROOT, "scenes", o["path"])
    d.pop("animation", None)
    with vsgl_cl.Renderer(d, rsm_resolution=rsm) as r:
        n = sum(1 for _ in r.scene.lights) * rsm * rsm * 6   # at least every texel of every face
        out = [("VPLs (every texel)", r.render("vpl").aovs["indirect"])]
        for em, label in (("vmf", "VSGLs, vMF lobe (paper)"), ("clamped_cosine", "VSGLs, clipped lobe (default)")):
            f = r.render("vsgl", vsgl_sampling="mip", vsgl_count=n, diffuse_emission=em)
            out.append((label, f.aovs["indirect"]))
    return out


def figure(items, out: str):
    """The panels side by side, one exposure (the VPL image's 99th luminance percentile), labels below."""
    ref = np.asarray(items[0][1], np.float64)
    lum = ref @ np.array([0.2126, 0.7152, 0.0722])
    white = float(np.percentile(lum[lum > 0], 99.0)) if np.any(lum > 0) else 1.0
    tiles = [tonemap(img, white) for _, img in items]
    h, w = tiles[0].shape[:2]
    pad, text_h = 4, 18
    canvas = Image.new("RGB", (len(tiles) * (w + pad) + pad, h + 2 * pad + text_h), (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    for i, ((label, _), t) in enumerate(zip(items, tiles)):
        x = pad + i * (w + pad)
        canvas.paste(Image.fromarray(t, "RGB"), (x, pad))
        draw.text((x + 2, h + pad + 3), label, fill=(0, 0, 0))
    with atomic_path(out) as tmp:
        canvas.save(tmp, format="PNG")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="caustic_ring", help="a shipped scene (scenes/NAME.json)")
    p.add_argument("--res", type=int, default=192, help="pixels per side")
    p.add_argument("--rsm", type=int, default=64, help="RSM texels per side")
    p.add_argument("-o", "--output", default=os.path.join(ROOT, "docs", "emission.png"))
    a = p.parse_args(argv)
    items = panels(a.scene, a.res, a.rsm)
    figure(items, a.output)
    for label, img in items:
        print(f"{label}: mean indirect {float(np.mean(img)):.5f}")
    print(f"wrote {a.output}")


if __name__ == "__main__":
    main()
