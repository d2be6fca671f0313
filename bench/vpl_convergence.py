#!/usr/bin/env python3
"""How the VPL image and the finest-level VSGL image (vsgl_sampling="mip", vsgl_count = RSM^2 x 6:
every RSM texel a VSGL) converge with pixel and RSM resolution, per indirect AOV: the measurements
behind tests/test_pipeline.py ENERGY_BOUND and SHARP (issue #3: "as the VSGL count grows, the VSGL
image tends to the VPL image").

Each row renders Renderer(scene at RES x RES, rsm_resolution=RSM).render("vpl" / "vsgl").aovs and
records the mean over pixels and channels (float64) of indirect_diffuse, indirect_glossy and
indirect. The mean of a k x k box-filtered image is the mean of the image it was filtered from,
so the RES axis is also the "energy after box-filtered supersampling" axis; --jitter K averages
K x K sub-pixel camera offsets, i.e. (K RES)^2 samples without holding them in memory.
--zero-specular MATERIAL renders the scene with that material's k_s = 0: both methods are linear
in k_s (RSM specular flux and receiver glossy term), so image - image(k_s = 0) is exactly the part
the material's specular lobes and glossy receiver term carry. --receivers splits each ratio by the
receiver's material (G-buffer); --objects keeps only the listed objects (e.g. a lit floor alone,
whose VPL image is exactly 0: what the VSGL image shows there is leak). Tables:
bench/results/vpl_convergence.md, rows: bench/results/vpl_convergence.json.

    python bench/vpl_convergence.py                                  # mirror_floor, caustic_ring
    python bench/vpl_convergence.py --scenes caustic_ring --zero-specular gold --res 64 512 --rsm 16
    python bench/vpl_convergence.py --scenes mirror_floor --methods vpl --res 2048 --rsm 16 --jitter 4
    python bench/vpl_convergence.py --scenes mesh_torus_knot --res 32 --rsm 32 --receivers
    python bench/vpl_convergence.py --scenes mesh_torus_knot --res 32 --rsm 16 32 64 --objects 0

VSGL renders stay at RES <= 256: sg_shade crashes PoCL (segmentation fault, both platforms) from
about 300^2 pixels (launched with a NULL local size; an explicit one works). The VSGL image is
smooth (finding 1), so that costs nothing here.

Findings (bench/results/vpl_convergence.md; PoCL 3.0-rc2 on a 2-core Xeon, PYOPENCL_CTX=1; the
Debian PoCL 3.1 gives the same digits for the test's quantities and the knot):

1. The VPL image of the two sharp scenes does not converge at CI resolutions. mirror_floor's floor
   (alpha 4e-4) sends each VPL's light into a spot ~1e-3 wide, smaller than a pixel even at 4096^2,
   and shows each lit texel as a highlight of that size: over RES 32-4096 and RSM 8-256 its VPL
   indirect_diffuse mean takes values 0.008-0.17 and indirect_glossy 0.011-0.57, where the VSGL's
   stay within 0.058-0.069 and 0.088-0.100 and move by < 2% with RES from 64^2 up (< 1% at RSM
   <= 64; up to 6% at 32^2 with RSM >= 64, 11% for caustic_ring's glossy). With 8192^2 samples (4x4
   offsets of 2048^2; 6-8 min each on 2 cores, so stated, not tested) the VPL image settles: the
   spread over the 16 offsets is 15-19% (diffuse) and 5-10% (glossy), i.e. about +-5% and +-3% on
   the mean, and VSGL/VPL is 1.09 and 0.98 at RSM 16, 1.06 and 1.03 at RSM 32, 1.04 and 1.02 for
   the part of indirect_diffuse that the floor's k_s carries (the mirrored spot light).
   caustic_ring (alpha 4.9e-3) converges: at RSM 16 its VPL indirect_diffuse mean is 0.0263,
   0.0265, 0.0269, 0.0269 at 512^2, 1024^2, 2048^2 and 4x4 offsets of 1024^2.
2. The finest-level VSGL image does not tend to the VPL image on lit planes. A texel's VSGL has
   its footprint's variance A_p/12 (§3.5); §5.1 spreads it over a sphere around the receiver, half
   above a coplanar receiver's horizon, and the vMF Lambert lobe emits there (toward and below its
   own horizon: e^-2.29 = 10% of the peak, §2.4), so coplanar texels, which exchange no light in
   the VPL image, do in the VSGL image. A lit plane alone (mesh_torus_knot's floor) shows 3.07%,
   3.36%, 3.55%, 3.68% of its direct light at RSM 16, 32, 64, 128: scale-free, no VSGL count or
   RSM resolution removes it. A float64 quadrature of §5.1 over a lattice of such texels gives
   4.4% of the reflected flux density (the measured floor: 3.4% / rho 0.7 = 4.8%); an exact
   clamped-cosine lobe in the same model gives exactly 0 (it emits nothing below its horizon).
3. mesh_torus_knot, VSGL/VPL of indirect at 32^2: 1.246, 1.141, 1.123, 1.098 at RSM 16, 32, 64,
   128 (indirect_diffuse 1.205, 1.174, 1.163, 1.147; indirect_glossy 1.351, 1.052, 1.026, 0.982).
   By receiver at RSM 32: floor 1.525, backdrop 0.996, copper 0.987. The floor's pixels carry
   +14.6% of the VPL image, every other pixel -0.5%, and the floor alone under the same light
   puts 15.1% on the same pixels (its own VPL image: 0): the knot's excess is the floor's coplanar
   leak of finding 2 (the same at 64^2, RSM 64: +14.6% against 15.2%), not its tubes facing each
   other (copper receivers 1.31 at RSM 16, where texels are as large as the gaps, then 0.99, 0.95,
   0.91 at RSM 32, 64, 128). Not a bug.
4. caustic_ring, indirect_diffuse: VSGL/VPL 1.41 against the converged VPL image (RSM 16 and 32).
   The part the gold's k_s carries (the caustic) is 1.047, 1.038, 1.022, 1.020 against the VPL at
   512^2, 1024^2, 2048^2 and 4x4 offsets of 1024^2 (RSM 16; 1.036 at 2048^2, RSM 32), and with 4,
   16, 64 VSGLs instead of all 256 it is 0.27, 0.29, 0.57. The k_s = 0 rest is the floor's
   coplanar leak: VSGL 0.0109-0.0122 against a VPL image of 0.0005-0.0006 that only the ring's 3%
   diffuse albedo feeds. indirect_glossy (the ring reflecting the floor's VPLs at contact range):
   1.38 at RSM 16, 0.76 at RSM 32 against the VPL at 2048^2 and beyond.
5. mirror_floor with the floor's k_s = 0 (the rest), 32^2: 1.404, 1.377, 1.347, 1.340 at RSM 8,
   16, 32, 64; by receiver (RSM 32) floor 1.11, back wall 1.56, sphere 1.18, boxes 1.30, 1.30.
   The back wall and the floor alone show 0.0033 of VSGL light where their VPL image is 0; the
   scene's excess is 0.0030: the leak again.

These findings and the committed tables are of the paper's vMF diffuse lobe (diffuse_emission
"vmf", now `--emission vmf`): they were measured before the horizon-clipped lobe existed, and
findings 2-5 are why it does. With the default "clamped_cosine" (32^2, RSM 32, measured in
tests/test_pipeline.py): a lit plane alone shows 0.10% of its direct light instead of 3.4%,
mesh_torus_knot's ratio is 1.070 instead of 1.141, mirror_floor's k_s = 0 rest 1.027 instead of
1.347.
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EMISSION = "clamped_cosine"   # the VSGLs' diffuse_emission (--emission)
AOVS = ("indirect_diffuse", "indirect_glossy", "indirect")


def scene_dict(sid: str, res: int, zero_specular: str | None = None, objects=None) -> dict:
    """The shipped scene at res x res with mesh paths made absolute; zero_specular: a material
    whose k_s becomes 0; objects: indices of the objects to keep (None: all)."""
    with open(os.path.join(ROOT, "scenes", f"{sid}.json"), encoding="utf-8") as fh:
        d = json.load(fh)
    d["camera"]["resolution"] = [res, res]
    for o in d["objects"]:
        if o["type"] == "mesh":
            o["path"] = os.path.join(ROOT, "scenes", o["path"])
    if zero_specular:
        d["materials"][zero_specular]["specular"] = [0.0, 0.0, 0.0]
    if objects is not None:
        d["objects"] = [o for i, o in enumerate(d["objects"]) if i in objects]
    return d


def variant(sid, zero_specular=None, objects=None) -> str:
    return sid + (f"[{zero_specular} ks=0]" if zero_specular else "") + \
        (f"[objects {','.join(map(str, objects))}]" if objects is not None else "")


def jittered(d: dict, dx: float, dy: float) -> dict:
    """The camera turned by (dx, dy) pixels (look_at moved in the image plane). The means of k x k
    such renders at offsets (i + 0.5) / k - 0.5 integrate each pixel like a k x k supersampled
    render (exactly at the image centre, within the tan^2 of the half field of view elsewhere)."""
    d = copy.deepcopy(d)
    cam = d["camera"]
    pos, at = np.array(cam["position"], float), np.array(cam["look_at"], float)
    fwd = at - pos
    dist = np.linalg.norm(fwd)
    fwd /= dist
    right = np.cross(fwd, np.array(cam.get("up", [0, 1, 0]), float))
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    px = 2 * dist * np.tan(np.radians(cam["fov_y_deg"]) / 2) / cam["resolution"][1]
    cam["look_at"] = list(at + px * (dx * right + dy * up))
    return d


def _render(r, m, rsm, count=None):
    kw = (dict(vsgl_sampling="mip", vsgl_count=count or rsm * rsm * 6, diffuse_emission=EMISSION)
          if m == "vsgl" else {})
    t0 = time.perf_counter()
    f = r.render(m, **kw)
    return f, time.perf_counter() - t0


def _means(f) -> dict:
    return {a: float(f.aovs[a].astype(np.float64).mean()) for a in AOVS + ("direct",)}


def measure(sid, res, rsm, methods, zero_specular=None, objects=None, jitter=1, receivers=False, save=None,
            count=None):
    """One row per method (a jittered row averages its jitter^2 renders); count: the VSGL count
    (None: every texel, the finest mip level)."""
    import vsgl_cl
    from vsgl_cl import raycast

    name = variant(sid, zero_specular, objects)
    base = scene_dict(sid, res, zero_specular, objects)
    offs = [((i + 0.5) / jitter - 0.5, (j + 0.5) / jitter - 0.5) for i in range(jitter) for j in range(jitter)]
    per = {m: [] for m in methods}
    secs = {m: 0.0 for m in methods}
    split = {}
    device = None
    for dx, dy in offs:
        d = jittered(base, dx, dy) if jitter > 1 else base
        with vsgl_cl.Renderer(d, rsm_resolution=rsm) as r:
            device = r.device.get("name", "?")
            imgs = {}
            for m in methods:
                f, dt = _render(r, m, rsm, count)
                per[m].append(_means(f))
                secs[m] += dt
                imgs[m] = f.aovs
                if save:
                    os.makedirs(save, exist_ok=True)
                    tag = name.replace("[", "_").replace("]", "").replace(" ", "_").replace("=", "").replace(",", "-")
                    np.savez_compressed(os.path.join(save, f"{tag}_{m}_{res}_{rsm}.npz"), **{a: f.aovs[a] for a in AOVS})
            if receivers and jitter == 1 and {"vpl", "vsgl"} <= set(methods):
                mat = raycast.render_gbuffer(r.scene, r.tracer).material
                names = list(d["materials"])
                for a in AOVS:
                    v, g = (imgs[m][a].astype(np.float64).sum(2) for m in ("vpl", "vsgl"))
                    split[a] = {names[k]: {"vsgl_over_vpl": float(g[mat == k].sum() / v[mat == k].sum())
                                           if v[mat == k].sum() > 0 else None,
                                           "vpl_share": float(v[mat == k].sum() / v.sum()) if v.sum() > 0 else 0.0}
                                for k in np.unique(mat) if k >= 0}
    rows = []
    for m in methods:
        row = {"scene": name, "method": m if m == "vpl" or not count else f"vsgl{count}", "res": res, "rsm": rsm,
               "jitter": jitter, "seconds": round(secs[m], 3),
               "device": device, "platform": os.environ.get("PYOPENCL_CTX", "")}
        for a in AOVS + ("direct",):
            vals = [p[a] for p in per[m]]
            row[a] = float(np.mean(vals))
            if jitter > 1:
                row[a + "_spread"] = float(np.std(vals) / max(abs(row[a]), 1e-30))
        if split and m == "vsgl":
            row["receivers"] = split
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def plane_leak(sid, res, rsm, obj: int) -> dict:
    """How much of the scene's VSGL - VPL excess sits on object `obj`'s pixels, against what `obj`
    alone under the same light shows on those pixels in the VSGL image (its own VPL image is 0
    where obj is a plane: coplanar texels exchange no light). obj's material must be its own."""
    import vsgl_cl
    from vsgl_cl import raycast

    d = scene_dict(sid, res)
    out = {}
    for tag, scene in (("full", d), ("alone", scene_dict(sid, res, objects=[obj]))):
        with vsgl_cl.Renderer(scene, rsm_resolution=rsm) as r:
            if tag == "full":
                mask = raycast.render_gbuffer(r.scene, r.tracer).material == list(d["materials"]).index(
                    d["objects"][obj]["material"])
            out[tag] = {m: r.render(m, **({} if m == "vpl" else dict(vsgl_sampling="mip", vsgl_count=rsm * rsm * 6)))
                        .aovs for m in ("vpl", "vsgl")}
    sum_ = lambda a, k=None: float(a.astype(np.float64).sum(2)[mask if k is None else k].sum())
    f, a = out["full"], out["alone"]
    total = sum_(f["vpl"]["indirect"], np.ones(mask.shape, bool))
    lit = mask & (f["vpl"]["direct"].sum(2) > 0.05 * f["vpl"]["direct"].sum(2)[mask].max())
    row = {"scene": sid, "method": "plane_leak", "object": obj, "res": res, "rsm": rsm, "jitter": 1,
           "ratio": sum_(f["vsgl"]["indirect"], np.ones(mask.shape, bool)) / total,
           "excess_on_object": (sum_(f["vsgl"]["indirect"]) - sum_(f["vpl"]["indirect"])) / total,
           "excess_elsewhere": (sum_(f["vsgl"]["indirect"], ~mask) - sum_(f["vpl"]["indirect"], ~mask)) / total,
           "alone_vsgl_on_object": sum_(a["vsgl"]["indirect"]) / total,
           "alone_vpl_on_object": sum_(a["vpl"]["indirect"]) / total,
           "alone_vsgl_over_direct_lit": sum_(a["vsgl"]["indirect"], lit) / sum_(a["vpl"]["direct"], lit)}
    print(json.dumps(row), flush=True)
    return row


def _key(x):
    return (x["scene"], x["method"], x["res"], x["rsm"], x.get("jitter", 1))


def _label(res, jitter):
    return f"{res}" if jitter == 1 else f"{res} ({jitter}x{jitter} offsets)"


def tables(rows) -> str:
    """Per scene variant and AOV: VPL means (rows: pixels, columns: RSM), the VSGL mean (at the
    largest RES measured, with its range over RES) and VSGL/VPL."""
    out = []
    for sid in sorted({x["scene"] for x in rows}):
        mine = [x for x in rows if x["scene"] == sid and x["method"] != "plane_leak"]
        leaks = [x for x in rows if x["scene"] == sid and x["method"] == "plane_leak"]
        rsms = sorted({x["rsm"] for x in mine})
        vpl_rows = sorted({(x["res"] * x.get("jitter", 1), x["res"], x.get("jitter", 1)) for x in mine if x["method"] == "vpl"})
        for a in AOVS:
            if all(x[a] == 0 for x in mine) or (a == "indirect" and all(x["indirect_glossy"] == 0 for x in mine)):
                continue
            cell = {(x["method"], x["res"], x.get("jitter", 1), x["rsm"]): x[a] for x in mine}
            vs = {}
            for s in rsms:
                g = sorted((x["res"], x[a]) for x in mine if x["method"] == "vsgl" and x["rsm"] == s)
                if g:
                    vals = [v for _, v in g]
                    vs[s] = (g[-1][1], min(vals), max(vals), g[0][0], g[-1][0])
            out += [f"### {sid}: {a}", "",
                    "VPL mean per pixel resolution (rows) and RSM resolution (columns) with **VSGL/VPL** (the VSGL image "
                    "at the same pixels, else at the largest RES measured); last rows: the VSGL mean (finest level) at the "
                    "largest RES measured and its range over the RES measured.", "",
                    "| RES \\ RSM | " + " | ".join(map(str, rsms)) + " |", "|---" * (len(rsms) + 1) + "|"]
            for _, res, j in vpl_rows:
                cells = []
                for s in rsms:
                    v = cell.get(("vpl", res, j, s))
                    g = cell.get(("vsgl", res, 1, s)) if j == 1 else None   # same pixels, else the largest RES
                    g = g if g is not None else (vs[s][0] if s in vs else None)
                    cells.append("-" if v is None else (f"{v:.4g} (**{g / v:.3f}**)" if g is not None and v > 0 else f"{v:.4g}"))
                out.append(f"| {_label(res, j)} | " + " | ".join(cells) + " |")
            out.append("| VSGL | " + " | ".join(f"{vs[s][0]:.4g}" if s in vs else "-" for s in rsms) + " |")
            out.append("| VSGL range over RES | " + " | ".join(
                f"{vs[s][1]:.4g}-{vs[s][2]:.4g} ({vs[s][3]}-{vs[s][4]})" if s in vs else "-" for s in rsms) + " |")
            out.append("")
            counts = sorted({(x["rsm"], int(x["method"][4:])) for x in mine if x["method"][4:].isdigit()})
            if counts:
                out.append("VSGL mean with fewer VSGLs (mip levels above the finest): " + ", ".join(
                    f"RSM {s} N={n}: {cell[(f'vsgl{n}', r, 1, s)]:.4g}" for s, n in counts
                    for r in sorted({x['res'] for x in mine if x['method'] == f'vsgl{n}' and x['rsm'] == s})))
                out.append("")
        for x in leaks:
            out += [f"Object {x['object']} alone (RES {x['res']}, RSM {x['rsm']}): the scene's VSGL/VPL is {x['ratio']:.3f}; "
                    f"the excess on the object's pixels is {x['excess_on_object']:+.1%} of the VPL image, elsewhere "
                    f"{x['excess_elsewhere']:+.1%}; the object alone puts {x['alone_vsgl_on_object']:.1%} of the scene's VPL "
                    f"image on those pixels in its VSGL image (its VPL image: {x['alone_vpl_on_object']:.1%}), "
                    f"{x['alone_vsgl_over_direct_lit']:.2%} of its direct light where lit.", ""]
        rec = [x for x in mine if "receivers" in x]
        for x in rec:
            out += [f"By receiver material, VSGL/VPL (share of the VPL image), RES {x['res']}, RSM {x['rsm']}:", ""]
            for a, per in x["receivers"].items():
                if not any(v["vsgl_over_vpl"] is not None for v in per.values()):
                    continue
                out.append(f"- {a}: " + ", ".join(
                    f"{k} {v['vsgl_over_vpl']:.3f} ({v['vpl_share']:.0%})" for k, v in per.items() if v["vsgl_over_vpl"] is not None))
            out.append("")
    return "\n".join(out + specular_parts(rows))


def specular_parts(rows) -> list:
    """For scenes measured with a material's k_s = 0 too: the part that k_s carries,
    mean(image) - mean(image with k_s = 0), for the VPL (per RES; the k_s = 0 VPL image at the same
    RES, else at its largest, it being smooth) and the VSGL (both at their largest RES <= 256)."""
    out = []
    for rest in sorted({x["scene"] for x in rows if x["scene"].endswith(" ks=0]")}):
        sid, mat = rest.split("[")[0], rest.split("[")[1].split(" ")[0]
        full = [x for x in rows if x["scene"] == sid]
        zero = [x for x in rows if x["scene"] == rest]
        rsms = sorted({x["rsm"] for x in zero} & {x["rsm"] for x in full})
        if not rsms:
            continue

        def best(rs, m, s, res=None):
            c = sorted((x["res"] * x.get("jitter", 1), x) for x in rs if x["method"] == m and x["rsm"] == s
                       and (res is None or (x["res"], x.get("jitter", 1)) == res))
            return c[-1][1] if c else None

        for a in ("indirect_diffuse", "indirect_glossy"):
            out += [f"### {sid}: the part of {a} that {mat}'s k_s carries (image - image with k_s = 0)", "",
                    "VPL part per pixel resolution (rows) and RSM (columns), with VSGL/VPL; last row: the VSGL part.", "",
                    "| RES \\ RSM | " + " | ".join(map(str, rsms)) + " |", "|---" * (len(rsms) + 1) + "|"]
            vs = {}
            for s in rsms:
                g, g0 = best(full, "vsgl", s), best(zero, "vsgl", s)
                if g and g0:
                    vs[s] = g[a] - g0[a]
            for res, j in sorted({(x["res"], x.get("jitter", 1)) for x in full if x["method"] == "vpl"},
                                 key=lambda t: t[0] * t[1]):
                cells = []
                for s in rsms:
                    v, v0 = best(full, "vpl", s, (res, j)), best(zero, "vpl", s, (res, j)) or best(zero, "vpl", s)
                    if v is None or v0 is None:
                        cells.append("-")
                        continue
                    part = v[a] - v0[a]
                    cells.append(f"{part:.4g} (**{vs[s] / part:.3f}**)" if s in vs and part > 0 else f"{part:.4g}")
                out.append(f"| {_label(res, j)} | " + " | ".join(cells) + " |")
            out.append("| VSGL | " + " | ".join(f"{vs[s]:.4g}" if s in vs else "-" for s in rsms) + " |")
            out.append("")
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", nargs="+", default=["mirror_floor", "caustic_ring"])
    p.add_argument("--res", nargs="+", type=int, default=[32, 64, 128, 256])
    p.add_argument("--rsm", nargs="+", type=int, default=[32, 64, 128, 256])
    p.add_argument("--methods", nargs="+", default=["vpl", "vsgl"], choices=["vpl", "vsgl"])
    p.add_argument("--jitter", type=int, default=1, metavar="K", help="average K x K sub-pixel camera offsets")
    p.add_argument("--zero-specular", default=None, metavar="MATERIAL", help="render with this material's k_s = 0")
    p.add_argument("--objects", default=None, help="comma-separated indices of the objects to keep")
    p.add_argument("--receivers", action="store_true", help="split VSGL/VPL by receiver material")
    p.add_argument("--plane-leak", type=int, default=None, metavar="OBJ",
                   help="split the excess by object OBJ's pixels and render OBJ alone (see plane_leak)")
    p.add_argument("--vsgl-count", type=int, default=None, help="VSGLs (default: every texel); rows 'vsglN'")
    p.add_argument("--emission", default="clamped_cosine", choices=["clamped_cosine", "vmf"],
                   help="the VSGLs' diffuse emission (the committed tables: vmf)")
    p.add_argument("--json", default=os.path.join(ROOT, "bench", "results", "vpl_convergence.json"))
    p.add_argument("--save", default=None, help="also save every render's AOVs here (.npz)")
    p.add_argument("--tables-only", action="store_true", help="render nothing: rewrite the .md from the .json")
    a = p.parse_args(argv)
    global EMISSION
    EMISSION = a.emission
    if a.tables_only:
        a.scenes = []
    objects = [int(i) for i in a.objects.split(",")] if a.objects else None
    rows = []
    if os.path.exists(a.json):
        with open(a.json, encoding="utf-8") as fh:
            rows = json.load(fh)["rows"]
    for sid in a.scenes:
        for rsm in a.rsm:
            for res in a.res:
                if a.plane_leak is not None:
                    new = [plane_leak(sid, res, rsm, a.plane_leak)]
                    rows = [x for x in rows if not (x["method"] == "plane_leak" and _key(x) == _key(new[0])
                                                    and x["object"] == a.plane_leak)] + new
                    with open(a.json, "w", encoding="utf-8") as fh:
                        json.dump({"date": time.strftime("%Y-%m-%d"), "rows": rows}, fh, indent=1)
                    continue
                methods = [m for m in a.methods if m == "vpl" or res <= 256]   # see the docstring
                new = measure(sid, res, rsm, methods, a.zero_specular, objects, a.jitter, a.receivers, a.save,
                              a.vsgl_count)
                keys = {_key(x) for x in new}
                rows = [x for x in rows if _key(x) not in keys] + new
                with open(a.json, "w", encoding="utf-8") as fh:
                    json.dump({"date": time.strftime("%Y-%m-%d"), "rows": rows}, fh, indent=1)
    md = os.path.splitext(a.json)[0] + ".md"
    with open(md, "w", encoding="utf-8") as fh:
        fh.write("# VPL image vs finest-level VSGL image: energy against pixel and RSM resolution\n\n"
                 "Written by `bench/vpl_convergence.py` from `vpl_convergence.json`; what the numbers show is in "
                 "the script's docstring. Means over pixels and channels; `[m ks=0]`: material m's k_s set to 0; "
                 "`[objects ...]`: only those objects.\n\n")
        fh.write(tables(rows))
    print("wrote", a.json, md)


if __name__ == "__main__":
    main()
