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
    # Half width 0.25 at distance 1 is exactly 8 texels of 2/64: the plate's edges are texel edges.
    small = {"type": "quad", "origin": [-0.25, 0, -0.25], "edge1": [0, 0, 0.5], "edge2": [0.5, 0, 0], "material": "white"}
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
    # Footprints of the hit texels tile the plate: total area 0.25 (centre-sampled d^2/cos per texel:
    # O(1/N^2) error).
    assert hit.sum() == 16 * 16
    assert r.footprint.sum() == pytest.approx(0.25, rel=1e-3)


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
