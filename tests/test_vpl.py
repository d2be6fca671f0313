"""The VPL baselines: "vpl" (no visibility) and "vpl_visibility" (Embree per pixel-VPL pair)."""
import numpy as np
import pytest

import vsgl_cl
from vsgl_cl import vpl
from scenes_util import scene, whole_pixels


def _corner(extra=(), floor="gloss"):
    """A lit floor and a back wall facing the camera: every floor VPL sees every wall pixel."""
    mats = {"white": {"diffuse": [0.7, 0.7, 0.7]},
            "gloss": {"diffuse": [0.2, 0.2, 0.2], "specular": [0.6, 0.6, 0.6], "roughness": 0.3},
            "pure_gloss": {"diffuse": [0, 0, 0], "specular": [0.8, 0.8, 0.8], "roughness": 0.3}}
    objs = [{"type": "quad", "origin": [-1, 0, -1], "edge1": [0, 0, 2], "edge2": [2, 0, 0], "material": floor},
            {"type": "quad", "origin": [-1, 0, -1], "edge1": [2, 0, 0], "edge2": [0, 2, 0], "material": "white"},
            *extra]
    cam = {"position": [0, 1, 3], "look_at": [0, 0.8, -1], "fov_y_deg": 50, "resolution": [24, 24]}
    light = {"type": "spot", "position": [0, 1.8, 0.5], "look_at": [0, 0, 0], "intensity": [4, 4, 4], "cutoff_deg": 50}
    return scene([light], objs, mats, cam)


def test_vpl_equals_vpl_visibility_where_nothing_occludes():
    with vsgl_cl.Renderer(_corner(), rsm_resolution=16) as r:
        a, b = r.render("vpl"), r.render("vpl_visibility")
    assert a.aovs["indirect"].sum() > 0
    # Same kernel, all pairs visible: identical up to the order-free float32 sum (bit-equal here).
    np.testing.assert_allclose(b.aovs["indirect_diffuse"], a.aovs["indirect_diffuse"], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(b.aovs["indirect_glossy"], a.aovs["indirect_glossy"], rtol=1e-6, atol=1e-9)
    assert "embree_vpl_visibility" in b.timings


def test_vpl_visibility_casts_indirect_shadows(monkeypatch):
    blocker = {"type": "box", "min": [-0.5, 0.3, -0.95], "max": [0.5, 0.5, -0.6], "material": "white"}
    d = _corner([blocker])
    # small chunks: the gather is accumulated over several visibility launches
    monkeypatch.setattr(vpl, "VISIBILITY_PAIRS", 24 * 24 * 37)
    with vsgl_cl.Renderer(d, rsm_resolution=16) as r:
        a, b = r.render("vpl"), r.render("vpl_visibility")
    ia, ib = a.aovs["indirect"].sum(-1), b.aovs["indirect"].sum(-1)
    assert np.all(ib <= ia * (1 + 1e-6) + 1e-9)      # visibility only removes light
    assert (ib < 0.9 * ia).mean() > 0.05               # and some pixels lose a good part of it
    assert np.all(np.isfinite(b.aovs["indirect"])) and np.all(b.aovs["indirect"] >= 0)
    with monkeypatch.context() as m:
        m.setattr(vpl, "VISIBILITY_PAIRS", 1 << 26)
        with vsgl_cl.Renderer(d, rsm_resolution=16) as r:
            c = r.render("vpl_visibility")
    np.testing.assert_allclose(c.aovs["indirect"], b.aovs["indirect"], rtol=1e-5, atol=1e-9)


def test_no_light_leaves_a_sealed_box_through_its_edges():
    """A point light inside a closed box, centred so that RSM texels fall on the box's vertical
    edges; outside, a wall the camera sees. No VPL may light it: with the VPL's end offset along
    its normal (toward the pixel's side) an edge texel stayed on the other wall's plane and wall
    pixels got light through it (258 of 1024 at RSM 64); offset toward the light it came from, none do."""
    d = scene([{"type": "point", "position": [0, 0.7, 0], "intensity": [1, 1, 1]}],
              [{"type": "quad", "origin": [-3, 0, -3], "edge1": [0, 0, 6], "edge2": [6, 0, 0], "material": "white"},
               {"type": "box", "min": [-0.5, 0, -0.5], "max": [0.5, 1, 0.5], "material": "white"},
               {"type": "quad", "origin": [2, 0, -3], "edge1": [0, 3, 0], "edge2": [0, 0, 6], "material": "white"}],
              camera={"position": [0.9, 1, 0], "look_at": [2, 0.5, 0], "up": [0, 1, 0], "fov_y_deg": 60,
                      "resolution": [32, 32]})
    with vsgl_cl.Renderer(d, rsm_resolution=32) as r:
        f = r.render("vpl_visibility")
        free = r.render("vpl")
    assert free.aovs["indirect"].max() > 0   # without visibility the box's walls light the outside
    assert np.all(f.aovs["indirect"] == 0)


@pytest.mark.parametrize("floor", ["gloss", "pure_gloss"])   # pure_gloss: VPLs with specular flux only
def test_importance_sampled_vpl_subsets_are_unbiased_and_redrawn_each_frame(floor):
    d = _corner(floor=floor)
    d["animation"] = {"frames": 3, "light": 0, "path": [[0, 1.8, 0.5], [0.01, 1.8, 0.5]]}
    with vsgl_cl.Renderer(d, rsm_resolution=16) as r:
        full = r.render("vpl").aovs["indirect"].sum()
        e = {n: np.array([r.render("vpl", vpl_count=n, seed=s).aovs["indirect"].sum() / full for s in range(12)])
             for n in (32, 512)}
        a, b = r.render("vpl", vpl_count=64, seed=3), r.render("vpl", vpl_count=64, seed=3)
        f0, f1 = r.render("vpl", vpl_count=64, frame=0), r.render("vpl", vpl_count=64, frame=1)
    for n, x in e.items():
        # unbiased: the mean of 12 draws is within 4 standard errors of the all-texel image
        assert abs(x.mean() - 1) <= 4 * x.std(ddof=1) / np.sqrt(len(x)) + 1e-3, (n, x.mean(), x.std())
    assert e[512].std() < e[32].std()                       # more VPLs, less noise
    np.testing.assert_array_equal(a.image, b.image)        # a seed and frame fix the draw
    assert not np.array_equal(f0.aovs["indirect"], f1.aovs["indirect"])   # re-drawn each frame


def test_vpl_visibility_agrees_with_the_reference_within_bias_and_noise():
    """EVALUATION.md: vpl_visibility at a high RSM resolution matches the path-traced reference
    within the reference's noise plus a stated bias budget (0.5%: the VPL model's at RSM 128^2;
    measured -0.28%, the raw point-light sum (vpl_footprint=False) -0.10%, the reference's
    error 0.14%), over the pixels wholly on their centre's surface (scenes_util.whole_pixels),
    where the reference's footprint average and the centre value that vpl_visibility shades
    estimate the same: over all pixels it reads 2.2% low, all of it in the pixels that straddle
    an edge (223 of 576 by 32 x 32 sub-pixel rays; 5.6% low there). The footprint discs are a
    bounded correction (0.18% here) that this scene cannot tell from the raw sum: an earlier
    version asserted they bring v closer, which held only over a mask that let edge pixels in
    (helper 40). (Before the reference normalised by its own samples it agreed over all pixels,
    0.33%: its 8 x 8 coverage rays overcounted those pixels by ~6%. A footprint term off by pi
    fails test_pipeline's VSGL-to-VPL convergence tests, not this one.)"""
    from test_scenes import SCENE_FILES, SCENE_IDS, _small

    d = _small(SCENE_FILES[SCENE_IDS.index("cornell_glossy")], 24)
    with vsgl_cl.Renderer(d, rsm_resolution=128, reference_spp=2048) as r:
        inner = whole_pixels(r.scene, r.tracer)
        mean = lambda a: a[inner].astype(np.float64).mean()
        ref = r.render("reference")
        v = mean(r.render("vpl_visibility").aovs["indirect"])
        raw = mean(r.render("vpl_visibility", vpl_footprint=False).aovs["indirect"])
    R = mean(ref.aovs["indirect"])
    # the error of the mean over pixels and channels, the channels' errors taken as correlated
    # (one light path carries all three): sqrt(sum over pixels of their channel sum^2) / (3 n)
    se_px = ref.aovs["indirect_stderr"][inner].astype(np.float64).sum(axis=-1)
    se = np.sqrt(np.sum(se_px ** 2)) / (3 * inner.sum())
    bias = abs(raw - v)
    print(f"vpl_visibility {v:.5f}, raw {raw:.5f}, reference {R:.5f} +- {se:.5f}; footprint bias {bias / v:.2%}")
    assert bias / v < 0.15                        # the singularity handling is a bounded correction
    assert abs(v - R) <= 0.005 * R + 4 * se       # agreement within the stated bias plus noise
    assert abs(raw - R) <= 0.005 * R + 4 * se     # and the raw sum's: the footprint is not the error
