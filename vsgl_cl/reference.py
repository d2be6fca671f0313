"""The unbiased one-bounce path-traced reference (EVALUATION.md "Ground truth", VSGL_MATH.md §8).

It estimates, for every pixel, the average over the pixel's footprint on its centre's surface
("What is estimated" below) of the one-bounce indirect radiance at camera hits x (shading normal
n, view v), L(x -> v) = int f(x; wi, v) (n.wi) L_d(y -> x) dwi, where y is the surface seen from
x along wi and L_d(y -> x) is y's direct light (point, spot and directional lights, with shadow
rays). Paths are camera <- x <- y <- light; three sampling strategies generate them and are
combined by multiple importance sampling.

Camera vertex. Each sample of pixel j traces a camera ray through a uniform point of the pixel
  (the pinhole of raycast.camera_rays); its hit x is kept where it lies on the centre's surface
  S_j (_Pixels.same_surface); else the sample has no camera vertex, and only the light-traced
  splats that land in the pixel are in it ("What is estimated" says how the pixel's sum is
  normalised). C and A start from it.
C, camera (the former estimator, alone before). From x draw wi by a one-sample mixture of
  cosine-weighted hemisphere sampling (probability p = lum(rho_d) / (lum(rho_d) + lum(k_s)),
  lum = mean of RGB) and GGX visible-normal sampling of the half vector h around n for v (Dupuy &
  Benyoub 2023), wi = the reflection of v about h; reject wi below the geometric or the shading
  horizon; trace it with Embree (origin offset by Tracer.epsilon along the geometric normal) to
  y, and add next-event estimation of every light at y. The one-sample mixture weight
  f cos / (p pdf_c + (1 - p) pdf_v) is the same whichever component drew wi (Veach 1997, ch. 9).
A, lit points ("RSM texel with jitter"). Per pixel sample, pick light k with probability P_k
  (proportional to a bound on its power), draw an emitted direction (point: uniform sphere;
  spot: uniform in the cutoff cone; directional: a uniform point of raycast.directional_frame's
  rectangle), trace to the first hit y, connect y -> x with a shadow ray.
L, light tracing (BDPT with t = 1). Light paths as in A reach y; where y's specular lobe has
  GGX alpha <= LIGHT_TRACED_ALPHA_MAX, sample the lobe by VNDF around the light's direction and
  trace to x', connect x' to the camera with a shadow ray and splat into the pixel j that sees
  x' (LIGHT_PATHS_PER_PIXEL paths per sample and valid pixel). Only these lobes: the diffuse lobe
  of y and rougher lobes are left to C and A.

MIS. The strategies estimate an integral over paths (x, y), x on S_j: J_j = int int w(x) F(x, y)
dA_y dA_x, F the path's integrand per m^2 of y at a given x (L(x -> v) = int F dA_y) and
w(x) = cos_x,cam / (A_pix r_cam^2 cos_axis^3) the density per m^2 at x of hits of camera rays
through a uniform point of the pixel (_Camera.density; A_pix: the pixel's area on the image
plane at distance 1; over S_j it integrates to c_j, the fraction of the pixel whose rays hit
S_j), so J_j = c_j I_j ("What is estimated"). The three strategies' densities
of (x, y) per m^2 of both are w(x) p_C, w(x) p_A and M p_A pdf_vndf(y; light -> x) cos_x / r^2,
with p_C = pdf_mix(wi) cos_y / r^2 and p_A = P_k pdf_k cos_l / r_l^2 (directional: P_k cos_l /
area) the densities of y per m^2 given x (light paths reach y as A does) and M the light paths
per sample. Dividing by w(x), with p_L = M p_A pdf_vndf (cos_x / r^2) / w(x), the balance
heuristic gives every C sample, A sample and L splat of a lobe of y the same contribution
w F / (w (p_C + p_A + p_L)) = F / (p_C + p_A + p_L): for C it is F / p_C times
p_C / (p_C + p_A [+ p_L]), for A F / (p_A + p_C [+ p_L]), for L w F / (M p_A pdf_vndf
cos_x / r^2) times p_L / (p_C + p_A + p_L). w(x) is evaluated at the path's own x (C and A: the
jittered camera hit; L: the light path's hit), so every path's weights sum to 1 and the sum is
unbiased for J_j. p_L enters only for the light-traced specular lobes,
and only in pixels whose grid coverage g_j > 0 ("What is estimated"; the only ones that take
splats); other lobes are shared by C and A. One sample of the estimator per pixel is one camera
vertex with one C and one A sample, and the splats of M light paths: samples are independent
and identically distributed, so the standard error below is honest where enough of them land on
S_j ("Noise"). `strategy` "camera" runs C alone and "light" runs L alone on
its lobes (C elsewhere); they estimate the same image and are what the tests compare. "light"
converges slowly on near-mirror receivers (alpha ~ 1e-3 and below): a light path rarely lands in
so narrow a lobe, its rare large samples are missing at any practical spp, and its standard
error understates the error there (review, a roughness-0.02 mirror pixel at 2048 spp: 0.0549 +-
1e-5 against mis 0.0585 +- 1.4e-5; at roughness 0.25 the strategies agree within their errors).

What is estimated. I_j, the average of L(x -> v) over S_j, the part of pixel j's footprint that
lies on its centre's surface (same material, shading normals within 30 degrees, within one pixel
footprint of the centre's tangent plane, SAME_SURFACE_COS): (1 / (c_j A_pix)) int over the
pixel's image-plane points s with x(s) on S_j of L(x(s) -> v(s)) ds = J_j / c_j, the
anti-aliased value of that surface, never light from another surface in the pixel. The estimate
is the ratio of the pixel's sum of contributions (unbiased for N J_j over N samples) to its
number of camera vertices on S_j (unbiased for N c_j): consistent, with a bias of order 1 / N
where c_j < 1 (and, with probability (1 - c_j)^N, the fallback's below) and none where the
pixel lies wholly on S_j (c_j = 1). Dividing by the coverage g_j of a fixed COVERAGE_SUBPIXELS^2
grid of sub-pixel rays instead, as before, was biased by c_j / g_j at every N, and
systematically: an edge through a row or a diagonal of the grid (box edges under a symmetric
camera) is counted on its covered side, so cornell_glossy's pixels that straddle an edge at
24^2 had a median g_j 1.077x the coverage of 64x64 rays, and the image mean came out 1.6 % low
(1024 spp; a ceiling ending inside two pixel columns: 1.13x and 0.93x). The grid decides only
which pixels have g_j = 0 (a surface under the centre narrower than its spacing, 1/8 pixel):
they keep the centre's hit as x (on S_j by definition) and take no splats, so their value is
the centre's; and g_j normalises a pixel none of whose N vertices landed on S_j (then only
splats can be in its sum). Why not the point value at the centre: L cannot estimate it (a
splat lands at a random x of the pixel) and the camera side finds a path through a lobe of width
alpha only with probability ~(alpha d)^2 / area per sample (1e-5 to 1e-7 on the shipped mirror
scenes), so where L's weight is large (caustics and reflections of lit surfaces in near-mirrors)
it is out of reach. The G-buffer methods (vsgl, vpl, vpl_visibility, direct) shade the pixel
centre: their difference from the footprint average (the radiance's variation over a pixel) is
part of their error against the reference. Its size, measured at 64^2 as the RMS difference
between pixel footprints of 1 and 1/3 of a pixel around the same centres over the image mean:
cornell_glossy not measurable (< ~3 %), mirror_floor 3.4 %, caustic_ring 69 %: its caustic lines
(alpha = 0.0049, ~2.5 mm wide) are far below the 64^2 footprint (~5 cm), so pixel-centre values
are aliased point samples there. The tests' glossy plate at 4^2 pixels differs by up to 4 %.

Why this design (measured; 64^2, 256 spp, CPU seconds of the process on a shared 2-core machine,
RMS standard error over the image mean; efficiency = 1 / (stderr^2 time) relative to C):

    scene          C alone        C+A            C+L (M=2)      C+A+L (M=2)
    mirror_floor   8.54, 2.0 s    8.35, 3.9 s    0.080, 4.6 s   0.080, 6.2 s   (x0.6, x4900, x3600)
    caustic_ring   11.0, 1.7 s    9.99, 2.7 s    0.157, 3.5 s   0.157, 4.7 s   (x0.7, x2400, x1800)
    cornell_glossy 0.864, 2.7 s   0.616, 4.8 s   0.098, 5.3 s   0.082, 7.4 s   (x0.9, x40, x41)
    point_room*    0.147          x1.7           x0.6           x1.7
    flashlight*    0.323          x1.6           x1.0           x1.9
    sun_room*      0.464          x0.8           x1.7           x1.9
    (* 128 spp.) A alone (design (a)) helps little where it matters: the near-mirror lobe at y is
    as narrow seen from the light as from the camera (mirror_floor, caustic_ring: no change). L
    is what cuts the noise on the mirror scenes and on cornell_glossy's glossy floor and block; A
    pays on diffuse and rough scenes, so "mis" uses all three (MIS_STRATEGIES). M = 4 paths per
    pixel is ~1.4x more efficient than 2 on the caustic scenes and ~1.7x less on the others.
    At equal time against the former estimator (1024 spp; same machine, same run): mirror_floor
    RMS stderr 4.65 -> 0.066 of the mean, caustic_ring 5.74 -> 0.119, cornell_glossy 0.42 -> 0.062.
    These were measured with C and A at the pixel centre. Jittering their camera vertex over the
    pixel (one more camera ray per sample and its frame; same run, 64^2, 256 spp, PoCL 3.1 CPU
    device) costs cornell_glossy 22.1 -> 27.1 ms of CPU per spp (median of 3; wall 34 -> 46 ms,
    machine loaded), and the pixel's radiance spread adds a little noise: RMS stderr over the mean
    cornell_glossy 0.082 -> 0.085, mirror_floor 0.080 -> 0.081, caustic_ring 0.156 -> 0.158.

BRDF evaluation. For C, f at x is evaluated by the device BRDF (cl_kernels/ggx.h brdf_eval, the
code that shades the direct light), once with a diffuse-only and once with a specular-only copy
of the material table, so both AOVs use the renderer's exact conventions. The one exception is
the specular term of materials with alpha < ALPHA_DEVICE_MIN: there f_s is a near-delta lobe,
and the device (float32) recomputes h from float32 wi and v, whose rounding (~6e-8) is not small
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
0.3). Everything else (f at y, f at the A and L vertices, every pdf and sampling formula) is
float64 numpy with the same GGX (D from |n x h|^2 + a^2 (n.h)^2, finite down to alpha = 2^-31).

Noise. Per pixel, the standard error of the ratio estimate by the delta method (_RatioStats:
means, M2 and co-moment of (diffuse + glossy) and of the on-S_j indicator, merged batch by batch
with Chan et al.'s parallel formula in float64); where c_j = 1 it is the standard error of the
mean sqrt(M2 / (N (N - 1))). It is honest once a few tens of the pixel's vertices land on S_j
(review, z-score RMS over pixels of a silhouette or strip: 1.4-1.7 at N c_j ~ 9, 1.5 at ~10,
1.05-1.12 at 36-41; 31 at 2.6). With spp = 1, or fewer than two vertices on S_j, no variance
can be estimated; indirect_stderr is then the magnitude of the estimate (100 %; at least the
splats' own error where none landed), a placeholder that marks the pixel as unconverged.

Random numbers: three numpy Generators, SeedSequence(seed, spawn_key=(frame, k)) for k = 0, 1, 2
(numpy's keys for independent streams: every (seed, frame) pair draws its own numbers; seeding
with seed + frame, as the Renderer did, made frame 1 at seed 0 frame 0 at seed 1): the first gives
five uniforms per sample of each valid pixel (the camera vertex's sub-pixel position, then C's
direction), the second three per sample of each valid pixel (A), the third five per light path
(L), each in (sample, pixel or path) order, so the samples do not depend on the batch size.
"""
from __future__ import annotations

import math

import numpy as np
from tqdm import tqdm

from . import direct, raycast
from .scene import REFERENCE_STRATEGIES, DirectionalLight, SpotLight

# Specular terms of materials with GGX alpha below this are weighted analytically in float64
# (module docstring): at alpha = 2^-6 the float32 half vector's rounding changes D by
# ~2 * 6e-8 / alpha ~ 1e-5 relative, so the device is exact enough above it.
ALPHA_DEVICE_MIN = 2.0 ** -6
# Specular lobes of second vertices y with GGX alpha <= this are also reached by light tracing
# (strategy L, module docstring); rougher lobes and diffuse ones are left to strategies C and A.
# 0.3 (roughness 0.55) takes in the shipped lobes up to roughness 0.5: raising it from 0.1 to 0.3
# measured x1.3-2.0 more efficient on flashlight, sun_room and mesh_torus_knot.
LIGHT_TRACED_ALPHA_MAX = 0.3
# Light paths per sample and valid pixel when `light_paths` is None (module docstring: 2 is the
# measured compromise between the caustic scenes, which want more, and the rest).
LIGHT_PATHS_PER_PIXEL = 2.0
# Sub-pixel rays per axis of the grid coverage g_j (module docstring, "What is estimated"): which
# pixels keep their centre's hit and take no splats (g_j = 0), and what normalises a pixel none
# of whose camera vertices landed on its centre's surface.
COVERAGE_SUBPIXELS = 8
# "The same surface as the pixel centre": same material, shading normals within 30 degrees, and
# within one pixel footprint of the centre's tangent plane.
SAME_SURFACE_COS = math.cos(math.radians(30.0))
STRATEGIES = REFERENCE_STRATEGIES
# The strategies "mis" combines: C (camera), A (lit points), L (light tracing); module docstring.
MIS_STRATEGIES = "CAL"
# Rays traced per batch when `batch` is None: two Embree chunks (raycast._CHUNK), one per thread,
# and ~100 MB of float64 temporaries.
RAYS_PER_BATCH = 1 << 17
# Smallest denominator of a weight; every real one is far larger (pdfs here are >= ~1e-20).
_TINY = 1e-300


def render_reference(renderer, scene, gbuf, spp: int, seed: int = 0, progress: bool = False,
                     batch: int | None = None, strategy: str = "mis", light_paths: int | None = None,
                     frame: int = 0) -> dict:
    """One-bounce indirect light by Monte Carlo path tracing (module docstring).

    renderer: a vsgl_cl.Renderer (its runtime, tracer and packed material table are used);
    scene: the Scene being rendered (possibly an animation frame of renderer.scene: its lights and
    camera are used, the geometry and materials are the renderer's); gbuf: the camera
    raycast.GBuffer of scene.camera. spp: samples per pixel, >= 1; seed and frame (integers >= 0):
    the key of the numpy Generators (module docstring), so frames of one seed draw independent
    numbers and a fixed frame key draws the same ones for every frame;
    progress: show a tqdm bar; batch: samples per pixel traced at once (None: about
    RAYS_PER_BATCH rays per batch). strategy: "mis" (camera, lit-point and light-tracing samples
    combined by the balance heuristic), "camera" (the camera strategy alone, the former
    estimator) or "light" (light tracing alone for the specular lobes it covers, the camera
    strategy for everything else; slow on near-mirror receivers, module docstring); all three
    estimate the same image. light_paths: light paths
    per sample (None: LIGHT_PATHS_PER_PIXEL per valid pixel).

    -> {"indirect_diffuse": (H, W, 3) float32 radiance [W/(m^2 sr)] through the rho_d/pi term,
        averaged over each pixel's footprint on its centre's surface (module docstring),
        "indirect_glossy": (H, W, 3) float32 through the k_s * GGX term,
        "indirect_stderr": (H, W, 3) float32 standard error of diffuse + glossy (module
        docstring, "Noise")}.
    Pixels that miss (material -1) are 0 in all three."""
    spp = _count("spp", spp)
    if batch is not None:
        batch = _count("batch", batch)
    for name, x in (("seed", seed), ("frame", frame)):
        if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, np.integer)) or x < 0:
            raise ValueError(f"{name}: must be an integer >= 0, got {x!r}")
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy: must be one of {', '.join(STRATEGIES)}, got {strategy!r}")
    if light_paths is not None:
        light_paths = _count("light_paths", light_paths)
    h, w = gbuf.material.shape
    tracer = renderer.tracer
    origin = np.asarray(gbuf.frame_origin if gbuf.frame_origin is not None else tracer.origin, np.float64)
    mats = _Materials(renderer.scene)

    # Camera hits that can reflect anything toward the camera.
    mat_all = gbuf.material.reshape(-1)
    n_all = _unit(gbuf.normal.reshape(-1, 3).astype(np.float64))
    v_all = _unit(gbuf.view_dir.reshape(-1, 3).astype(np.float64))
    valid = mat_all >= 0
    mi = np.where(valid, mat_all, 0)
    valid &= (mats.lum[mi] > 0) & (np.sum(n_all * v_all, axis=1) > 0)   # f = 0 if v is below n's horizon
    pix = np.flatnonzero(valid)
    npx = len(pix)

    out_d = np.zeros((h * w, 3))
    out_s = np.zeros((h * w, 3))
    stats = _RatioStats(npx)
    bar = tqdm(total=spp, disable=not progress, desc="reference", unit="spp", leave=False)
    try:
        if npx:
            cam = _Camera(scene.camera, h, w)
            px = _Pixels(gbuf, origin, pix, mi[pix], n_all[pix], v_all[pix], mats)
            px.measure_coverage(cam, tracer)
            lights = _Lights(scene, renderer.scene)
            use = {"camera": "C", "light": "CL", "mis": MIS_STRATEGIES}[strategy]
            m_paths = 0
            if "L" in use and mats.traced.any() and lights.total > 0 and np.any(px.coverage > 0):
                m_paths = light_paths or max(1, int(round(LIGHT_PATHS_PER_PIXEL * npx)))
            ctx = _Context(renderer, px, mats, lights, m_paths, use_a="A" in use and lights.total > 0,
                           light_only=strategy == "light")
            # camera samples, lit points, light paths: their own streams
            rng, rng_a, rng_l = (np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(frame), k)))
                                 for k in range(3))
            b = batch or max(1, min(spp, RAYS_PER_BATCH // ((3 if ctx.use_a else 2) * npx + m_paths)))
            sum_d = np.zeros((npx, 3))
            sum_s = np.zeros((npx, 3))
            sum_on = np.zeros(npx)   # camera vertices on the centre's surface (module docstring, "What is estimated")
            done = 0
            while done < spp:
                k = min(b, spp - done)
                u = rng.random((k * npx, 5))   # sub-pixel position, then C's direction
                sm = _Samples(px, cam, tracer, u[:, :2])
                cd, cs = _camera_batch(sm, ctx, u[:, 2:])
                if ctx.use_a:
                    ad, as_ = _lit_point_batch(sm, ctx, rng_a.random((k * npx, 3)))
                    cd += ad
                    cs += as_
                if m_paths:
                    ul = rng_l.random((k * m_paths, 5))
                    tgt, sd, ss = _light_batch(px, ctx, cam, ul)
                    for c in range(3):
                        cd[:, c] += np.bincount(tgt, sd[:, c], minlength=k * npx)
                        cs[:, c] += np.bincount(tgt, ss[:, c], minlength=k * npx)
                cd, cs = cd.reshape(k, npx, 3), cs.reshape(k, npx, 3)
                on = sm.on.reshape(k, npx)
                sum_d += cd.sum(axis=0)
                sum_s += cs.sum(axis=0)
                sum_on += on.sum(axis=0)
                stats.add(cd + cs, on)
                done += k
                bar.update(k)
            # The ratio estimate; where no camera vertex landed on S_j (few spp, small c_j), the
            # grid coverage g_j instead.
            den = np.where(sum_on > 0, sum_on, spp * px.coverage)[:, None]
            out_d[pix] = sum_d / den
            out_s[pix] = sum_s / den
    finally:
        bar.close()
    err = np.zeros((h * w, 3))
    if npx:
        est = np.abs(out_d[pix] + out_s[pix])
        if spp > 1:
            err[pix] = stats.stderr(px.coverage)
            few = sum_on < 2   # no variance estimate of the ratio there (module docstring, "Noise")
            err[pix[few]] = np.maximum(err[pix[few]], est[few])
        else:
            err[pix] = est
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


def inv_ggx_d_world(n, h, a2):
    """1 / D(h) for world-space unit n and h with n.h > 0: t = |n x h|^2 + alpha^2 (n.h)^2 (the
    form of ggx.h ggx_d, exact near the peak)."""
    c = np.cross(n, h)
    nh = _dot(n, h)
    t = _dot(c, c) + a2 * nh * nh
    return np.pi * t * t / a2


# --------------------------------------------------------------------------- scene data
class _Materials:
    """The material table in float64, with the strategy choices that depend on it."""

    def __init__(self, scene):
        m = scene.material_arrays()
        self.kd = m["diffuse"].astype(np.float64)
        self.ks = m["specular"].astype(np.float64)
        self.alpha = m["alpha"].astype(np.float64)
        self.a2 = self.alpha ** 2
        self.sep = m["separable"].astype(bool)
        lum_d, lum_s = self.kd.mean(axis=1), self.ks.mean(axis=1)
        self.lum = lum_d + lum_s
        self.p = np.where(self.lum > 0, lum_d / np.where(self.lum > 0, self.lum, 1.0), 1.0)   # P(cosine sampling)
        # Specular lobes light tracing reaches at the second vertex (strategy L).
        self.traced = (lum_s > 0) & (self.alpha <= LIGHT_TRACED_ALPHA_MAX)


class _Lights:
    """Emission sampling and next-event estimation for the scene's lights, float64.

    A light path picks light k with probability P_k proportional to (a bound on) its power, then
    a direction: uniform on the sphere (point), uniform in the cutoff cone (spot), or a ray along
    the light from a uniform point of raycast.directional_frame's rectangle (directional). pdf_k
    is per steradian (point, spot) or per m^2 of that rectangle (directional); `area_pdf` turns
    it into the density of the first hit y per m^2 of surface."""

    def __init__(self, scene, geometry_scene):
        self.lights = list(scene.lights)
        power, self.pdf, self.frames = [], [], []
        for L in self.lights:
            if isinstance(L, DirectionalLight):
                fr = raycast.directional_frame(geometry_scene, L)
                area = 4.0 * fr[3] * fr[4]
                power.append(float(np.mean(L.irradiance)) * area)
                self.pdf.append(1.0 / area)
                self.frames.append(fr)
            else:
                cut = math.radians(L.cutoff_deg) if isinstance(L, SpotLight) else math.pi
                solid = 2.0 * math.pi * (1.0 - math.cos(cut))
                power.append(float(np.mean(L.intensity)) * solid)
                self.pdf.append(1.0 / solid)
                self.frames.append(raycast.onb(L.direction) if isinstance(L, SpotLight) else None)
        power = np.maximum(np.asarray(power, np.float64), 0.0)
        self.total = float(power.sum())
        self.prob = power / self.total if self.total > 0 else power
        self.cdf = np.cumsum(self.prob)

    def emission(self, k, d):
        """Radiant intensity (m, 3) of point/spot light k in unit directions d (m, 3) from it."""
        L = self.lights[k]
        if isinstance(L, SpotLight):
            return L.intensity[None, :] * raycast.spot_falloff(d @ L.direction, L.cutoff_deg, L.beam_deg)[:, None]
        return np.broadcast_to(L.intensity, d.shape).astype(np.float64)

    def sample(self, u):
        """Light paths' first rays from uniforms u (n, 3) -> (light index (n,), origin, unit
        direction (n, 3), emitted intensity [W/sr] or irradiance [W/m^2] (n, 3), P_k pdf_k (n,))."""
        n = len(u)
        k = np.minimum(np.searchsorted(self.cdf, u[:, 0] * self.cdf[-1], side="right"), len(self.lights) - 1)
        o, d, e, pdf = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)
        for i, L in enumerate(self.lights):
            s = slice(None) if len(self.lights) == 1 else np.flatnonzero(k == i)
            if self.prob[i] <= 0:
                continue
            u1, u2 = u[s, 1], u[s, 2]
            if isinstance(L, DirectionalLight):
                centre, t, b, hw, hh, depth = self.frames[i]
                o[s] = (centre - depth * L.direction)[None] + ((2 * u1 - 1) * hw)[:, None] * t + ((2 * u2 - 1) * hh)[:, None] * b
                d[s] = L.direction
                e[s] = L.irradiance
            else:
                o[s] = L.position
                phi = 2.0 * np.pi * u2
                if isinstance(L, SpotLight):
                    ct = 1.0 - u1 * (1.0 - math.cos(math.radians(L.cutoff_deg)))
                    t, b = self.frames[i]
                    axis = L.direction
                else:
                    ct = 1.0 - 2.0 * u1
                    t, b, axis = np.eye(3)
                st = np.sqrt(np.maximum(1.0 - ct * ct, 0.0))
                di = _unit(ct[:, None] * axis + (st * np.cos(phi))[:, None] * t + (st * np.sin(phi))[:, None] * b)
                d[s] = di
                e[s] = self.emission(i, di)
            pdf[s] = self.prob[i] * self.pdf[i]
        return k, o, d, e, pdf

    def area_pdf(self, k, cos_g, dist2):
        """Density per m^2 of the first hit of a light path from light k (P_k included), for the
        geometric cosine cos_g at the hit and its squared distance to the light."""
        if isinstance(self.lights[k], DirectionalLight):
            return self.prob[k] * self.pdf[k] * cos_g
        return self.prob[k] * self.pdf[k] * cos_g / dist2

    def incident(self, k, y, ng, tracer):
        """Direct light of light k at points y (geometric normals ng): -> (unit directions to the
        light (m, 3), squared distances (m,), irradiance on a plane facing the light times
        visibility (m, 3)). Shadow rays as raycast.light_visibility: origin offset along ng toward
        the light, ending that far short of it."""
        L, eps = self.lights[k], tracer.epsilon
        m = len(y)
        if isinstance(L, DirectionalLight):
            wl = np.broadcast_to(-L.direction, y.shape)
            d2 = np.ones(m)
            e = np.broadcast_to(L.irradiance, y.shape).astype(np.float64)
        else:
            dl = L.position - y
            d2 = np.sum(dl * dl, axis=1)
            wl = dl / np.sqrt(np.maximum(d2, _TINY))[:, None]
            e = self.emission(k, -wl) / np.maximum(d2, _TINY)[:, None]
        ok = np.any(e > 0, axis=1) & (_dot(ng, wl) > 0)
        e = np.where(ok[:, None], e, 0.0)
        lit = np.flatnonzero(ok)
        if len(lit):
            o = y[lit] + ng[lit] * eps
            if isinstance(L, DirectionalLight):
                far = np.full(len(lit), 1e30)
            else:
                far = np.maximum(np.linalg.norm(L.position - o, axis=1) - eps, 0.0)
            vis = tracer.visible(o, wl[lit], far)
            e[lit[~vis]] = 0.0
        return np.ascontiguousarray(wl), d2, e


class _Camera:
    """The pinhole of raycast.camera_rays: pixel centres on the image plane at distance 1."""

    def __init__(self, cam, h, w):
        if (cam.height, cam.width) != (h, w):
            raise ValueError(f"gbuf: {h}x{w} pixels, but the scene's camera has {cam.height}x{cam.width}")
        self.pos, self.fwd, self.right, self.up = (np.asarray(a, np.float64) for a in
                                                   (cam.position, cam.forward, cam.right, cam.up))
        self.h, self.w = h, w
        self.th = math.tan(math.radians(cam.fov_y_deg) / 2)
        self.tw = self.th * w / h
        self.pixel_area = (2 * self.tw / w) * (2 * self.th / h)   # on the image plane
        self.pixel_angle = 2 * self.th / h

    def project(self, x):
        """World points (n, 3) -> (flat pixel index or -1 (n,), unit direction camera -> x,
        distance, cos to the optical axis)."""
        d = x - self.pos
        r = np.linalg.norm(d, axis=1)
        d = d / np.maximum(r, _TINY)[:, None]
        z = d @ self.fwd
        zs = np.where(z > 0, z, 1.0)
        col = np.floor(((d @ self.right) / zs / self.tw + 1.0) * 0.5 * self.w)
        row = np.floor((1.0 - (d @ self.up) / zs / self.th) * 0.5 * self.h)
        ok = (z > 0) & (col >= 0) & (col < self.w) & (row >= 0) & (row < self.h)
        flat = np.where(ok, row * self.w + col, -1).astype(np.int64)
        return flat, d, r, z

    def _rays(self, row, col, sx, sy):
        """Unit directions through the image-plane points (col + sx, row + sy) in pixel units
        (x right, y down from the top-left corner), as raycast.camera_rays maps pixel centres."""
        cx = ((col + sx) / self.w * 2 - 1) * self.tw
        cy = (1 - (row + sy) / self.h * 2) * self.th
        return _unit(self.fwd + cx.reshape(-1, 1) * self.right + cy.reshape(-1, 1) * self.up)

    def subpixel_rays(self, flat, k):
        """k x k stratified ray directions (len(flat) * k * k, 3) through each pixel."""
        row, col = np.divmod(np.asarray(flat, np.int64), self.w)
        s = (np.arange(k) + 0.5) / k
        sx, sy = np.meshgrid(s, s)
        return self._rays(row[:, None], col[:, None], sx.reshape(1, -1), sy.reshape(1, -1))

    def jittered_rays(self, flat, u):
        """Ray directions (n, 3) through uniform points of pixels flat (n,), from uniforms u (n, 2)."""
        row, col = np.divmod(np.asarray(flat, np.int64), self.w)
        return self._rays(row, col, u[:, 0], u[:, 1])

    def density(self, cos_x, r, cos_axis):
        """w(x) = cos_x / (A_pix r^2 cos_axis^3): the density per m^2 at a hit x (distance r, cosine
        cos_x between its geometric normal and the direction to the camera, cos_axis between
        that direction and the optical axis) of camera rays through a uniform point of a pixel."""
        return cos_x / (self.pixel_area * r * r * cos_axis ** 3)


class _Pixels:
    """The valid pixel-centre hits, float64, with their local frames and materials, and the
    pixel's coverage by the centre's surface."""

    def __init__(self, gbuf, origin, pix, mat, n, v, mats):
        self.pix = pix
        self.x = gbuf.position.reshape(-1, 3)[pix].astype(np.float64) + origin
        self.ng = _unit(gbuf.geo_normal.reshape(-1, 3)[pix].astype(np.float64))
        self.n, self.v, self.mat = n, v, mat
        self.alpha = mats.alpha[mat]
        self.a2 = self.alpha ** 2
        self.sep = mats.sep[mat]
        self.p = mats.p[mat]
        self.kd, self.ks = mats.kd[mat], mats.ks[mat]
        self.device_spec = self.alpha >= ALPHA_DEVICE_MIN

    def measure_coverage(self, cam, tracer):
        """Per pixel j: the lookup flat pixel -> j, the footprint tolerance of same_surface and
        the grid coverage g_j (the fraction of the pixel whose camera ray hits the centre's surface,
        from k x k sub-pixel rays)."""
        npx = len(self.pix)
        self.lookup = np.full(cam.h * cam.w, -1, np.int64)
        self.lookup[self.pix] = np.arange(npx)
        r0 = np.linalg.norm(self.x - cam.pos, axis=1)
        self.tol = np.maximum(r0 * cam.pixel_angle, 4.0 * tracer.epsilon)
        k = COVERAGE_SUBPIXELS
        per = max(1, RAYS_PER_BATCH // (k * k))
        cov = np.zeros(npx)
        for a in range(0, npx, per):
            j = np.arange(a, min(a + per, npx))
            d = cam.subpixel_rays(self.pix[j], k)
            hit, pos, ns, ng, mat = tracer.surface(np.broadcast_to(cam.pos, d.shape), d)
            jj = np.repeat(j, k * k)
            ok = hit & self.same_surface(jj, mat, pos, ns) & (_dot(ns, -d) > 0)
            cov[j] = ok.reshape(-1, k * k).mean(axis=1)
        self.coverage = cov

    def same_surface(self, j, mat, pos, ns):
        """Whether hits (pos, shading normal ns facing the camera, material) lie on the surface
        of pixel j's centre (SAME_SURFACE_COS, footprint tolerance)."""
        return ((mat == self.mat[j]) & (_dot(ns, self.n[j]) >= SAME_SURFACE_COS)
                & (np.abs(_dot(pos - self.x[j], self.ng[j])) <= self.tol[j]))


class _Samples:
    """The camera vertices x of one batch, one per sample of each valid pixel j, in (sample,
    pixel) order: the hit of the camera ray through a uniform point of pixel j, kept (on = True)
    where it lies on the centre's surface, else a zero sample; pixels with g_j = 0 keep the
    centre's hit (module docstring, "What is estimated").
    Attributes as _Pixels' (one row per sample), plus w_cam = the camera density w(x) per m^2
    (0 where no splat can land: g_j = 0) and live = the samples with on = True."""

    def __init__(self, px: _Pixels, cam: _Camera, tracer, u):
        npx = len(px.pix)
        j = np.tile(np.arange(npx), len(u) // npx)
        cov = px.coverage[j]
        jit = np.flatnonzero(cov > 0)
        d = cam.jittered_rays(px.pix[j[jit]], u[jit])
        if len(jit):
            hit, pos, ns, ng, mat = tracer.surface(np.broadcast_to(cam.pos, d.shape), d)
            on = hit & px.same_surface(j[jit], mat, pos, ns) & (_dot(ns, -d) > 0)
        else:
            pos = ns = ng = d
            on = np.zeros(0, bool)
        s, d = jit[on], d[on]
        self.x, self.n, self.ng, self.v = px.x[j], px.n[j], px.ng[j], px.v[j]
        self.x[s], self.n[s], self.ng[s], self.v[s] = pos[on], ns[on], ng[on], -d
        self.on = cov <= 0
        self.on[s] = True
        self.w_cam = np.zeros(len(j))
        self.w_cam[s] = cam.density(_dot(ng[on], -d), np.linalg.norm(pos[on] - cam.pos, axis=1), d @ cam.fwd)
        self.live = np.flatnonzero(self.on)
        self.t, self.b = onb(self.n)
        self.vl = np.stack([_dot(self.v, self.t), _dot(self.v, self.b), _dot(self.v, self.n)], axis=1)
        self.vl[:, 2] = np.maximum(self.vl[:, 2], 1e-300)   # > 0: checked above, and for centres
        for a in ("mat", "alpha", "a2", "sep", "p", "kd", "ks", "device_spec"):
            setattr(self, a, getattr(px, a)[j])


class _Context:
    """What every batch needs: tracer, materials, lights, the strategies in use, the device BRDF."""

    def __init__(self, renderer, px, mats, lights, m_paths, use_a, light_only):
        self.tracer, self.px, self.mats, self.lights = renderer.tracer, px, mats, lights
        self.m_paths, self.use_a, self.light_only = m_paths, use_a, light_only
        self.rt = renderer.runtime
        packed = direct.pack_materials(renderer.scene).reshape(-1, 2, 4)
        diffuse_only, specular_only = packed.copy(), packed.copy()
        diffuse_only[:, 1, :3] = 0.0
        specular_only[:, 0, :3] = 0.0
        self.nmat = len(packed)
        self.split_materials = self.rt.buffer(np.concatenate([diffuse_only, specular_only]).reshape(-1, 4))

    def traced_at(self, mat, w_cam):
        """Whether light tracing reaches the specular lobe of material `mat` at y for camera
        vertices x of camera density w_cam (m,) bool: the lobe is light-traced and x's pixel
        takes splats (w_cam > 0, _Samples)."""
        if not self.m_paths:
            return np.zeros(len(mat), bool)
        return self.mats.traced[mat] & (w_cam > 0)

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
               two(n), two(wi), two(wo), self.split_materials, rt.buffer(ids), out, guarded=True)
        f = rt.unsoa(rt.read(out, (3 * npad,)), 2 * m).astype(np.float64)
        return f[:m], f[m:]


# --------------------------------------------------------------------------- per-batch work
def _camera_batch(sm: _Samples, ctx: _Context, u: np.ndarray):
    """Strategy C: contributions (k * npx, 3) to the diffuse and glossy AOVs of the batch's
    samples sm (u: three uniforms each), each lobe at y weighted by the balance heuristic over
    the strategies in use (live samples only)."""
    cd = np.zeros((len(sm.on), 3))
    cs = np.zeros((len(sm.on), 3))
    idx = sm.live
    u = u[idx]
    vl, a2, p = sm.vl[idx], sm.a2[idx], sm.p[idx]
    oz = vl[:, 2]
    use_cos = u[:, 0] < p
    c, g = np.flatnonzero(use_cos), np.flatnonzero(~use_cos)   # each strategy only where it was drawn
    wl = np.empty_like(vl)
    hl = np.empty_like(vl)
    wl[c] = sample_cosine(u[c, 1], u[c, 2])
    hl[c] = _unit(wl[c] + vl[c])
    hl[g] = sample_vndf(vl[g], sm.alpha[idx[g]], u[g, 1], u[g, 2])   # the sampled h exactly
    wl[g] = 2.0 * _dot(vl[g], hl[g])[:, None] * hl[g] - vl[g]
    iz = wl[:, 2]
    n = sm.n[idx]
    wi = _unit(wl[:, :1] * sm.t[idx] + wl[:, 1:2] * sm.b[idx] + wl[:, 2:] * n)
    accept = (iz > 0) & (_dot(wi, sm.ng[idx]) > 0) & (hl[:, 2] > 0)
    a = np.flatnonzero(accept)
    if len(a) == 0:
        return cd, cs
    ia = idx[a]
    iz, oz, a2, p, hl, wi = iz[a], oz[a], a2[a], p[a], hl[a], wi[a]
    inv_d = inv_ggx_d(hl, a2)
    pdf = mixture_pdf(iz, inv_d, oz, a2, p)
    # Bounce ray, from x offset toward wi's side (accepted: wi . ng > 0).
    o = sm.x[ia] + sm.ng[ia] * ctx.tracer.epsilon
    L = _radiance_at_y(sm, ctx, ia, o, wi, pdf)
    fd, fs = ctx.brdf(n[a], wi, sm.v[ia], sm.mat[ia])
    scale = (iz / np.maximum(pdf, _TINY))[:, None]
    wd = fd * scale
    ws_analytic = sm.ks[ia] * specular_weight(iz, inv_d, oz, a2, p, sm.sep[ia])[:, None]
    ws = np.where(sm.device_spec[ia][:, None], fs * scale, ws_analytic)
    cd[ia] = wd * L
    cs[ia] = ws * L
    return cd, cs


def _radiance_at_y(sm, ctx, ia, o, wi, pdf_x):
    """Direct light leaving the bounce hits y toward x (m, 3) float64, each lobe of y weighted
    for strategy C: L = sum_k [rho_d/pi w_C,d + f_s w_C,s] E_k with E_k = I_k S cos_l V / r_l^2
    and the balance-heuristic weights w_C = p_C / (p_C + p_A + p_L) (module docstring, "MIS")."""
    mats, lights = ctx.mats, ctx.lights
    m = len(ia)
    out = np.zeros((m, 3))
    hit, y, ns, ng, mat = ctx.tracer.surface(o, wi)
    ok = hit & (mat >= 0)
    mi = np.where(ok, mat, 0)
    wo = -wi
    oz = _dot(ns, wo)
    ok &= (mats.lum[mi] > 0) & (oz > 0)   # y reflects toward x only above its shading horizon
    s = np.flatnonzero(ok)
    if not len(s):
        return out
    y, ns, ng, mi, wo, oz, xs, wi = y[s], ns[s], ng[s], mi[s], wo[s], oz[s], ia[s], wi[s]
    kd, ks, a2, sep = mats.kd[mi], mats.ks[mi], mats.a2[mi], mats.sep[mi]
    r2 = np.sum((y - sm.x[xs]) ** 2, axis=1)
    p_c = pdf_x[s] * _dot(ng, wo) / r2                           # per m^2 at y
    cos_x = _dot(sm.ng[xs], wi)                                  # geometric cosine at x toward y
    traced = ctx.traced_at(mi, sm.w_cam[xs])
    acc = np.zeros((len(s), 3))
    for kk in range(len(lights.lights)):
        wl, d2, e = lights.incident(kk, y, ng, ctx.tracer)
        il = _dot(ns, wl)
        lit = np.flatnonzero(np.any(e > 0, axis=1) & (il > 0))
        if not len(lit):
            continue
        il_, oz_, a2_ = il[lit], oz[lit], a2[lit]
        fs = specular_over_d(il_, oz_, a2_, sep[lit]) / inv_ggx_d_world(ns[lit], _unit(wl[lit] + wo[lit]), a2_)
        pc = p_c[lit]
        pa = lights.area_pdf(kk, _dot(ng[lit], wl[lit]), d2[lit]) if ctx.use_a else 0.0
        pl = np.zeros(len(lit))
        tr = traced[lit]
        if ctx.m_paths and tr.any():
            pe = lights.area_pdf(kk, _dot(ng[lit], wl[lit]), d2[lit])
            pl = np.where(tr, ctx.m_paths * pe * vndf_pdf_over_d(il_, a2_) / np.maximum(
                inv_ggx_d_world(ns[lit], _unit(wl[lit] + wo[lit]), a2_), _TINY) * cos_x[lit]
                / (r2[lit] * np.maximum(sm.w_cam[xs[lit]], _TINY)), 0.0)
        w_d = pc / np.maximum(pc + pa, _TINY)
        w_s = np.where(tr & ctx.light_only, 0.0, pc / np.maximum(pc + pa + pl, _TINY))
        acc[lit] += (kd[lit] / np.pi * w_d[:, None] + ks[lit] * (fs * w_s)[:, None]) * (e[lit] * il_[:, None])
    out[s] = acc
    return out


def _lit_point_batch(sm: _Samples, ctx: _Context, u: np.ndarray):
    """Strategy A: per sample, a point y drawn from a light's emission (the light path's first
    hit; u: three uniforms per sample), connected to the sample's camera vertex x with a shadow
    ray. -> contributions (k * npx, 3) to the diffuse and glossy AOVs, each lobe of y weighted by
    the balance heuristic (live samples only)."""
    mats, lights, tracer, eps = ctx.mats, ctx.lights, ctx.tracer, ctx.tracer.epsilon
    cd = np.zeros((len(sm.on), 3))
    cs = np.zeros((len(sm.on), 3))
    smp = sm.live
    kl, o, d, e, pdf_e = lights.sample(u[smp])
    xs = smp
    hit, y, ns, ng, my = tracer.surface(o, d)
    wl = -d
    il = _dot(ns, wl)
    ok = hit & (my >= 0) & np.any(e > 0, axis=1)
    mi = np.where(ok, my, 0)
    ok &= (mats.lum[mi] > 0) & (il > 0)
    s = np.flatnonzero(ok)
    if not len(s):
        return cd, cs
    kl, o, y, ns, ng, my, wl, il, e, xs, smp = (a[s] for a in (kl, o, y, ns, ng, my, wl, il, e, xs, smp))
    dxy = y - sm.x[xs]
    r2 = np.sum(dxy * dxy, axis=1)
    wi = dxy / np.sqrt(np.maximum(r2, _TINY))[:, None]
    wo = -wi
    iz, oz, cos_x, cos_y = _dot(sm.n[xs], wi), _dot(ns, wo), _dot(sm.ng[xs], wi), _dot(ng, wo)
    ok = (iz > 0) & (cos_x > 0) & (oz > 0) & (cos_y > 0) & (r2 > 0)
    s = np.flatnonzero(ok)
    if not len(s):
        return cd, cs
    kl, o, y, ns, ng, my, wl, il, e, xs, smp, r2, wi, wo, iz, oz, cos_x, cos_y = (
        a[s] for a in (kl, o, y, ns, ng, my, wl, il, e, xs, smp, r2, wi, wo, iz, oz, cos_x, cos_y))
    # Shadow ray x <-> y, both ends offset by eps along their normals to the sides facing each
    # other (cos_x, cos_y > 0), traced all the way to y's offset point: stopping eps short of it
    # (as raycast.pair_visibility does for RSM texels) let segments through a wall that meets y's
    # surface within eps of a corner (a sealed box lit inside lit the floor outside). y is a
    # continuous sample, so the borderline case of y exactly on an edge has probability 0.
    ox = sm.x[xs] + sm.ng[xs] * eps
    t = (y + ng * eps) - ox
    dist = np.linalg.norm(t, axis=1)
    vis = tracer.visible(ox, t / np.maximum(dist, _TINY)[:, None], dist)
    s = np.flatnonzero(vis)
    if not len(s):
        return cd, cs
    kl, o, y, ns, ng, my, wl, il, e, xs, smp, r2, wi, wo, iz, oz, cos_x, cos_y = (
        a[s] for a in (kl, o, y, ns, ng, my, wl, il, e, xs, smp, r2, wi, wo, iz, oz, cos_x, cos_y))
    pa, irr = np.empty(len(s)), np.empty((len(s), 3))
    for i in range(len(lights.lights)):
        t = np.flatnonzero(kl == i)
        if len(t):
            d2 = (np.sum((y[t] - o[t]) ** 2, axis=1) if not isinstance(lights.lights[i], DirectionalLight)
                  else np.ones(len(t)))
            pa[t] = lights.area_pdf(i, _dot(ng[t], wl[t]), d2)
            irr[t] = e[t] / d2[:, None]
    # BRDFs at x (toward the camera) and at y (light -> x), float64.
    a2x = sm.a2[xs]
    inv_dx = inv_ggx_d_world(sm.n[xs], _unit(wi + sm.v[xs]), a2x)
    vz = sm.vl[xs, 2]
    fxs = sm.ks[xs] * (specular_over_d(iz, vz, a2x, sm.sep[xs]) / inv_dx)[:, None]
    fxd = sm.kd[xs] / np.pi
    a2y = mats.a2[my]
    inv_dy = inv_ggx_d_world(ns, _unit(wl + wo), a2y)
    fys = mats.ks[my] * (specular_over_d(il, oz, a2y, mats.sep[my]) / inv_dy)[:, None]
    fyd = mats.kd[my] / np.pi
    pc = mixture_pdf(iz, inv_dx, vz, a2x, sm.p[xs]) * cos_y / r2
    traced = ctx.traced_at(my, sm.w_cam[xs])
    pl = np.zeros(len(s))
    if ctx.m_paths and traced.any():
        pl = np.where(traced, ctx.m_paths * pa * vndf_pdf_over_d(il, a2y) / inv_dy * cos_x
                      / (r2 * np.maximum(sm.w_cam[xs], _TINY)), 0.0)
    g = iz * cos_y / r2
    w_d = g / np.maximum(pa + pc, _TINY)                 # F / (p_A + p_C) per unit f_x f_y E
    w_s = g / np.maximum(pa + pc + pl, _TINY)
    ly = (fyd * w_d[:, None] + fys * w_s[:, None]) * (irr * il[:, None])
    cd[smp] = fxd * ly
    cs[smp] = fxs * ly
    return cd, cs


def _light_batch(px: _Pixels, ctx: _Context, cam: _Camera, u: np.ndarray):
    """Strategy L: light paths light -> y (a light-traced specular lobe, sampled by VNDF around
    the light's direction) -> x -> camera, splatted into the pixel that sees x when x lies on
    the surface of that pixel's centre. u: (n, 5) uniforms of n = k * M paths in (sample, path)
    order. -> (flat target sample * npx + j, diffuse and glossy contributions (m, 3))."""
    mats, lights, tracer = ctx.mats, ctx.lights, ctx.tracer
    npx, m_paths, eps = len(px.mat), ctx.m_paths, tracer.epsilon
    empty = (np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)))
    kl, o, d, e, pdf_e = lights.sample(u[:, :3])
    path = np.arange(len(u))
    # 1. The first hit y, on a light-traced specular lobe facing the light.
    hit, y, ns, ng, my = tracer.surface(o, d)
    wl = -d
    il = _dot(ns, wl)
    ok = hit & (my >= 0) & np.any(e > 0, axis=1) & (pdf_e > 0)
    mi = np.where(ok, my, 0)
    ok &= mats.traced[mi] & (il > 0)
    s = np.flatnonzero(ok)
    if not len(s):
        return empty
    path, kl, o, y, ns, ng, my, wl, il, e, u = (a[s] for a in (path, kl, o, y, ns, ng, my, wl, il, e, u))
    cg = _dot(ng, wl)
    pe = np.empty(len(s))
    irr = np.empty((len(s), 3))
    for i, L in enumerate(lights.lights):
        t = np.flatnonzero(kl == i)
        if not len(t):
            continue
        d2 = np.sum((y[t] - o[t]) ** 2, axis=1) if not isinstance(L, DirectionalLight) else np.ones(len(t))
        pe[t] = lights.area_pdf(i, cg[t], d2)
        irr[t] = e[t] / d2[:, None]
    # 2. VNDF around the light's direction at y: the mirror-like bounce toward x.
    alpha, a2 = mats.alpha[my], mats.a2[my]
    t, b = onb(ns)
    vl = np.stack([_dot(wl, t), _dot(wl, b), il], axis=1)
    hl = sample_vndf(vl, alpha, u[:, 3], u[:, 4])
    ol = 2.0 * _dot(vl, hl)[:, None] * hl - vl
    wy = _unit(ol[:, :1] * t + ol[:, 1:2] * b + ol[:, 2:] * ns)
    ok = (ol[:, 2] > 0) & (hl[:, 2] > 0) & (_dot(wy, ng) > 0)
    s = np.flatnonzero(ok)
    if not len(s):
        return empty
    path, y, ng, my, il, irr, pe, hl, ol, wy, a2 = (a[s] for a in (path, y, ng, my, il, irr, pe, hl, ol, wy, a2))
    inv_dy = inv_ggx_d(hl, a2)
    pv = vndf_pdf_over_d(il, a2) / inv_dy                                  # VNDF pdf per sr
    fy = mats.ks[my] * (specular_over_d(il, ol[:, 2], a2, mats.sep[my]) / inv_dy)[:, None] * (irr * il[:, None])
    cos_y = _dot(ng, wy)
    # 3. The hit x, seen by the camera from the side y lies on, on its pixel centre's surface.
    hit, x, nx, gx, mx = tracer.surface(y + ng * eps, wy)
    ok = hit & (mx >= 0)
    mi = np.where(ok, mx, 0)
    ok &= mats.lum[mi] > 0
    flat, dc, rc, cos_c = cam.project(x)
    vx = -dc
    wix = -wy
    ok &= (flat >= 0) & (_dot(gx, vx) > 0) & (_dot(nx, vx) > 0) & (_dot(nx, wix) > 0)
    j = np.where(ok, px.lookup[np.maximum(flat, 0)], -1)
    ok &= j >= 0
    jj = np.maximum(j, 0)
    ok &= (px.coverage[jj] > 0) & px.same_surface(jj, mi, x, nx)
    s = np.flatnonzero(ok)
    if not len(s):
        return empty
    keep = lambda s, *arrs: tuple(a[s] for a in arrs)
    path, j, x, nx, gx, mx, vx, wix, rc, cos_c, fy, pe, pv, cos_y, y = keep(
        s, path, j, x, nx, gx, mx, vx, wix, rc, cos_c, fy, pe, pv, cos_y, y)
    vis = tracer.visible(x + gx * eps, vx, np.maximum(rc - eps, 0.0))
    s = np.flatnonzero(vis)
    if not len(s):
        return empty
    path, j, x, nx, gx, mx, vx, wix, rc, cos_c, fy, pe, pv, cos_y, y = keep(
        s, path, j, x, nx, gx, mx, vx, wix, rc, cos_c, fy, pe, pv, cos_y, y)
    # 4. The contribution w F / (w p_C + w p_A + M p_A pdf_vndf cos_x / r^2) (module docstring, "MIS").
    iz, oz = _dot(nx, wix), _dot(nx, vx)
    a2x = mats.a2[mx]
    inv_dx = inv_ggx_d_world(nx, _unit(wix + vx), a2x)
    fsx = mats.ks[mx] * (specular_over_d(iz, oz, a2x, mats.sep[mx]) / inv_dx)[:, None]
    fdx = mats.kd[mx] / np.pi
    cos_x = _dot(gx, wix)
    r2 = np.sum((x - y) ** 2, axis=1)
    pl = m_paths * pe * pv * cos_x / r2 / cam.density(_dot(gx, vx), rc, cos_c)
    den = pl.copy()
    if not ctx.light_only:
        den += mixture_pdf(iz, inv_dx, oz, a2x, mats.p[mx]) * cos_y / r2
        if ctx.use_a:
            den += pe
    base = fy * (iz * cos_y / r2 / np.maximum(den, _TINY))[:, None]
    tgt = (path // m_paths) * npx + j
    return tgt, base * fdx, base * fsx


class _RatioStats:
    """Per pixel, the standard error of the ratio estimate sum(y) / sum(x) (y: a sample's value
    (3,), x: 1 if its camera vertex lies on the centre's surface, else 0) by the delta method:
    var(R) ~ sum((y - R x)^2) / (N (N - 1) mean(x)^2), with sum((y - R x)^2) = M2_y - 2 R C_xy +
    R^2 M2_x (y - R x has mean 0). Means, M2 and the co-moment C_xy are merged batch by batch
    (Chan et al. 1979), in float64."""

    def __init__(self, n):
        self.count = 0
        self.my, self.m2y, self.cxy = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        self.mx, self.m2x = np.zeros((n, 1)), np.zeros((n, 1))

    def add(self, y, x):   # y: (k, n, 3), x: (k, n)
        k = len(y)
        x = x[..., None].astype(np.float64)
        my, mx = y.mean(axis=0), x.mean(axis=0)
        dy, dx = y - my, x - mx
        tot = self.count + k
        f = self.count * k / tot
        ey, ex = my - self.my, mx - self.mx
        self.m2y += np.sum(dy * dy, axis=0) + ey * ey * f
        self.m2x += np.sum(dx * dx, axis=0) + ex * ex * f
        self.cxy += np.sum(dy * dx, axis=0) + ey * ex * f
        self.my += ey * (k / tot)
        self.mx += ex * (k / tot)
        self.count = tot

    def stderr(self, coverage):
        """(n, 3), for count >= 2; pixels with mean(x) = 0 as their value is normalised: by the
        grid coverage g_j (n,)."""
        n = self.count
        has = self.mx > 0
        mx = np.where(has, self.mx, 1.0)
        r = self.my / mx
        m2z = np.where(has, self.m2y - 2.0 * r * self.cxy + r * r * self.m2x, self.m2y)
        c = np.where(has, mx, np.maximum(coverage, _TINY)[:, None])
        return np.sqrt(np.maximum(m2z, 0.0) / (n * (n - 1.0))) / c
