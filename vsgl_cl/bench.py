"""Benchmarks driven by `vsgl-cl bench` (EVALUATION.md): one harness, warm-up, >= 5 timed runs,
medians, the device named, results as JSON plus a human-readable Markdown table. Ratios are taken
within one run, on one device."""
from __future__ import annotations

import datetime
import glob
import json
import os
import platform
import statistics

import numpy as np

from .device import describe
from .renderer import Renderer
from .scene import load_scene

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


def shipped_scenes() -> list[str]:
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    return sorted(glob.glob(os.path.join(here, "scenes", "*.json")))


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
    return {"environment": env, "runs": runs, "rows": rows}


def effects_markdown(result: dict) -> str:
    env = result["environment"]
    d = env["device"]
    lines = ["# Effects: device time with kernels specialised to the scene", "",
             f"Device: {d['name']} ({d['platform_version']}), VW = {env['vector_width']}, {env['date']}. "
             f"Method `vsgl` at each scene's defaults; median of {result['runs']} warm renders; device time "
             "= the sum of the profiled OpenCL stages. `max diff` is the largest pixel difference between "
             "the two images over the peak.", "",
             "| scene | auto (ms) | all (ms) | saved (ms) | all / auto | max diff | skipped |",
             "| --- | ---: | ---: | ---: | ---: | ---: | --- |"]
    for r in result["rows"]:
        lines.append(f"| {r['scene']} | {r['auto_ms']:.1f} | {r['all_ms']:.1f} | {r['saved_ms']:.1f} | "
                     f"{r['speedup']:.2f} | {r['max_diff_rel_peak']:.1e} | {'; '.join(r['skipped']) or '-'} |")
    return "\n".join(lines) + "\n"


def write_results(stem: str, result: dict, markdown: str):
    """bench/results/STEM.json and .md (atomically)."""
    from .io import atomic_path

    os.makedirs(os.path.dirname(stem) or ".", exist_ok=True)
    with atomic_path(stem + ".json") as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=1, default=float)
    with atomic_path(stem + ".md") as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(markdown)
