"""`vsgl-cl bench compare`: `vsgl-cl bench kernels --json` results of several devices (or OpenCL
implementations) side by side, the vendor-neutral table of EVALUATION.md "Performance".

Every column is one file, exactly as measured there: ratios are same-run ratios of that device,
throughputs its medians. Rows "x first" divide a throughput by the first column's, which is only
a like-for-like speedup when both runs had the same inputs; the table says when they did not."""
from __future__ import annotations

import json
import os

from .kernel_bench import _si

# Fields every `bench kernels` JSON has had since the table was first committed; ratio_range and a
# non-zero peak are newer and optional.
REQUIRED = ("device", "environment", "quick", "scene", "pixels", "vsgls", "rsm_texels", "ratios", "targets",
            "targets_met", "stages", "embree", "peak")
STAGE_FIELDS = {"sg_shading": ("pairs_per_s", "gflops"), "vpl_gather": ("pairs_per_s",),
                "mip_reduce": ("gb_per_s",), "pyramid": ("texels_per_s",), "vsgl_generate": ("vsgls_per_s",),
                "direct": ("pairs_per_s",), "copy": ("gb_per_s",), "fma_probe": ("gflops",)}


# Optional embree fields, one row each (n/a where a file lacks it): the one-thread rates, bare
# since the first table, the pipeline's and the host work in it since Tracer(threads=).
ONE_THREAD_ROWS = (("Embree in the pipeline, 1 thread", "pipeline_1thread_rays_per_s", lambda v: _si(v, "rays/s")),
                   ("bare embreex, 1 thread", "bare_1thread_rays_per_s", lambda v: _si(v, "rays/s")),
                   ("host work around Embree, 1 thread", "host_ns_per_ray", lambda v: f"{v:.0f} ns a ray"))
OPTIONAL_EMBREE = tuple(k for _, k, _ in ONE_THREAD_ROWS)


def _number(v) -> bool:
    """A JSON number (bool is an int to Python, not a number here)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def load(path: str) -> dict:
    """One `bench kernels --json` result; ValueError naming the file and the first missing field."""
    try:
        with open(path, encoding="utf-8") as fh:
            res = json.load(fh)
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except OSError as e:   # a folder, no permission
        raise ValueError(f"{path}: cannot read it ({e.strerror or e})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: not JSON ({e})") from None
    except RecursionError:
        raise ValueError(f"{path}: not JSON (nested too deeply)") from None
    except ValueError as e:   # an integer literal past Python's digit limit
        raise ValueError(f"{path}: not JSON ({e})") from None
    if not isinstance(res, dict):
        raise ValueError(f"{path}: not a `vsgl-cl bench kernels --json` result (a JSON object)")
    for k in REQUIRED:
        if k not in res:
            raise ValueError(f"{path}: not a `vsgl-cl bench kernels --json` result (no field {k!r})")
    for k in ("device", "environment", "ratios", "targets", "targets_met", "stages", "embree", "peak"):
        if not isinstance(res[k], dict):
            raise ValueError(f"{path}: field {k!r} is not an object")
    numbers = [(f"ratios.{k}", v) for k, v in res["ratios"].items()]
    numbers += [(k, res[k]) for k in ("pixels", "vsgls", "rsm_texels")]
    for stage, fields in STAGE_FIELDS.items():
        st = res["stages"].get(stage)
        for f in fields:
            if not isinstance(st, dict) or f not in st:
                raise ValueError(f"{path}: no field 'stages.{stage}.{f}'")
            numbers.append((f"stages.{stage}.{f}", st[f]))
    for k in ("pipeline_rays_per_s", "bare_rays_per_s"):
        if k not in res["embree"]:
            raise ValueError(f"{path}: no field 'embree.{k}'")
        numbers.append((f"embree.{k}", res["embree"][k]))
    numbers += [(f"embree.{k}", res["embree"][k]) for k in OPTIONAL_EMBREE if k in res["embree"]]
    for name, v in numbers:
        if not _number(v):
            raise ValueError(f"{path}: field {name!r} is not a number ({v!r})")
    rr = res.get("ratio_range", {})
    if not isinstance(rr, dict) or not all(isinstance(v, list) and len(v) == 2 and all(map(_number, v))
                                           for v in rr.values()):
        raise ValueError(f"{path}: field 'ratio_range' is not an object of [low, high] pairs")
    peak = res["peak"].get("gflops")
    if peak is not None and not _number(peak):
        raise ValueError(f"{path}: field 'peak.gflops' is not a number ({peak!r})")
    return res


def implementation(res: dict) -> str:
    """The OpenCL implementation a result ran on: 'PoCL 3.1', or the platform and driver version."""
    env, d = res["environment"], res["device"]
    return env.get("pocl") or f"{d.get('platform', '?')} {d.get('driver_version', '')}".strip()


def inputs(res: dict) -> str:
    return (f"{res['scene']}, {res['pixels']} px, {res['vsgls']} VSGLs, {res['rsm_texels']} RSM texels"
            f"{' (--quick)' if res['quick'] else ''}")


def _cell(text: str) -> str:
    """A Markdown table cell: '|' (PoCL's device type reads 'ALL | CPU') escaped."""
    return str(text).replace("|", "\\|")


def _ratio_cell(res: dict, k: str) -> str:
    if k not in res["ratios"]:
        return "-"
    v, rr = res["ratios"][k], res.get("ratio_range", {}).get(k)
    span = f" ({rr[0]:.3g} - {rr[1]:.3g})" if rr else ""
    return f"{v:.3g}{span} {'yes' if res['targets_met'].get(k) else 'NO'}"


def compare_table(results: list[dict], names: list[str] | None = None) -> str:
    """The Markdown table: a column per result (`names`: their file names, shown under each
    column), rows for the device, the five ratios with their targets, and stage throughputs."""
    if not results:
        raise ValueError("bench compare: no results to compare")
    names = names or [f"#{i + 1}" for i in range(len(results))]
    cols = [implementation(r) for r in results]
    row = lambda label, cells: f"| {label} | " + " | ".join(_cell(c) for c in cells) + " |"
    first = results[0]
    L = [f"# vsgl-cl bench kernels on {len(results)} device{'s' if len(results) > 1 else ''}", "",
         "Each column is one `vsgl-cl bench kernels --json` file as measured: ratios are that run's "
         "same-device ratios (value, range over its interleaved runs, target met), throughputs its medians.", ""]
    same = len({inputs(r) for r in results}) == 1
    # Throughputs are per pair, texel, VSGL or ray, so image sizes may differ (a GPU needs a larger
    # one to fill); another scene, VSGL count or RSM is other work, and then only ratios compare.
    work = len({(r["scene"], r["vsgls"], r["rsm_texels"]) for r in results}) == 1
    L.append(f"Inputs: {inputs(first)} in every column." if same else
             "Image sizes differ between columns (see the inputs row); throughputs are per pair, texel, VSGL or "
             "ray, so they compare, but a small image may not fill a device." if work else
             "Inputs differ between columns (scene, VSGL count or RSM; see the inputs row): compare their "
             "ratios; the throughputs come from different work, so no row divides them.")
    L += ["", row("", cols), "| --- |" + " --- |" * len(results),
          row("file", [f"`{os.path.basename(n)}`" for n in names]),
          row("device", [f"{r['device'].get('name', '?')} ({r['device'].get('type', '?')}, "
                         f"{r['device'].get('compute_units', '?')} CUs, {r['device'].get('max_clock_mhz', '?')} MHz)"
                         for r in results]),
          row("date", [str(r["environment"].get("date", "?")) for r in results]),
          row("inputs", [inputs(r) for r in results]),
          row("vector width (VW)", [str(r["environment"].get("vector_width", "?")) for r in results])]
    ratios = list(dict.fromkeys(k for r in results for k in r["ratios"]))
    for k in ratios:
        target = next((r["targets"][k] for r in results if k in r["targets"]), "")
        L.append(row(f"**{k}** ({target})", [_ratio_cell(r, k) for r in results]))
    st = lambda r, s, f: r["stages"][s][f]
    rows = [("SG shading", lambda r: _si(st(r, "sg_shading", "pairs_per_s"), "pairs/s"),
             lambda r: st(r, "sg_shading", "pairs_per_s")),
            ("SG shading GFLOP/s (full-path count)", lambda r: f"{st(r, 'sg_shading', 'gflops'):.1f}", None),
            ("VPL gather", lambda r: _si(st(r, "vpl_gather", "pairs_per_s"), "pairs/s"),
             lambda r: st(r, "vpl_gather", "pairs_per_s")),
            ("mip reduction", lambda r: f"{st(r, 'mip_reduce', 'gb_per_s'):.2f} GB/s",
             lambda r: st(r, "mip_reduce", "gb_per_s")),
            ("pyramid (moments + reduction)", lambda r: _si(st(r, "pyramid", "texels_per_s"), "texels/s"),
             lambda r: st(r, "pyramid", "texels_per_s")),
            ("VSGL generation", lambda r: _si(st(r, "vsgl_generate", "vsgls_per_s"), "VSGLs/s"), None),
            ("direct light", lambda r: _si(st(r, "direct", "pairs_per_s"), "pairs/s"), None),
            ("copy kernel", lambda r: f"{st(r, 'copy', 'gb_per_s'):.2f} GB/s", None),
            ("FMA probe", lambda r: f"{st(r, 'fma_probe', 'gflops'):.1f} GFLOP/s", None),
            ("theoretical peak", lambda r: f"{r['peak']['gflops']:.0f} GFLOP/s" if r["peak"].get("gflops") else "n/a",
             None),
            ("Embree in the pipeline", lambda r: _si(r["embree"]["pipeline_rays_per_s"], "rays/s"), None),
            ("bare embreex", lambda r: _si(r["embree"]["bare_rays_per_s"], "rays/s"), None)]
    optional = lambda k, fmt: lambda r: fmt(r["embree"][k]) if k in r["embree"] else "n/a"
    rows += [(label, optional(k, fmt), None) for label, k, fmt in ONE_THREAD_ROWS]
    for label, cell, value in rows:
        L.append(row(label, [cell(r) for r in results]))
        if value is not None and len(results) > 1 and work:
            base = value(first)
            L.append(row(f"{label}, x first", [f"{value(r) / base:.2f}x" if base > 0 else "n/a" for r in results]))
    return "\n".join(L) + "\n"
