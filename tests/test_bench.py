"""`vsgl-cl bench`: the harness writes its table and data, and what it measures is consistent."""
import json
import math
import os
import types

import numpy as np
import pytest

from vsgl_cl import bench, cli
from test_scenes import SCENE_FILES, SCENE_IDS


def test_bench_effects_quick(tmp_path, capsys):
    stem = tmp_path / "effects"
    path = SCENE_FILES[SCENE_IDS.index("diffuse_only")]
    assert cli.main(["bench", "effects", path, "--quick", "--out", str(stem)]) == 0
    res = json.loads((tmp_path / "effects.json").read_text())
    (row,) = res["rows"]
    assert row["scene"] == "diffuse_only" and row["auto_ms"] > 0 and row["all_ms"] > 0
    assert row["max_diff_rel_peak"] <= 1e-6     # the specialised image is the full one
    assert "sg_shading" in row["stages_auto"] and any("glossy receivers" in s for s in row["skipped"])
    assert res["environment"]["device"]["name"]
    md = (tmp_path / "effects.md").read_text()
    assert "| diffuse_only |" in md and res["environment"]["device"]["name"] in md


def _quick_accuracy(runs=2):
    from vsgl_cl import bench

    path = SCENE_FILES[SCENE_IDS.index("cornell_glossy")]   # animated: the flicker table too
    return bench.accuracy_bench(path, quick=True, resolution=16, spp=16, frames=2, runs=runs, log=lambda *a: None)


def test_accuracy_bench_says_which_rows_are_single_renders_and_the_flicker_floor(tmp_path):
    """vpl_visibility is rendered once, not warmed (seconds a frame); the header says so instead
    of claiming the median of `runs` warm renders for it. The flicker table states a perfect
    method's score, the reference's own noise measured with a second reference sequence."""
    from vsgl_cl import bench

    res = _quick_accuracy()
    runs = {r["label"]: r["runs"] for r in res["rows"]}
    assert {k for k, v in runs.items() if v == 1} == {k for k in runs if k.startswith("vpl_visibility")} != set()
    assert all(v == 2 for k, v in runs.items() if not k.startswith("vpl_visibility"))
    md = bench.accuracy_markdown(res)
    assert "median of 2 warm renders (one render, not warmed: vpl_visibility all" in md
    floor = res["flicker"]["noise_floor"]
    assert 0 < floor < 10 and f"a perfect method would score {floor:.4f}" in md


def test_accuracy_outputs_are_replaced_together(tmp_path, monkeypatch):
    """JSON, Markdown and plot are written to temporary files and replaced only once all three
    are: a failing plot leaves the earlier three as they were (before, JSON and Markdown were
    already replaced and the old plot stayed beside them)."""
    import os

    from vsgl_cl import bench

    res = _quick_accuracy(runs=1)
    stem = str(tmp_path / "cornell_glossy")
    fig = bench.accuracy_figure(res)
    bench.write_results(stem, res, bench.accuracy_markdown(res), fig)
    before = {e: open(stem + e, "rb").read() for e in (".json", ".md", ".png")}
    assert before[".png"][:4] == b"\x89PNG"

    def fail(*a, **k):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(type(fig), "savefig", fail)
    res["scene"] = "changed"
    try:
        bench.write_results(stem, res, bench.accuracy_markdown(res), fig)
    except OSError:
        pass
    else:
        raise AssertionError("the failing plot did not fail")
    assert {e: open(stem + e, "rb").read() for e in (".json", ".md", ".png")} == before
    assert sorted(os.listdir(tmp_path)) == ["cornell_glossy.json", "cornell_glossy.md", "cornell_glossy.png"]


def test_flicker_references_share_their_random_numbers():
    """bench's flicker references draw every frame with the same random numbers: a light that does
    not move gives the same image in every frame, where the Renderer's frames draw independent
    noise (its reference key is (seed, frame))."""
    import copy

    import numpy as np

    import vsgl_cl
    from vsgl_cl import bench

    path = SCENE_FILES[SCENE_IDS.index("cornell_glossy")]
    d = json.loads(open(path).read())
    d = copy.deepcopy(d)
    d["camera"]["resolution"] = [12, 12]
    d["animation"]["path"] = [d["animation"]["path"][0]]   # the light stays put
    s = vsgl_cl.load_scene(d, base_dir=os.path.dirname(path))
    with vsgl_cl.Renderer(s, reference_spp=4) as r:
        same = bench._fixed_noise_references(r, [0, 1], 4, 1)
        other = bench._fixed_noise_references(r, [0], 4, 2)
        plain = [r.render("reference", frame=i, seed=1).aovs["indirect"].astype(np.float64) for i in (0, 1)]
    np.testing.assert_array_equal(same[0], same[1])
    assert not np.array_equal(same[0], other[0])
    assert not np.array_equal(plain[0], plain[1])
    np.testing.assert_allclose(same[0], plain[0], rtol=1e-6, atol=1e-7)   # frame 0 is the Renderer's (sums in float32 there)


def test_bench_effects_checks_its_input_before_the_sweep(tmp_path, capsys, monkeypatch):
    """A bad output stem or a bad scene anywhere in the list fails at once, naming it (it failed
    after the sweep, or after the scenes before it); --device is restored in the caller."""
    from vsgl_cl import bench

    def sweep(*a, **k):
        raise AssertionError("the sweep ran")
    monkeypatch.setattr(bench, "effects_bench", sweep)
    monkeypatch.setenv("PYOPENCL_CTX", "0")
    good = SCENE_FILES[SCENE_IDS.index("diffuse_only")]
    afile = tmp_path / "a-file"
    afile.write_text("x")
    (tmp_path / "d.json").mkdir()
    for args, msg in ((["--out", str(afile / "effects")], "--out: .*is not a folder"),
                      (["--out", str(tmp_path / "d")], "--out: .*d.json' is a folder"),
                      ([str(tmp_path / "missing.json"), "--out", str(tmp_path / "e")], "missing.json")):
        scenes = [good] + [a for a in args if a.endswith("missing.json")]
        rest = [a for a in args if not a.endswith("missing.json")]
        assert cli.main(["bench", "effects", *scenes, "--quick", "--device", "1", *rest]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and __import__("re").search(msg, err), err
        assert os.environ["PYOPENCL_CTX"] == "0"
    assert sorted(os.listdir(tmp_path)) == ["a-file", "d.json"]


def test_bench_accuracy_checks_its_output_before_the_sweep(tmp_path, capsys, monkeypatch):
    """An --out that is a file, a missing folder or one that takes no file fails at once, naming
    --out (it failed after the whole sweep)."""
    from vsgl_cl import bench

    def sweep(*a, **k):
        raise AssertionError("the sweep ran")
    monkeypatch.setattr(bench, "accuracy_bench", sweep)
    good = SCENE_FILES[SCENE_IDS.index("diffuse_only")]
    afile = tmp_path / "a-file"
    afile.write_text("x")
    (tmp_path / "diffuse_only.png").mkdir()
    for out, msg in ((afile, "--out: .*is not a folder"), (afile / "sub", "--out: .*a-file' is not a folder"),
                     ("/proc", "--out: cannot write in folder"), (tmp_path, "--out: .*diffuse_only.png' is a folder")):
        assert cli.main(["bench", "accuracy", good, "--quick", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and __import__("re").search(msg, err), err


def test_quick_benchmarks_leave_the_committed_tables_alone(tmp_path, capsys, monkeypatch):
    """--quick's default output folder is bench/results/quick/ (created), not bench/results/, and
    the quick effects table says its RSMs were capped."""
    from vsgl_cl import bench

    row = {"scene": "s", "auto_ms": 1.0, "all_ms": 1.0, "saved_ms": 0.0, "speedup": 1.0, "max_diff_rel_peak": 0.0,
           "skipped": []}
    env = {"device": {"name": "d", "platform_version": "p"}, "vector_width": 16, "date": "today"}
    seen = {}

    def sweep(scenes, resolution=None, runs=5, progress=None):
        seen["rsm"] = resolution
        return {"environment": env, "runs": runs, "rsm_max": resolution, "rows": [row]}
    monkeypatch.setattr(bench, "effects_bench", sweep)
    monkeypatch.chdir(tmp_path)
    good = SCENE_FILES[SCENE_IDS.index("diffuse_only")]
    assert cli.main(["bench", "effects", good, "--quick"]) == 0
    assert sorted(os.listdir(tmp_path / "bench" / "results")) == ["quick"]
    assert sorted(os.listdir(tmp_path / "bench" / "results" / "quick")) == ["effects.json", "effects.md"]
    md = (tmp_path / "bench" / "results" / "quick" / "effects.md").read_text()
    assert seen["rsm"] == 32 and "RSMs of at most 32²" in md
    assert cli.main(["bench", "effects", good]) == 0
    assert "RSMs of at most" not in (tmp_path / "bench" / "results" / "effects.md").read_text()
    assert cli.main(["bench", "effects", good, "--out", str(tmp_path / "new" / "deeper" / "e")]) == 0   # folders made
    assert sorted(os.listdir(tmp_path / "new" / "deeper")) == ["e.json", "e.md"]
    # accuracy --quick: bench/results/quick/SCENE.*, the files named after the scene's file when it has no name
    nameless = json.loads(open(good).read())
    nameless.pop("name", None)
    (tmp_path / "room.json").write_text(json.dumps(nameless))
    monkeypatch.setattr(bench, "accuracy_bench", lambda path, **k: {"scene": bench.load_scene(path).name})
    monkeypatch.setattr(bench, "accuracy_markdown", lambda res: f"# {res['scene']}\n")
    monkeypatch.setattr(bench, "accuracy_figure", lambda res: None)
    assert cli.main(["bench", "accuracy", "room.json", "--quick"]) == 0
    assert (tmp_path / "bench" / "results" / "quick" / "room.md").read_text() == "# room\n"
    capsys.readouterr()


def test_shipped_scenes_are_listed_and_load():
    """bench's default scenes come from the package (vsgl_cl.scenes): every one is listed and loads.
    (That a wheel holds them, meshes included, .ci/run checks on the installed wheel.)"""
    import vsgl_cl
    from vsgl_cl import bench

    found = bench.shipped_scenes()
    assert [os.path.basename(p) for p in found] == sorted(os.path.basename(p) for p in SCENE_FILES)
    for p in found:
        assert vsgl_cl.load_scene(p).triangles.size > 0


# --------------------------------------------------------------------------- a mutation audit (helper 39)
def test_pareto_front_by_hand():
    """lower is better in both; dominated rows and rows without a score are off the front."""
    rows = [{"total_ms": t, "relmse": e} for t, e in
            [(1.0, 0.5), (2.0, 0.4), (2.0, 0.3), (3.0, 0.3), (0.5, None), (4.0, 0.1), (5.0, 0.2), (0.9, 0.9)]]
    bench.mark_pareto(rows)
    assert [r["pareto"] for r in rows] == [True, False, True, False, False, True, False, True]


class _Frame:
    def __init__(self, timings):
        self.timings = timings


class _FakeRenderer:
    def __init__(self, seq):
        self.seq = iter(seq)

    def render(self, method, **opts):
        return _Frame(next(self.seq))


def test_timed_medians_exclude_the_warmup_and_device_is_the_median_of_frame_sums():
    warm = {"sg_shading": 100.0, "direct": 100.0, "embree_gbuffer": 7.0, "total": 1000.0}
    fr = [{"sg_shading": 1.0, "direct": 10.0, "embree_gbuffer": 1.0, "total": 20.0},
          {"sg_shading": 10.0, "direct": 1.0, "embree_gbuffer": 2.0, "total": 30.0},
          {"sg_shading": 5.0, "direct": 5.0, "embree_gbuffer": 3.0, "total": 25.0}]
    st, last = bench.timed(_FakeRenderer([warm] + fr), "vsgl", runs=3, warmup=1)
    assert st["sg_shading"] == 5.0 and st["direct"] == 5.0 and st["total"] == 25.0
    assert st["device"] == 11.0            # frame sums 11, 11, 10 (the sum of medians would be 10)
    assert last.timings is fr[-1]
    (a, _), (b, _) = bench.interleaved([_FakeRenderer([warm] + fr), _FakeRenderer([warm] + fr[::-1])], "vsgl", runs=3)
    assert a["device"] == b["device"] == 11.0 and a["total"] == 25.0


def test_device_ms_sums_every_opencl_stage_and_nothing_else():
    t = {k: float(2 ** i) for i, k in enumerate(bench.DEVICE_STAGES)}
    t.update({"embree_gbuffer": 1000.0, "total": 5000.0, "reference": 7000.0})
    assert bench.device_ms(_Frame(t)) == float(2 ** len(bench.DEVICE_STAGES) - 1)
    assert set(bench.DEVICE_STAGES) == {"direct", "mip_moments", "mip_reduce", "vsgl_generate", "sg_shading", "vpl_gather"}


def test_flicker_noise_floor_is_the_second_sequence_over_sqrt2(monkeypatch):
    """Reference sequence 1: all ones; sequence 2 alternates 1 and 1.2: flicker_index(seq2, seq1)
    = 0.2, so a perfect method would score 0.2 / sqrt(2)."""
    one = np.ones((4, 4, 3))
    seqs = {1: [one, one, one], 2: [one, one * 1.2, one]}
    monkeypatch.setattr(bench, "_fixed_noise_references", lambda r, idx, spp, k: [x.copy() for x in seqs[k]])

    class R:
        def render(self, method, frame=0, **o):
            return types.SimpleNamespace(aovs={"indirect": one.astype(np.float32)})

    scene = types.SimpleNamespace(animation=types.SimpleNamespace(frames=3))
    out = bench._flicker(scene, R(), 64, 3, True, lambda *a: None)
    assert out["noise_floor"] == pytest.approx(0.2 / math.sqrt(2))
    assert out["frames"] == [0, 1, 2] and out["reference_spp"] == 16
    assert all(r["flicker_index"] == 0.0 for r in out["rows"])


def test_accuracy_rows_total_time_includes_embree():
    """total_ms is the frame's wall time (Embree rays included), device_ms only its OpenCL stages:
    every row's total exceeds its device time, and the Pareto front is of total time."""
    res = _quick_accuracy(runs=1)
    for r in res["rows"]:
        assert r["total_ms"] > r["device_ms"] > 0, r["label"]
        assert r["device_ms"] == pytest.approx(sum(r["stages"].get(k, 0.0) for k in bench.DEVICE_STAGES), rel=1e-9) \
            or r["runs"] > 1, r["label"]
