"""Degenerate scenes through the whole pipeline with every method (issue 5, item 3).

Each scene is a small JSON dict built here (24^2 or 25^2 pixels, RSM 16 or 32). Every method and
variant (VARIANTS: direct, vpl and vpl_visibility with and without the texel footprint, the path-traced
reference, and vsgl in every sampling mode x diffuse method x glossy method, plus one VSGL per RSM
texel and one per face) renders every scene once (module-scoped cache), and:

- everywhere: the image and every AOV are finite and >= 0, image = direct + indirect,
  indirect = indirect_diffuse + indirect_glossy, and pixels that see nothing are exactly 0;
- where a comparison applies (decided per scene below, with the measurement behind each tolerance):

| scene | light | what is degenerate | compared |
| --- | --- | --- | --- |
| tiny_reflector | spot | the only lit surface is one RSM texel: every cluster of every mode is that texel | all vsgl modes equal; vsgl vs vpl energy; reference n/a |
| touching | directional | a wall stands on the lit floor: receivers at d -> 0 from the VPLs | vpl = vpl_visibility; vpl_visibility vs reference; vsgl vs vpl energy |
| at_mean | directional | the centre pixel sits exactly at the top-level VSGL mean (d = 0, §7 #10) | no hole or spike at d = 0 |
| mirror | point | roughness 0 floor (alpha = 2^-31): mirror receiver and mirror reflector (a caustic) | vsgl and the reference vs a float64 oracle (mirror image on the floor; wall light + caustic on the walls) |
| rough1 | spot | roughness 1 on every surface (alpha = 1, §7 #15) | vpl = vpl_visibility; vpl_visibility vs reference; vsgl vs vpl energy |
| grazing | directional + point | camera 5 mm above a glossy floor, a point light 1 cm above it (§7 #11-13) | as rough1 |
| light_box | point | the light is sealed inside a box: nothing outside is lit | direct, vpl_visibility, reference exactly 0 |
| dark_lights | spot + point + directional | every light has zero intensity | every AOV of every method exactly 0 |
| black_materials | spot + point + directional | every material is black | every AOV of every method exactly 0 |

dark_lights and black_materials also run with effects="all", so the indirect kernels really run on
all-zero flux (with "auto" they are compiled out).

Only the reference and vpl_visibility see indirect shadows; vpl and vsgl leak through occluders by
design (VSGL_MATH.md §8.1), so they are compared with the reference only where nothing occludes.
VSGLs are a smoothed, lobe-fitted approximation of the VPLs: their energy against the VPL image (or the
mirror oracle) is held to a per-scene band measured over the vsgl variants here (two groups: one VSGL
per face or light, and the rest), widened by 20 %. That band catches a lost factor (NaN -> 0, pi, a
missing lobe), not the approximation's known error, which the comments beside each band explain.

Runtime (pytest --durations, PoCL kernel cache warm, 469 items): ~30 s on the 2-core machine with
Debian's PoCL 3.1 (the default device), ~60 s with the pip PoCL 3.0-rc2; vpl_visibility's Embree rays are
half of it (grazing: 28672 VPLs x 576 pixels, twice).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import vsgl_cl
from vsgl_cl import raycast
from vsgl_cl.scene import ALPHA_MIN, DIFFUSE_METHODS, GLOSSY_METHODS, SAMPLING_MODES

RES = 24
SAMPLED_VSGLS = 64          # vsgl_count of the sampling-mode grid (mip: the 8x8 level of a face)
EVERY_TEXEL = 1 << 24       # vsgl_count that makes mip take level 0: one VSGL per RSM texel


# --------------------------------------------------------------------------- scenes
def _quad(origin, e1, e2, material):
    return {"type": "quad", "origin": origin, "edge1": e1, "edge2": e2, "material": material}


def _camera(position, look_at, fov=60.0, res=RES, up=None):
    c = {"position": position, "look_at": look_at, "fov_y_deg": fov, "resolution": [res, res]}
    if up is not None:
        c["up"] = up
    return c


def _scene(name, camera, materials, lights, objects):
    return {"format": 1, "name": name, "camera": camera, "materials": materials, "lights": lights,
            "objects": objects}


GLOSSY = {"diffuse": [0.5, 0.45, 0.4], "specular": [0.3, 0.3, 0.3], "roughness": 0.4}
WHITE = {"diffuse": [0.7, 0.7, 0.7]}
TINY_RSM = 16
TINY_CUTOFF = 3.0


def tiny_reflector(rsm=TINY_RSM):
    """A spot light at (-1, 0.5, 0) along +x with a 3 degree cutoff; a chip 0.6 texels wide, tilted 45
    degrees so that it mirrors the beam straight down onto an unlit glossy floor. The chip is centred on
    the ray through the centre of texel (row N/2 - 1, column N/2) (the spot's frame for axis +x is
    right = -z, up = +y), so exactly one texel sees it; the beam misses everything else."""
    t = math.tan(math.radians(TINY_CUTOFF)) / rsm        # texel centre offset on the plane x = 0
    side = 1.2 * t                                        # 0.6 of the texel width 2t
    e2 = [side / math.sqrt(2), -side / math.sqrt(2), 0.0]   # normal (-1, -1, 0)/sqrt 2
    chip = _quad([-e2[0] / 2, 0.5 + t - e2[1] / 2, -t - side / 2], [0, 0, side], e2, "chip")
    mats = {"chip": {"diffuse": [0.4, 0.4, 0.4], "specular": [0.5, 0.5, 0.5], "roughness": 0.3}, "floor": GLOSSY}
    light = {"type": "spot", "position": [-1, 0.5, 0], "direction": [1, 0, 0], "intensity": [2000] * 3,
             "cutoff_deg": TINY_CUTOFF, "beam_deg": TINY_CUTOFF}
    return _scene("tiny_reflector", _camera([-1.2, 1.1, 1.3], [0, 0, 0]), mats, [light],
                  [chip, _quad([-1.5, 0, -1.2], [0, 0, 2.4], [2.5, 0, 0], "floor")])


def touching(top=False):
    """A lit glossy floor [-1, 1]^2 with a glossy wall standing on it along z = 0, lit straight down
    (the wall is edge-on to the light and to every RSM ray: no texel sees it). Every VPL is on the
    floor, so the wall's bottom row and the floor itself are receivers at d -> 0 from their reflector.
    top=True ("at_mean"): the floor alone, seen by a camera straight above the origin with an odd
    resolution, so the centre pixel's ray is exactly -y and hits (0, 0, 0), the mean of the top-level
    VSGL (the symmetric floor's centre). (The wall is left out: it would be edge-on to that camera, and
    rays in its plane hit it or the floor by chance.)"""
    mats = {"floor": GLOSSY, "wall": {"diffuse": [0.6, 0.6, 0.6], "specular": [0.2, 0.2, 0.2], "roughness": 0.6}}
    light = {"type": "directional", "direction": [0, -1, 0], "irradiance": [3, 3, 3]}
    floor = _quad([-1, 0, -1], [0, 0, 2], [2, 0, 0], "floor")
    if top:
        return _scene("at_mean", _camera([0, 1, 0], [0, 0, 0], 50, RES + 1, up=[0, 0, -1]), mats, [light], [floor])
    return _scene("touching", _camera([0.4, 0.7, 1.6], [0, 0, 0], 60), mats, [light],
                  [floor, _quad([-1, 0, 0], [2, 0, 0], [0, 1, 0], "wall")])


MIRROR_KS = 0.9
MIRROR_FLOOR = (-1.5, 1.5, -1.0, 2.0)   # x0, x1, z0, z1 of the mirror at y = 0


def mirror():
    """A roughness-0 mirror floor (rho_d = 0, k_s = 0.9) in the corner of two diffuse walls, a point
    light above it. The camera sees the walls and their mirror images. Nothing occludes anything."""
    x0, x1, z0, z1 = MIRROR_FLOOR
    mats = {"mirror": {"diffuse": [0, 0, 0], "specular": [MIRROR_KS] * 3, "roughness": 0.0},
            "back": {"diffuse": [0.7, 0.6, 0.5]}, "left": {"diffuse": [0.2, 0.6, 0.3]}}
    light = {"type": "point", "position": [0.3, 1.4, 0.4], "intensity": [3, 3, 3]}
    return _scene("mirror", _camera([0, 0.8, 2.2], [0, 0.4, 0], 55), mats, [light],
                  [_quad([x0, 0, z0], [0, 0, z1 - z0], [x1 - x0, 0, 0], "mirror"),
                   _quad([x0, 0, z0], [x1 - x0, 0, 0], [0, 2, 0], "back"),
                   _quad([x0, 0, z0], [0, 2, 0], [0, 0, z1 - z0], "left")])


def rough1():
    """Three faces of a box (floor, back and left wall) seen from inside, every material with
    roughness 1 (one with separable Smith), lit by a spot light."""
    mats = {"a": {"diffuse": [0.4, 0.4, 0.4], "specular": [0.5, 0.5, 0.5], "roughness": 1.0},
            "b": {"diffuse": [0.6, 0.2, 0.1], "specular": [0.3, 0.3, 0.3], "roughness": 1.0, "smith": "separable"}}
    light = {"type": "spot", "position": [0.2, 1.3, 0.3], "look_at": [-0.3, 0, -0.3], "intensity": [4, 4, 4],
             "cutoff_deg": 50, "beam_deg": 30}
    return _scene("rough1", _camera([0.8, 0.9, 0.9], [-0.3, 0.4, -0.3], 70), mats, [light],
                  [_quad([-1, 0, -1], [0, 0, 2], [2, 0, 0], "a"), _quad([-1, 0, -1], [2, 0, 0], [0, 2, 0], "b"),
                   _quad([-1, 0, -1], [0, 2, 0], [0, 0, 2], "a")])


def grazing():
    """A camera 5 mm above a 4 m glossy floor looking along it at a wall, tilted up 0.5 degrees so
    that the pixel row under the horizon meets the floor at ~0.125 degrees (the top corners see
    nothing), a directional light and a point light 1 cm above the floor (light grazing the floor).
    The point light is dim (0.05 W/sr): its hot spot under it (1/h^2 = 10^4) is what a camera-only
    reference samples worst, and at 0.5 W/sr that reference came out 4.6 % low, 5 of its own standard
    errors; the grazing numerics do not depend on the intensity's scale."""
    mats = {"floor": {"diffuse": [0.3, 0.3, 0.3], "specular": [0.6, 0.6, 0.6], "roughness": 0.25}, "wall": WHITE}
    lights = [{"type": "directional", "direction": [0.2, -1, -0.4], "irradiance": [2, 2, 2]},
              {"type": "point", "position": [0.3, 0.01, 0.5], "intensity": [0.05, 0.05, 0.05]}]
    return _scene("grazing", _camera([0, 0.005, 1.9], [0, 0.005 + 2.9 * math.tan(math.radians(0.5)), -1], 30), mats, lights,
                  [_quad([-1, 0, -2], [0, 0, 4], [2, 0, 0], "floor"), _quad([-1, 0, -2], [2, 0, 0], [0, 1, 0], "wall")])


def light_box():
    """A point light sealed inside a closed box hanging above a floor; the camera is outside. The
    light sits off the box's diagonals, so that no RSM texel centre lands exactly on a box edge: with
    the light at (0.05, 0.6, -0.05), 0.25 from the (+x, -z) edge both ways, the corner texel of the -y
    cube face hits (0.3, 0.333, -0.3) on that edge, a VPL that floor points outside can see, and
    vpl_visibility leaked 6.9e-5 of the vpl image's light (measured): point-sampled texels, not a bug."""
    mats = {"box": {"diffuse": [0.6, 0.6, 0.6], "specular": [0.2, 0.2, 0.2], "roughness": 0.5}, "floor": GLOSSY}
    light = {"type": "point", "position": [0.07, 0.62, -0.03], "intensity": [2, 2, 2]}
    return _scene("light_box", _camera([1.6, 1.2, 1.8], [0, 0.5, 0], 50), mats, [light],
                  [{"type": "box", "min": [-0.3, 0.3, -0.3], "max": [0.3, 0.9, 0.3], "material": "box"},
                   _quad([-2, 0, -2], [0, 0, 4], [4, 0, 0], "floor")])


def _room(materials):
    objs = [_quad([-1, 0, -1], [0, 0, 2], [2, 0, 0], "gloss"), _quad([-1, 0, -1], [2, 0, 0], [0, 2, 0], "white"),
            _quad([-1, 0, -1], [0, 2, 0], [0, 0, 2], "red"),
            {"type": "sphere", "center": [0.2, 0.3, -0.2], "radius": 0.3, "subdivisions": 2, "material": "white"}]
    return _camera([0.7, 1.0, 1.5], [-0.2, 0.4, -0.3]), materials, objs


def _three_lights(k):
    return [{"type": "spot", "position": [0.2, 1.8, 0.3], "look_at": [0, 0, 0], "intensity": [3 * k] * 3, "cutoff_deg": 50},
            {"type": "point", "position": [0.5, 1.2, 0.5], "intensity": [k] * 3},
            {"type": "directional", "direction": [0.3, -1, 0.2], "irradiance": [k] * 3}]


def dark_lights():
    cam, mats, objs = _room({"white": WHITE, "gloss": GLOSSY,
                             "red": {"diffuse": [0.6, 0.1, 0.1], "specular": [0.2, 0.2, 0.2], "roughness": 0.6}})
    return _scene("dark_lights", cam, mats, _three_lights(0.0), objs)


def black_materials():
    black = {"diffuse": [0, 0, 0], "specular": [0, 0, 0], "roughness": 0.5}
    cam, mats, objs = _room({"white": black, "gloss": dict(black, roughness=0.0), "red": dict(black, roughness=1.0)})
    return _scene("black_materials", cam, mats, _three_lights(1.0), objs)


SCENES = {"tiny_reflector": tiny_reflector, "touching": touching, "at_mean": lambda: touching(top=True),
          "mirror": mirror, "rough1": rough1, "grazing": grazing, "light_box": light_box,
          "dark_lights": dark_lights, "black_materials": black_materials}

# case id -> (scene, Renderer options). Where vpl_visibility is compared with the reference the RSM is
# as fine as that needs (see test_vpl_visibility_matches_the_reference); the mirror's oracle needs
# none. Reference spp: enough for the image mean's standard error to be < 1 % where it is compared,
# 16 where only finiteness is checked (light_box's and the black scenes' reference is exactly 0).
CASES = {
    "tiny_reflector": ("tiny_reflector", {"rsm_resolution": TINY_RSM, "reference_spp": 16}),
    "touching": ("touching", {"rsm_resolution": 64, "reference_spp": 256}),
    "at_mean": ("at_mean", {"rsm_resolution": 16, "reference_spp": 16}),
    "mirror": ("mirror", {"rsm_resolution": 32, "reference_spp": 64}),
    "rough1": ("rough1", {"rsm_resolution": 128, "reference_spp": 256}),
    "grazing": ("grazing", {"rsm_resolution": 64, "reference_spp": 256}),
    "light_box": ("light_box", {"rsm_resolution": 16, "reference_spp": 16}),
    "dark_lights": ("dark_lights", {"rsm_resolution": 16, "reference_spp": 16}),
    "dark_lights-effects_all": ("dark_lights", {"rsm_resolution": 16, "reference_spp": 16, "effects": "all"}),
    "black_materials": ("black_materials", {"rsm_resolution": 16, "reference_spp": 16}),
    "black_materials-effects_all": ("black_materials", {"rsm_resolution": 16, "reference_spp": 16, "effects": "all"}),
}
ZERO_CASES = ("dark_lights", "dark_lights-effects_all", "black_materials", "black_materials-effects_all")

# variant id -> (method, options)
VARIANTS = {
    "direct": ("direct", {}),
    "vpl": ("vpl", {}),
    "vpl-raw": ("vpl", {"vpl_footprint": False}),
    "vpl_visibility": ("vpl_visibility", {}),
    "vpl_visibility-raw": ("vpl_visibility", {"vpl_footprint": False}),
    "reference": ("reference", {}),
    "vsgl-texels": ("vsgl", {"vsgl_sampling": "mip", "vsgl_count": EVERY_TEXEL}),
    "vsgl-top": ("vsgl", {"vsgl_sampling": "mip", "vsgl_count": 1}),
    "vsgl-texels-vmf": ("vsgl", {"vsgl_sampling": "mip", "vsgl_count": EVERY_TEXEL, "diffuse_emission": "vmf"}),
    "vsgl-fis-vmf": ("vsgl", {"vsgl_sampling": "fis", "vsgl_count": SAMPLED_VSGLS, "diffuse_emission": "vmf"}),
    **{f"vsgl-{s}-{d}-{g}": ("vsgl", {"vsgl_sampling": s, "vsgl_count": SAMPLED_VSGLS, "diffuse_method": d,
                                      "glossy_method": g})
       for s in SAMPLING_MODES for d in DIFFUSE_METHODS for g in GLOSSY_METHODS},
}
VSGL_VARIANTS = tuple(v for v in VARIANTS if v.startswith("vsgl"))

# Device bugs found by these scenes: {(case, variant): exact diagnosis}; each such pair is a strict
# xfail of test_finite_and_non_negative. None: no kernel gave a NaN, Inf or negative value on any of
# these scenes (a spike at d = 0 is test_shading_point_at_the_vsgl_mean's).
KNOWN_BAD: dict = {}


class _Renders:
    """One Renderer per case and one Frame per (case, variant), made on first use."""

    def __init__(self):
        self.renderers, self.frames, self.gbuffers = {}, {}, {}

    def renderer(self, case):
        if case not in self.renderers:
            scene, opts = CASES[case]
            self.renderers[case] = vsgl_cl.Renderer(SCENES[scene](), **opts)
        return self.renderers[case]

    def frame(self, case, variant):
        key = (case, variant)
        if key not in self.frames:
            method, opts = VARIANTS[variant]
            self.frames[key] = self.renderer(case).render(method, **opts)
        return self.frames[key]

    def gbuffer(self, case):
        if case not in self.gbuffers:
            r = self.renderer(case)
            self.gbuffers[case] = raycast.render_gbuffer(r.scene, r.tracer)
        return self.gbuffers[case]

    def close(self):
        for r in self.renderers.values():
            r.close()


@pytest.fixture(scope="module")
def renders():
    r = _Renders()
    yield r
    r.close()


def _mean(frame, aov="indirect", mask=None):
    a = frame.aovs[aov].astype(np.float64)
    return float(a[mask].mean() if mask is not None else a.mean())


def _stderr_of_mean(ref, mask=None):
    """Standard error of the reference's mean over the pixels in `mask` (all channels), from its
    per-pixel standard errors (pixels are independent)."""
    se = ref.aovs["indirect_stderr"].astype(np.float64)
    se = se[mask] if mask is not None else se.reshape(-1, 3)
    return float(np.sqrt(np.sum(se ** 2)) / se.size)


# --------------------------------------------------------------------------- every scene, every variant
def _finite_params():
    out = []
    for case in CASES:
        for variant in VARIANTS:
            marks = [pytest.mark.xfail(strict=True, reason=KNOWN_BAD[(case, variant)])] if (case, variant) in KNOWN_BAD else []
            out.append(pytest.param(case, variant, id=f"{case}-{variant}", marks=marks))
    return out


@pytest.mark.parametrize("case, variant", _finite_params())
def test_finite_and_non_negative(renders, case, variant):
    f = renders.frame(case, variant)
    missed = renders.gbuffer(case).material < 0
    for name, img in [("image", f.image), *f.aovs.items()]:
        assert img.shape == (*missed.shape, 3) and img.dtype == np.float32, name
        bad = ~np.isfinite(img)
        assert not bad.any(), f"{name}: {bad.any(-1).sum()} non-finite pixels, e.g. {np.argwhere(bad)[:4].tolist()}"
        neg = img < 0
        assert not neg.any(), f"{name}: {neg.any(-1).sum()} negative pixels, min {img.min()} at {np.argwhere(neg)[:4].tolist()}"
        assert np.all(img[missed] == 0), f"{name}: a pixel that sees nothing is not 0"
    np.testing.assert_array_equal(f.aovs["indirect"], f.aovs["indirect_diffuse"] + f.aovs["indirect_glossy"])
    np.testing.assert_array_equal(f.image, f.aovs["direct"] + f.aovs["indirect"])


def test_the_scenes_are_what_they_claim(renders):
    """Preconditions of the comparisons below, and what the API promises for degenerate input: every
    scene loads without dropping a triangle (the 4 mm chip is not 'degenerate'), roughness 0 is a
    near-mirror with alpha = ALPHA_MIN = 2^-31 and roughness 1 gives alpha = 1 (SCENE_FORMAT.md),
    zero intensities are valid; the grazing camera really grazes (a view ray within 0.3 degrees of
    the floor; measured 0.12) and its top corners see nothing (so the missed-pixel check runs)."""
    import warnings

    for name, build in SCENES.items():
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            vsgl_cl.load_scene(build())
    alpha = lambda case, m: renders.renderer(case).scene.material_arrays()["alpha"][m]
    assert alpha("mirror", 0) == np.float32(ALPHA_MIN)
    assert np.all(renders.renderer("rough1").scene.material_arrays()["alpha"] == 1)
    assert all(float(np.max(L.intensity if L.kind != "directional" else L.irradiance)) == 0
               for L in renders.renderer("dark_lights").scene.lights)
    g = renders.gbuffer("grazing")
    hit = g.material >= 0
    assert np.sum(g.normal * g.view_dir, -1)[hit].min() < math.sin(math.radians(0.3))
    assert (~hit).sum() > 0


# --------------------------------------------------------------------------- exactly zero
@pytest.mark.parametrize("case, variant", [pytest.param(c, v, id=f"{c}-{v}") for c in ZERO_CASES for v in VARIANTS])
def test_no_light_gives_exactly_zero(renders, case, variant):
    """Zero-intensity lights, or black materials everywhere: every AOV of every method is exactly 0
    (not merely small: the flux is exactly 0 and every weight is 0 x finite). With effects="all" the
    indirect kernels do run on the all-zero RSM (checked), so their 0/0 guards are exercised."""
    f = renders.frame(case, variant)
    for name, img in [("image", f.image), *f.aovs.items()]:
        assert np.all(img == 0), f"{name}: max {np.abs(img).max()}"
    method = VARIANTS[variant][0]
    stage = {"vsgl": "sg_shading", "vpl": "vpl_gather", "vpl_visibility": "vpl_gather"}.get(method)
    if stage is not None:
        assert (stage in f.effects.ran) == case.endswith("effects_all"), f.effects.ran


# --------------------------------------------------------------------------- light sealed in a box
def test_light_box_is_dark_outside(renders):
    """Only the reference and vpl_visibility see indirect shadows: outside the sealed box the truth is
    black, and both must give exactly 0, as must the direct light (every shadow ray is blocked). vpl and
    vsgl, which ignore indirect visibility, light the outside through the walls: that leak is why they
    are not compared here (it is checked to be there, so this scene does test visibility)."""
    for variant in ("direct", "reference", "vpl_visibility", "vpl_visibility-raw"):
        f = renders.frame("light_box", variant)
        for name, img in f.aovs.items():
            assert np.all(img == 0), f"{variant} {name}: max {img.max()}"
    assert _mean(renders.frame("light_box", "vpl")) > 0
    assert _mean(renders.frame("light_box", "vsgl-texels")) > 0


# --------------------------------------------------------------------------- VPLs and the reference
OPEN_CASES = ("tiny_reflector", "touching", "mirror", "rough1", "grazing")


@pytest.mark.parametrize("case", OPEN_CASES)
def test_vpl_equals_vpl_visibility_where_nothing_occludes(renders, case):
    """Nothing occludes in these scenes (touching: the wall blocks only floor-to-floor pairs through
    its bottom edge, whose cosine weight is already 0), so visibility changes nothing: same kernel,
    every pair visible (measured bit-equal; bound as tests/test_vpl.py)."""
    a = renders.frame(case, "vpl").aovs
    b = renders.frame(case, "vpl_visibility").aovs
    assert a["indirect"].max() > 0
    for k in ("indirect_diffuse", "indirect_glossy"):
        np.testing.assert_allclose(b[k], a[k], rtol=1e-6, atol=1e-9 * float(a["indirect"].max()), err_msg=k)


# vpl_visibility against the reference, image means (EVALUATION.md: within the reference's noise plus
# the VPL singularity bias, the bias measured as |raw point-light sum - footprint sum| as in
# tests/test_vpl.py). Measured, 256 spp (vpl_visibility/reference, raw/reference; bias; standard error
# of the reference's mean; |vis - ref| / (bias + 4 se), which must be <= 1):
#   touching, RSM 64:  0.997, 1.014; 1.7 %; 0.40 %; 0.09   (RSM 32: 0.43)
#   rough1,   RSM 128: 0.986, 1.006; 2.1 %; 0.35 %; 0.41   (RSM 32: 0.94, 64: 0.91: the spot light close
#                                                           to three walls converges slowly)
#   grazing,  RSM 64:  1.001, 1.012; 1.0 %; 0.23 %; 0.06   (RSM 32 fails: the VPLs under the point
#                                                           light 1 cm above the floor; the camera-only
#                                                           reference of commit 1de34b0: 1.009, 0.19)
# mirror is left out: its VPLs miss the caustic (see MIRROR_ENERGY); its oracle checks the reference.
VIS_REF_CASES = ("touching", "rough1", "grazing")


@pytest.mark.parametrize("case", VIS_REF_CASES)
def test_vpl_visibility_matches_the_reference(renders, case):
    ref = renders.frame(case, "reference")
    R, se = _mean(ref), _stderr_of_mean(ref)
    vis, raw = _mean(renders.frame(case, "vpl_visibility")), _mean(renders.frame(case, "vpl_visibility-raw"))
    bias = abs(raw - vis)
    assert R > 0 and se < 0.01 * R, (R, se)
    assert bias < 0.1 * vis, (bias, vis)                    # the footprint is a bounded correction
    assert abs(vis - R) <= bias + 4 * se, (vis / R, raw / R, bias / vis, se / R)
    assert abs(raw - R) <= bias + 4 * se, (vis / R, raw / R, bias / vis, se / R)


# --------------------------------------------------------------------------- VSGLs against the VPLs
def _group(variant):
    """'single': one VSGL per RSM face (vsgl-top) or per light and lobe (two); 'clustered': the rest."""
    return "single" if variant == "vsgl-top" or variant.startswith("vsgl-two") else "clustered"


MARGIN = 1.2
# Image-mean energy of each vsgl variant over the vpl image (nothing occludes in these scenes, so the
# VPLs are what VSGLs approximate, §8.1): the (min, max) measured over the variants of each group here
# (the pixels and RSMs of CASES); the test allows min / MARGIN .. max * MARGIN.
#  - tiny_reflector: one texel, so every VSGL of every mode is that texel's VPL with SG-fitted lobes
#    (§2.4): what remains is the fit (the SG for the GGX lobe; the Lambert lobe is exact with the
#    default horizon-clipped emission, 0.904 with the vMF one) and the SG receiver integrals: 0.845
#    (sg_cosine + asg) .. 0.938 (accurate + ndf_filtering), the same in both groups.
#  - touching: receivers coplanar with and next to the lit floor (the leak regime, §8.3): 0.891 ..
#    1.061 (one VSGL per texel with the vMF lobe; 0.968 for fis); single VSGL (the whole floor,
#    sigma = 0.58) 0.707 .. 0.944.
#  - rough1: alpha = 1 makes each reflector's specular lobe lambda_h = 2/alpha^2 - 2 = 0, a uniform
#    sphere carrying all of k_s Phi (no GGX energy loss, §2.3 [C]), half of it through the surface
#    and along it into the coplanar receivers: 1.300 (mip sg_cosine asg) .. 2.820 (one VSGL per
#    texel, vMF); single 0.970 .. 1.435. (The same scene with k_s = 0 measured 0.98 .. 1.04, two 0.70,
#    with the vMF lobe.)
#  - grazing: 0.496 (mip sg_cosine ndf_filtering) .. 1.291 (one VSGL per texel, vMF); single 0.255 ..
#    0.331: the lit floor is seen edge-on from inside its own Gaussians (d ~ sigma, coplanar), the
#    fewer and wider the VSGLs the less of their light the grazing receivers take.
# (Measured at RSM 32 with the default diffuse_emission "clamped_cosine" and the two "-vmf" variants.)
ENERGY_VS_VPL = {
    "tiny_reflector": {"clustered": (0.845, 0.938), "single": (0.845, 0.938)},
    "touching": {"clustered": (0.891, 1.061), "single": (0.707, 0.944)},
    "rough1": {"clustered": (1.300, 2.820), "single": (0.970, 1.435)},
    "grazing": {"clustered": (0.496, 1.291), "single": (0.255, 0.331)},
}


@pytest.mark.parametrize("case, variant", [pytest.param(c, v, id=f"{c}-{v}") for c in ENERGY_VS_VPL for v in VSGL_VARIANTS])
def test_vsgl_energy_against_vpl(renders, case, variant):
    lo, hi = ENERGY_VS_VPL[case][_group(variant)]
    e = _mean(renders.frame(case, variant)) / _mean(renders.frame(case, "vpl"))
    assert lo / MARGIN <= e <= hi * MARGIN, f"{case} {variant}: vsgl/vpl energy {e:.3f}, measured {lo}..{hi}"


# --------------------------------------------------------------------------- one-texel reflector
def test_tiny_reflector_is_one_texel_and_every_mode_gives_the_same_image(renders):
    """With one lit texel every cluster of every sampling mode is that texel: mip (64 texels of the
    8x8 level, 63 of them empty), fis and modified_fis (64 VSGLs, each the texel with flux / 64), two
    (2 VSGLs), one per texel and one per face all give the same image, up to float32 summation order
    (measured <= 2.7e-6 of the peak over 64 terms; bound 1e-5). The raw point-light VPL sum differs
    from the footprint one by the disc's (A_p/pi)/d^2 only: measured 7.3e-5 of the peak, bound 1e-3."""
    r = renders.renderer("tiny_reflector")
    rsms = raycast.render_rsms(r.scene, TINY_RSM, r.tracer)
    assert sum(int((x.flux.sum(-1) > 0).sum()) for x in rsms) == 1, "the chip must be seen by exactly one texel"
    for d in DIFFUSE_METHODS:
        for g in GLOSSY_METHODS:
            imgs = {s: renders.frame("tiny_reflector", f"vsgl-{s}-{d}-{g}").aovs["indirect"] for s in SAMPLING_MODES}
            peak = float(imgs["mip"].max())
            assert peak > 0
            for s, img in imgs.items():
                assert np.abs(img - imgs["mip"]).max() <= 1e-5 * peak, (d, g, s)
    top, texels = (renders.frame("tiny_reflector", v).aovs["indirect"] for v in ("vsgl-top", "vsgl-texels"))
    assert np.abs(top - texels).max() <= 1e-5 * float(top.max())
    a, b = (renders.frame("tiny_reflector", v).aovs["indirect"] for v in ("vpl", "vpl-raw"))
    assert np.abs(a - b).max() <= 1e-3 * float(a.max())


# --------------------------------------------------------------------------- shading point at the mean
@pytest.mark.parametrize("variant", ["vsgl-top"] + [f"vsgl-two-{d}-{g}" for d in DIFFUSE_METHODS for g in GLOSSY_METHODS])
def test_shading_point_at_the_vsgl_mean(renders, variant):
    """at_mean: the centre pixel's shading point is the VSGL mean (measured distance exactly 0 for both
    modes), the d = 0 case of §7 #10 (lambda_p xi_p = d (mu - x)/sigma^2 with no division by d). The
    light there must be neither a hole nor a spike: the floor is symmetric about the centre, so its 4
    neighbours (0.08 away, sigma = 0.58) are equal, and the centre is a smooth maximum just above them:
    measured +0.41 .. +0.42 % for every diffuse/glossy method; bound 2 %."""
    f = renders.frame("at_mean", variant)
    gb = renders.gbuffer("at_mean")
    c = gb.material.shape[0] // 2
    x = gb.position[c, c].astype(np.float64) + gb.frame_origin
    assert np.linalg.norm(f.vsgls.mean.astype(np.float64) - x, axis=1).min() <= 1e-6
    img = f.aovs["indirect"].astype(np.float64).sum(-1)
    nb = np.array([img[c - 1, c], img[c + 1, c], img[c, c - 1], img[c, c + 1]])
    assert nb.min() > 0 and np.ptp(nb) <= 1e-5 * nb.mean(), nb
    assert abs(img[c, c] / nb.mean() - 1) <= 0.02, (img[c, c], nb)


# --------------------------------------------------------------------------- mirror floor
def _gauss_legendre(a, b, panels, order=4):
    g, w = np.polynomial.legendre.leggauss(order)
    e = np.linspace(a, b, panels + 1)
    lo, hi = e[:-1, None], e[1:, None]
    return (0.5 * (lo + hi) + 0.5 * (hi - lo) * g).ravel(), (0.5 * (hi - lo) * w).ravel()


MIRROR_PANELS = 32   # composite 4-point Gauss-Legendre panels per wall side: 0.13 % from 64 (measured)


def _mirror_oracle(renderer, gbuf, panels=MIRROR_PANELS):
    """(H, W, 3) float64 one-bounce radiance of the mirror scene, from the radiometry (float64):
    - wall pixels: the other wall's direct light, rho/pi int L_y cos_x cos_y / r^2 dA_y (Gauss-Legendre
      over the other wall; a wall sends nothing to itself, the floor has rho_d = 0), plus the caustic:
      the planar mirror of reflectance k_s (F = 1, G2 -> 1 as alpha -> 0) shows the point light as a
      virtual light k_s I at its image below y = 0, seen by every wall point through the floor (which
      spans the room), so that part is rho/pi k_s I max(n.w, 0)/r^2 toward the image;
    - floor pixels: k_s times the direct radiance of the wall point that the mirrored view ray hits
      (0 where it leaves the room).
    Nothing occludes anything in this scene, so no visibility enters."""
    scene = renderer.scene
    light = scene.lights[0]
    p, inten = light.position, light.intensity
    rho = scene.material_arrays()["diffuse"].astype(np.float64)
    x0, x1, z0, z1 = MIRROR_FLOOR
    walls = {1: (np.array([0.0, 0.0, 1.0]), lambda u, v: np.stack([u, v, np.full_like(u, z0)], -1), (x0, x1)),
             2: (np.array([1.0, 0.0, 0.0]), lambda u, v: np.stack([np.full_like(u, x0), v, u], -1), (z0, z1))}

    def direct(y, n, m):   # radiance leaving diffuse wall points y (P, 3) of material m
        dl = p - y
        rl = np.linalg.norm(dl, axis=-1)
        return rho[m] / np.pi * (inten * (np.maximum(dl @ n, 0.0) / rl ** 3)[..., None])

    x = gbuf.position.reshape(-1, 3).astype(np.float64) + gbuf.frame_origin
    nx = gbuf.normal.reshape(-1, 3).astype(np.float64)
    mat = gbuf.material.reshape(-1)
    out = np.zeros((len(x), 3))
    for m, (n, at, (a, b)) in walls.items():
        u, wu = _gauss_legendre(a, b, panels)
        v, wv = _gauss_legendre(0.0, 2.0, panels)
        uu, vv = np.meshgrid(u, v)
        y = at(uu.ravel(), vv.ravel())
        w = np.outer(wv, wu).ravel()
        ly = direct(y, n, m)
        for i in np.flatnonzero((mat > 0) & (mat != m)):
            d = y - x[i]
            r2 = np.sum(d * d, 1)
            g = np.maximum(d @ nx[i], 0.0) * np.maximum(-(d @ n), 0.0) / (r2 * r2)
            out[i] += rho[mat[i]] / np.pi * np.sum((w * g)[:, None] * ly, 0)
    image = p * np.array([1.0, -1.0, 1.0])
    sel = np.flatnonzero(mat > 0)
    d = image - x[sel]
    r2 = np.sum(d * d, 1)
    t = x[sel, 1] / (x[sel, 1] - image[1])   # where x -> image crosses the mirror plane y = 0
    hit = x[sel] + t[:, None] * d
    assert np.all((hit[:, 0] >= x0) & (hit[:, 0] <= x1) & (hit[:, 2] >= z0) & (hit[:, 2] <= z1))
    cos = np.maximum(np.sum(nx[sel] * d, 1) / np.sqrt(r2), 0.0)
    out[sel] += rho[mat[sel]] / np.pi * MIRROR_KS * inten * (cos / r2)[:, None]
    sel = np.flatnonzero(mat == 0)
    view = gbuf.view_dir.reshape(-1, 3)[sel].astype(np.float64)
    refl = view * np.array([-1.0, 1.0, -1.0])          # reflect(-view) about n = +y
    t, prim, _, _ = renderer.tracer.intersect(x[sel] + 1e-6 * refl, refl)
    hit_mat = np.where(prim >= 0, scene.tri_material[np.maximum(prim, 0)], -1)
    y = x[sel] + (t.astype(np.float64) + 1e-6)[:, None] * refl
    for m, (n, _, _) in walls.items():
        k = hit_mat == m
        out[sel[k]] = MIRROR_KS * direct(y[k], n, m)
    return out.reshape(gbuf.material.shape + (3,))


@pytest.fixture(scope="module")
def mirror_oracle(renders):
    return _mirror_oracle(renders.renderer("mirror"), renders.gbuffer("mirror"))


# vsgl over the oracle, image means over the mirror floor's pixels (indirect_glossy: the walls seen in
# the mirror) and over the walls' pixels (indirect: the other wall's light plus the caustic, which is
# 83 % of it), (min, max) over the variants of each group (as for ENERGY_VS_VPL), RSM 32:
# floor 0.802 (mip ndf_filtering) .. 1.155 (modified_fis asg), single 0.588 .. 0.736; walls 0.575
# (fis sg_cosine) .. 1.059 (one VSGL per texel, vMF emission), single 0.348 .. 0.414 (one VSGL for the
# whole mirror spreads its caustic over the room). The walls' low end is the cheap receiver integral:
# with the mirror's k_s = 0 (the walls' mutual light alone) vsgl/vpl is 0.78 (fis 64) and 0.85 (every
# texel) with sg_cosine, 0.91 and 1.01 with accurate; the vMF lobe's leak made those 1.9 and 2.6 (1.29
# and 1.48), which lifted fis sg_cosine to 0.724 of the oracle (measured, RSM 32). VPLs are not compared: a point light is never seen in a
# roughness-0 mirror, nor does a roughness-0 VPL lobe ever point at a receiver (vpl gives 2e-13 of the
# floor's light, measured), the spikes that VSGLs exist to remove.
MIRROR_ENERGY = {"floor": {"clustered": (0.802, 1.155), "single": (0.588, 0.736)},
                 "walls": {"clustered": (0.575, 1.059), "single": (0.348, 0.414)}}


@pytest.mark.parametrize("variant", VSGL_VARIANTS)
def test_mirror_vsgl_against_the_oracle(renders, mirror_oracle, variant):
    gb = renders.gbuffer("mirror")
    f = renders.frame("mirror", variant)
    for part, aov, mask in (("floor", "indirect_glossy", gb.material == 0), ("walls", "indirect", gb.material > 0)):
        lo, hi = MIRROR_ENERGY[part][_group(variant)]
        e = _mean(f, aov, mask) / float(mirror_oracle[mask].mean())
        assert lo / MARGIN <= e <= hi * MARGIN, f"{part}: vsgl/oracle {e:.3f}, measured {lo}..{hi}"


REFERENCE_NO_CAUSTIC = ("reference misses the mirror caustic: at the second vertex y it evaluates the direct light "
                        "with the device BRDF, and a roughness-0 lobe (alpha = 2^-31) is never hit by a point light's "
                        "direction, so light -> mirror -> wall is lost (measured: the walls get 0.17 of the oracle)")


def test_reference_matches_the_mirror_oracle(renders, mirror_oracle):
    """The oracle checked against the reference (and the reference against it): on the mirror floor
    (rho_d = 0: every sample is a mirror sample, its only noise the camera ray's jitter over the pixel
    footprint, standard error 3.7e-4 of the mean) the pixel-centre oracle's mean and the reference's
    footprint averages agree to 1e-4 (measured; the bounce ray starts Tracer.epsilon above the floor),
    bound 1e-3; on the walls
    within 4 standard errors of the reference's mean (1.5 % at 64 spp) + 0.5 % for the quadrature
    (0.02 % from 64 panels): measured 1.0003 with the light-traced reference. A camera-only reference
    has no caustic (0.17 of the oracle): that is an xfail naming the reason, not a pass."""
    gb = renders.gbuffer("mirror")
    ref = renders.frame("mirror", "reference")
    floor, walls = gb.material == 0, gb.material > 0
    assert np.all(ref.aovs["indirect_diffuse"][floor] == 0)
    e = _mean(ref, "indirect_glossy", floor) / float(mirror_oracle[floor].mean())
    assert abs(e - 1) <= 1e-3, e
    o = float(mirror_oracle[walls].mean())
    got, se = _mean(ref, mask=walls), _stderr_of_mean(ref, walls)
    if got < 0.3 * o:
        pytest.xfail(f"{REFERENCE_NO_CAUSTIC}; here {got / o:.3f}")
    assert abs(got - o) <= 4 * se + 0.005 * o, (got / o, se / o)


# --------------------------------------------------------------------------- fast_math (issue 5 item 4)
@pytest.mark.parametrize("glossy", GLOSSY_METHODS)
def test_fast_math_at_roughness_one(glossy):
    """The one degenerate case -cl-fast-relaxed-math broke (bench/fast_math_cases.py measures every
    case): rough1, method vsgl. Up to commit a8d239d ndf_filtering gave 1.7014117e+38 (2^127) on every
    glossy pixel with fast_math (exact max 0.0802): sg_make_receiver set at2 = a2 / max(1 - a2, FLT_MIN)
    = 2^126 at alpha = 1, sg_glossy_ndf's 2 at2 lam + 1 overflowed to +inf, which the exact build turns
    into the intended 0 but -cl-finite-math-only need not; 0c2fd27 caps at2 at 2^41. The image with
    fast_math must equal the one without within 1e-3 of the peak (the unbroken rows of the benchmark
    differ by <= 1.1e-4: mirror_floor)."""
    d = rough1()
    with vsgl_cl.Renderer(d, rsm_resolution=16) as r0, vsgl_cl.Renderer(d, rsm_resolution=16, fast_math=True) as r1:
        a, b = (r.render("vsgl", glossy_method=glossy).aovs["indirect_glossy"] for r in (r0, r1))
    assert a.max() > 0 and np.all(np.isfinite(b))
    assert np.abs(b.astype(np.float64) - a).max() <= 1e-3 * float(a.max()), (float(a.max()), float(b.max()))
