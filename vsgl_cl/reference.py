"""The unbiased one-bounce path-traced reference (EVALUATION.md "Ground truth", VSGL_MATH.md §8).

For every camera hit x (shading normal n, view v) and every sample:
1. draw an incident direction wi from a one-sample mixture of cosine-weighted hemisphere sampling
   (probability p = lum(rho_d) / (lum(rho_d) + lum(k_s)), lum = mean of RGB) and GGX
   visible-normal sampling of the half vector h around n for v (Dupuy & Benyoub 2023), wi = the
   reflection of v about h;
2. reject wi below the geometric or the shading horizon at x (the sample then contributes 0);
3. trace the bounce ray with Embree (origin offset by Tracer.epsilon along the geometric normal)
   to the second vertex y, and evaluate the direct light leaving y toward x, L(y -> x), with
   shadow rays (raycast.light_visibility) and the device's own direct kernel (cl_kernels/direct.cl);
4. add f(x; wi, v) (n.wi) / pdf_mix(wi) * L(y -> x), split into the rho_d/pi part
   (indirect_diffuse) and the k_s * GGX part (indirect_glossy).

The estimator is the one-sample mixture ("balance heuristic with one sample") estimator, whose
weight f cos / (p pdf_c + (1 - p) pdf_v) is the same whichever strategy drew wi, so it is
unbiased for every p in [0, 1] (Veach's thesis, 1997, ch. 9: the one-sample model).

BRDF evaluation. f is evaluated by the device BRDF (cl_kernels/ggx.h brdf_eval, the code that
shades the direct light), once with a diffuse-only and once with a specular-only copy of the
material table, so both AOVs use the renderer's exact conventions. The one exception is the
specular term of materials with alpha < ALPHA_DEVICE_MIN: there f_s is a near-delta lobe, and
the device (float32) recomputes h from float32 wi and v, whose rounding (~6e-8) is not small
against alpha (down to 2^-31), so D(h) would be wrong by orders of magnitude. For those
materials the specular weight is computed in float64 in a form where D cancels (D is the peak
height of f_s and of pdf_v alike):

    f_s cos / pdf_mix = q iz / (p iz / (pi D) + (1 - p) / (2 (oz + s_o))),

with q = f_s / D = 1 / (2 (s_i oz + s_o iz)) (height-correlated Smith) or
1 / ((iz + s_i)(oz + s_o)) (separable), s_u = sqrt(a^2 + (1 - a^2) u_z^2) (VSGL_MATH.md §5.2)
and 1 / D = pi t^2 / a^2, t = h_x^2 + h_y^2 + a^2 h_z^2 computed from the sampled h in the
local frame. It never overflows: 1/D <= pi 2^62 in float64. For a VNDF-sampled direction at
alpha -> 0 it tends to G2/G1 / (1 - p) = 1 / (1 - p), the mirror's weight, and for a
cosine-sampled direction off the mirror to ~0, as it must. The device path and this form agree
to float32 rounding wherever both are accurate (tests/test_reference.py checks it at roughness
0.3); every pdf and sampling formula is float64 numpy.

Noise. Per pixel, the mean and M2 of (diffuse + glossy) are merged batch by batch with Chan et
al.'s parallel formula in float64, giving the standard error of the mean
sqrt(M2 / (N (N - 1))). With spp = 1 no variance can be estimated; indirect_stderr is then the
magnitude of the single sample (100 %), a placeholder that marks the image as unconverged.

Random numbers: one numpy Generator(seed); each sample of each valid pixel consumes three
uniforms in (sample, pixel) order, so the samples do not depend on the batch size.
"""
from __future__ import annotations

import numpy as np
from tqdm import tqdm

from . import direct, raycast

# Specular terms of materials with GGX alpha below this are weighted analytically in float64
# (module docstring): at alpha = 2^-6 the float32 half vector's rounding changes D by
# ~2 * 6e-8 / alpha ~ 1e-5 relative, so the device is exact enough above it.
ALPHA_DEVICE_MIN = 2.0 ** -6
# Rays traced per batch when `batch` is None: two Embree chunks (raycast._CHUNK), one per thread,
# and ~100 MB of float64 temporaries.
RAYS_PER_BATCH = 1 << 17
# Smallest denominator of a weight; every real one is far larger (pdfs here are >= ~1e-20).
_TINY = 1e-300


def render_reference(renderer, scene, gbuf, spp: int, seed: int = 0, progress: bool = False,
                     batch: int | None = None) -> dict:
    """One-bounce indirect light by Monte Carlo path tracing (module docstring).

    renderer: a vsgl_cl.Renderer (its runtime, tracer and packed material table are used);
    scene: the Scene being rendered (possibly an animation frame of renderer.scene: its lights are
    used, the geometry and materials are the renderer's); gbuf: the camera raycast.GBuffer.
    spp: samples per pixel, >= 1; seed: of the numpy Generator; progress: show a tqdm bar;
    batch: samples per pixel traced at once (None: about RAYS_PER_BATCH rays per batch).

    -> {"indirect_diffuse": (H, W, 3) float32 radiance [W/(m^2 sr)] through the rho_d/pi term,
        "indirect_glossy": (H, W, 3) float32 through the k_s * GGX term,
        "indirect_stderr": (H, W, 3) float32 standard error of the mean of diffuse + glossy}.
    Pixels that miss (material -1) are 0 in all three."""
    spp = _count("spp", spp)
    if batch is not None:
        batch = _count("batch", batch)
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
    h, w = gbuf.material.shape
    tracer, rt = renderer.tracer, renderer.runtime
    origin = np.asarray(gbuf.frame_origin if gbuf.frame_origin is not None else tracer.origin, np.float64)

    mats = renderer.scene.material_arrays()
    kd_m = mats["diffuse"].astype(np.float64)
    ks_m = mats["specular"].astype(np.float64)
    alpha_m = mats["alpha"].astype(np.float64)
    sep_m = mats["separable"].astype(bool)
    lum_d, lum_s = kd_m.mean(axis=1), ks_m.mean(axis=1)
    lum = lum_d + lum_s
    p_m = np.where(lum > 0, lum_d / np.where(lum > 0, lum, 1.0), 1.0)   # P(cosine sampling)

    # Camera hits that can reflect anything toward the camera.
    mat_all = gbuf.material.reshape(-1)
    n_all = _unit(gbuf.normal.reshape(-1, 3).astype(np.float64))
    v_all = _unit(gbuf.view_dir.reshape(-1, 3).astype(np.float64))
    valid = mat_all >= 0
    mi = np.where(valid, mat_all, 0)
    valid &= (lum[mi] > 0) & (np.sum(n_all * v_all, axis=1) > 0)   # f = 0 if v is below n's horizon
    pix = np.flatnonzero(valid)
    npx = len(pix)

    out_d = np.zeros((h * w, 3))
    out_s = np.zeros((h * w, 3))
    stats = _Welford(npx)
    bar = tqdm(total=spp, disable=not progress, desc="reference", unit="spp", leave=False)
    try:
        if npx:
            px = _Pixels(gbuf, origin, pix, mi[pix], n_all[pix], v_all[pix], kd_m, ks_m, alpha_m, sep_m, p_m)
            ctx = _Device(renderer, scene, origin)
            rng = np.random.default_rng(seed)
            b = batch or max(1, min(spp, RAYS_PER_BATCH // npx))
            sum_d = np.zeros((npx, 3))
            sum_s = np.zeros((npx, 3))
            done = 0
            while done < spp:
                k = min(b, spp - done)
                u = rng.random((k, npx, 3))
                cd, cs = _batch(px, ctx, u.reshape(-1, 3), k)
                cd, cs = cd.reshape(k, npx, 3), cs.reshape(k, npx, 3)
                sum_d += cd.sum(axis=0)
                sum_s += cs.sum(axis=0)
                stats.add(cd + cs)
                done += k
                bar.update(k)
            out_d[pix] = sum_d / spp
            out_s[pix] = sum_s / spp
    finally:
        bar.close()
    err = np.zeros((h * w, 3))
    if npx:
        err[pix] = stats.stderr()
    f = lambda a: np.ascontiguousarray(a.reshape(h, w, 3), np.float32)
    return {"indirect_diffuse": f(out_d), "indirect_glossy": f(out_s), "indirect_stderr": f(err)}


def _count(name, v) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise ValueError(f"{name}: must be an integer >= 1, got {v!r}")
    return int(v)


def _unit(a):
    return a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), _TINY)


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def onb(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tangent frames (t, b) around unit normals n (N, 3) (Duff et al. 2017, vectorised
    raycast.onb): continuous everywhere except at n_z = -1, no division by a small number."""
    s = np.where(n[:, 2] >= 0, 1.0, -1.0)
    a = -1.0 / (s + n[:, 2])
    b = n[:, 0] * n[:, 1] * a
    t = np.stack([1.0 + s * n[:, 0] ** 2 * a, s * b, -s * n[:, 0]], axis=1)
    bb = np.stack([b, s + n[:, 1] ** 2 * a, -n[:, 1]], axis=1)
    return t, bb


# --------------------------------------------------------------------------- sampling (float64)
def sample_cosine(u1, u2) -> np.ndarray:
    """Cosine-weighted direction in the local frame (z = normal), pdf z / pi (Malley's method:
    a uniform point on the unit disc lifted to the hemisphere; pbrt-v4 SampleCosineHemisphere)."""
    r = np.sqrt(u1)
    phi = 2.0 * np.pi * u2
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(1.0 - u1, 0.0))], axis=1)


def sample_vndf(v, alpha, u1, u2) -> np.ndarray:
    """GGX visible normal h for a local view v (v_z > 0), isotropic alpha: Dupuy & Benyoub 2023,
    "Sampling Visible GGX Normals with Spherical Caps" (the same distribution as Heitz 2018,
    D_v(h) = G1(v) max(v.h, 0) D(h) / v_z). Stretch v to the alpha = 1 configuration,
    sample the spherical cap of directions c with c_z >= -v_z, h = unstretch(c + v)."""
    a = alpha[:, None]
    vs = _unit(np.concatenate([a * v[:, :2], v[:, 2:]], axis=1))
    phi = 2.0 * np.pi * u1
    z = (1.0 - u2) * (1.0 + vs[:, 2]) - vs[:, 2]
    st = np.sqrt(np.clip(1.0 - z * z, 0.0, 1.0))
    hs = np.stack([st * np.cos(phi), st * np.sin(phi), z], axis=1) + vs
    h = np.concatenate([a * hs[:, :2], hs[:, 2:]], axis=1)
    ln = np.linalg.norm(h, axis=1, keepdims=True)
    return np.where(ln > _TINY, h / np.maximum(ln, _TINY), np.array([0.0, 0.0, 1.0]))   # c = -vs: measure 0


def smith_s(a2, z):
    """sqrt(alpha^2 + (1 - alpha^2) z^2), the Smith term of VSGL_MATH.md §5.2."""
    return np.sqrt(a2 + (1.0 - a2) * z * z)


def inv_ggx_d(h, a2):
    """1 / D(h) = pi t^2 / alpha^2, t = h_x^2 + h_y^2 + alpha^2 h_z^2, for local unit h with h_z > 0
    (VSGL_MATH.md §5.2; h_x^2 + h_y^2 instead of 1 - h_z^2 keeps it exact near the peak)."""
    t = h[:, 0] ** 2 + h[:, 1] ** 2 + a2 * h[:, 2] ** 2
    return np.pi * t * t / a2


def vndf_pdf_over_d(oz, a2):
    """pdf_v(wi) / D(h) for wi = reflect(v, h): D_v(h) / (4 v.h) = G1(v) D(h) / (4 v_z) with
    G1(v) = 2 v_z / (v_z + s_v) (Heitz 2018, JCGT 7(4), with the reflection Jacobian 1 / (4 v.h))."""
    return 1.0 / (2.0 * (oz + smith_s(a2, oz)))


def specular_over_d(iz, oz, a2, separable):
    """f_s / D = G2 / (4 iz oz): 1 / (2 (s_i oz + s_o iz)) height-correlated, or
    1 / ((iz + s_i)(oz + s_o)) separable (VSGL_MATH.md §5.2, ggx.h ggx_specular)."""
    si, so = smith_s(a2, iz), smith_s(a2, oz)
    return np.where(separable, 1.0 / ((iz + si) * (oz + so)), 0.5 / (si * oz + so * iz))


def mixture_pdf(iz, inv_d, oz, a2, p):
    """p cos/pi + (1 - p) pdf_v: the density of the one-sample mixture (solid angle measure)."""
    return p * iz / np.pi + (1.0 - p) * vndf_pdf_over_d(oz, a2) / inv_d


def specular_weight(iz, inv_d, oz, a2, p, separable):
    """f_s cos / pdf_mix with D cancelled (module docstring): finite for every alpha >= 2^-31."""
    den = p * iz * inv_d / np.pi + (1.0 - p) * vndf_pdf_over_d(oz, a2)
    return specular_over_d(iz, oz, a2, separable) * iz / np.maximum(den, _TINY)


# --------------------------------------------------------------------------- per-batch work
class _Pixels:
    """The valid camera hits, float64, with their local frames and materials."""

    def __init__(self, gbuf, origin, pix, mat, n, v, kd_m, ks_m, alpha_m, sep_m, p_m):
        self.x = gbuf.position.reshape(-1, 3)[pix].astype(np.float64) + origin
        self.ng = _unit(gbuf.geo_normal.reshape(-1, 3)[pix].astype(np.float64))
        self.n, self.v, self.mat = n, v, mat
        self.t, self.b = onb(n)
        self.vl = np.stack([_dot(v, self.t), _dot(v, self.b), _dot(v, n)], axis=1)
        self.vl[:, 2] = np.maximum(self.vl[:, 2], 1e-300)   # > 0 for valid pixels already
        self.alpha = alpha_m[mat]
        self.a2 = self.alpha ** 2
        self.sep = sep_m[mat]
        self.p = p_m[mat]
        self.kd, self.ks = kd_m[mat], ks_m[mat]
        self.device_spec = self.alpha >= ALPHA_DEVICE_MIN


class _Device:
    """What the bounce needs on the renderer's device: lights, split material tables."""

    def __init__(self, renderer, scene, origin):
        self.renderer, self.scene, self.origin = renderer, scene, origin
        self.rt, self.tracer = renderer.runtime, renderer.tracer
        self.lights = self.rt.buffer(direct.pack_lights(scene, origin))
        packed = direct.pack_materials(renderer.scene).reshape(-1, 2, 4)
        diffuse_only, specular_only = packed.copy(), packed.copy()
        diffuse_only[:, 1, :3] = 0.0
        specular_only[:, 0, :3] = 0.0
        self.nmat = len(packed)
        self.split_materials = self.rt.buffer(np.concatenate([diffuse_only, specular_only]).reshape(-1, 4))

    def brdf(self, n, wi, wo, mat):
        """Device f_d and f_s (m, 3) float64 (ggx.h brdf_eval via cl_kernels/probe.cl)."""
        rt = self.rt
        m = len(n)
        npad = rt.padded(2 * m)
        ids = np.full(npad, -1, np.int32)
        ids[:m], ids[m:2 * m] = mat, mat + self.nmat
        two = lambda a: rt.buffer(rt.soa(np.concatenate([a, a]), npad))
        out = rt.buffer(nbytes=npad * 12)
        rt.run("reference_brdf", rt.kernel("probe", "probe_brdf"), (npad // rt.vw,), None, np.int32(npad),
               two(n), two(wi), two(wo), self.split_materials, rt.buffer(ids), out)
        f = rt.unsoa(rt.read(out, (3 * npad,)), 2 * m).astype(np.float64)
        return f[:m], f[m:]

    def radiance(self, hit, pos, ns, ng, mat, wi):
        """L(y -> x) (m, 3) float64: direct light leaving the bounce hits y toward -wi."""
        rt, m = self.rt, len(hit)
        ok = hit & (mat >= 0)
        f3 = lambda a: np.ascontiguousarray(a.reshape(m, 1, 3), np.float32)
        gb = raycast.GBuffer(position=f3(np.where(ok[:, None], pos - self.origin, 0.0)),
                             normal=f3(np.where(ok[:, None], ns, 0.0)), geo_normal=f3(np.where(ok[:, None], ng, 0.0)),
                             material=np.where(ok, mat, -1).astype(np.int32).reshape(m, 1), view_dir=f3(-wi),
                             frame_origin=self.origin)
        vis = raycast.light_visibility(self.scene, self.tracer, gb)
        up = self.renderer._upload_gbuffer(gb)
        n0 = len(rt.events)
        # Always the full kernel: the glossy reflection of direct light at y (light -> glossy y -> x)
        # is part of the truth whether or not the camera sees glossy receivers.
        buf = direct.render_direct(rt, up, self.lights, self.renderer._materials, len(self.scene.lights), vis,
                                   {"HAVE_GLOSSY_RECEIVERS": 1})
        # The frame's timings (Runtime.collect_timings) get this stage's device time under its own name.
        rt.events[n0:] = [("reference_direct", ev) for _, ev in rt.events[n0:]]
        return rt.unsoa(rt.read(buf, (3 * up["npad"],)), m).astype(np.float64)


def _batch(px: _Pixels, dev: _Device, u: np.ndarray, k: int):
    """Contributions (k * npx, 3) to the diffuse and glossy AOVs of k samples of every pixel."""
    npx = len(px.mat)
    idx = np.tile(np.arange(npx), k)
    vl, a2, p = px.vl[idx], px.a2[idx], px.p[idx]
    oz = vl[:, 2]
    use_cos = u[:, 0] < p
    c, g = np.flatnonzero(use_cos), np.flatnonzero(~use_cos)   # each strategy only where it was drawn
    wl = np.empty_like(vl)
    hl = np.empty_like(vl)
    wl[c] = sample_cosine(u[c, 1], u[c, 2])
    hl[c] = _unit(wl[c] + vl[c])
    hl[g] = sample_vndf(vl[g], px.alpha[idx[g]], u[g, 1], u[g, 2])   # the sampled h exactly
    wl[g] = 2.0 * _dot(vl[g], hl[g])[:, None] * hl[g] - vl[g]
    iz = wl[:, 2]
    n = px.n[idx]
    wi = _unit(wl[:, :1] * px.t[idx] + wl[:, 1:2] * px.b[idx] + wl[:, 2:] * n)
    accept = (iz > 0) & (_dot(wi, px.ng[idx]) > 0) & (hl[:, 2] > 0)
    cd = np.zeros((len(idx), 3))
    cs = np.zeros((len(idx), 3))
    a = np.flatnonzero(accept)
    if len(a) == 0:
        return cd, cs
    ia = idx[a]
    iz, oz, a2, p, hl, wi = iz[a], oz[a], a2[a], p[a], hl[a], wi[a]
    inv_d = inv_ggx_d(hl, a2)
    pdf = mixture_pdf(iz, inv_d, oz, a2, p)
    # Bounce ray, from x offset toward wi's side (accepted: wi . ng > 0).
    o = px.x[ia] + px.ng[ia] * dev.tracer.epsilon
    hit, pos, ns, ngy, maty = dev.tracer.surface(o, wi)
    L = dev.radiance(hit, pos, ns, ngy, maty, wi)
    fd, fs = dev.brdf(n[a], wi, px.v[ia], px.mat[ia])
    scale = (iz / np.maximum(pdf, _TINY))[:, None]
    wd = fd * scale
    ws_analytic = px.ks[ia] * specular_weight(iz, inv_d, oz, a2, p, px.sep[ia])[:, None]
    ws = np.where(px.device_spec[ia][:, None], fs * scale, ws_analytic)
    cd[a] = wd * L
    cs[a] = ws * L
    return cd, cs


class _Welford:
    """Per-pixel mean and M2 of the sample values, merged batch by batch (Chan et al. 1979)."""

    def __init__(self, n):
        self.count = 0
        self.mean = np.zeros((n, 3))
        self.m2 = np.zeros((n, 3))
        self.first = np.zeros((n, 3))   # |sample| when there is only one (spp = 1)

    def add(self, c):   # c: (k, n, 3)
        k = len(c)
        mb = c.mean(axis=0)
        m2b = np.sum((c - mb) ** 2, axis=0)
        if self.count == 0:
            self.first = np.abs(mb)
        tot = self.count + k
        delta = mb - self.mean
        self.mean = self.mean + delta * (k / tot)
        self.m2 = self.m2 + m2b + delta * delta * (self.count * k / tot)
        self.count = tot

    def stderr(self):
        if self.count < 2:
            return self.first
        return np.sqrt(np.maximum(self.m2, 0.0) / (self.count * (self.count - 1.0)))
