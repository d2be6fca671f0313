"""Direct light against closed forms on a diffuse plane, and against the BRDF oracle."""
import numpy as np
import pytest

import vsgl_cl
from vsgl_cl import raycast
from oracles import ggx_brdf, spot_falloff
from scenes_util import ground, scene

RHO = np.array([0.8, 0.6, 0.4])


def _render(d):
    """-> (frame, G-buffer, world positions (H, W, 3) float64)."""
    with vsgl_cl.Renderer(d) as r:
        frame = r.render("direct")
        gb = raycast.render_gbuffer(r.scene, r.tracer)
    return frame, gb, gb.position + gb.frame_origin


def _check(frame, gb, expected, weight=None):
    """1e-3 relative at every lit pixel (float32 math on float32 positions: ~1e-6 relative;
    1e-3 is the issue's bound). Where the spot falloff is below 1% the relative error of
    (cutoff - theta)/(cutoff - beam) grows as theta -> cutoff, so those pixels are held to 1e-5 of
    the peak (float32 rounding of the bright pixels is ~1e-6 of the peak)."""
    got = frame.aovs["direct"].astype(np.float64)
    lit = expected > 0
    assert lit.any(axis=-1).mean() > 0.2, "the test scene must light a good part of the image"
    strict = lit if weight is None else lit & (weight[..., None] >= 0.01)
    np.testing.assert_allclose(got[strict], expected[strict], rtol=1e-3)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-5 * expected.max())
    assert np.all(frame.image == frame.aovs["direct"])


@pytest.mark.parametrize("beam", [25, 40])   # 40: a hard-edged cone (beam = cutoff)
def test_spot_on_diffuse_plane(beam):
    I = np.array([3.0, 2.0, 1.0])
    d = scene([{"type": "spot", "position": [0.3, 1.5, -0.2], "look_at": [0, 0, 0], "intensity": I.tolist(),
                "cutoff_deg": 40, "beam_deg": beam}], [ground()])
    frame, gb, x = _render(d)
    n = gb.normal.astype(np.float64)
    L = np.array([0.3, 1.5, -0.2])
    v = L - x
    dist2 = np.sum(v * v, -1)
    wi = v / np.sqrt(dist2)[..., None]
    axis = -L / np.linalg.norm(L)
    fall = spot_falloff(np.sum(-wi * axis, -1), 40, beam)
    cos = np.clip(np.sum(n * wi, -1), 0, None)
    expected = RHO / np.pi * I * (fall * cos / dist2)[..., None]
    _check(frame, gb, expected, fall)
    assert (fall == 0).any() and (fall == 1).any()   # the cone edge is inside the picture


@pytest.mark.parametrize("floor", [ground(), {"type": "quad", "origin": [-2, 0, -2], "edge1": [0, 0, 5.4],
                                              "edge2": [4.6, 0, 0], "material": "white"}],
                         ids=["centred", "off_centre"])   # off_centre: a frame origin of (0.3, 0, 0.7)
def test_point_on_diffuse_plane(floor):
    I = np.array([2.0, 2.0, 2.0])
    L = np.array([-0.4, 0.7, 0.3])
    d = scene([{"type": "point", "position": L.tolist(), "intensity": I.tolist()}], [floor])
    frame, gb, x = _render(d)
    assert np.any(gb.frame_origin != 0) == (floor["edge1"][2] != 4)
    n = gb.normal.astype(np.float64)
    v = L - x
    dist2 = np.sum(v * v, -1)
    cos = np.clip(np.sum(n * v, -1) / np.sqrt(dist2), 0, None)
    expected = RHO / np.pi * I * (cos / dist2)[..., None] * (gb.material >= 0)[..., None]
    _check(frame, gb, expected)


def test_directional_on_diffuse_plane():
    E = np.array([1.5, 1.0, 0.5])
    w = np.array([0.3, -1.0, 0.2])
    w /= np.linalg.norm(w)
    d = scene([{"type": "directional", "direction": w.tolist(), "irradiance": E.tolist()}], [ground()])
    frame, gb, _ = _render(d)
    cos = np.clip(gb.normal.astype(np.float64) @ -w, 0, None)
    expected = RHO / np.pi * E * cos[..., None] * (gb.material >= 0)[..., None]
    _check(frame, gb, expected)


@pytest.mark.parametrize("smith", ["correlated", "separable"])
def test_glossy_plane_matches_brdf_oracle(smith):
    I = np.array([2.0, 2.0, 2.0])
    L = np.array([0.5, 1.0, 0.0])
    mats = {"white": {"diffuse": [0.2, 0.2, 0.2], "specular": [0.7, 0.6, 0.5], "roughness": 0.3, "smith": smith}}
    cam = {"position": [-1.5, 1.2, 0.0], "look_at": [0, 0, 0], "fov_y_deg": 60, "resolution": [64, 64]}
    d = scene([{"type": "point", "position": L.tolist(), "intensity": I.tolist()}], [ground()], mats, cam)
    frame, gb, x = _render(d)
    n, wo = (a.astype(np.float64) for a in (gb.normal, gb.view_dir))
    v = L - x
    dist2 = np.sum(v * v, -1)
    wi = v / np.sqrt(dist2)[..., None]
    f = ggx_brdf(n, wi, wo, [0.2] * 3, [0.7, 0.6, 0.5], 0.3, smith)
    cos = np.clip(np.sum(n * wi, -1), 0, None)
    expected = f * I * (cos / dist2 * (gb.material >= 0))[..., None]
    _check(frame, gb, expected)


def test_occluder_casts_a_shadow():
    blocker = {"type": "quad", "origin": [-0.3, 0.5, -0.3], "edge1": [0, 0, 0.6], "edge2": [0.6, 0, 0],
               "material": "white"}
    d = scene([{"type": "point", "position": [0, 1.0, 0], "intensity": [1, 1, 1]}], [ground(), blocker])
    frame, gb, pos = _render(d)
    img = frame.aovs["direct"][..., 0]
    on_floor = np.abs(pos[..., 1]) < 1e-4
    xz = pos[..., [0, 2]]
    # Floor points whose segment to the light crosses the blocker (|x|,|z| < 0.3 at y = 0.5 means
    # |x|,|z| < 0.6 on the floor) are dark; points well outside are lit.
    shadow = on_floor & np.all(np.abs(xz) < 0.55, -1)
    lit = on_floor & np.any(np.abs(xz) > 0.65, -1)
    assert shadow.sum() > 20 and lit.sum() > 20
    assert np.all(img[shadow] == 0)
    assert np.all(img[lit] > 0)
    # The top of the blocker faces the light and is lit (no self-shadowing from the ray offset).
    top = np.abs(pos[..., 1] - 0.5) < 1e-4
    assert top.sum() > 20 and np.all(img[top] > 0)


def test_a_small_objects_shadow_does_not_depend_on_the_grounds_size():
    """A 10 cm cube under a 45-degree sun: its shadow on the floor is x in (0.05, 0.15) however
    large the ground around it is. The shadow-ray offset scaled with the scene's diameter (1e-4 of
    it), so on a 400 m ground 234 of the 396 floor pixels inside that shadow came out lit; now
    it is 64 float32 ulps of the scene's extent (Tracer.epsilon) and the masks are equal."""
    masks = []
    for half in (2, 200):
        d = scene([{"type": "directional", "direction": [1, -1, 0], "irradiance": [1, 1, 1]}],
                  [ground(half=half), {"type": "box", "min": [-0.05, 0, -0.05], "max": [0.05, 0.1, 0.05],
                                       "material": "white"}],
                  camera={"position": [0.1, 1, 0.0001], "look_at": [0.1, 0, 0], "up": [0, 0, -1], "fov_y_deg": 16,
                          "resolution": [64, 64]})
        with vsgl_cl.Renderer(d) as r:
            gb = raycast.render_gbuffer(r.scene, r.tracer)
            lit = r.render("direct").aovs["direct"][..., 0] > 0
        x = gb.position.astype(np.float64) + gb.frame_origin
        floor = (gb.material >= 0) & (np.abs(x[..., 1]) < 1e-6)
        inside = floor & (np.abs(x[..., 2]) < 0.04) & (x[..., 0] > 0.05) & (x[..., 0] < 0.145)
        assert inside.sum() > 300
        assert not np.any(lit & inside), half
        masks.append(lit & floor)
    np.testing.assert_array_equal(masks[0], masks[1])


@pytest.mark.parametrize("method", ["direct", "vpl", "vpl_visibility"])
def test_two_lights_give_the_sum_of_each_alone(method):
    """Every light with its own shadows (direct.cl reads light l's visibility row) and its own
    RSM faces: a spot and a point light around an occluder, rendered together, equal the sum of
    the two rendered alone."""
    lights = [{"type": "spot", "position": [0.8, 1.2, 0.2], "look_at": [0, 0, 0], "intensity": [3, 2, 1],
               "cutoff_deg": 50, "beam_deg": 30},
              {"type": "point", "position": [-0.6, 0.9, -0.3], "intensity": [1, 2, 3]}]
    objs = [ground(), {"type": "box", "min": [-0.2, 0, -0.2], "max": [0.2, 0.4, 0.2], "material": "white"},
            {"type": "quad", "origin": [-1, 0, -1], "edge1": [0, 1.5, 0], "edge2": [0, 0, 2], "material": "white"}]
    cam = {"position": [0.3, 2.4, 1.6], "look_at": [0, 0.1, 0], "fov_y_deg": 60, "resolution": [32, 32]}
    imgs = []
    for ls in (lights, lights[:1], lights[1:]):
        with vsgl_cl.Renderer(scene(ls, objs, camera=cam), rsm_resolution=16) as r:
            imgs.append(r.render(method).image.astype(np.float64))
    both, a, b = imgs
    peak = both.max()
    assert a.max() > 0.1 * peak and b.max() > 0.1 * peak
    np.testing.assert_allclose(both, a + b, rtol=1e-5, atol=1e-6 * peak)
