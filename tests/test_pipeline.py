"""The VSGL pipeline end to end on the shipped scenes (method "vsgl" against method "vpl")."""
import copy

import numpy as np
import pytest

import vsgl_cl
from vsgl_cl import cli
from test_scenes import SCENE_FILES, SCENE_IDS, _small

RES, RSM = 32, 32


def _shifted(d, off):
    """The same scene moved by `off` along every axis."""
    d = copy.deepcopy(d)
    add = lambda v: [a + off for a in v]
    for k in ("position", "look_at"):
        d["camera"][k] = add(d["camera"][k])
    for light in d["lights"]:
        for k in ("position", "look_at"):
            if k in light:
                light[k] = add(light[k])
    for o in d["objects"]:
        for k in ("origin", "min", "max", "center"):
            if k in o:
                o[k] = add(o[k])
        if o["type"] == "mesh":
            t = o.setdefault("transform", {})
            t["translate"] = add(t.get("translate", [0, 0, 0]))
    if "animation" in d:
        d["animation"]["path"] = [add(p) for p in d["animation"]["path"]]
    return d


@pytest.fixture(scope="module", params=list(zip(SCENE_IDS, SCENE_FILES)), ids=SCENE_IDS)
def scene_renderer(request):
    sid, path = request.param
    with vsgl_cl.Renderer(_small(path, RES), rsm_resolution=RSM) as r:
        yield sid, r


METHOD_COMBOS = [(d, g) for d in ("accurate", "sg_cosine") for g in ("ndf_filtering", "asg")]


@pytest.mark.parametrize("sampling", ["mip", "fis", "modified_fis", "two"])
def test_every_mode_and_method_renders_finite_non_negative(scene_renderer, sampling):
    sid, r = scene_renderer
    for diffuse, glossy in METHOD_COMBOS:
        f = r.render("vsgl", vsgl_sampling=sampling, vsgl_count=64, diffuse_method=diffuse, glossy_method=glossy)
        for name, img in f.aovs.items():
            assert np.all(np.isfinite(img)), f"{sid} {sampling} {diffuse}/{glossy}: {name} not finite"
            assert np.all(img >= 0), f"{sid} {sampling} {diffuse}/{glossy}: {name} negative"
        np.testing.assert_array_equal(f.aovs["indirect"], f.aovs["indirect_diffuse"] + f.aovs["indirect_glossy"])
        np.testing.assert_array_equal(f.image, f.aovs["direct"] + f.aovs["indirect"])
        assert f.aovs["indirect"].sum() > 0, f"{sid} {sampling}: no indirect light"
        assert isinstance(f.vsgls, vsgl_cl.VSGLSet) and len(f.vsgls) == (2 * len(r.scene.lights) if sampling == "two" else len(f.vsgls))
        assert {"mip_moments", "mip_reduce", "vsgl_generate", "sg_shading"} <= set(f.timings)


# Energy of the VSGL image at the finest level (every texel a VSGL) over the VPL image, per
# scene, with the bound the test holds it to (measured at 32^2 pixels and RSM 32: 1.06, 1.03,
# 1.03, 0.99, 1.07, 1.14). VSGLs and VPLs share the RSM, the flux and the absence of
# visibility; what remains is the SG fit of each texel's lobes (a vMF for the Lambert lobe,
# which sends ~10% of its peak toward the horizon and 1% backwards, §2.4), the SG receiver
# integrals (§5.3c, §5.4c) and light reaching receivers coplanar with, or close behind, a lit
# reflector (§8.3).
# mesh_torus_knot (1.141) is all coplanar leak on its lit floor (bench/vpl_convergence.py):
# the floor's pixels carry +14.6% of the VPL image and every other receiver -0.5% (the knot's own
# tubes 0.99), and the floor alone under the same light gives a VSGL image of 3.4% of its direct
# light on exactly those pixels (+15.1% of the knot's VPL image) where the VPL image is exactly 0:
# coplanar texels exchange no light, but a finest-level VSGL spreads its texel over a Gaussian of
# variance A_p/12 (§3.5) that §5.1 places on a sphere around the receiver, half above the
# receiver's horizon, and toward there (at and below its own horizon) the vMF Lambert lobe still
# emits e^-2.29 = 10% of its peak (§2.4), where a clamped cosine emits nothing. The leak is
# scale-free (3.1%, 3.4%, 3.6% of the floor's direct light at RSM 16, 32, 64), so no VSGL count or
# RSM resolution removes it: the knot's ratio is 1.25, 1.14, 1.12, 1.10 at RSM 16, 32, 64, 128
# (bound 0.17). A property of the VSGL model, not a bug.
ENERGY_BOUND = {"cornell_glossy": 0.10, "flashlight": 0.06, "diffuse_only": 0.06, "point_room": 0.06,
                "sun_room": 0.12, "mesh_torus_knot": 0.17}
# mirror_floor (roughness 0.02) and caustic_ring (0.07): each VPL's lobe, and the mirror
# receiver's, is far narrower than a pixel, so the VPL image's energy swings 0.7x-3.5x with the
# pixel and RSM resolution (measured) -- the VPL spikes VSGLs exist to remove. VPLs are no
# reference there; the path-traced reference is.
SHARP = {"mirror_floor", "caustic_ring"}


def test_vsgl_image_tends_to_the_vpl_image(scene_renderer):
    sid, r = scene_renderer
    if sid in SHARP:
        pytest.skip(f"{sid}: the VPL image of near-mirror lobes is not converged at any CI resolution")
    vpl = r.render("vpl").aovs["indirect"].astype(np.float64)
    m = vpl.mean()
    err = {}
    for count in (16, RSM * RSM * 6):
        img = r.render("vsgl", vsgl_sampling="mip", vsgl_count=count).aovs["indirect"].astype(np.float64)
        err[count] = (img.sum() / vpl.sum(), np.sqrt(np.mean((img - vpl) ** 2)) / m)
    energy, rmse = err[RSM * RSM * 6]
    assert abs(energy - 1) <= ENERGY_BOUND[sid], f"{sid}: energy ratio {energy:.3f}"
    assert rmse <= err[16][1] + 1e-3, f"{sid}: error grew with the VSGL count {err}"


def test_every_shipped_scene_has_an_energy_bound():
    assert set(ENERGY_BOUND) | SHARP == set(SCENE_IDS)


@pytest.mark.parametrize("method", ["direct", "vpl", "vsgl"])
def test_image_is_unchanged_far_from_the_origin(method):
    """Every device position is relative to the scene's centre (raycast.Tracer.origin), so moving
    the whole scene 10^4 units away changes the image by float64 rounding only (bound 1e-3)."""
    d = _small(SCENE_FILES[SCENE_IDS.index("cornell_glossy")], RES)
    imgs = []
    for off in (0.0, 1e4):
        with vsgl_cl.Renderer(_shifted(d, off), rsm_resolution=RSM) as r:
            imgs.append(r.render(method).image.astype(np.float64))
    assert imgs[0].max() > 0
    np.testing.assert_allclose(imgs[1], imgs[0], rtol=0, atol=1e-3 * imgs[0].max())


def test_cli_renders_vsgl_with_its_flags(tmp_path, capsys):
    out = tmp_path / "c.exr"
    path = SCENE_FILES[SCENE_IDS.index("cornell_glossy")]
    rc = cli.main(["render", path, "-o", str(out), "--method", "vsgl", "--vsgls", "32", "--rsm", "16",
                   "--sampling", "modified_fis", "--diffuse", "sg_cosine", "--glossy", "asg", "-q"])
    assert rc == 0 and out.exists()
    from vsgl_cl import io

    layers = io.read_exr(str(out))
    assert layers["indirect_glossy"].sum() > 0 and layers["indirect_diffuse"].sum() > 0
