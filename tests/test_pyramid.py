"""The device moment pyramid against a float64 numpy reduction, level by level (VSGL_MATH.md §3.1-3.2, §3.5)."""
import numpy as np
import pytest

from vsgl_cl import pyramid
from oracles import central_moments, reduce_moments, rsm_moments
from scenes_util import LIGHTS, glossy_room, pipeline


@pytest.mark.parametrize("light", sorted(LIGHTS))
def test_pyramid_matches_float64_reduction_at_every_level(light):
    r, rsms, vpls, pyr = pipeline(glossy_room(LIGHTS[light]), 32)
    assert pyr.nfaces == (6 if light == "point" else 1) and pyr.levels == 6
    want0 = [rsm_moments(x) for x in rsms]
    for level in range(pyr.levels):
        got = pyramid.read_level(r.runtime, pyr, level)
        for f, w0 in enumerate(want0):
            want = central_moments(reduce_moments(w0, level))
            for lobe in ("diffuse", "specular"):
                w = want[f"weight_{lobe}"]
                for k in ("flux", "dir", "weight"):
                    g, v = got[f"{k}_{lobe}"][f].astype(np.float64), want[f"{k}_{lobe}"]
                    # float32 per-texel moments (~1e-6 relative; the Banerjee root of sharp specular
                    # lobes ~3e-8 absolute) summed over up to 4^5 texels: 2e-5 of the field's scale.
                    scale = np.abs(central_moments(w0)[f"{k}_{lobe}"]).max() * (1 << 2 * level) + 1e-30
                    np.testing.assert_allclose(g, v, rtol=1e-4, atol=2e-5 * scale, err_msg=f"{k}_{lobe} {level} {f}")
                # Chan's merge: no cancellation against |y - o|^2 (raw moment sums lost 1e-3 here).
                # What is left grows with |mu| / texel spacing (each texel's float32 mean is rounded
                # on its own): 1.6e-5 of M at N = 512 near a spot, 3.6e-5 at 1024 (review).
                lit = w > 0
                g = got[f"mean_{lobe}"][f].astype(np.float64)
                np.testing.assert_allclose(g[lit], want[f"mean_{lobe}"][lit], rtol=0, atol=2e-6,
                                           err_msg=f"mean_{lobe} {level} {f}")
                assert np.isfinite(g).all()
                g = got[f"m2_{lobe}"][f].astype(np.float64)
                np.testing.assert_allclose(g, want[f"m2_{lobe}"], rtol=2e-5, atol=0, err_msg=f"m2_{lobe} {level} {f}")
    r.close()


def test_top_level_holds_the_total_flux():
    r, rsms, vpls, pyr = pipeline(glossy_room(LIGHTS["point"]), 16)
    top = pyramid.read_level(r.runtime, pyr, pyr.levels - 1)
    np.testing.assert_allclose(top["flux_diffuse"].sum(axis=(0, 1, 2)), vpls.total_flux[0], rtol=1e-5)
    np.testing.assert_allclose(top["flux_specular"].sum(axis=(0, 1, 2)), vpls.total_flux[1], rtol=1e-5)
    assert vpls.total_flux[1].sum() > 0.05 * vpls.total_flux[0].sum()   # the scene has glossy reflectors
    r.close()


def test_moments_are_relative_to_the_light():
    """Texel positions enter relative to the face's local origin (§3.5), so moving the scene far
    from the world origin leaves the moments unchanged."""
    base = glossy_room(LIGHTS["spot"])
    shifted = glossy_room(dict(LIGHTS["spot"], position=[1e4 + 0.2, 1e4 + 1.9, 1e4 + 0.1],
                               look_at=[1e4, 1e4, 1e4]))
    for o in shifted["objects"]:
        for key in ("origin", "min", "max"):
            if key in o:
                o[key] = [c + 1e4 for c in o[key]]
    tops = []
    for d in (base, shifted):
        r, rsms, vpls, pyr = pipeline(d, 32)
        tops.append(pyramid.read_level(r.runtime, pyr, 3))
        r.close()
    for k in tops[0]:
        scale = np.abs(tops[0][k]).max()
        np.testing.assert_allclose(tops[1][k], tops[0][k], rtol=1e-4, atol=1e-5 * scale, err_msg=k)


@pytest.mark.parametrize("light, n", [("point", 2), ("point", 8), ("spot", 16), ("spot", 64)])
def test_fused_reduction_is_the_level_by_level_merge(light, n, monkeypatch):
    """mip_reduce does 1-3 levels per launch (pyramid.reduce_plan) in the order of one level per
    launch: every level equals the one-level-per-launch pyramid bit for bit, and its flux,
    direction and weight sums are ((c00 + c01) + c10) + c11 of the level below in float32."""
    plan = pyramid.reduce_plan(int(np.log2(n)))
    assert [l for l, _ in plan] == list(np.cumsum([0] + [d for _, d in plan])[:-1]) and all(1 <= d <= 3 for _, d in plan)
    assert len(plan) == -(-int(np.log2(n)) // 3)   # as few launches as 3 levels each allow
    assert sum(d for _, d in plan) == int(np.log2(n))
    r, rsms, vpls, pyr = pipeline(glossy_room(LIGHTS[light]), n)
    try:
        shape = (pyr.nfaces, pyr.face_stride, pyr.stride, 4)
        raw = r.runtime.read(pyr.buffer, shape)
        monkeypatch.setattr(pyramid, "reduce_plan", lambda levels: [(l, 1) for l in range(levels)])
        single = r.runtime.read(pyramid.build_pyramid(r.runtime, vpls).buffer, shape)
        np.testing.assert_array_equal(raw.view(np.uint32), single.view(np.uint32))
        level = lambda l: raw[:, pyr.offsets[l]: pyr.offsets[l] + (n >> l) ** 2].reshape(pyr.nfaces, n >> l, n >> l, -1, 4)
        linear = lambda a: np.concatenate([a[..., 0::3, :3], a[..., 1::3, :]], axis=-1)   # P, D and w of each block
        want = linear(level(0))
        for l in range(1, pyr.levels):
            want = ((want[:, 0::2, 0::2] + want[:, 0::2, 1::2]) + want[:, 1::2, 0::2]) + want[:, 1::2, 1::2]
            np.testing.assert_array_equal(linear(level(l)), want, err_msg=f"level {l}")
    finally:
        r.close()


def _edge_case_vpls(n, faces, seed=3):
    """(faces * n^2, 5, 4) random VPL records with the specular lobe's hard cases mixed in:
    alpha 0 and 1, w_i = n and -n (m underflows in length(), §7 #12), zero normal and light vectors."""
    rng = np.random.default_rng(seed)
    t = faces * n * n
    unit = lambda: (lambda a: a / np.linalg.norm(a, axis=1, keepdims=True))(rng.standard_normal((t, 3)))
    v = np.zeros((t, 5, 4), np.float32)
    v[:, 0, :3], v[:, 0, 3] = rng.uniform(-5, 5, (t, 3)), rng.uniform(0, 0.01, t)
    v[:, 1, :3], v[:, 2, :3] = unit(), unit()
    v[:, 1, 3] = np.exp(rng.uniform(np.log(1e-12), 0, t))
    v[::7, 1, 3], v[::11, 1, 3] = 0.0, 1.0
    v[::13, 2, :3], v[::17, 2, :3] = v[::13, 1, :3], -v[::17, 1, :3]
    v[::19, 1, :3], v[::23, 2, :3] = 0.0, 0.0
    v[:, 3, :3], v[:, 4, :3] = rng.uniform(0, 1, (t, 3)), rng.uniform(0, 1, (t, 3))
    v[::5, 3:, :3] = 0.0
    return v


@pytest.mark.parametrize("n, faces", [(2, 6), (4, 1), (32, 2)])
def test_moment_lanes_equal_one_texel_per_work_item(n, faces):
    """rsm_moments runs VW texels per work-item in SIMD lanes (a face's last lanes past its texels
    store nothing): the pyramid equals the VW = 1 build's bit for bit, hard cases included. The
    lanes compute PoCL's float3 dot() and length() (rsm_mip.cl lane_dot): on other OpenCL
    implementations (Intel's CPU runtime fuses its dot) the builds agree to a few ulp."""
    from vsgl_cl.device import Runtime
    recs = _edge_case_vpls(n, faces)
    origins = np.zeros((faces, 4), np.float32)
    origins[:, :3] = np.random.default_rng(1).uniform(-1, 1, (faces, 3))
    got = {}
    for vw in (1, 16):
        rt = Runtime(vector_width=vw)
        vpls = pyramid.VPLs(rt.buffer(recs.reshape(-1, 4)), len(recs), n, faces, rt.buffer(origins), origins,
                            np.array([[0, faces]], np.int32), np.zeros((2, 3)))
        pyr = pyramid.build_pyramid(rt, vpls)
        got[vw] = rt.read(pyr.buffer, (faces, pyr.face_stride, pyr.stride, 4))
    assert np.isfinite(got[1]).all()
    if "PoCL" in rt.device.platform.version:
        np.testing.assert_array_equal(got[16].view(np.uint32), got[1].view(np.uint32))
    else:   # measured on intel-opencl-rt 2026.2: <= 2.1e-7 absolute, 1e-7 of the largest value
        np.testing.assert_allclose(got[16], got[1], rtol=1e-6, atol=1e-6 * float(np.abs(got[1]).max()))


def test_vpl_records_are_the_rsm_fields_whatever_their_layout():
    """pack_vpls copies each texel's fields into its record (rsm_mip.cl layout) the same from
    raycast's plane-backed views and from contiguous (N, N, 3) rows (an RSM a user built)."""
    import dataclasses

    r, rsms, vpls, pyr = pipeline(glossy_room(LIGHTS["point"]), 16)
    try:
        scene = r.scene
        rows = [dataclasses.replace(x, **{f: np.ascontiguousarray(getattr(x, f)) for f in
                                          ("position", "normal", "to_light", "flux_diffuse", "flux_specular")})
                for x in rsms]
        assert not rsms[0].position.flags.c_contiguous and rows[0].position.flags.c_contiguous
        sep = scene.material_arrays()["separable"].astype(np.float32)
        f0 = next(k for k, x in enumerate(rsms) if np.any(sep[x.material] > 0))
        empty = rsms[f0].material.copy().reshape(-1)
        gone = np.flatnonzero(sep[empty] > 0)[:3]
        empty[gone] = -1   # empty texels where the material was separable (the room is closed)
        rsms[f0], rows[f0] = (dataclasses.replace(x, material=empty.reshape(16, 16)) for x in (rsms[f0], rows[f0]))
        got, want = pyramid.pack_vpls(rsms, scene), pyramid.pack_vpls(rows, scene)
        np.testing.assert_array_equal(got, want)
        n = 16 * 16
        for k, f in enumerate(("position", "normal", "to_light", "flux_diffuse", "flux_specular")):
            np.testing.assert_array_equal(got[:n, k, :3], getattr(rsms[0], f).reshape(n, 3))
        np.testing.assert_array_equal(got[:n, 0, 3], rsms[0].footprint.reshape(n))
        np.testing.assert_array_equal(got[:n, 1, 3], rsms[0].roughness.reshape(n) ** 2)
        mat = np.concatenate([x.material.reshape(-1) for x in rsms])
        np.testing.assert_array_equal(got[:, 2, 3], np.where(mat >= 0, sep[np.maximum(mat, 0)], 0))
        assert set(got[:, 2, 3]) == {0.0, 1.0} and len(gone) == 3 and np.all(got[f0 * n + gone, 2, 3] == 0)
        assert np.all(got[:, 3:, 3] == 0)
    finally:
        r.close()


MIX_KERNEL = """#include "vsgl_generate.cl"
__kernel void t_mix(__global const float4 *a, __global const float4 *b, __global const float *s, __global float4 *out) {
    int i = get_global_id(0);
    store_rec(out + MOMENT_STRIDE * i, mix_moments(load_moments(a, i), load_moments(b, i), s[2 * i], s[2 * i + 1]));
}
"""


def _random_records(rng, n, lobes, w_exp):
    """(n, 3 * lobes, 4) float32 records (P, M) (D, w) (mu, 0) of random blocks with weights 10^w_exp."""
    rec = np.zeros((n, 3 * lobes, 4), np.float32)
    for j in range(lobes):
        p = rng.uniform(0, 1, (n, 3)) * 10.0 ** w_exp[:, None]
        w = p.astype(np.float32).sum(-1)
        rec[:, 3 * j, :3], rec[:, 3 * j + 1, 3] = p, w
        rec[:, 3 * j, 3] = w * rng.uniform(0, 0.01, n)                  # M: w times a variance trace
        rec[:, 3 * j + 1, :3] = w[:, None] * rng.uniform(-0.5, 0.5, (n, 3))
        rec[:, 3 * j + 2, :3] = rng.uniform(-3, 3, (n, 3))               # means
    return rec


@pytest.mark.parametrize("lobes", [(1, 1), (1, 0), (0, 1)])
def test_mixture_of_two_records_is_chans_merge(lobes):
    """mix_moments (vsgl_generate.cl; FIS lerps two levels with it, generate_two merges faces) against
    the float64 moments of the weighted mixture sa A + sb B: weights, flux and D scale and add, the
    mean is the weighted mean, M = sa M_a + sb M_b + sum s w |mu - mu_ab|^2. Random scales
    (FIS: 1 - t and t / 4^k), one side 0, both 0, and weights from 1e3 down to 1e-36 (and
    subnormal ones, which must only stay finite)."""
    from vsgl_cl.device import Runtime

    rt = Runtime()
    defines = {**rt.base_defines, "VW": 1, "HAVE_DIFFUSE_LOBES": lobes[0], "HAVE_SPECULAR_LOBES": lobes[1]}
    prog = rt.build_source(MIX_KERNEL, defines, label="t_mix")
    rng = np.random.default_rng(7)
    n, nl = 4096, sum(lobes)
    w_exp = rng.choice([3.0, 0.0, -5.0, -20.0, -36.0, -39.0, -41.0], n)   # below -38: subnormal weights
    a, b = _random_records(rng, n, nl, w_exp), _random_records(rng, n, nl, w_exp + rng.uniform(-2, 2, n))
    t, k = rng.uniform(0, 1, n), rng.integers(1, 4, n)
    s = np.stack([1 - t, t / 4.0 ** k], 1)
    s[:64] = [1, 0]
    s[64:128] = [0, 1]
    s[128:160] = [0, 0]
    s[160:224] = [1, 1]
    s = s.astype(np.float32)
    out = rt.buffer(nbytes=a.nbytes)
    prog.t_mix(rt.queue, (n,), None, rt.buffer(a.reshape(-1, 4)), rt.buffer(b.reshape(-1, 4)), rt.buffer(s.reshape(-1)), out)
    got = rt.read(out, a.shape).astype(np.float64)
    assert np.isfinite(got).all()
    s64, A, B = s.astype(np.float64), a.astype(np.float64), b.astype(np.float64)
    for j in range(nl):
        sa, sb = s64[:, :1], s64[:, 1:]
        wa, wb = sa[:, 0] * A[:, 3 * j + 1, 3], sb[:, 0] * B[:, 3 * j + 1, 3]
        W = wa + wb
        # linear parts (flux, D, w): two float32 roundings of each term (D's signed terms may
        # cancel), 1e-6 of their sizes, or 2 subnormal steps of 1.4e-45
        for g, x, y in ((got[:, 3 * j, :3], A[:, 3 * j, :3], B[:, 3 * j, :3]), (got[:, 3 * j + 1], A[:, 3 * j + 1], B[:, 3 * j + 1])):
            assert np.all(np.abs(g - (sa * x + sb * y)) <= 1e-6 * (np.abs(sa * x) + np.abs(sb * y)) + 3e-45)
        lit = W > 0
        ma, mb = A[:, 3 * j + 2, :3], B[:, 3 * j + 2, :3]
        mu = (wa[lit, None] * ma[lit] + wb[lit, None] * mb[lit]) / W[lit, None]
        normal = W[lit] > 1e-30
        np.testing.assert_allclose(got[lit, 3 * j + 2, :3][normal], mu[normal], rtol=0, atol=6e-6)
        # subnormal weights carry a few bits, and their products w mu fewer: finite, that is all.
        # The pyramid's weight scale (pyramid.weight_scale) keeps real weights normal.
        np.testing.assert_array_equal(got[~lit, 3 * j + 2, :3], ma[~lit])   # no weight: a's mean, finite
        m2 = sa[:, 0] * A[:, 3 * j, 3] + sb[:, 0] * B[:, 3 * j, 3]
        m2[lit] += wa[lit] * np.sum((ma[lit] - mu) ** 2, -1) + wb[lit] * np.sum((mb[lit] - mu) ** 2, -1)
        normal = W > 1e-30
        np.testing.assert_allclose(got[normal, 3 * j, 3], m2[normal], rtol=1e-5, atol=0)
        assert np.all(got[:, 3 * j, 3] >= 0)


@pytest.mark.parametrize("intensity", [3.0, 1e-36, 1e24])
def test_weights_are_scaled_to_a_total_near_one(intensity):
    """pyramid.weight_scale: the stored weights sum to [0.5, 1) whatever the light's brightness (a
    1e-36 W/sr light's raw flux weights are subnormal, a 1e24 one's second moments near FLT_MAX),
    and read_level gives the moments back in flux units, exactly (a power of two)."""
    from vsgl_cl.pyramid import weight_scale

    d = glossy_room(dict(LIGHTS["spot"], intensity=[intensity] * 3))
    r, rsms, vpls, pyr = pipeline(d, 16)
    try:
        s = pyr.weight_scale
        assert s == weight_scale(vpls.total_flux) and np.log2(s) == int(np.log2(s))
        raw = r.runtime.read(pyr.buffer, (pyr.nfaces, pyr.face_stride, pyr.stride, 4))
        top = raw[:, pyr.offsets[-1]]
        assert 0.5 <= top[:, 1::3, 3].astype(np.float64).sum() < 1.0   # w of each lobe kind, all faces
        got = pyramid.read_level(r.runtime, pyr, 0)
        want = central_moments(rsm_moments(rsms[0]))
        np.testing.assert_allclose(got["weight_diffuse"][0], want["weight_diffuse"], rtol=1e-6, atol=0)
        np.testing.assert_allclose(got["flux_diffuse"][0], want["flux_diffuse"], rtol=1e-6, atol=0)
    finally:
        r.close()
