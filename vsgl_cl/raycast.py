"""Embree ray casting (embreex): camera G-buffer, reflective shadow maps, shadow rays.

All arrays are float32 at the boundary. Images are (H, W, ...) with row 0 at the top; RSMs are
(N, N, ...) with row 0 at the top of the light's image plane. Rays are traced on the Tracer's
threads, two by default (embreex releases the GIL; PLATFORM_NOTES.md).
"""
from __future__ import annotations

import functools
import math
import os
import threading
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from dataclasses import dataclass, replace

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from .scene import DirectionalLight, PointLight, Scene, SpotLight

THREADS = max(1, min(2, os.cpu_count() or 1))
_CHUNK = 1 << 13   # rays per embreex call and per span of numpy work: both threads busy from 128^2 on
_POOL_THREAD = threading.local()   # .busy: this thread runs an item of Tracer._share


@dataclass(frozen=True)
class GBuffer:
    """What the camera sees. Missed pixels have material -1, zero normal and finite position.

    Positions are relative to `frame_origin` (the scene's bounds centre, float64): float32 keeps
    full precision however far the scene lies from the world origin (VSGL_MATH.md §3.5, §7 #9).

    render_gbuffer's (H, W, 3) fields are views of (3, H, W) planes, not C-contiguous: a.reshape(-1,
    3) is still a view, and its .T the contiguous planes the device uploads take (any layout works)."""
    position: np.ndarray   # (H, W, 3) world position - frame_origin
    normal: np.ndarray     # (H, W, 3) unit shading normal, flipped toward the viewer
    geo_normal: np.ndarray  # (H, W, 3) unit geometric normal, same side as `normal`
    material: np.ndarray   # (H, W) int32, -1 where the ray missed
    view_dir: np.ndarray   # (H, W, 3) unit, from the surface toward the camera
    frame_origin: np.ndarray = None   # (3,) float64


@dataclass(frozen=True)
class RSM:
    """Reflective shadow map of one light face (VSGL_MATH.md §2). Arrays are (N, N, ...) float32.

    Texels that see nothing have zero flux, the light's position (or the ray origin for a
    directional light) as position, and -ray direction as normal, so every value is finite.
    Positions are relative to `frame_origin`, and the (N, N, 3) fields views of planes, as in GBuffer."""
    light: int              # index into scene.lights
    face: int               # 0 for spot/directional, 0..5 (+x, -x, +y, -y, +z, -z) for point lights
    projection: str         # "perspective" | "cube" | "orthographic"
    position: np.ndarray    # (N, N, 3) y_p - frame_origin
    normal: np.ndarray      # (N, N, 3) n_p, unit, facing the light
    to_light: np.ndarray    # (N, N, 3) omega_l,p, unit, from y_p toward the light
    flux: np.ndarray        # (N, N, 3) Phi_p, W arriving at the texel (§2.2)
    flux_diffuse: np.ndarray   # (N, N, 3) W reflected diffusely, rho_d * Phi_p (§2.3)
    flux_specular: np.ndarray  # (N, N, 3) W reflected specularly, k_s * Phi_p (§2.3, F = 1)
    roughness: np.ndarray   # (N, N) perceptual roughness of the texel's material
    material: np.ndarray    # (N, N) int32, -1 where the ray missed
    footprint: np.ndarray   # (N, N) world area A_p of the texel on the surface (§2.2), 0 if empty
    moment_origin: np.ndarray  # (3,) float64 local origin of the moments (§3.5), relative to
                               # frame_origin: the flux-weighted mean of the light's texels (_centred)
    frame_origin: np.ndarray = None  # (3,) float64

    @property
    def resolution(self) -> int:
        return self.position.shape[0]


class Tracer:
    """One Embree scene for the whole scene; build it once, trace many times. `threads`: how many
    threads trace a batch and take it apart (default THREADS); 1 traces on the calling thread."""

    def __init__(self, scene: Scene, threads: int | None = None):
        threads = THREADS if threads is None else threads
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads: a whole number >= 1, got {threads!r}")
        self.threads = threads
        self.scene = scene
        self.triangles = scene.triangles   # float64 world space
        lo, hi = scene.bounds
        # Frame origin: Embree traces, and the device shades, in float32 coordinates relative to
        # the bounds centre, so a scene far from the world origin loses no precision.
        self.origin = 0.5 * (lo + hi)
        self._embree = rtcore_scene.EmbreeScene()
        TriangleMesh(self._embree, np.ascontiguousarray(scene.triangles - self.origin, np.float32))
        self.diameter = float(np.linalg.norm(hi - lo))
        self.magnitude = 0.5 * self.diameter
        self._pool = ThreadPoolExecutor(threads) if threads > 1 else None
        self.rays_traced = 0
        self._count_lock = threading.Lock()   # the Renderer traces RSMs on a second thread
        self._tiled = np.empty(0)   # self.origin repeated, for _relative32
        # Per-triangle tables, built on first use: _surface_table (float64), _table32 (float32),
        # _material_table, and _material_arrays' (scene.materials, arrays) pair.
        self._table = self._tab32 = self._mat32 = self._materials = None

    # Offset of shadow-ray origins and ends (embreex has no tnear): 64 float32 ulps of the largest
    # frame-relative coordinate Embree works in (ulp = 2^-23 |x| at most), well above the few ulps
    # a float32 hit point is off its surface. It was 1e-4 of the scene's diameter, 850 of those
    # ulps: a 10 cm cube on a 400 m ground lost 60% of its shadow through the offset. No shipped
    # scene self-shadows at 1e-7 of its diameter (measured: every pixel that changes has an
    # occluder at least 1 cm away along its ray, a shadow edge or a contact shadow regained).
    @property
    def epsilon(self) -> float:
        return 64 * 2.0 ** -23 * self.magnitude

    def _spans(self, fn, n):
        """fn(a, b) over [0, n) in spans of _CHUNK on the pool's threads (_share); a caller's per-ray
        work split this way gives the results of one span to the bit."""
        return self._share(lambda s: fn(*s), [(a, min(a + _CHUNK, n)) for a in range(0, n, _CHUNK)])

    def _share(self, fn, items):
        """[fn(x) for x in items] on the pool's threads (Embree and numpy's array loops release the
        GIL) while this thread waits; from inside a pool thread, in that thread (a nested call
        would wait on a pool its own caller keeps busy). The caller does not work too: that saved
        a thread handoff (2-5% of a 128^2 stage run alone) but made four threads of the Renderer's
        two tracing threads on two cores, 3-10% slower there (measured). Every item is done or
        cancelled before an error leaves, so no thread still writes into the caller's arrays."""
        if self._pool is None or len(items) <= 1 or getattr(_POOL_THREAD, "busy", False):
            return [fn(x) for x in items]

        def run(x):
            _POOL_THREAD.busy = True
            try:
                return fn(x)
            finally:
                _POOL_THREAD.busy = False

        futures = []
        try:
            futures += (self._pool.submit(run, x) for x in items)
            wait(futures, return_when=FIRST_EXCEPTION)
        finally:   # an item's error or Ctrl-C: the queued items are cancelled, the running waited for
            for f in futures:
                f.cancel()
            wait(futures)
        # the items' own errors first: an item cancelled after the error (between its worker taking
        # it and starting it) would otherwise raise CancelledError in its place
        for f in futures:
            if not f.cancelled() and f.exception() is not None:
                raise f.exception()
        return [f.result() for f in futures]

    def _map(self, fn, n):
        """_spans over n rays, counted."""
        self._count(n)
        return self._spans(fn, n)

    def _count(self, n):
        with self._count_lock:
            self.rays_traced += n

    def _relative32(self, points):
        """(n, 3) world points -> float32 (n, 3) relative to self.origin, subtracted in float64.

        (n, 3) - (3,) in numpy runs an inner loop of 3 (~100 us at n = 4096); the flat subtraction
        of a cached tiled origin takes ~6 us. A broadcast single point (camera, light) stays a
        broadcast: embreex reads any strides (tests/test_raycast_speedpaths.py)."""
        x = np.asarray(points, np.float64).reshape(-1, 3)
        if x.strides[0] == 0:
            return np.broadcast_to((x[0] - self.origin).astype(np.float32), x.shape)
        out = np.empty(x.shape, np.float32)
        np.subtract(x.reshape(-1), self._tiled_origin(x.size), out=out.reshape(-1))
        return out

    def _tiled_origin(self, size):
        """self.origin repeated to `size` float64 values (cached, grown by doubling)."""
        tiled = self._tiled
        if len(tiled) < size:
            tiled = self._tiled = np.tile(self.origin, max(size // 3, 2 * len(tiled) // 3))
        return tiled[:size]

    @staticmethod
    def _dirs32(dirs):
        """(n, 3) float32 directions for embreex, which reads any strides: float32 ones are taken as
        they are (render_gbuffer's transposed camera planes), a broadcast single direction stays a
        broadcast, others are converted."""
        d = np.asarray(dirs).reshape(-1, 3)
        if d.strides[0] == 0:
            return np.broadcast_to(d[0].astype(np.float32), d.shape)
        return d if d.dtype == np.float32 else np.ascontiguousarray(d, np.float32)

    def intersect(self, origins: np.ndarray, dirs: np.ndarray):
        """Closest hits of (n, 3) world-space rays -> (tfar, prim, u, v); prim is -1 for a miss."""
        return self._hits32(self._relative32(origins), self._dirs32(dirs))

    def visible(self, origins: np.ndarray, dirs: np.ndarray, tfar: np.ndarray) -> np.ndarray:
        """(n,) bool: True where nothing is hit within (0, tfar) along each world-space ray."""
        far = np.array(tfar, np.float32).reshape(-1)   # a copy: embreex overwrites it
        return self._occluded32(self._relative32(origins), self._dirs32(dirs), far)

    # The two calls into Embree: float32 (n, 3) rays relative to self.origin, any strides (embreex
    # reads them; tests/test_raycast_speedpaths.py). kernel_bench's ray recorder wraps these two.
    def _hits32(self, o, d):
        n = len(o)
        if n <= _CHUNK:   # one chunk: embreex's own arrays, no copies
            self._count(n)
            r = self._embree.run(o, d, output=1)
            return r["tfar"], r["primID"], r["u"], r["v"]
        t = np.empty(n, np.float32)
        prim = np.empty(n, np.int32)
        u = np.empty(n, np.float32)
        v = np.empty(n, np.float32)

        def run(a, b):
            r = self._embree.run(o[a:b], d[a:b], output=1)
            t[a:b], prim[a:b], u[a:b], v[a:b] = r["tfar"], r["primID"], r["u"], r["v"]

        self._map(run, n)
        return t, prim, u, v

    def _occluded32(self, o, d, far):
        """visible() on float32 frame-relative rays; `far` (n,) float32 is overwritten."""
        out = np.empty(len(o), bool)

        def run(a, b):
            out[a:b] = self._embree.run(o[a:b], d[a:b], dists=far[a:b], query="OCCLUDED") == -1

        self._map(run, len(o))
        return out

    def surface(self, origins, dirs):
        """Trace rays and return the surface they hit, normals flipped toward the ray origin.

        -> (hit (n,) bool, position, shading normal, geometric normal (n,3) float64, material (n,)).

        Per-triangle data (corner, edges, unit geometric normal, float64 corner normals) is built
        once (_surface_table) and gathered per hit with one np.take into coordinate planes; the
        float64 operations are the same, on the same values and in the same order, as computing
        them per ray, so the results are identical to that, only about twice as fast."""
        t, prim, u, v = self.intersect(origins, dirs)
        hit = prim >= 0
        p = np.where(hit, prim, 0)
        g = np.take(self._surface_table(), p, axis=1)   # (21, n) planes
        u, v = u.astype(np.float64), v.astype(np.float64)
        # v0 + u e1 + v e2, not (1-u-v) v0 + ...: the float32 weight 1-u-v times a coordinate
        # far from the origin would lose ~ulp(1) * |v0|.
        pos = g[0:3] + u * g[3:6]
        pos += v * g[6:9]
        ng = g[9:12]
        ns = (1.0 - u - v) * g[12:15]
        ns += u * g[15:18]
        ns += v * g[18:21]
        ns /= np.maximum(np.sqrt(ns[0] * ns[0] + ns[1] * ns[1] + ns[2] * ns[2]), 1e-300)
        # Shading normal on the geometric side first, then both toward the ray origin (two-sided).
        d = np.asarray(dirs, np.float64).reshape(-1, 3)
        side = np.where(ng[0] * d[:, 0] + ng[1] * d[:, 1] + ng[2] * d[:, 2] > 0, -1.0, 1.0)
        ns *= np.where(ns[0] * ng[0] + ns[1] * ng[1] + ns[2] * ng[2] < 0, -side, side)
        ng *= side
        mat = np.where(hit, np.take(self.scene.tri_material, p), -1).astype(np.int32)
        return hit, np.ascontiguousarray(pos.T), np.ascontiguousarray(ns.T), np.ascontiguousarray(ng.T), mat

    def _material_arrays(self, scene):
        """scene.material_arrays() with a zero entry appended, which material index -1 (a miss)
        takes, as contiguous planes ((3, M + 1) for the colours: _trace_rsm gathers planes); rebuilt
        only when scene.materials (a tuple) is another object."""
        c = self._materials
        if c is None or c[0] is not scene.materials:
            m = {k: np.ascontiguousarray(np.concatenate([a, np.zeros_like(a[:1])]).T)
                 for k, a in scene.material_arrays().items()}
            c = self._materials = (scene.materials, m)
        return c[1]

    def _surface32(self, origins, dirs, post=None):
        """surface() in float32 coordinates relative to self.origin, for the G-buffer and RSMs, whose
        outputs are float32 anyway -> (hit (n,) bool; position, shading normal, geometric normal as
        (3, n) float32 planes; material (n,) int32, -1 for a miss; |geometric normal . dir| (n,);
        the float32 directions as (3, n) planes, a broadcast for a single direction).
        Rays that missed get finite values of the last triangle: callers replace them.

        Differs from surface() by a few float32 ulps (positions: ulps of their distance to the
        origin). float32 planes from two gathers of per-triangle planes (_table32): the planes the
        outputs are made in (so the outputs, views of them, keep nothing else alive) and the edges
        and normal differences they are interpolated with, updated in place: the 64 x 64
        cornell_glossy G-buffer's numpy time fell from ~0.65 to ~0.3 ms (Embree itself: ~0.45 ms).

        A batch of more than _CHUNK rays is traced and taken apart chunk by chunk on the pool's
        threads (_spans; Embree and numpy's array loops release the GIL), each chunk's results
        copied into the batch's planes: every operation is per ray, so they are the one-chunk
        results to the bit.
        `post(a, b, result)`, if given, runs in the same thread right after rays [a, b) of the
        result tuple are in place (a caller's per-ray work, while they are in cache)."""
        d32 = self._dirs32(dirs)
        o32 = self._relative32(origins)
        d = _planes(d32)
        n = len(d32)
        if self._pool is None or n <= _CHUNK:
            res = self._surface32_span(o32, d32, d)
            if post is not None:
                post(0, n, res)
            return res
        hit, mat, c = np.empty(n, bool), np.empty(n, np.int32), np.empty(n, np.float32)
        pos, ns, ng = (np.empty((3, n), np.float32) for _ in range(3))
        res = (hit, pos, ns, ng, mat, c, d)

        def run(a, b):
            hit[a:b], pos[:, a:b], ns[:, a:b], ng[:, a:b], mat[a:b], c[a:b], _ = \
                self._surface32_span(o32[a:b], d32[a:b], d[:, a:b])
            if post is not None:
                post(a, b, res)

        self._spans(run, n)   # not _map: each span's _hits32 counts its rays
        return res

    def _surface32_span(self, o32, d32, d):
        """_surface32 of at most _CHUNK rays (frame-relative float32 origins and directions, and the
        directions as (3, n) planes `d`), in the calling thread."""
        t, prim, u, v = self._hits32(o32, d32)
        hit = prim >= 0
        kind, keep, tmp = self._table32()
        # intp indices and mode="wrap" (prim -1 takes the last triangle): np.take's default int32
        # conversion and bounds checks cost ~2x the gather itself (~0.1 ms a 64 x 64 call).
        p = prim.astype(np.intp)
        g, e = np.take(keep, p, axis=1, mode="wrap"), np.take(tmp, p, axis=1, mode="wrap")
        if kind == "smooth":
            pn = g[0:6]      # v0 | n0 + u (e1 | n1 - n0) + v (e2 | n2 - n0)
            pn += np.multiply(u, e[0:6], out=e[0:6])   # in place: no (6, n) temporaries
            pn += np.multiply(v, e[6:12], out=e[6:12])
            pos, ns, ng = pn[0:3], pn[3:6], g[6:9]
            ns /= np.maximum(np.sqrt(_dot(ns, ns)), np.float32(1e-30))
            # Shading normal on the geometric side first, then both toward the ray origin (two-sided).
            c = _dot(ng, d)
            side = _side(c > 0)
            ns *= _side(_dot(ns, ng) < 0) * side
        else:   # flat shading: ns per triangle, on ng's side already ("flat_ng": ns is ng)
            pos, ng, ns = g[0:3], g[3:6], g[6:9] if kind == "flat" else None
            pos += np.multiply(u, e[0:3], out=e[0:3])
            pos += np.multiply(v, e[3:6], out=e[3:6])
            c = _dot(ng, d)
            side = _side(c > 0)
            if ns is not None:
                ns *= side
        ng *= side
        if ns is None:
            ns = ng.copy()
        mat = np.take(self._material_table(), p, mode="wrap")   # -1 takes the appended -1
        return hit, pos, ns, ng, mat, np.abs(c), d

    def _material_table(self):
        """scene.tri_material as int32 with -1 appended (the material of a miss, prim -1)."""
        tab = self._mat32
        if tab is None:
            tab = self._mat32 = np.append(np.asarray(self.scene.tri_material, np.int32), np.int32(-1))
        return tab

    def _table32(self):
        """(kind, keep, tmp): float32 planes per triangle for _surface32, from the float64 values of
        _surface_table, as two contiguous (k, T) tables: `keep`, the planes the outputs are built in,
        and `tmp`, what they are interpolated with. kind "smooth": keep = v0 - origin | n0 | unit
        geometric normal ng, tmp = e1 | n1 - n0 | e2 | n2 - n0. When every triangle's three corner
        normals are equal (flat-shaded scenes, e.g. cornell_glossy), "flat": keep = v0 - origin | ng |
        the unit shading normal flipped to ng's side, tmp = e1 | e2 (6 planes fewer, no per-ray
        normalisation: ~0.05 ms a 64 x 64 call); and "flat_ng" where that normal is ng bit for bit
        in float32 (every shipped flat scene): keep = v0 - origin | ng (~0.04 ms a 128 x 128 call)."""
        tab = self._tab32
        if tab is None:
            f = self._surface_table()
            v0 = f[0:3] - self.origin[:, None]
            n = self.scene.normals
            f32 = lambda *a: np.ascontiguousarray(np.concatenate(a), np.float32)
            if np.array_equal(n[:, 1], n[:, 0]) and np.array_equal(n[:, 2], n[:, 0]):
                ns = f[12:15] / np.maximum(np.sqrt(np.sum(f[12:15] ** 2, axis=0)), 1e-300)
                ns *= np.where(np.sum(ns * f[9:12], axis=0) < 0, -1.0, 1.0)
                same = np.array_equal(f32(f[9:12]).view(np.uint32), f32(ns).view(np.uint32))   # -0 != +0
                tab = ("flat_ng", f32(v0, f[9:12]), f32(f[3:6], f[6:9])) if same else \
                      ("flat", f32(v0, f[9:12], ns), f32(f[3:6], f[6:9]))
            else:
                tab = ("smooth", f32(v0, f[12:15], f[9:12]),
                       f32(f[3:6], f[15:18] - f[12:15], f[6:9], f[18:21] - f[12:15]))
            self._tab32 = tab
        return tab

    def _surface_table(self):
        """(21, T) float64 planes per triangle: corner v0, edges e1 = v1 - v0 and e2 = v2 - v0,
        the unit geometric normal e1 x e2 / |e1 x e2| and the three corner normals; built on first use."""
        tab = self._table
        if tab is None:
            tri = np.asarray(self.triangles, np.float64)
            e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
            ng = np.cross(e1, e2)
            ng /= np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-300)
            nrm = np.asarray(self.scene.normals, np.float64).reshape(-1, 9)
            tab = self._table = np.ascontiguousarray(np.concatenate([tri[:, 0], e1, e2, ng, nrm], axis=1).T)
        return tab

    def close(self):
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None


def _dot(a, b):
    """Per-ray dot product of (3, n) planes (einsum: the same sums as a0 b0 + a1 b1 + a2 b2, but in
    one pass; ~7x slower when a plane is strided, as the (3, n) transpose of (n, 3) rows is)."""
    return np.einsum("in,in->n", a, b)


def _planes(rows):
    """(n, 3) float32 rows -> (3, n) planes, contiguous (a copy) unless they are the transposed view
    of planes already; a broadcast single row stays a broadcast."""
    t = rows.T
    return t if rows.strides[0] == 0 else np.ascontiguousarray(t)


def _side(mask):
    """float32 -1 where `mask`, else 1: bool -> 0/1 -> 1 - 2 m, ~10x faster than np.where with
    scalar branches (whose 0-d operands take numpy's slow broadcasting path)."""
    s = mask.view(np.uint8).astype(np.float32)
    s *= np.float32(-2)
    s += np.float32(1)
    return s


def _as_rows(planes, *shape):
    """(3, n) planes -> a (*shape, 3) view of them (GBuffer and RSM fields): no copy. Its
    reshape(-1, 3) is again a view, whose .T is the planes, so the device uploads (Runtime.soa)
    and the shadow rays read them back without a transpose."""
    return planes.reshape((3,) + shape).transpose(tuple(range(1, len(shape) + 1)) + (0,))


def onb(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal basis (t, b) around unit n, continuous except at n_z = -1 (Duff et al. 2017)."""
    s = math.copysign(1.0, n[2])
    a = -1.0 / (s + n[2])
    b = n[0] * n[1] * a
    t = np.array([1.0 + s * n[0] * n[0] * a, s * b, -s * n[0]])
    bb = np.array([b, s + n[1] * n[1] * a, -n[1]])
    return t, bb


# --------------------------------------------------------------------------- camera
def camera_rays(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Primary rays through pixel centres -> origins, unit directions (H*W, 3) float64 (read-only:
    cached per camera, since every frame of a still camera traces the same rays)."""
    d = _camera_dirs(*_camera_key(scene.camera))
    return np.broadcast_to(scene.camera.position, d.shape), d


def _camera_key(cam):
    return tuple(cam.position), tuple(cam.forward), tuple(cam.right), tuple(cam.up), cam.fov_y_deg, cam.width, cam.height


@functools.lru_cache(maxsize=16)
def _camera_dirs(position, forward, right, up, fov_y_deg, w, h):
    forward, right, up = (np.asarray(a, np.float64) for a in (forward, right, up))
    th = math.tan(math.radians(fov_y_deg) / 2)
    tw = th * w / h
    x = ((np.arange(w) + 0.5) / w * 2 - 1) * tw
    y = (1 - (np.arange(h) + 0.5) / h * 2) * th
    xx, yy = np.meshgrid(x, y)
    d = forward + xx[..., None] * right + yy[..., None] * up
    d = (d / np.linalg.norm(d, axis=-1, keepdims=True)).reshape(-1, 3)
    d.setflags(write=False)
    return d


def _rows32(d):
    """Read-only float32 (n, 3) rows of `d` that are the view of contiguous (3, n) planes: what
    Tracer._surface32 traces and takes apart without a conversion or transpose."""
    p = np.ascontiguousarray(d.T, np.float32)
    p.setflags(write=False)
    return p.T


@functools.lru_cache(maxsize=16)
def _camera_rows32(*key):
    """_rows32 of _camera_dirs, cached like it, for render_gbuffer."""
    return _rows32(_camera_dirs(*key))


def render_gbuffer(scene: Scene, tracer: Tracer) -> GBuffer:
    d = _camera_rows32(*_camera_key(scene.camera))
    view = np.empty((3, len(d)), np.float32)

    def post(a, b, res):   # in _surface32's spans: misses zeroed, the view direction
        hit, pos, ns, ng, _, _, d32 = res
        if not hit[a:b].all():   # on the planes, in place: a boolean mask of the (h, w, 3) rows cost ~10x more
            miss = ~hit[a:b]
            for x in (pos, ns, ng):
                np.copyto(x[:, a:b], 0.0, where=miss)
        np.negative(d32[:, a:b], out=view[:, a:b])

    _, pos, ns, ng, mat, _, _ = tracer._surface32(np.broadcast_to(scene.camera.position, d.shape), d, post=post)
    h, w = scene.camera.height, scene.camera.width
    pos, ns, ng, view = (_as_rows(a, h, w) for a in (pos, ns, ng, view))
    return GBuffer(pos, ns, ng, mat.reshape(h, w), view, tracer.origin.copy())


# --------------------------------------------------------------------------- RSMs
CUBE_FACES = (  # (axis, right, up) of the six 90-degree faces
    ((1, 0, 0), (0, 0, -1), (0, 1, 0)), ((-1, 0, 0), (0, 0, 1), (0, 1, 0)),
    ((0, 1, 0), (1, 0, 0), (0, 0, -1)), ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
    ((0, 0, 1), (1, 0, 0), (0, 1, 0)), ((0, 0, -1), (-1, 0, 0), (0, 1, 0)),
)


def _rect_solid_angle(u0, u1, v0, v1):
    """Exact solid angle of [u0,u1]x[v0,v1] on the plane at unit distance (VSGL_MATH.md §2.2:
    the integral of (1+u^2+v^2)^(-3/2) du dv, whose antiderivative is atan(uv/sqrt(1+u^2+v^2)))."""
    F = lambda u, v: np.arctan(u * v / np.sqrt(1 + u * u + v * v))
    return F(u1, v1) - F(u0, v1) - F(u1, v0) + F(u0, v0)


def _perspective_texels(axis, right, up, tan_half, n, equiangular=False):
    """Unit directions (N*N,3) through texel centres, their exact solid angles (N*N,) and the
    directions in float32 (_rows32); all read-only, cached per frame and resolution (every frame
    of a still light reuses them). Texel edges on the image plane at unit distance are evenly
    spaced, or with `equiangular` the tangents of evenly spaced angles (a spot's face)."""
    return _texels(tuple(np.asarray(axis, float)), tuple(np.asarray(right, float)), tuple(np.asarray(up, float)),
                   float(tan_half), int(n), bool(equiangular))


@functools.lru_cache(maxsize=64)
def _texels(axis, right, up, tan_half, n, equiangular):
    axis, right, up = (np.asarray(a, np.float64) for a in (axis, right, up))
    if equiangular:   # edges and centres at evenly spaced angles from the axis, in each image direction
        a = np.linspace(-math.atan(tan_half), math.atan(tan_half), n + 1)
        edges, c = np.tan(a), np.tan(0.5 * (a[1:] + a[:-1]))
        edges[0], edges[-1] = -tan_half, tan_half
    else:
        edges = np.linspace(-tan_half, tan_half, n + 1)
        c = 0.5 * (edges[1:] + edges[:-1])
    uu, vv = np.meshgrid(c, c[::-1])   # row 0 at the top (largest v)
    d = axis + uu[..., None] * right + vv[..., None] * up
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    u0, v1 = np.meshgrid(edges[:-1], edges[::-1][:-1])
    u1, v0 = np.meshgrid(edges[1:], edges[::-1][1:])
    d, dw = d.reshape(-1, 3), _rect_solid_angle(u0, u1, v0, v1).reshape(-1)
    for a in (d, dw):
        a.setflags(write=False)
    return d, dw, _rows32(d)


def spot_falloff(cos_theta, cutoff_deg, beam_deg):
    """Linear-in-angle falloff (SCENE_FORMAT.md): 1 inside the beam, 0 outside the cutoff."""
    theta = np.degrees(np.arccos(np.clip(cos_theta, -1.0, 1.0)))
    if cutoff_deg > beam_deg:
        return np.clip((cutoff_deg - theta) / (cutoff_deg - beam_deg), 0.0, 1.0)
    return (theta <= cutoff_deg).astype(np.float64)


@functools.lru_cache(maxsize=64)
def _spot_texels(direction, cutoff_deg, beam_deg, n):
    """A spot light's texel solid angles, falloff x solid angle (N*N,) and float32 directions (as
    _texels), read-only, cached per light frame and resolution like _texels (~0.2 ms a face at 64 x 64).

    One face spanning the cutoff, its texels evenly spaced in angle: evenly spaced on the image
    plane, a wide cone's centre texels are huge (at a cutoff of 89.9 degrees and N = 128 each of
    the four centre texels covered 1.4 sr and the centre rays missed a ceiling the whole cone
    lit: no indirect light at all; at 85 degrees and N = 16, 18% lost). Evenly spaced angles
    give every texel about (2 cutoff / N)^2 sr."""
    axis = np.asarray(direction, np.float64)
    t, b = onb(axis)
    d, dw, d32 = _perspective_texels(axis, t, b, math.tan(math.radians(cutoff_deg)), n, equiangular=True)
    weight = spot_falloff(d @ axis, cutoff_deg, beam_deg) * dw
    weight.setflags(write=False)
    return dw, weight, d32


def render_rsms(scene: Scene, resolution: int, tracer: Tracer) -> list[RSM]:
    """Every light's RSM faces: one per spot or directional light, six per point light."""
    out = []
    for i, light in enumerate(scene.lights):
        faces = []
        if isinstance(light, SpotLight):
            dw, weight, d = _spot_texels(tuple(light.direction), light.cutoff_deg, light.beam_deg, resolution)
            faces.append(_trace_rsm(scene, tracer, i, 0, "perspective", np.broadcast_to(light.position, d.shape),
                                    d, light.intensity, weight, dw, light.position))
        elif isinstance(light, PointLight):
            for f, (a, r, u) in enumerate(CUBE_FACES):
                _, dw, d = _perspective_texels(np.array(a, float), np.array(r, float), np.array(u, float), 1.0, resolution)
                faces.append(_trace_rsm(scene, tracer, i, f, "cube", np.broadcast_to(light.position, d.shape),
                                        d, light.intensity, dw, dw, light.position))
        elif isinstance(light, DirectionalLight):
            faces.append(_directional_rsm(scene, tracer, i, light, resolution))
        out += _centred(faces)
    return out


def _centred(faces: list[RSM]) -> list[RSM]:
    """One light's faces with their shared moment origin (VSGL_MATH.md §3.5) moved from the light
    (or map centre) to the flux-weighted mean of their texels, in float64 from at most ~1024 texels a
    face (~10 us). The pyramid's float32 means are relative to it, so their error is ulps of the
    texels' distance to it, not of the light's: a spot 3000 above a 2 x 2 quad. (Before the
    pyramid merged central moments, its raw second moments about the light gave such VSGLs
    variance 0.) Any point among the texels does; a light that lights nothing keeps its own
    position. Shared by the faces, which generate_two merges."""
    def mean(step):
        w = [f.flux[::step, ::step].astype(np.float64).sum(-1).reshape(-1) for f in faces]
        tot = sum(x.sum() for x in w)
        if not tot > 0:
            return None
        return sum(x @ f.position[::step, ::step].astype(np.float64).reshape(-1, 3) for x, f in zip(w, faces)) / tot

    step = max(1, faces[0].resolution // 32)
    c = mean(step)
    if c is None and step > 1:   # lit texels between the sampled ones only
        c = mean(1)
    return faces if c is None else [replace(f, moment_origin=c) for f in faces]


def directional_frame(scene: Scene, light: DirectionalLight):
    """Orthographic frame fitted to the scene bounds -> (centre, t, b, half_w, half_h, depth)."""
    t, b = onb(light.direction)
    lo, hi = scene.bounds
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    centre = 0.5 * (lo + hi)
    rel = corners - centre
    pad = 1.0 + 1e-4   # so rays along the bounds still hit the outermost surfaces
    half_w = max(np.max(np.abs(rel @ t)), 1e-6) * pad
    half_h = max(np.max(np.abs(rel @ b)), 1e-6) * pad
    depth = np.max(np.abs(rel @ light.direction)) * 1.01 + 1e-3 * np.linalg.norm(hi - lo)
    return centre, t, b, half_w, half_h, depth


def _directional_rsm(scene, tracer, i, light, n):
    centre, t, b, hw, hh, depth = directional_frame(scene, light)
    c = (np.arange(n) + 0.5) / n * 2 - 1
    uu, vv = np.meshgrid(c * hw, -c * hh)
    o = (centre - depth * light.direction + uu[..., None] * t + vv[..., None] * b).reshape(-1, 3)
    d = np.broadcast_to(light.direction, o.shape)
    area = np.full(len(o), (2 * hw / n) * (2 * hh / n))   # Phi_p = E (W/N)(H/N), §2.2
    return _trace_rsm(scene, tracer, i, 0, "orthographic", o, d, light.irradiance, area, area, centre)


def _trace_rsm(scene, tracer, light, face, projection, o, d, color, weight, measure, origin) -> RSM:
    """Trace one face. Texel flux is weight (n,) x color (3,). `measure` is the texel's solid
    angle (perspective: rays from `origin`) or area (orthographic).

    float32 (3, n) planes from Tracer._surface32 throughout; the RSM's (N, N, 3) fields are views
    of them (_as_rows). At 128 x 128 texels ~0.6 ms of numpy (Embree: ~1.7 ms); float64 rows,
    where/astype per field, took ~2.5x as long. The per-texel work runs in _surface32's spans, on
    the tracer's threads, like the G-buffer's."""
    n = int(round(math.sqrt(len(d))))
    m = tracer._material_arrays(scene)   # material -1 takes its zero row
    if projection == "orthographic":
        start = _planes(tracer._relative32(o))   # (3, n) ray origins
    else:
        start = (np.asarray(origin, np.float64) - tracer.origin).astype(np.float32)[:, None]   # the light
    color = np.asarray(color, np.float64)
    nt = n * n
    to_light, phi, fd, fs = (np.empty((3, nt), np.float32) for _ in range(4))
    rough, foot32 = np.empty(nt, np.float32), np.empty(nt, np.float32)

    def span(a, b, res):   # texels [a, b), in _surface32's spans (per texel: the same bits in any split)
        hit, pos, ns, _, mat, cos, d32 = res
        ps, nss, cs = pos[:, a:b], ns[:, a:b], cos[a:b]
        if projection == "orthographic":
            st = start[:, a:b]
            foot = measure[a:b] / np.maximum(cs, 1e-6)
        else:
            st = start
            rel = ps - st
            foot = measure[a:b] * _dot(rel, rel) / np.maximum(cs, 1e-6)
        tl = np.negative(d32[:, a:b], out=to_light[:, a:b])   # full planes, also for a broadcast direction
        wt = np.array(weight[a:b], np.float64)
        if not hit[a:b].all():   # empty texels: finite, at the ray origin, normal toward the light (§2.1), no flux
            miss = ~hit[a:b]   # masked copies in place: np.where(hit, ...) or index assignment cost 3-6x more
            np.copyto(ps, st, where=miss)
            np.copyto(nss, tl, where=miss)
            np.copyto(wt, 0.0, where=miss)
            np.copyto(foot, 0.0, where=miss)
        ph = phi[:, a:b]
        ph[...] = np.multiply.outer(color, wt)   # float64 products, rounded to float32 once
        mi = mat[a:b].astype(np.intp)   # -1 takes the zero row (see Tracer._surface32 for intp / wrap)
        texels = lambda t: np.take(t, mi, axis=-1, mode="wrap")   # (3, m) planes or (m,) per texel
        np.multiply(ph, texels(m["diffuse"]), out=fd[:, a:b])
        np.multiply(ph, texels(m["specular"]), out=fs[:, a:b])
        rough[a:b], foot32[a:b] = texels(m["roughness"]), foot

    _, pos, ns, _, mat, _, _ = tracer._surface32(o, d, post=span)
    rows = lambda a: _as_rows(a, n, n)
    return RSM(light=light, face=face, projection=projection, position=rows(pos), normal=rows(ns),
               to_light=rows(to_light), flux=rows(phi), flux_diffuse=rows(fd), flux_specular=rows(fs),
               roughness=rough.reshape(n, n), material=mat.reshape(n, n), footprint=foot32.reshape(n, n),
               moment_origin=np.asarray(origin, np.float64) - tracer.origin, frame_origin=tracer.origin.copy())


# --------------------------------------------------------------------------- shadow rays
def light_visibility(scene: Scene, tracer: Tracer, gbuf: GBuffer) -> np.ndarray:
    """(L, H, W) float32: 1 where light l is unoccluded from the G-buffer point, else 0.

    Origins are offset along the geometric normal toward the light's side; the ray ends short of
    the light by the same offset (embreex has no tnear).

    Set up in float32 (3, n) planes relative to the frame origin, like the G-buffer itself (Embree
    takes float32 rays anyway): at 64 x 64 pixels ~0.15 ms of numpy per light instead of ~0.65 ms
    with float64 (n, 3) rows, whose per-row reductions and broadcasts run inner loops of 3."""
    h, w = gbuf.material.shape
    valid = gbuf.material.reshape(-1) >= 0
    every = bool(valid.all())
    # (3, n) planes: views for render_gbuffer's G-buffers (raycast._as_rows), a transpose otherwise
    p, ng = gbuf.position.reshape(-1, 3).T, gbuf.geo_normal.reshape(-1, 3).T
    if not every:   # np.take of the hit columns: a boolean mask costs ~4x as much (~0.2 ms at 128^2)
        rows = np.flatnonzero(valid)
        p, ng = np.take(p, rows, axis=1, mode="wrap"), np.take(ng, rows, axis=1, mode="wrap")   # wrap: no checks
    p, ng = np.ascontiguousarray(p), np.ascontiguousarray(ng)
    fo = np.asarray(gbuf.frame_origin, np.float64)
    same = np.array_equal(fo, tracer.origin)
    eps = np.float32(tracer.epsilon)
    out = np.zeros((len(scene.lights), h * w), np.float32)

    def span(i, light, a, b):   # pixels [a, b) of the valid ones: the rays, traced, stored
        pa, na = p[:, a:b], ng[:, a:b]
        if isinstance(light, DirectionalLight):
            wl = -np.asarray(light.direction, np.float32)
            o = pa + (eps * _side(wl @ na < 0)) * na
            wl, far = np.broadcast_to(wl, (b - a, 3)), np.float32(1e30)
        else:
            lp = (np.asarray(light.position, np.float64) - fo).astype(np.float32)[:, None]
            wl = lp - pa
            wl /= np.maximum(np.sqrt(_dot(wl, wl)), np.float32(1e-30))
            o = pa + (eps * _side(_dot(na, wl) < 0)) * na
            t = lp - o
            far = np.maximum(np.sqrt(_dot(t, t)) - eps, np.float32(0))
            wl = wl.T
        if same:   # Embree takes the (n, 3) views of the planes as they are (~0.06 ms a light at 64 x 64)
            vis = tracer._occluded32(o.T, wl, np.array(np.broadcast_to(far, o.shape[1:]), np.float32))
        else:      # visible() takes world rays (and subtracts tracer.origin)
            vis = tracer.visible(np.ascontiguousarray(o.T, np.float64) + fo, wl, np.broadcast_to(far, o.shape[1:]))
        if every:
            out[i, a:b] = vis
        else:
            out[i, rows[a:b]] = vis

    for i, light in enumerate(scene.lights):   # each light's spans on the tracer's threads
        tracer._spans(lambda a, b: span(i, light, a, b), p.shape[1])
    return out.reshape(len(scene.lights), h, w)


def pair_visibility(tracer: Tracer, gbuf: GBuffer, points: np.ndarray, normals: np.ndarray, to_light: np.ndarray,
                    npad: int, active: np.ndarray | None = None) -> np.ndarray:
    """(P, npad) uint8: 1 where G-buffer pixel i sees point p (VPLs with visibility), else 0.

    `points` (P, 3) are world positions of RSM texels, `normals` their unit normals facing the
    light and `to_light` the unit directions from each toward its light (RSM.normal, .to_light).
    The pixel's end is offset by tracer.epsilon along its geometric normal toward the point's
    side; the point's end by epsilon (n + w_l), into the free space its light came through (at
    least epsilon off its surface, and off a second wall meeting it at an edge: offset along the
    normal toward the pixel instead, such a texel stayed on that wall's plane and rays along its
    outside reached it, so a box lit inside lit the wall outside), and the ray goes all the way
    to it. Pixels that missed the scene, and points not in `active` (P,) bool (VPLs without
    flux), get 0 and cost no ray."""
    h, w = gbuf.material.shape
    valid = np.flatnonzero(gbuf.material.reshape(-1) >= 0)
    x = gbuf.position.reshape(-1, 3)[valid].astype(np.float64) + gbuf.frame_origin
    ng = gbuf.geo_normal.reshape(-1, 3)[valid].astype(np.float64)
    eps = tracer.epsilon
    out = np.zeros((len(points), npad), np.uint8)
    ends = np.asarray(points, np.float64) + eps * (np.asarray(normals, np.float64) + np.asarray(to_light, np.float64))
    for k, y in enumerate(ends):
        if active is not None and not active[k]:
            continue
        d = y - x
        o = x + np.where(np.sum(d * ng, axis=1) >= 0, eps, -eps)[:, None] * ng
        t = y - o
        dist = np.linalg.norm(t, axis=1)
        out[k, valid] = tracer.visible(o, t / np.maximum(dist, 1e-30)[:, None], dist)
    return out
