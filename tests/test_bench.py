"""`vsgl-cl bench`: the harness writes its table and data, and what it measures is consistent."""
import json

from vsgl_cl import cli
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
