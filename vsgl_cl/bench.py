"""Benchmarks driven by `vsgl-cl bench` (EVALUATION.md): one harness, warm-up, >= 5 timed runs,
medians, the device named, results as JSON plus a human-readable Markdown table. Ratios are taken
within one run, on one device."""
from __future__ import annotations

import datetime
import json
import math
import os
import platform
import statistics

import numpy as np

from .device import describe
from .renderer import Renderer
from .scene import load_scene, shipped_scenes   # shipped_scenes: bench's default scenes

DEVICE_STAGES = ("direct", "mip_moments", "mip_reduce", "vsgl_generate", "sg_shading", "vpl_gather")


def device_ms(frame) -> float:
    """Device time of a frame: the sum of its profiled OpenCL stages."""
    return float(sum(v for k, v in frame.timings.items() if k in DEVICE_STAGES))


def timed(renderer, method, runs=5, warmup=1, **options):
    """Median stage timings (ms) of `runs` warm renders, plus the last frame."""
    for _ in range(warmup):
        renderer.render(method, **options)
    frames = [renderer.render(method, **options) for _ in range(runs)]
    stages = {k: statistics.median(f.timings.get(k, 0.0) for f in frames) for k in frames[-1].timings}
    stages["device"] = statistics.median(device_ms(f) for f in frames)
    return stages, frames[-1]


def interleaved(renderers, method, runs=5, warmup=1, **options):
    """Like `timed` for several renderers at once, alternating them run by run so that a drift in
    the machine's load affects each alike (the ratios are what the benchmarks report)."""
    for r in renderers:
        for _ in range(warmup):
            r.render(method, **options)
    frames = [[] for _ in renderers]
    for _ in range(runs):
        for i, r in enumerate(renderers):
            frames[i].append(r.render(method, **options))
    out = []
    for fs in frames:
        stages = {k: statistics.median(f.timings.get(k, 0.0) for f in fs) for k in fs[-1].timings}
        stages["device"] = statistics.median(device_ms(f) for f in fs)
        out.append((stages, fs[-1]))
    return out


def environment(renderer) -> dict:
    return {"device": describe(renderer.runtime.device), "vector_width": renderer.runtime.vw,
            "date": datetime.date.today().isoformat(), "python": platform.python_version(),
            "machine": platform.machine(), "cpus": os.cpu_count()}


def effects_bench(scenes=None, resolution=None, runs=5, progress=None) -> dict:
    """Device time of method "vsgl" with kernels specialised to each scene (effects="auto") and
    with every path kept (effects="all"), in the same process on the same device."""
    rows = []
    env = None
    for path in scenes or shipped_scenes():
        scene = load_scene(path)
        opts = {}
        if resolution:
            opts["rsm_resolution"] = min(resolution, scene.render.get("rsm_resolution", 128))
        with Renderer(scene, effects="auto", **opts) as ra, Renderer(scene, effects="all", **opts) as rb:
            env = env or environment(ra)
            (ta, fa), (tb, fb) = interleaved([ra, rb], "vsgl", runs=runs)
            res = {"auto": (ta, fa), "all": (tb, fb)}
        (ta, fa), (tb, fb) = res["auto"], res["all"]
        diff = float(np.abs(fa.image - fb.image).max() / max(float(fb.image.max()), 1e-30))
        rows.append({"scene": scene.name, "auto_ms": ta["device"], "all_ms": tb["device"],
                     "saved_ms": tb["device"] - ta["device"], "speedup": tb["device"] / max(ta["device"], 1e-9),
                     "max_diff_rel_peak": diff, "skipped": list(fa.effects.skipped),
                     "stages_auto": {k: ta[k] for k in DEVICE_STAGES if k in ta},
                     "stages_all": {k: tb[k] for k in DEVICE_STAGES if k in tb}})
        if progress:
            progress(rows[-1])
    return {"environment": env, "runs": runs, "rsm_max": resolution, "rows": rows}


def effects_markdown(result: dict) -> str:
    env = result["environment"]
    d = env["device"]
    lines = ["# Effects: device time with kernels specialised to the scene", "",
             f"Device: {d['name']} ({d['platform_version']}), VW = {env['vector_width']}, {env['date']}. "
             f"Method `vsgl` at each scene's defaults"
             + (f" but RSMs of at most {result['rsm_max']}² (quick)" if result.get("rsm_max") else "")
             + f"; median of {result['runs']} warm renders; device time "
             "= the sum of the profiled OpenCL stages. `max diff` is the largest pixel difference between "
             "the two images over the peak.", "",
             "| scene | auto (ms) | all (ms) | saved (ms) | all / auto | max diff | skipped |",
             "| --- | ---: | ---: | ---: | ---: | ---: | --- |"]
    for r in result["rows"]:
        lines.append(f"| {r['scene']} | {r['auto_ms']:.1f} | {r['all_ms']:.1f} | {r['saved_ms']:.1f} | "
                     f"{r['speedup']:.2f} | {r['max_diff_rel_peak']:.1e} | {'; '.join(r['skipped']) or '-'} |")
    return "\n".join(lines) + "\n"


def write_results(stem: str, result: dict, markdown: str, figure=None):
    """bench/results/STEM.json and .md, and STEM.png of a matplotlib `figure` if given: replaced
    together once all are written (io.atomic_paths), so no file of an earlier run survives beside
    them."""
    from .io import atomic_paths

    os.makedirs(os.path.dirname(stem) or ".", exist_ok=True)
    paths = [stem + ".json", stem + ".md"] + ([stem + ".png"] if figure is not None else [])
    with atomic_paths(*paths) as tmps:
        with open(tmps[0], "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=1, default=float)
        with open(tmps[1], "w", encoding="utf-8") as fh:
            fh.write(markdown)
        if figure is not None:
            figure.savefig(tmps[2], format="png")


# --------------------------------------------------------------------------- accuracy vs time
def _config_rows(texels: int, quick: bool):
    """(label, family, method, options) of the accuracy sweep (EVALUATION.md)."""
    counts = (8, 64, 256) if quick else (2, 8, 32, 128, 256, 512, 2048, 4096)
    rows = [(f"vsgl fis N={n}", "vsgl fis", "vsgl", {"vsgl_sampling": "fis", "vsgl_count": n}) for n in counts]
    for mode in ("mip", "modified_fis"):
        rows.append((f"vsgl {mode} N=256", f"vsgl {mode}", "vsgl", {"vsgl_sampling": mode, "vsgl_count": 256}))
    rows.append(("vsgl two (2 per light)", "vsgl two", "vsgl", {"vsgl_sampling": "two"}))
    rows.append(("vsgl fis N=256 sg_cosine", "vsgl methods", "vsgl", {"vsgl_count": 256, "diffuse_method": "sg_cosine"}))
    rows.append(("vsgl fis N=256 asg", "vsgl methods", "vsgl", {"vsgl_count": 256, "glossy_method": "asg"}))
    rows.append(("vsgl fis N=256 vmf emission", "vsgl methods", "vsgl", {"vsgl_count": 256, "diffuse_emission": "vmf"}))
    rows.append(("vsgl fis N=256 sg_cosine+asg", "vsgl methods", "vsgl",
                 {"vsgl_count": 256, "diffuse_method": "sg_cosine", "glossy_method": "asg"}))
    vcounts = (64, 256) if quick else (64, 256, 1024, 4096)
    rows += [(f"vpl N={n}", "vpl", "vpl", {"vpl_count": n}) for n in vcounts if n < texels]
    rows.append((f"vpl all {texels}", "vpl", "vpl", {}))
    rows.append((f"vpl_visibility all {texels}", "vpl_visibility", "vpl_visibility", {}))
    return rows


def _pareto(points):
    """Indices of the points not dominated in (time, error): lower is better in both."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], float("inf")
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def mark_pareto(rows):
    """Mark the rows on the Pareto front of frame time (total, Embree included: visibility rays
    are part of vpl_visibility's cost) and relMSE; rows without a score are never on it."""
    ok = [i for i, r in enumerate(rows) if r["relmse"] is not None]
    front = {ok[i] for i in _pareto([(rows[i]["total_ms"], rows[i]["relmse"]) for i in ok])}
    for i, r in enumerate(rows):
        r["pareto"] = i in front


def regenerate(stem: str):
    """Rewrite STEM.md and STEM.png from STEM.json (after a change to the report's layout)."""
    with open(stem + ".json", encoding="utf-8") as fh:
        res = json.load(fh)
    mark_pareto(res["rows"])
    write_results(stem, res, accuracy_markdown(res), accuracy_figure(res))


def accuracy_bench(path: str, quick: bool = False, resolution: int | None = None, spp: int | None = None,
                   runs: int = 5, frames: int | None = None, log=print) -> dict:
    """The accuracy-versus-time table of one scene: every configuration timed (median of `runs`
    warm renders) and scored against the path-traced reference; with an animation block, the
    flicker index and spike rate of each method over `frames` frames."""
    import copy
    import json as _json

    from . import metrics

    with open(path, encoding="utf-8") as fh:
        raw = _json.load(fh)
    d = copy.deepcopy(raw)
    d.setdefault("name", os.path.splitext(os.path.basename(path))[0])   # as load_scene names a file
    res = resolution or (32 if quick else 64)
    d["camera"]["resolution"] = [res, res]
    scene = load_scene(d, base_dir=os.path.dirname(os.path.abspath(path)))
    spp = spp or (64 if quick else 1024)
    rsm = 32 if quick else scene.render.get("rsm_resolution", 128)
    texels = rsm * rsm * sum(6 if L.kind == "point" else 1 for L in scene.lights)
    out = {"scene": scene.name, "resolution": res, "reference_spp": spp, "rsm_resolution": rsm, "runs": runs}
    with Renderer(scene, rsm_resolution=rsm, reference_spp=spp) as r0:
        out["environment"] = environment(r0)
        log(f"{scene.name}: reference {res}x{res} at {spp} spp ...")
        ref_frame = r0.render("reference", progress=True)
    ref = ref_frame.aovs["indirect"].astype(np.float64)
    m = float(ref.mean())
    out["reference"] = {"ms": ref_frame.timings["reference"], "mean": m,
                        "stderr_rel": float(np.sqrt(np.mean(ref_frame.aovs["indirect_stderr"].astype(np.float64) ** 2)) / m)}
    renderers = {}

    def renderer(rsm_res, fast=False, flush=False):
        key = (rsm_res, fast, flush)
        if key not in renderers:
            renderers[key] = Renderer(scene, rsm_resolution=rsm_res, fast_math=fast, flush_subnormals=flush)
        return renderers[key]

    configs = _config_rows(texels, quick)
    for n in ((32, 64) if quick else (32, 64, 256)):
        if n != rsm:
            configs.append((f"vsgl fis N=256 rsm={n}", "vsgl rsm", "vsgl", {"vsgl_count": 256, "_rsm": n}))
    configs.append(("vsgl fis N=256 fast_math", "vsgl fast_math", "vsgl", {"vsgl_count": 256, "_fast": True}))
    configs.append(("vsgl fis N=256 flush_subnormals", "vsgl flush_subnormals", "vsgl",
                    {"vsgl_count": 256, "_flush": True}))
    rows = []
    try:
        for label, family, method, opts in configs:
            opts = dict(opts)
            rr = renderer(opts.pop("_rsm", rsm), opts.pop("_fast", False), opts.pop("_flush", False))
            n_runs = 1 if method == "vpl_visibility" else runs
            t, f = timed(rr, method, runs=n_runs, warmup=0 if method == "vpl_visibility" else 1, **opts)
            img = f.aovs["indirect"].astype(np.float64)
            bad = float(np.mean(~np.isfinite(img).all(axis=-1)))
            if bad:   # measured, not hidden: e.g. fast_math breaking expm1/erfc (VSGL_MATH.md §7 #21)
                score = {k: None for k in ("relmse", "rmse_rel", "energy", "spike_rate", "flip")}
            else:
                score = metrics.score(img, ref)
            score["nonfinite_pixels"] = bad
            if f.vsgls is not None and opts.get("vsgl_count", len(f.vsgls)) != len(f.vsgls):   # mip: whole levels
                label = label.replace(f"N={opts['vsgl_count']}", f"N={len(f.vsgls)} (of {opts['vsgl_count']} asked)")
            row = {"label": label, "family": family, "method": method, "options": opts,
                   "device_ms": t["device"], "total_ms": t["total"], "runs": n_runs,
                   "stages": {k: v for k, v in t.items() if k not in ("device", "total")}, **score}
            rows.append(row)
            log(f"  {label:32s} device {t['device']:9.2f} ms  " + (f"relmse {score['relmse']:.4f}  energy "
                f"{score['energy']:.3f}" if not bad else f"{bad:.1%} of pixels NaN or Inf"))
        mark_pareto(rows)
        out["rows"] = rows
        if scene.animation is not None:
            out["flicker"] = _flicker(scene, renderer(rsm), spp, frames or (3 if quick else 8), quick, log)
    finally:
        for rr in renderers.values():
            rr.close()
    return out


def _flicker(scene, r, spp, frames, quick, log):
    """EVALUATION.md temporal stability: frames t of the animation, each method vs the reference."""
    from . import metrics

    frames = min(frames, scene.animation.frames)
    idx = np.linspace(0, scene.animation.frames - 1, frames).round().astype(int)
    spp_f = max(16, spp // 4)
    log(f"  flicker: {frames} frames, two references at {spp_f} spp ...")

    references = lambda k: _fixed_noise_references(r, idx, spp_f, k)
    refs = references(1)
    # a perfect method's flicker index against refs is the reference's own noise: a second sequence
    # of other random numbers against refs measures it times sqrt(2) (independent, equal noise)
    floor = metrics.flicker_index(references(2), refs) / math.sqrt(2)
    cfg = [("vsgl fis N=32", "vsgl", {"vsgl_count": 32}), ("vsgl fis N=256", "vsgl", {"vsgl_count": 256}),
           ("vsgl modified_fis N=256", "vsgl", {"vsgl_count": 256, "vsgl_sampling": "modified_fis"}),
           ("vsgl two", "vsgl", {"vsgl_sampling": "two"}), ("vpl N=256", "vpl", {"vpl_count": 256}),
           ("vpl N=1024", "vpl", {"vpl_count": 1024}), ("vpl all", "vpl", {})]
    if not quick:
        cfg.insert(2, ("vsgl fis N=1024", "vsgl", {"vsgl_count": 1024}))
    rows = []
    for label, method, opts in cfg:
        imgs = [r.render(method, frame=int(i), **opts).aovs["indirect"].astype(np.float64) for i in idx]
        imgs = [np.nan_to_num(x, nan=0.0, posinf=0.0) if not np.isfinite(x).all() else x for x in imgs]
        rows.append({"label": label, "flicker_index": metrics.flicker_index(imgs, refs),
                     "spike_rate": float(np.mean([metrics.spike_rate(a, b) for a, b in zip(imgs, refs)])),
                     "relmse": float(np.mean([metrics.relmse(a, b) for a, b in zip(imgs, refs)]))})
        log(f"    {label:28s} flicker {rows[-1]['flicker_index']:.4f}  spikes {rows[-1]['spike_rate']:.4f}")
    ref_flicker = metrics.flicker_index(refs, [np.zeros_like(x) + x.mean() for x in refs])
    return {"frames": [int(i) for i in idx], "reference_spp": spp_f, "rows": rows,
            "reference_change": ref_flicker, "noise_floor": floor}



def _fixed_noise_references(r, frames, spp, seed):
    """The references of `frames` (float64 (H, W, 3) indirect light each), every frame drawn with
    the same random numbers (reference key (seed, 0); the Renderer keys frame i with (seed, i)), so
    their noise changes little from frame to frame: with other numbers per frame it was ~73% of the
    best row's flicker index on cornell_glossy."""
    from . import raycast, reference

    out = []
    for i in frames:
        sc = r.scene.animated(int(i))
        res = reference.render_reference(r, sc, raycast.render_gbuffer(sc, r.tracer), spp, seed=seed, frame=0,
                                         strategy=r.options["reference_strategy"],
                                         light_paths=r.options["reference_light_paths"])
        out.append(res["indirect_diffuse"].astype(np.float64) + res["indirect_glossy"])
    return out


def _single_runs(res: dict) -> str:
    """The header's note on rows timed otherwise than the others (vpl_visibility: one render of
    seconds, not warmed), from the rows' own `runs`; older results without it say nothing."""
    odd = [r["label"] for r in res["rows"] if r.get("runs", res["runs"]) != res["runs"]]
    return f" (one render, not warmed: {', '.join(odd)})" if odd else ""


def accuracy_markdown(res: dict) -> str:
    env, d = res["environment"], res["environment"]["device"]
    ref = res["reference"]
    lines = [f"# Accuracy versus time: {res['scene']}", "",
             f"Device: {d['name']} ({d['platform_version']}; driver {d['driver_version']}), VW = {env['vector_width']}, "
             f"{env['date']}. Image {res['resolution']}², RSM {res['rsm_resolution']}² per face. Reference: one-bounce "
             f"path tracing at {res['reference_spp']} spp ({ref['ms'] / 1e3:.1f} s), RMS standard error "
             f"{ref['stderr_rel']:.3%} of the mean. Indirect light only; metrics as defined in EVALUATION.md. Times: "
             f"median of {res['runs']} warm renders{_single_runs(res)}; `device` = the profiled OpenCL stages, `total` "
             "includes Embree (RSM, G-buffer, shadow and visibility rays). ★ = on the Pareto front of total time and "
             "relMSE.", "",
             "| configuration | device ms | total ms | relMSE | rmse_rel | energy | spike rate | FLIP |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in res["rows"]:
        star = " ★" if r["pareto"] else ""
        if r["relmse"] is None:
            lines.append(f"| {r['label']} | {r['device_ms']:.2f} | {r['total_ms']:.1f} | "
                         f"{r['nonfinite_pixels']:.1%} of pixels NaN/Inf | | | | |")
            continue
        lines.append(f"| {r['label']}{star} | {r['device_ms']:.2f} | {r['total_ms']:.1f} | {r['relmse']:.4f} | "
                     f"{r['rmse_rel']:.3f} | {r['energy']:.3f} | {r['spike_rate']:.4f} | {r['flip']:.3f} |")
    fl = res.get("flicker")
    if fl:
        lines += ["", f"## Flicker ({len(fl['frames'])} frames of the animation, reference at {fl['reference_spp']} spp)", "",
                  "Flicker index: mean over frames of mean(|ΔI − ΔR|)/m (0 when a method changes exactly as the truth "
                  "does; the reference's own noise adds to every row"
                  + (f": a perfect method would score {fl['noise_floor']:.4f}, measured with a second reference "
                     "sequence" if fl.get("noise_floor") is not None else "") +
                  "). Spike rate and relMSE: averages over the frames.", "",
                  "| method | flicker index | spike rate | relMSE |", "| --- | ---: | ---: | ---: |"]
        for r in fl["rows"]:
            lines.append(f"| {r['label']} | {r['flicker_index']:.4f} | {r['spike_rate']:.4f} | {r['relmse']:.4f} |")
    return "\n".join(lines) + "\n"


def require_matplotlib():
    """RuntimeError saying how to install it unless matplotlib imports (before long work)."""
    try:
        import matplotlib
    except ImportError as e:
        raise RuntimeError("the accuracy plot needs matplotlib: pip install 'vsgl-cl[bench]'") from e
    matplotlib.use("Agg")


def accuracy_figure(res: dict):
    """Error against device time, log-log, one curve per method family, the Pareto front marked
    (a matplotlib figure: write_results saves it beside the table)."""
    require_matplotlib()
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.8), dpi=110)
    fams = {}
    for r in res["rows"]:
        if r["relmse"] is not None:
            fams.setdefault(r["family"], []).append(r)
    for fam, rows in fams.items():
        rows = sorted(rows, key=lambda r: r["total_ms"])
        x = [r["total_ms"] for r in rows]
        y = [max(r["relmse"], 1e-6) for r in rows]
        ax.plot(x, y, "o-" if len(rows) > 1 else "o", label=fam, alpha=0.85)
    front = sorted((r for r in res["rows"] if r["pareto"]), key=lambda r: r["total_ms"])
    ax.plot([r["total_ms"] for r in front], [max(r["relmse"], 1e-6) for r in front], "k--", lw=1,
            label="Pareto front")
    ax.scatter([r["total_ms"] for r in front], [max(r["relmse"], 1e-6) for r in front], s=90,
               facecolors="none", edgecolors="k")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("time per frame (ms; OpenCL stages + Embree)")
    ax.set_ylabel("relMSE of indirect light vs reference")
    d = res["environment"]["device"]
    ax.set_title(f"{res['scene']}: {d['name'][:40]}, {res['environment']['date']}", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    plt.close(fig)   # out of pyplot's registry; savefig still works
    return fig
