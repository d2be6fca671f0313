"""Effects: kernels specialised to what a scene calls for give the image of the full kernels, and
the stages they skip never run (ARCHITECTURE.md, "Effects")."""
import copy

import numpy as np
import pytest

import vsgl_cl
from vsgl_cl.effects import analyze
from test_scenes import SCENE_FILES, SCENE_IDS, _small

RES, RSM = 24, 16


def _variants():
    """Every shipped scene, plus cornell_glossy with one effect removed at a time."""
    base = _small(SCENE_FILES[SCENE_IDS.index("cornell_glossy")], RES)
    out = [(sid, _small(p, RES)) for sid, p in zip(SCENE_IDS, SCENE_FILES)]
    no_gloss = copy.deepcopy(base)
    for m in no_gloss["materials"].values():
        m["specular"] = [0, 0, 0]
    no_diffuse = copy.deepcopy(base)
    for m in no_diffuse["materials"].values():
        m["specular"] = [min(1.0, a + b) for a, b in zip(m["diffuse"], m.get("specular", [0, 0, 0]))]
        m["diffuse"] = [0, 0, 0]
        m["roughness"] = max(m.get("roughness", 1.0), 0.2)
    dark = copy.deepcopy(base)
    dark["lights"][0]["intensity"] = [0, 0, 0]
    point = copy.deepcopy(base)
    point["lights"] = [{"type": "point", "position": [0, 1.8, 0], "intensity": [2, 2, 2]}]
    point.pop("animation", None)
    one_channel = copy.deepcopy(base)   # k_s red only, rho_d green only: an effect is on if any channel is
    for m in one_channel["materials"].values():
        m["specular"] = [max(m.get("specular", [0, 0, 0])), 0, 0]
        m["diffuse"] = [0, max(m["diffuse"]), 0]
    out += [("no_glossy", no_gloss), ("no_diffuse", no_diffuse), ("no_indirect", dark), ("point_only", point),
            ("one_channel", one_channel)]
    return out


VARIANTS = _variants()


@pytest.mark.parametrize("sid,d", VARIANTS, ids=[v[0] for v in VARIANTS])
@pytest.mark.parametrize("method", ["vsgl", "vpl"])
def test_specialised_image_equals_the_full_one(sid, d, method):
    imgs = {}
    for mode in ("auto", "all"):
        with vsgl_cl.Renderer(d, rsm_resolution=RSM, effects=mode, vsgl_count=64) as r:
            f = r.render(method)
            imgs[mode] = f
    a, b = imgs["auto"], imgs["all"]
    peak = max(float(b.image.max()), 1e-30)
    for k in b.aovs:
        np.testing.assert_allclose(a.aovs[k], b.aovs[k], rtol=0, atol=1e-6 * peak, err_msg=f"{sid} {k}")
    assert b.effects.mode == "all" and not any("glossy" in s for s in b.effects.skipped)


def test_analysis_of_the_variants():
    e = {sid: analyze(vsgl_cl.load_scene(d)) for sid, d in VARIANTS}
    assert e["diffuse_only"].glossy_receivers is False and e["diffuse_only"].specular_lobes is False
    assert e["diffuse_only"].diffuse_lobes and e["diffuse_only"].indirect
    assert e["no_diffuse"].diffuse_lobes is False and e["no_diffuse"].specular_lobes
    assert e["no_indirect"].indirect is False
    assert e["point_only"].light_kinds == ("cube",)
    assert e["sun_room"].light_kinds == ("orthographic",)
    assert e["cornell_glossy"].light_kinds == ("perspective",)
    assert any("glossy receivers" in s for s in e["no_glossy"].skipped)
    one = e["one_channel"]
    assert one.glossy_receivers and one.specular_lobes and one.diffuse_lobes and one.indirect, one.skipped


def _launch_and_bytes(d, mode, method="vsgl"):
    with vsgl_cl.Renderer(d, rsm_resolution=RSM, effects=mode, vsgl_count=64) as r:
        r.render(method)          # compile and warm
        r.runtime.launches.clear()
        r.runtime.allocations.clear()
        f = r.render(method)
        return list(r.runtime.launches), sum(r.runtime.allocations), f, r


def test_skipped_stages_do_not_run_in_a_diffuse_only_scene():
    d = dict(VARIANTS)["no_glossy"]
    la, ba, fa, r = _launch_and_bytes(d, "auto")
    ll, bl, fl, _ = _launch_and_bytes(d, "all")
    shade = [x for x in la if x[2] == "sg_shade"]
    assert len(shade) == 1 and shade[0][3]["HAVE_GLOSSY_RECEIVERS"] == 0 and shade[0][3]["HAVE_SPECULAR_LOBES"] == 0
    assert all(x[3].get("HAVE_SPECULAR_LOBES", 1) == 0 for x in la if x[0] in ("mip_moments", "mip_reduce", "vsgl_generate"))
    assert all(x[3].get("HAVE_SPECULAR_LOBES", 1) == 1 for x in ll if x[0] in ("mip_moments", "sg_shading"))
    # Saved exactly: the specular half of every pyramid record (3 float4 per texel over all
    # levels) and the glossy AOV buffer (3 floats per padded pixel).
    npad = r.runtime.padded(RES * RES)
    texels = sum((RSM >> l) ** 2 for l in range(int(np.log2(RSM)) + 1))
    assert bl - ba == texels * 3 * 16 + npad * 12
    assert "glossy receivers: no material has k_s > 0" in fa.effects.skipped
    assert np.all(fa.aovs["indirect_glossy"] == 0)


def test_no_indirect_stage_runs_without_indirect_light():
    d = dict(VARIANTS)["no_indirect"]
    for method in ("vsgl", "vpl"):
        launches, _, f, _ = _launch_and_bytes(d, "auto", method)
        assert [x[0] for x in launches] == ["direct"]
        assert "embree_rsm" not in f.timings and "sg_shading" not in f.timings
        assert any(s.startswith("indirect:") for s in f.effects.skipped)
    launches, _, _, _ = _launch_and_bytes(d, "all")
    assert "sg_shading" in [x[0] for x in launches]


def test_cli_prints_the_effects(tmp_path, capsys):
    from vsgl_cl import cli

    path = SCENE_FILES[SCENE_IDS.index("diffuse_only")]
    assert cli.main(["render", path, "-o", str(tmp_path / "x.exr"), "--method", "vsgl", "--rsm", "16", "--vsgls", "16"]) == 0
    out = capsys.readouterr().out
    assert "effects (auto)" in out and "skipped: glossy receivers" in out
