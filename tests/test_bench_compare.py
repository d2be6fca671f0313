"""`vsgl-cl bench compare`: the committed `bench kernels` results side by side (vsgl_cl/bench_compare.py)."""
import copy
import json
import os
import re

import pytest

from vsgl_cl import bench_compare as bc
from vsgl_cl import cli

RESULTS = os.path.join(os.path.dirname(__file__), "..", "bench", "results")
FILES = [os.path.join(RESULTS, f) for f in ("kernels_pocl3.0.json", "kernels_pocl3.1.json", "kernels_intel2026.2.json")]


def _cells(md: str, label: str) -> list[str]:
    """The cells after the label of the table row `label` (escaped pipes kept inside cells)."""
    for line in md.splitlines():
        parts = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
        if parts and parts[0] == label:
            return parts[1:]
    raise AssertionError(f"no row {label!r}")


@pytest.fixture(scope="module")
def committed():
    return [bc.load(f) for f in FILES]


def test_every_column_is_its_file(committed):
    md = bc.compare_table(committed, FILES)
    assert _cells(md, "") == [bc.implementation(r) for r in committed]
    assert bc.implementation(committed[0]).startswith("PoCL 3.0") and bc.implementation(committed[2]).startswith("Intel")
    assert _cells(md, "file") == [f"`{os.path.basename(f)}`" for f in FILES]
    for k in committed[0]["ratios"]:
        cells = _cells(md, f"**{k}** ({committed[0]['targets'][k]})")
        for r, c in zip(committed, cells):
            assert c.startswith(f"{r['ratios'][k]:.3g}") and c.endswith("yes" if r["targets_met"][k] else "NO"), (k, c)
            rr = r.get("ratio_range", {}).get(k)
            assert (f"({rr[0]:.3g} - {rr[1]:.3g})" in c) if rr else ("(" not in c), (k, c)
    for r, c in zip(committed, _cells(md, "Embree in the pipeline")):
        assert c == bc._si(r["embree"]["pipeline_rays_per_s"], "rays/s")


def test_speedups_are_against_the_first_column(committed):
    md = bc.compare_table(committed, FILES)
    for label, stage, field in (("SG shading", "sg_shading", "pairs_per_s"), ("VPL gather", "vpl_gather", "pairs_per_s"),
                                ("mip reduction", "mip_reduce", "gb_per_s")):
        base = committed[0]["stages"][stage][field]
        want = [f"{r['stages'][stage][field] / base:.2f}x" for r in committed]
        assert _cells(md, f"{label}, x first") == want and want[0] == "1.00x"
    # one column: no speedup rows
    assert "x first" not in bc.compare_table(committed[:1])


def test_rows_are_well_formed_markdown(committed):
    md = bc.compare_table(committed, FILES)
    rows = [l for l in md.splitlines() if l.startswith("|")]
    widths = {len(re.split(r"(?<!\\)\|", l)) for l in rows}
    assert len(widths) == 1, widths   # PoCL's device type "ALL | CPU" is escaped, not a column
    assert "ALL \\| CPU" in md


def test_one_thread_rows_are_shown_where_a_file_has_them(committed):
    """The one-thread Embree rates: a file from before Tracer(threads=) has no pipeline one, and
    reads n/a there rather than being refused."""
    older = copy.deepcopy(committed[0])
    older["embree"].pop("pipeline_1thread_rays_per_s", None)
    newer = copy.deepcopy(committed[1])
    older["embree"].pop("host_ns_per_ray", None)
    newer["embree"]["pipeline_1thread_rays_per_s"], newer["embree"]["host_ns_per_ray"] = 5.0e6, 61.4
    md = bc.compare_table([older, newer])
    assert _cells(md, "Embree in the pipeline, 1 thread") == ["n/a", bc._si(5.0e6, "rays/s")]
    assert _cells(md, "host work around Embree, 1 thread") == ["n/a", "61 ns a ray"]
    assert _cells(md, "bare embreex, 1 thread") == [bc._si(r["embree"]["bare_1thread_rays_per_s"], "rays/s")
                                                    for r in (older, newer)]


def test_inputs_that_differ_are_flagged(committed):
    assert "in every column" in bc.compare_table(committed)
    # another image size (a GPU run at --pixels 1024): throughputs per pair still compare
    other = copy.deepcopy(committed[1])
    other["pixels"], other["quick"] = 4096, True
    md = bc.compare_table([committed[0], other])
    assert "Image sizes differ" in md and "(--quick)" in _cells(md, "inputs")[1] and "x first" in md
    # other work (VSGL count): only the ratios compare, no row divides throughputs
    other["vsgls"] = 128
    md = bc.compare_table([committed[0], other])
    assert "Inputs differ" in md and "x first" not in md


@pytest.mark.parametrize("edit, field", [
    (lambda r: r.pop("ratios"), "'ratios'"),
    (lambda r: r["stages"]["sg_shading"].pop("pairs_per_s"), "stages.sg_shading.pairs_per_s"),
    (lambda r: r["embree"].pop("bare_rays_per_s"), "embree.bare_rays_per_s"),
    (lambda r: r["ratios"].update(opencl_vs_numpy=None), "ratios.opencl_vs_numpy"),
    (lambda r: r["ratios"].update(opencl_vs_numpy="30"), "ratios.opencl_vs_numpy"),
    (lambda r: r["stages"].update(sg_shading=[1, 2]), "stages.sg_shading.pairs_per_s"),
    (lambda r: r["stages"]["vpl_gather"].update(pairs_per_s=True), "stages.vpl_gather.pairs_per_s"),
    (lambda r: r.update(environment=None), "'environment'"),
    (lambda r: r.update(ratio_range={"opencl_vs_numpy": [1]}), "ratio_range"),
    (lambda r: r["peak"].update(gflops="fast"), "peak.gflops"),
    (lambda r: r.update(pixels="many"), "'pixels'"),
    (lambda r: r["embree"].update(pipeline_1thread_rays_per_s="slow"), "embree.pipeline_1thread_rays_per_s"),
    (lambda r: r["embree"].update(host_ns_per_ray=None), "embree.host_ns_per_ray"),
])
def test_incomplete_results_are_refused_naming_the_field(tmp_path, committed, edit, field):
    r = copy.deepcopy(committed[0])
    edit(r)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(r))
    with pytest.raises(ValueError, match=re.escape(field)) as e:
        bc.load(str(p))
    assert str(p) in str(e.value)


def test_cli_prints_and_writes_atomically(tmp_path, capsys):
    out = tmp_path / "compare.md"
    assert cli.main(["bench", "compare", *FILES[:2], "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert out.read_text() == printed and _cells(printed, "")[1] == "PoCL 3.1"
    # a later run with a bad file fails before writing: the good table stays as it was
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    for argv in ([FILES[0], str(bad)], [FILES[0], str(tmp_path / "missing.json")], [str(tmp_path)]):
        assert cli.main(["bench", "compare", *argv, "-o", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and str(tmp_path) in err[0], err
    assert out.read_text() == printed
    assert [p.name for p in tmp_path.iterdir()] and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    # an unwritable -o is refused before anything is read or printed, naming -o
    for o in (tmp_path / "no" / "x.md", tmp_path):
        assert cli.main(["bench", "compare", FILES[0], "-o", str(o)]) == 2
        got = capsys.readouterr()
        assert got.out == "" and got.err.startswith("error: -o: ") and len(got.err.strip().splitlines()) == 1, got


@pytest.mark.parametrize("text, why", [("[" * 100000 + "]" * 100000, "nested too deeply"),
                                       ('{"pixels": ' + "9" * 5000 + "}", "not JSON")])
def test_hostile_json_is_refused_with_a_message(tmp_path, text, why):
    """Not a RecursionError traceback (deep nesting) nor a bare ValueError (huge integer)."""
    p = tmp_path / "x.json"
    p.write_text(text)
    with pytest.raises(ValueError, match=why) as e:
        bc.load(str(p))
    assert str(e.value).startswith(str(p))


def test_every_x_first_row_divides_its_own_throughput():
    files = [os.path.join(os.path.dirname(__file__), "..", "bench", "results", f)
             for f in ("kernels_pocl3.0.json", "kernels_pocl3.1.json", "kernels_intel2026.2.json")]
    res = [bc.load(f) for f in files]
    md = bc.compare_table(res, files)
    cells = {}
    for line in md.splitlines():
        parts = [c.strip() for c in line.split("|")[1:-1]]
        if parts and parts[0].endswith(", x first"):
            cells[parts[0][:-len(", x first")]] = parts[1:]
    want = {"SG shading": ("sg_shading", "pairs_per_s"), "VPL gather": ("vpl_gather", "pairs_per_s"),
            "mip reduction": ("mip_reduce", "gb_per_s"), "pyramid (moments + reduction)": ("pyramid", "texels_per_s")}
    assert set(cells) == set(want)
    for label, (stage, field) in want.items():
        base = res[0]["stages"][stage][field]
        assert cells[label] == [f"{r['stages'][stage][field] / base:.2f}x" for r in res], label
