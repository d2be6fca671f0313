"""Renderer: owns the state that persists between frames (device runtime, compiled programs,
device buffers, the Embree scene) and runs the pipeline stages in one direction."""
from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np

from . import direct, generate, pyramid, raycast, shading, vpl
from .device import Runtime, describe
from .effects import analyze
from .frame import Frame
from .scene import DEFAULT_OPTIONS, METHODS, Scene, load_scene, validate_options

IMPLEMENTED_METHODS = ("direct", "vsgl", "vpl", "vpl_visibility", "reference")
RENDERER_OPTIONS = ("fast_math", "flush_subnormals", "effects")   # fixed when the Renderer is made


class Renderer:
    """Render a scene repeatedly on one OpenCL device.

    Options (each may also come from the scene's `render` block; see SCENE_FORMAT.md):
    method, rsm_resolution, vsgl_count, vsgl_sampling, diffuse_method, glossy_method,
    diffuse_emission, vpl_count,
    vpl_footprint, reference_spp, reference_strategy, reference_light_paths, seed, fast_math,
    flush_subnormals, effects. Invalid options raise ValueError naming the option."""

    def __init__(self, scene, device=None, **options):
        self.scene: Scene = load_scene(scene)
        opts = validate_options(options, "", error=ValueError)
        self.options = {**DEFAULT_OPTIONS, **self.scene.render, **opts}
        self.runtime = Runtime(device, fast_math=self.options["fast_math"],
                               flush_subnormals=self.options["flush_subnormals"])
        self.options["flush_subnormals"] = self.runtime.flush_subnormals   # as resolved (env)
        self.tracer = raycast.Tracer(self.scene)
        # The RSMs are traced on a second thread while the G-buffer and shadow rays are (both are
        # Embree and numpy, which release the GIL; no device work), each on the tracer's pool:
        # cornell_glossy, RSM at the image size, 40 interleaved runs on the 2-core machine, the
        # three stages one after the other against together: 6.5 -> 6.0-6.3 ms at 128^2 (once
        # 8.66 -> 5.85, when each stage traced on one thread), 25-27 -> 20-22 ms at 256^2.
        self._rsm_pool = ThreadPoolExecutor(1) if self.tracer.threads > 1 else None
        self.effects = analyze(self.scene, self.options["effects"])
        self._materials = self.runtime.buffer(direct.pack_materials(self.scene))

    @property
    def device(self) -> dict:
        return describe(self.runtime.device)

    def render(self, method: str | None = None, frame: int | None = None, progress: bool = False,
               **overrides) -> Frame:
        """Render one frame by `method` (None: the Renderer's option, i.e. the scene's render.method,
        else "vsgl"; "direct" renders direct light alone). `frame` selects an animation frame (the
        scene's `animation` block); `progress` shows a progress bar on long work (the path-traced
        reference). `overrides` are per-frame options; RENDERER_OPTIONS other than the Renderer's
        raise ValueError."""
        opts = dict(self.options)
        over = validate_options(overrides, "", error=ValueError)
        for k in RENDERER_OPTIONS:   # they chose the compiled programs and the effects: a frame cannot change them
            if k in over and over[k] != self.options[k]:
                raise ValueError(f"{k}: set it on the Renderer (Renderer(scene, {k}={over[k]!r})), not per frame")
        opts.update(over)
        if method is not None:
            opts.update(validate_options({"method": method}, "", error=ValueError))
        method = opts["method"]
        if method not in IMPLEMENTED_METHODS:
            raise ValueError(f"method: {method!r} is not implemented yet (available: {', '.join(IMPLEMENTED_METHODS)})")
        scene = self.scene if frame is None else self.scene.animated(frame)
        rt, timings = self.runtime, {}
        t0 = time.perf_counter()
        # RSMs (indirect methods only) on the second thread, beside the G-buffer and shadow rays;
        # timings["embree_rsm"] is its own wall time, overlapping embree_gbuffer and embree_shadow
        rsm_job = None
        if self._rsm_pool is not None and method in ("vsgl", "vpl", "vpl_visibility") and self.effects.indirect:
            rsm_job = self._rsm_pool.submit(self._trace_rsms, scene, opts["rsm_resolution"])
        try:
            return self._render(scene, method, opts, frame, progress, rt, timings, t0, rsm_job)
        finally:
            if rsm_job is not None:   # never leave a trace running past the frame (e.g. on an error)
                rsm_job.cancel() or rsm_job.exception()

    def _trace_rsms(self, scene, resolution):
        """raycast.render_rsms and its wall time (ms)."""
        t = time.perf_counter()
        rsms = raycast.render_rsms(scene, resolution, self.tracer)
        return rsms, (time.perf_counter() - t) * 1e3

    def _render(self, scene, method, opts, frame, progress, rt, timings, t0, rsm_job) -> Frame:
        gbuf = raycast.render_gbuffer(scene, self.tracer)
        timings["embree_gbuffer"] = (time.perf_counter() - t0) * 1e3
        t1 = time.perf_counter()
        vis = raycast.light_visibility(scene, self.tracer, gbuf)
        timings["embree_shadow"] = (time.perf_counter() - t1) * 1e3
        h, w = gbuf.material.shape
        gb = self._upload_gbuffer(gbuf)
        lights = rt.buffer(direct.pack_lights(scene, self.tracer.origin))
        glossy = {"HAVE_GLOSSY_RECEIVERS": int(self.effects.glossy_receivers)}
        out = direct.render_direct(rt, gb, lights, self._materials, len(scene.lights), vis, glossy)
        ran, skipped, vsgls = ["embree_gbuffer", "embree_shadow", "direct"], [], None
        ind = None
        ref_err = None
        if method == "direct":
            skipped.append("indirect: method 'direct' renders direct light only")
        elif method == "reference":
            from . import reference

            t2 = time.perf_counter()
            res = reference.render_reference(self, scene, gbuf, opts["reference_spp"], seed=opts["seed"], frame=frame or 0,
                                             progress=progress, strategy=opts["reference_strategy"],
                                             light_paths=opts["reference_light_paths"])
            timings["reference"] = (time.perf_counter() - t2) * 1e3
            ran.append("reference")
            ref_err = res["indirect_stderr"]
        elif not self.effects.indirect:
            pass   # the reason is already in effects.skipped
        else:
            rsms, timings["embree_rsm"] = rsm_job.result() if rsm_job else self._trace_rsms(scene, opts["rsm_resolution"])
            vpls = pyramid.upload_vpls(rt, scene, rsms, footprint=opts["vpl_footprint"] or method == "vsgl")
            ran.append("embree_rsm")
            if method == "vsgl":
                lobes = tuple(k for k in ("diffuse", "specular") if getattr(self.effects, f"{k}_lobes"))
                pyr = pyramid.build_pyramid(rt, vpls, lobes)
                parts = int(self.effects.diffuse_lobes) | (2 * int(self.effects.specular_lobes))
                buf, k = generate.generate(rt, pyr, vpls, opts["vsgl_sampling"], opts["vsgl_count"], parts)
                ind = shading.shade(rt, gb, self._materials, buf, k, shading.shading_defines(opts, self.effects))
                vsgls = generate.read_vsgls(rt, buf, k, self.tracer.origin)
                ran += ["mip_moments", "mip_reduce", "vsgl_generate", "sg_shading"]
            elif method == "vpl":
                if opts["vpl_count"] is not None:
                    rng = np.random.default_rng([opts["seed"], 0 if frame is None else frame])
                    vpls = vpl.importance_subset(rt, vpls, opts["vpl_count"], rng)
                ind = vpl.gather(rt, gb, self._materials, vpls, defines=self.effects.defines())
                ran.append("vpl_gather")
            else:
                t3 = time.perf_counter()
                pts = np.concatenate([r.position.reshape(-1, 3) for r in rsms]).astype(np.float64) + self.tracer.origin
                nrm, tl = (np.concatenate([getattr(r, k).reshape(-1, 3) for r in rsms]).astype(np.float64)
                           for k in ("normal", "to_light"))
                lit = np.concatenate([(r.flux_diffuse + r.flux_specular).reshape(-1, 3).sum(1) > 0 for r in rsms])
                ind = vpl.gather(rt, gb, self._materials, vpls, (self.tracer, gbuf, pts, nrm, tl, lit),
                                 defines=self.effects.defines())
                timings["embree_vpl_visibility"] = (time.perf_counter() - t3) * 1e3
                ran += ["embree_vpl_visibility", "vpl_gather"]
        read = lambda b: rt.unsoa(rt.read(b, (3 * gb["npad"],)), h * w).reshape(h, w, 3)
        img_direct = read(out)
        zero = np.zeros_like(img_direct)
        ind_d = read(ind[0]) if ind is not None else zero
        ind_s = read(ind[1]) if ind is not None and ind[1] is not None else zero
        if ref_err is not None:
            ind_d, ind_s = res["indirect_diffuse"], res["indirect_glossy"]
        timings.update(rt.collect_timings())
        timings["total"] = (time.perf_counter() - t0) * 1e3
        indirect = _add_saturating(ind_d, ind_s)
        aovs = {"direct": img_direct, "indirect": indirect, "indirect_diffuse": ind_d, "indirect_glossy": ind_s}
        if ref_err is not None:
            aovs["indirect_stderr"] = ref_err
        eff = _with_run(self.effects, ran, skipped)
        return Frame(image=_add_saturating(img_direct, indirect), aovs=aovs, timings=timings, effects=eff, method=method,
                     options=opts, device=self.device, vsgls=vsgls)

    def _upload_gbuffer(self, gbuf) -> dict:
        """G-buffer as SoA planes padded to whole VW-wide work-items (padding: material -1)."""
        rt = self.runtime
        n = int(gbuf.material.size)
        npad = rt.padded(n)
        mat = np.full(npad, -1, np.int32)
        mat[:n] = gbuf.material.reshape(-1)
        up = lambda a: rt.buffer(rt.soa(a.reshape(n, 3), npad))
        return {"npix": n, "npad": npad, "position": up(gbuf.position), "normal": up(gbuf.normal),
                "view": up(gbuf.view_dir), "material": rt.buffer(mat)}

    def close(self):
        if self._rsm_pool is not None:
            self._rsm_pool.shutdown()
            self._rsm_pool = None
        self.tracer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _with_run(effects, ran, skipped):
    return replace(effects, ran=tuple(ran), skipped=tuple(effects.skipped) + tuple(skipped))


_FLT_MAX = float(np.finfo(np.float32).max)


def _add_saturating(a, b):
    """a + b of non-negative float32 images, saturating at FLT_MAX as the kernels' outputs do (two
    saturated AOVs summed to +inf)."""
    with np.errstate(over="ignore"):
        s = a + b
    return np.minimum(s, _FLT_MAX, out=s)


def render(scene, method: str | None = None, device=None, **options) -> Frame:
    """One-shot convenience: Renderer(scene, device, **options).render(method). method None: the
    scene's render.method, else "vsgl"."""
    with Renderer(scene, device=device, **options) as r:
        return r.render(method)


__all__ = ["Renderer", "render", "METHODS", "IMPLEMENTED_METHODS"]
