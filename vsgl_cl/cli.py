"""Command line: `vsgl-cl render`, `vsgl-cl devices`.

Bad input exits 2 with one line `error: ...` on stderr and writes no file."""
from __future__ import annotations

import argparse
import os
import re
import sys
import warnings

from .scene import (DIFFUSE_EMISSIONS, DIFFUSE_METHODS, GLOSSY_METHODS, REFERENCE_STRATEGIES, RESOLUTION_MAX,
                    SAMPLING_MODES, SceneError, validate_options)

# render option -> the command-line flag that sets it (so errors name what the user typed)
_FLAGS = {"rsm_resolution": "--rsm", "vsgl_count": "--vsgls", "vsgl_sampling": "--sampling",
          "diffuse_method": "--diffuse", "glossy_method": "--glossy", "diffuse_emission": "--emission",
          "reference_spp": "--spp", "reference_strategy": "--reference-strategy",
          "seed": "--seed", "fast_math": "--fast-math", "flush_subnormals": "--flush-subnormals",
          "effects": "--effects"}


def _results_dir(quick: bool) -> str:
    """The bench commands' default output folder; --quick's is another, so smoke tests leave the
    committed full tables alone."""
    return os.path.join("bench", "results", *(("quick",) if quick else ()))


class _Parser(argparse.ArgumentParser):
    def error(self, message):   # one line, no usage dump, exit 2
        raise _UsageError(message)


class _UsageError(Exception):
    pass


def _resolution(v):
    """'N' (square) or 'WxH', each 1..RESOLUTION_MAX as in SCENE_FORMAT.md's camera.resolution."""
    parts = str(v).lower().split("x")
    try:
        w, h = (int(parts[0]), int(parts[0])) if len(parts) == 1 else (int(parts[0]), int(parts[1]))
        if len(parts) > 2:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be N or WxH, got {v!r}") from None
    if not (1 <= w <= RESOLUTION_MAX and 1 <= h <= RESOLUTION_MAX):
        raise argparse.ArgumentTypeError(f"width and height must be 1..{RESOLUTION_MAX}, got {v!r}")
    return w, h


def _positive(v):
    try:
        n = int(v)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {v!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {v!r}")
    return n


def _side(v):
    """An image side: 1..RESOLUTION_MAX, as camera.resolution."""
    n = _positive(v)
    if n > RESOLUTION_MAX:
        raise argparse.ArgumentTypeError(f"must be 1..{RESOLUTION_MAX}, got {v!r}")
    return n


def build_parser() -> argparse.ArgumentParser:
    from .renderer import IMPLEMENTED_METHODS

    p = _Parser(prog="vsgl-cl", description="Virtual Spherical Gaussian Lights on OpenCL.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    r = sub.add_parser("render", help="render a scene to EXR (and a PNG preview)",
                       description="Render a scene file. The EXR holds the image as R,G,B and one "
                                   "layer per AOV (direct.R, indirect.R, ...).")
    r.add_argument("scene", help="scene JSON file, or a shipped scene's name (e.g. cornell_glossy)")
    r.add_argument("-o", "--output", default=None, help="output .exr or .png (default: SCENE_NAME.exr)")
    r.add_argument("--method", choices=IMPLEMENTED_METHODS, default=None,
                   help="rendering method (default: the scene's render.method, else vsgl)")
    r.add_argument("--device", default=None, help="OpenCL device: 'P:D' from `vsgl-cl devices`, 'cpu', 'gpu' "
                                                  "or a name substring (default: PYOPENCL_CTX, else the fastest CPU)")
    r.add_argument("--png", action="store_true", help="also write a tone-mapped PNG preview beside the EXR")
    r.add_argument("--resolution", type=_resolution, default=None, metavar="N|WxH",
                   help="image size, overriding the scene camera's (e.g. 64 for a quick preview)")
    r.add_argument("--vsgls", type=_positive, default=None,
                   help="VSGL count (vsgl_count; --sampling mip takes the finest whole pyramid level with at most "
                        "N texels over all RSM faces, two takes 2 per light)")
    r.add_argument("--rsm", type=_positive, default=None, help="RSM resolution per face (power of two)")
    r.add_argument("--sampling", choices=SAMPLING_MODES, default=None, help="VSGL sampling mode")
    r.add_argument("--diffuse", choices=DIFFUSE_METHODS, default=None, help="SG diffuse method")
    r.add_argument("--glossy", choices=GLOSSY_METHODS, default=None, help="SG glossy method")
    r.add_argument("--emission", choices=DIFFUSE_EMISSIONS, default=None,
                   help="diffuse VSGL lobe: clipped at its reflectors' horizon (default) or the paper's vMF fit")
    r.add_argument("--spp", type=_positive, default=None, help="reference samples per pixel")
    r.add_argument("--reference-strategy", choices=REFERENCE_STRATEGIES, default=None,
                   help="the reference's estimator: camera + lit points + light tracing by MIS (default), or "
                        "the camera strategy alone, or light tracing for near-mirror lobes with the camera strategy")
    r.add_argument("--seed", type=int, default=None, help="random seed")
    r.add_argument("--fast-math", action=argparse.BooleanOptionalAction, default=None,
                   help="build with -cl-fast-relaxed-math (--no-fast-math: without, whatever the scene says)")
    r.add_argument("--flush-subnormals", action=argparse.BooleanOptionalAction, default=None,
                   help="build with -cl-denorms-are-zero: ~1.2x faster shading on x86 CPUs, values below "
                        "FLT_MIN flushed to zero (no gradual underflow)")
    r.add_argument("--effects", choices=("auto", "all"), default=None, help="specialise kernels to the scene (auto) or not")
    r.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    sub.add_parser("devices", help="list OpenCL devices", description="List OpenCL devices and their specs.")
    b = sub.add_parser("bench", help="benchmarks (see EVALUATION.md)", description="Run a benchmark and write "
                       "its table (Markdown) and data (JSON).")
    bsub = b.add_subparsers(dest="bench", metavar="BENCH", parser_class=_Parser)
    bsub.required = True
    e = bsub.add_parser("effects", help="device time saved by specialising kernels to each scene",
                        description="Time method vsgl with effects=auto and effects=all on every shipped scene.")
    e.add_argument("scenes", nargs="*", help="scene files or shipped scenes' names (default: every shipped scene)")
    e.add_argument("--quick", action="store_true", help="RSM 32 and 3 runs (seconds, for a smoke test)")
    e.add_argument("--out", default=None, help="output stem for .md and .json, its folder created if missing "
                   "(default: bench/results/effects, "
                   "--quick: bench/results/quick/effects, so a smoke test leaves the committed table alone)")
    e.add_argument("--device", default=None, help="OpenCL device spec (see `vsgl-cl devices`)")
    acc = bsub.add_parser("accuracy", help="accuracy versus time against the path-traced reference",
                          description="Sweep VSGL count, sampling, RSM resolution, SG methods, fast_math, flush_subnormals and the "
                                      "VPL baselines; time each and score it against the reference; with an "
                                      "animation block, also flicker. Writes OUT/SCENE.md, .json and .png.")
    acc.add_argument("scene", help="scene JSON file, or a shipped scene's name")
    acc.add_argument("--quick", action="store_true", help="32^2 image, RSM 32, 64 spp, fewer configurations")
    acc.add_argument("--res", type=_side, default=None, help="image resolution (default 64, quick 32)")
    acc.add_argument("--spp", type=_positive, default=None, help="reference samples per pixel (default 1024)")
    acc.add_argument("--frames", type=_positive, default=None, help="animation frames for flicker (default 8)")
    acc.add_argument("--out", default=None, help="output folder, created if missing (default bench/results, "
                     "--quick: bench/results/quick)")
    acc.add_argument("--device", default=None, help="OpenCL device spec (see `vsgl-cl devices`)")
    kb = bsub.add_parser("kernels", help="throughput of every device stage and the performance ratios",
                         description="Measure mip reduction, VSGL generation, VSGL shading, VPL gather, direct "
                                     "light and Embree on one device, the ratios of EVALUATION.md "
                                     "(\"Performance\"), scaling fits and every built-in the hot loops call. "
                                     "Prints the table; --json also writes the data.")
    kb.add_argument("--quick", action="store_true", help="64^2 pixels, RSM 64, 128 VSGLs, short launches "
                    "(under 2 minutes)")
    kb.add_argument("--json", default=None, metavar="OUT", help="also write the results as JSON to OUT")
    kb.add_argument("--pixels", type=int, default=None, metavar="N", help="camera pixels per side (default 128, "
                    "--quick 64); a GPU needs about 1024 to fill its cores")
    kb.add_argument("--device", default=None, help="OpenCL device spec (see `vsgl-cl devices`)")
    cmp_ = bsub.add_parser("compare", help="several `bench kernels --json` results side by side",
                           description="One table of the ratios and stage throughputs of several `vsgl-cl bench "
                                       "kernels --json` files (devices, OpenCL implementations), the first column "
                                       "the baseline of the 'x first' rows. Prints it; -o also writes it.")
    cmp_.add_argument("files", nargs="+", metavar="JSON", help="`vsgl-cl bench kernels --json` outputs")
    cmp_.add_argument("-o", "--output", default=None, metavar="OUT", help="also write the table (Markdown) to OUT")
    return p


def _check_flags(opts: dict):
    """validate_options on options from flags, before a device is opened, naming the flag."""
    for k, v in opts.items():
        try:
            validate_options({k: v}, "", error=ValueError)
        except ValueError as e:
            raise ValueError(f"{_FLAGS[k]}: {str(e).split(': ', 1)[-1]}") from None


def file_stem(name: str) -> str:
    """A scene name as a file name in the output folder: characters other than letters, digits,
    '.', '_' and '-' become '_' and leading dots go, so a name like '../x' or '/tmp/x' cannot
    send the default output elsewhere or hide it."""
    return re.sub(r"[^\w.-]", "_", name, flags=re.ASCII).lstrip(".") or "scene"


def _render(a) -> int:
    from .io import check_writable
    from .renderer import Renderer
    from .scene import load_scene

    scene = load_scene(a.scene)   # a file, or a shipped scene's name
    if a.resolution is not None:
        scene = scene.with_resolution(*a.resolution)
    out = a.output or f"{file_stem(scene.name)}.exr"
    ext = os.path.splitext(out)[1].lower()
    if ext not in (".exr", ".png"):
        raise ValueError(f"--output: must end in .exr or .png, got {out!r}")
    check_writable(out, "--output" if a.output else "name (the default output file's)")
    if a.png and ext == ".exr":   # the preview too, before the render
        check_writable(os.path.splitext(out)[0] + ".png", "--png")
    opts = {"rsm_resolution": a.rsm, "vsgl_count": a.vsgls, "vsgl_sampling": a.sampling,
            "diffuse_method": a.diffuse, "glossy_method": a.glossy, "diffuse_emission": a.emission,
            "reference_spp": a.spp,
            "reference_strategy": a.reference_strategy,
            "seed": a.seed, "fast_math": a.fast_math, "flush_subnormals": a.flush_subnormals, "effects": a.effects}
    opts = {k: v for k, v in opts.items() if v is not None}
    _check_flags(opts)
    with Renderer(scene, device=a.device, **opts) as r:
        frame = r.render(a.method, progress=not a.quiet)
    frame.save(out, png=a.png)
    if not a.quiet:
        dev = frame.device
        print(f"{scene.name}: {frame.method} on {dev['name']} ({dev['platform_version']})")
        print(frame.effects.summary())
        if frame.vsgls is not None:
            print(f"VSGLs: {len(frame.vsgls)} ({frame.options['vsgl_sampling']})")
        print("timings (ms): " + ", ".join(f"{k} {v:.2f}" for k, v in frame.timings.items()))
        print(f"wrote {out}" + (f" and {os.path.splitext(out)[0]}.png" if a.png and ext == ".exr" else ""))
    return 0


def _devices(a) -> int:
    from .device import DeviceError, choose_device, devices, optional_icds

    rows = devices()
    try:
        default = choose_device()
    except DeviceError as e:   # e.g. a stale PYOPENCL_CTX: still list what there is
        default, why = None, str(e).strip().splitlines()[0]
    for spec, plat, name, ver in rows:
        # by identity, not by name: two identical GPUs (or two PoCLs) must not both be marked
        mark = "*" if default is not None and choose_device(spec) == default else " "
        print(f"{mark} {spec:6s} {name}  [{plat}, {ver}]")
    if default is None:
        print(f"no default device: {why}")
    named = os.environ.get("OCL_ICD_FILENAMES", "").split(":")
    for what, lib, env in optional_icds():
        if lib not in named:
            exports = " ".join(f"{k}={v}" for k, v in {"OCL_ICD_FILENAMES": lib, **env}.items())
            print(f"also installed, not listed: {what}; to list it: export {exports}")
    print("* = default (set PYOPENCL_CTX or pass --device SPEC to choose another)")
    return 0


def _bench(a) -> int:
    """The bench commands; --device is PYOPENCL_CTX for their Renderers, restored afterwards."""
    old = os.environ.get("PYOPENCL_CTX")
    if getattr(a, "device", None):
        os.environ["PYOPENCL_CTX"] = a.device
    try:
        return _bench_run(a)
    finally:
        if old is None:
            os.environ.pop("PYOPENCL_CTX", None)
        else:
            os.environ["PYOPENCL_CTX"] = old


def _bench_run(a) -> int:
    from . import bench

    if a.bench == "compare":   # no device: reads JSON files only
        from . import bench_compare
        from .io import atomic_path, check_writable

        if a.output:
            check_writable(a.output, "-o")   # before reading anything
        md = bench_compare.compare_table([bench_compare.load(f) for f in a.files], a.files)
        print(md, end="")
        if a.output:
            with atomic_path(a.output) as tmp:
                with open(tmp, "w", encoding="utf-8") as fh:
                    fh.write(md)
            print(f"wrote {a.output}", file=sys.stderr)
    elif a.bench == "effects":
        from .io import check_writable
        from .scene import load_scene

        # bad input fails here, before any work: every scene, and the output stem's files
        scenes = [load_scene(s) for s in a.scenes or bench.shipped_scenes()]
        out = a.out or os.path.join(_results_dir(a.quick), "effects")
        for p in (out + ".json", out + ".md"):   # missing folders are made when the results are written
            check_writable(p, "--out", create_folders=True)
        res = bench.effects_bench(scenes, resolution=32 if a.quick else None, runs=3 if a.quick else 5,
                                  progress=lambda r: print(f"  {r['scene']}: auto {r['auto_ms']:.1f} ms, "
                                                           f"all {r['all_ms']:.1f} ms", flush=True))
        md = bench.effects_markdown(res)
        bench.write_results(out, res, md)
        print(md)
        print(f"wrote {out}.md and {out}.json")
    elif a.bench == "accuracy":
        from .io import check_writable
        from .scene import load_scene, scene_path

        path = scene_path(a.scene)
        scene = load_scene(path)   # bad input fails here, before any work
        _check_flags({"reference_spp": a.spp} if a.spp is not None else {})
        stem = os.path.join(a.out or _results_dir(a.quick), file_stem(scene.name))
        for ext in (".json", ".md", ".png"):   # the scene's name makes the file names
            check_writable(stem + ext, "--out" if a.out else "name (the output files')", create_folders=True)
        try:   # the plot is written last: fail before the sweep, in one line
            bench.require_matplotlib()
        except RuntimeError as e:
            raise ValueError(str(e)) from None
        res = bench.accuracy_bench(path, quick=a.quick, resolution=a.res, spp=a.spp, frames=a.frames)
        md = bench.accuracy_markdown(res)
        bench.write_results(stem, res, md, bench.accuracy_figure(res))
        print(md)
        print(f"wrote {stem}.md, {stem}.json and {stem}.png")
    elif a.bench == "kernels":
        from . import kernel_bench

        if a.json:
            kernel_bench.check_json_path(a.json)   # before minutes of work
        res = kernel_bench.run(quick=a.quick, device=a.device, pixels=a.pixels,
                               progress=lambda m: print(f"  {m}", file=sys.stderr, flush=True))
        print(kernel_bench.table(res))
        if a.json:
            kernel_bench.write_json(a.json, res)
            print(f"wrote {a.json}", file=sys.stderr)   # stdout is the table alone (> bench/results/...md)
    return 0


def main(argv=None) -> int:
    from .device import DeviceError

    parser = build_parser()
    try:
        a = parser.parse_args(argv)
        with warnings.catch_warnings():   # "warning: ..." lines (e.g. SceneWarning), none with -q
            warnings.showwarning = lambda message, *_: None if getattr(a, "quiet", False) else \
                print(f"warning: {message}", file=sys.stderr)
            return {"render": _render, "devices": _devices, "bench": _bench}[a.command](a)
    except (_UsageError, SceneError, ValueError, DeviceError) as e:
        msg = str(e).strip().splitlines()
        print(f"error: {msg[0] if msg else type(e).__name__}", file=sys.stderr)
        if isinstance(e, DeviceError) and len(msg) > 1:
            pass   # the build log stays available through the API (DeviceError.build_log)
        return 2
    except OSError as e:   # e.g. the output folder is not writable
        what = f"cannot write {e.filename!r}: {e.strerror}" if e.filename and e.strerror else str(e)
        print(f"error: {what}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
