"""RSM flux against analytic totals (VSGL_MATH.md §2.2) and the per-texel contents (§2.1)."""
import math

import numpy as np
import pytest

import vsgl_cl
from vsgl_cl import raycast
from oracles import spot_cone_flux
from scenes_util import closed_box, ground, scene


def _rsms(d, n):
    s = vsgl_cl.load_scene(d)
    t = raycast.Tracer(s)
    try:
        return s, raycast.render_rsms(s, n, t)
    finally:
        t.close()


def _total(rsms, key="flux"):
    return sum(getattr(r, key).astype(np.float64).sum(axis=(0, 1)) for r in rsms)


@pytest.mark.parametrize("cutoff,beam", [(50, 35), (30, 30), (60, 0)])
def test_spot_flux_is_the_cone_integral(cutoff, beam):
    I = np.array([8.0, 4.0, 2.0])
    d = scene([{"type": "spot", "position": [0, 1, 0], "direction": [0.1, -1, 0.05], "intensity": I.tolist(),
                "cutoff_deg": cutoff, "beam_deg": beam}], [ground(half=50)])
    _, rsms = _rsms(d, 256)
    assert len(rsms) == 1 and rsms[0].projection == "perspective"
    # Exact texel solid angles; the falloff is sampled at texel centres, whose error at the cone
    # edge and the beam kink is O(1/N^2) overall: ~1e-5 at N = 256, well inside 1e-3.
    np.testing.assert_allclose(_total(rsms), spot_cone_flux(I, cutoff, beam), rtol=1e-3)


@pytest.mark.parametrize("cutoff", [85.0, 89.9])
def test_wide_spot_lights_what_its_cone_lights(cutoff):
    """A spot of cutoff = beam near 90 degrees below a ceiling lights it as a point light does:
    the ceiling's flux in the RSM is I times its solid angle (4 atan(u^2 / sqrt(1 + 2 u^2)) for a
    square of half-width u h at height h, all inside the cone), and the floor's one-bounce VPL
    light equals the point light's. Texels evenly spaced on the image plane lost it all at 89.9
    degrees (the centre rays of the 1.4 sr centre texels missed the ceiling) and 18% at 85 degrees
    with N = 16; evenly spaced in angle, no texel inside the cone exceeds 0.15 sr at N = 16 (it
    was 0.74 and 1.55 sr; the largest now are in the corners, near 90 degrees in both directions)."""
    p, n = [0.3, 0.5, 0.2], 64
    plates = [ground(half=2.0, material="white"), {"type": "quad", "origin": [-2, 1, -2], "edge1": [4, 0, 0],
                                                   "edge2": [0, 0, 4], "material": "white"}]
    spot = {"type": "spot", "position": p, "direction": [0, 1, 0], "intensity": [1, 1, 1],
            "cutoff_deg": cutoff, "beam_deg": cutoff}
    cam = {"position": [0, 0.9, 0.001], "look_at": [0, 0, 0], "up": [0, 0, -1], "fov_y_deg": 30, "resolution": [8, 8]}
    s, rsms = _rsms(scene([spot], plates, camera=cam), n)
    r = rsms[0]
    dw, weight, _ = raycast._spot_texels(tuple(s.lights[0].direction), cutoff, cutoff, 16)
    assert dw[weight > 0].max() < 0.15
    on_ceiling = r.position[..., 1].astype(np.float64) + r.frame_origin[1] > 0.99
    # the ceiling's corners are 0.5 up and (2.3, 2.2) / (1.7, 1.8) across: four rectangles
    omega = sum(math.atan(a * b / math.sqrt(1 + a * a + b * b)) for a in (2.3 / 0.5, 1.7 / 0.5) for b in (2.2 / 0.5, 1.8 / 0.5))
    np.testing.assert_allclose(r.flux[..., 0][on_ceiling].astype(np.float64).sum(), omega, rtol=0.01)
    point = scene([{"type": "point", "position": p, "intensity": [1, 1, 1]}], plates, camera=cam)
    ind = {}
    for name, d in (("spot", scene([spot], plates, camera=cam)), ("point", point)):
        with vsgl_cl.Renderer(vsgl_cl.load_scene(d), rsm_resolution=32) as rr:
            ind[name] = rr.render("vpl").aovs["indirect"].astype(np.float64).mean()
    np.testing.assert_allclose(ind["spot"], ind["point"], rtol=0.01)


def test_point_flux_is_four_pi_i():
    I = np.array([1.0, 2.0, 3.0])
    d = scene([{"type": "point", "position": [0.2, -0.1, 0.3], "intensity": I.tolist()}], [closed_box(1.0)])
    _, rsms = _rsms(d, 64)
    assert [r.face for r in rsms] == list(range(6)) and all(r.projection == "cube" for r in rsms)
    assert all((r.material >= 0).all() for r in rsms)   # the closed box catches every texel
    np.testing.assert_allclose(_total(rsms), 4 * np.pi * I, rtol=1e-3)
    # Per-texel solid angles are exact, so the sum is exact up to float32 rounding.
    np.testing.assert_allclose(_total(rsms), 4 * np.pi * I, rtol=1e-5)


@pytest.mark.parametrize("direction", [[0, -1, 0], [0.4, -1, 0.3]])
def test_directional_flux_is_irradiance_times_area(direction):
    E = np.array([2.0, 1.0, 0.5])
    w = np.array(direction, float) / np.linalg.norm(direction)
    # A 2 x 3 plate inside a much larger, light-blocking-free scene bound: the plate's projected
    # area perpendicular to the light is 6 * |cos|.
    plate = {"type": "quad", "origin": [-1, 0, -1.5], "edge1": [0, 0, 3], "edge2": [2, 0, 0], "material": "white"}
    d = scene([{"type": "directional", "direction": w.tolist(), "irradiance": E.tolist()}], [plate])
    _, rsms = _rsms(d, 512)
    r = rsms[0]
    assert r.projection == "orthographic"
    want = E * 6.0 * abs(w[1])
    # Texels are sampled at their centres: the plate's outline cuts ~4N boundary texels, an error
    # of ~perimeter x texel size / area (0 for the axis-aligned case, < 1e-3 at N = 512 otherwise).
    np.testing.assert_allclose(_total(rsms), want, rtol=1e-3)


def test_reflected_flux_and_empty_texels():
    mats = {"white": {"diffuse": [0.5, 0.4, 0.3], "specular": [0.2, 0.3, 0.4], "roughness": 0.4}}
    # A spot's texels are evenly spaced in angle (raycast._spot_texels): at a 45 degree cutoff and
    # N = 64, tan(10 x 90/64 degrees) at distance 1 is 10 texels off the axis, so the plate's edges
    # are texel edges.
    h = math.tan(math.radians(10 * 90 / 64))
    small = {"type": "quad", "origin": [-h, 0, -h], "edge1": [0, 0, 2 * h], "edge2": [2 * h, 0, 0], "material": "white"}
    d = scene([{"type": "spot", "position": [0, 1, 0], "direction": [0, -1, 0], "intensity": [1, 1, 1],
                "cutoff_deg": 45}], [small], mats)
    _, (r,) = _rsms(d, 64)
    hit = r.material >= 0
    assert 0 < hit.mean() < 0.5
    for a in (r.position, r.normal, r.to_light, r.flux, r.flux_diffuse, r.flux_specular, r.footprint, r.roughness):
        assert np.all(np.isfinite(a))
    assert np.all(r.flux[~hit] == 0) and np.all(r.flux_diffuse[~hit] == 0) and np.all(r.flux_specular[~hit] == 0)
    assert np.all(r.footprint[~hit] == 0)
    np.testing.assert_allclose(r.flux_diffuse, r.flux * [0.5, 0.4, 0.3], rtol=1e-6)
    np.testing.assert_allclose(r.flux_specular, r.flux * [0.2, 0.3, 0.4], rtol=1e-6)
    assert np.allclose(r.roughness[hit], 0.4)
    # Normals face the light; to_light points from the texel to the light.
    assert np.all(np.sum(r.normal * r.to_light, -1)[hit] > 0)
    tl = np.array([0, 1, 0]) - (r.position + r.frame_origin)[hit]
    np.testing.assert_allclose(r.to_light[hit], tl / np.linalg.norm(tl, axis=-1, keepdims=True), atol=1e-5)
    # Footprints of the hit texels tile the plate: total area (2 h)^2 (centre-sampled d^2/cos per
    # texel: O(1/N^2) error).
    assert hit.sum() == 20 * 20
    assert r.footprint.sum() == pytest.approx((2 * h) ** 2, rel=1e-3)


def test_rsm_row_zero_is_the_top_of_the_light_image():
    """Texel directions follow the light frame: the up vector of the ONB at row 0."""
    d = scene([{"type": "spot", "position": [0, 1, 0], "direction": [0, -1, 0], "intensity": [1, 1, 1],
                "cutoff_deg": 45}], [ground(half=10)])
    s, (r,) = _rsms(d, 16)
    pos = r.position + r.frame_origin
    t, b = raycast.onb(np.array([0.0, -1.0, 0.0]))
    top = pos[0].mean(axis=0) @ b
    bottom = pos[-1].mean(axis=0) @ b
    left = pos[:, 0].mean(axis=0) @ t
    right = pos[:, -1].mean(axis=0) @ t
    assert top > 0 > bottom and right > 0 > left
    assert math.isclose(float(np.abs(pos[..., 1]).max()), 0.0, abs_tol=1e-6)


def test_rsms_still_hit_at_the_coordinate_limit():
    """A closed box whose walls reach scene.COORD_MAX: every RSM texel of the point light inside
    hits a wall, as at unit size (Embree found 5 of 256 texels of a room scaled by 1e13 and none
    at 1e14, which the limit keeps out)."""
    from vsgl_cl.scene import COORD_MAX

    s = COORD_MAX
    d = scene([{"type": "point", "position": [0.2 * s, -0.1 * s, 0.3 * s], "intensity": [1.0, 1.0, 1.0]}],
              [closed_box(s)], camera={"position": [0, 0, 0.5 * s], "look_at": [0, 0, 0], "fov_y_deg": 60,
                                       "resolution": [8, 8]})
    _, rsms = _rsms(d, 16)
    assert all((r.material >= 0).all() for r in rsms)
    np.testing.assert_allclose(_total(rsms), 4 * np.pi * np.ones(3), rtol=1e-5)


@pytest.mark.parametrize("direction", [[0, -1, 0], [0.4, -1, 0.3]])
def test_directional_footprints_tile_the_plate(direction):
    """A directional light's texel footprints (texel area / cos) add up to the lit plate's area
    (footprints multiplied by the cosine passed the suite; only the spot's were checked)."""
    w = np.array(direction, float) / np.linalg.norm(direction)
    plate = {"type": "quad", "origin": [-1, 0, -1.5], "edge1": [0, 0, 3], "edge2": [2, 0, 0], "material": "white"}
    s = vsgl_cl.load_scene(scene([{"type": "directional", "direction": w.tolist(), "irradiance": [1, 1, 1]}], [plate]))
    t = raycast.Tracer(s)
    try:
        (r,) = raycast.render_rsms(s, 256, t)
    finally:
        t.close()
    assert r.footprint.astype(np.float64).sum() == pytest.approx(6.0, rel=1e-2)
