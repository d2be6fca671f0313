"""raycast.py's fast host paths give what the plain ones give (float32 rounding at most)."""
import dataclasses

import numpy as np
import pytest

import vsgl_cl
from vsgl_cl import raycast
from scenes_util import LIGHTS, glossy_room, scene


def _spheres(off=0.0):
    """Smooth (interpolated) normals, flat quads, and rays that miss everything."""
    c = lambda *p: [x + off for x in p]
    objs = [{"type": "sphere", "center": c(0, 0.5, 0), "radius": 0.5, "material": "white"},
            {"type": "quad", "origin": c(-1, 0, -1), "edge1": [0, 0, 2], "edge2": [2, 0, 0], "material": "white"}]
    cam = {"position": c(0, 1.2, 2.5), "look_at": c(0, 0.4, 0), "fov_y_deg": 60, "resolution": [40, 32]}
    return scene([{"type": "point", "position": c(0.5, 2, 0.5), "intensity": [1, 1, 1]}], objs, camera=cam)


def test_embreex_reads_broadcast_and_strided_rays():
    """Tracer._relative32/_dirs32 hand embreex broadcast (stride-0) arrays without copying them."""
    s = vsgl_cl.load_scene(_spheres())
    t = raycast.Tracer(s)
    try:
        o, d = raycast.camera_rays(s)
        o32 = t._relative32(o)
        d32 = t._dirs32(d)
        assert o32.strides[0] == 0
        got = t._embree.run(o32, d32, output=1)
        want = t._embree.run(np.ascontiguousarray(o32), d32, output=1)
        for k in ("primID", "u", "v", "tfar"):
            np.testing.assert_array_equal(got[k], want[k])
        wide = np.empty((len(d32), 6), np.float32)
        wide[:, ::2] = d32
        got = t._embree.run(np.ascontiguousarray(o32), wide[:, ::2], output=1)
        np.testing.assert_array_equal(got["primID"], want["primID"])
    finally:
        t.close()


def _flat(tilted=False, off=0.0):
    """Flat quads only (every shading normal is the geometric one: the "flat_ng" tables), or with
    each triangle's three equal corner normals tilted away from it ("flat")."""
    c = lambda *p: [x + off for x in p]
    objs = [{"type": "quad", "origin": c(-1, 0, -1), "edge1": [0, 0, 2], "edge2": [2, 0, 0], "material": "white"},
            {"type": "quad", "origin": c(-1, 0, -1), "edge1": [2, 0, 0], "edge2": [0, 1.5, 0], "material": "white"}]
    cam = {"position": c(0.2, 1.2, 2.5), "look_at": c(0, 0.4, 0), "fov_y_deg": 70, "resolution": [40, 32]}
    s = vsgl_cl.load_scene(scene([{"type": "point", "position": c(0.5, 1, 0.5), "intensity": [1, 1, 1]}],
                                 objs, camera=cam))
    if tilted:
        n = s.normals.astype(np.float64) + np.array([0.3, 0.2, -0.25])
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        s = dataclasses.replace(s, normals=n.astype(np.float32))
    return s


@pytest.mark.parametrize("layout", ["smooth", "flat", "flat_ng"])
@pytest.mark.parametrize("off", [0.0, 1e4])
def test_float32_surface_matches_float64_surface(off, layout):
    """Every per-triangle table layout of _surface32 (smooth normals; flat, tilted; flat = ng)
    gives the float64 surface() to a few float32 ulps, hits and misses alike."""
    s = vsgl_cl.load_scene(_spheres(off)) if layout == "smooth" else _flat(layout == "flat", off)
    t = raycast.Tracer(s)
    try:
        assert t._table32()[0] == layout
        o, d = raycast.camera_rays(s)
        hit, pos, ns, ng, mat = t.surface(o, d)
        hit32, pos32, ns32, ng32, mat32, cos, d32 = t._surface32(o, d)
        assert 0 < hit.sum() < len(hit)   # both hits and misses
        np.testing.assert_array_equal(hit32, hit)
        np.testing.assert_array_equal(mat32, mat)
        np.testing.assert_array_equal(d32, d.T.astype(np.float32))
        h = hit
        scale = np.max(np.abs(pos[h] - t.origin))
        np.testing.assert_allclose(pos32.T[h], pos[h] - t.origin, rtol=0, atol=4 * 2.0 ** -24 * scale)
        np.testing.assert_allclose(ns32.T[h], ns[h], rtol=0, atol=4e-7)
        np.testing.assert_allclose(ng32.T[h], ng[h], rtol=0, atol=4e-7)
        np.testing.assert_allclose(cos[h], np.abs(np.sum(ng[h] * d[h], axis=1)), rtol=0, atol=4e-7)
        if layout == "flat":   # the tilt is seen (the normals are not ng's), and on ng's side
            assert np.max(np.abs(ns32.T[h] - ng32.T[h])) > 0.1 and np.all(_dot_rows(ns32.T[h], ng32.T[h]) > 0)
    finally:
        t.close()


def _dot_rows(a, b):
    return np.sum(a * b, axis=1)


def test_gbuffer_and_rsm_fields_are_views_of_planes():
    """render_gbuffer's and _trace_rsm's (.., 3) fields are views of contiguous (3, n) planes, so
    the device upload (Runtime.soa) and the shadow rays take each plane without a transpose;
    every other field is contiguous."""
    s = vsgl_cl.load_scene(glossy_room(LIGHTS["spot"], res=24))
    t = raycast.Tracer(s)
    try:
        gb = raycast.render_gbuffer(s, t)
        rsm = raycast.render_rsms(s, 16, t)[0]
        for obj, vec, flat in ((gb, ("position", "normal", "geo_normal", "view_dir"), ("material",)),
                               (rsm, ("position", "normal", "to_light", "flux", "flux_diffuse", "flux_specular"),
                                ("roughness", "material", "footprint"))):
            for f in vec:
                a = getattr(obj, f)
                assert a.shape[-1] == 3 and a.dtype == np.float32, f
                assert a.reshape(-1, 3).T.flags.c_contiguous, f
            for f in flat:
                assert getattr(obj, f).flags.c_contiguous, f
    finally:
        t.close()


@pytest.mark.parametrize("light", sorted(LIGHTS))
@pytest.mark.parametrize("chunk", [raycast._CHUNK, 257])
def test_one_chunk_and_many_chunks_agree(monkeypatch, chunk, light):
    """Batches split into spans on the tracer's threads (Embree and the per-ray numpy work:
    Tracer._spans) give the one-span G-buffer, shadow rays and RSMs bit for bit."""
    import dataclasses

    s = vsgl_cl.load_scene(glossy_room(LIGHTS[light], res=48))
    t = raycast.Tracer(s)
    try:
        monkeypatch.setattr(raycast, "_CHUNK", 1 << 30)   # one span each
        base = raycast.render_gbuffer(s, t), raycast.light_visibility(s, t, raycast.render_gbuffer(s, t))
        base_rsms = raycast.render_rsms(s, 32, t)
        monkeypatch.setattr(raycast, "_CHUNK", chunk)
        gb = raycast.render_gbuffer(s, t)
        for f in ("position", "normal", "geo_normal", "material", "view_dir"):
            a = getattr(gb, f)
            assert a.dtype == getattr(base[0], f).dtype
            np.testing.assert_array_equal(a, getattr(base[0], f))
        np.testing.assert_array_equal(raycast.light_visibility(s, t, gb), base[1])
        rsms = raycast.render_rsms(s, 32, t)
        assert len(rsms) == len(base_rsms) == (6 if light == "point" else 1)
        for r, q in zip(rsms, base_rsms):
            for f, v in dataclasses.asdict(q).items():
                if isinstance(v, np.ndarray):
                    w = getattr(r, f)
                    assert w.dtype == v.dtype and w.shape == v.shape, f
                    bits = lambda x: np.ascontiguousarray(x).view(np.uint8)   # -0 and NaN bits too
                    assert np.array_equal(bits(w), bits(v)), f
    finally:
        t.close()


def test_ray_log_records_the_rays_embree_traces():
    """kernel_bench's recorder keeps the float32 rays handed to Embree (the shadow rays of
    light_visibility's float32 path included): bare embreex on them gives the pipeline's answers."""
    from vsgl_cl import kernel_bench

    s = vsgl_cl.load_scene(glossy_room(LIGHTS["spot"], res=32))
    t = raycast.Tracer(s)
    try:
        with kernel_bench._RayLog(t) as log:
            gb = raycast.render_gbuffer(s, t)
            vis = raycast.light_visibility(s, t, gb)
        assert [c[0] for c in log.calls] == ["hit", "occ"]
        _, o, d, _ = log.calls[0]
        assert o.dtype == d.dtype == np.float32 and o.flags.c_contiguous and d.flags.c_contiguous
        r = t._embree.run(o, d, output=1)
        np.testing.assert_array_equal(np.where(r["primID"] >= 0, 0, -1), np.minimum(gb.material.reshape(-1), 0))
        _, o, d, far = log.calls[1]
        valid = gb.material.reshape(-1) >= 0
        bare = t._embree.run(o, d, dists=far.copy(), query="OCCLUDED") == -1
        np.testing.assert_array_equal(bare, vis[0].reshape(-1)[valid] > 0)
        assert t.intersect.__func__ is raycast.Tracer.intersect   # the recorder is gone
        assert "_hits32" not in vars(t) and "_occluded32" not in vars(t)
    finally:
        t.close()


def test_share_runs_each_item_once_in_order_and_nests():
    """Tracer._share: every item once, results in item order, on the pool's threads; a _share
    inside an item runs its items in that item's thread (waiting on the pool from inside it
    would wait forever once every pool thread did so). A spare pool thread here keeps a
    regression from hanging: the inner items then show up on other threads."""
    import threading

    s = vsgl_cl.load_scene(_spheres())
    t = raycast.Tracer(s, threads=3)
    try:
        seen, lock = [], threading.Lock()

        def f(x):
            with lock:
                seen.append((x, threading.get_ident()))
            return x * x

        items = list(range(37))
        assert t._share(f, items) == [x * x for x in items]
        assert sorted(x for x, _ in seen) == items
        assert threading.get_ident() not in {tid for _, tid in seen}   # the caller waits

        def outer(x):
            me, tids = threading.get_ident(), []
            got = t._share(lambda y: tids.append(threading.get_ident()) or x + y, list(range(5)))
            return sum(got), set(tids) == {me}

        assert t._share(outer, [0, 1]) == [(10, True), (15, True)]
    finally:
        t.close()


def test_share_error_waits_for_running_items_and_starts_no_more():
    """An item's error reaches the caller, itself, only once no item still runs; the items still
    queued then are cancelled, never started."""
    import threading
    import time

    s = vsgl_cl.load_scene(_spheres())
    t = raycast.Tracer(s, threads=4)
    try:
        lock, running, done = threading.Lock(), [0], []

        def f(x):
            with lock:
                running[0] += 1
            try:
                if x == 6:
                    raise ValueError(f"item {x}")
                time.sleep(0.005)
                done.append(x)
                return x
            finally:
                with lock:
                    running[0] -= 1

        with pytest.raises(ValueError, match="item 6"):
            t._share(f, list(range(400)))
        assert running[0] == 0   # nobody still inside an item
        n = len(done)
        time.sleep(0.05)
        assert len(done) == n < 100   # the rest was never started
    finally:
        t.close()


def test_one_thread_tracer_gives_the_same_bits():
    """Tracer(threads=1) traces on the calling thread (no pool) and gives the default tracer's
    G-buffer, shadow rays and RSMs bit for bit; a bad thread count is refused, naming the field."""
    s = vsgl_cl.load_scene(glossy_room(LIGHTS["spot"], res=96))   # 9216 rays: two spans
    t, t1 = raycast.Tracer(s), raycast.Tracer(s, threads=1)
    try:
        assert t1.threads == 1 and t1._pool is None and t.threads == raycast.THREADS
        g, g1 = raycast.render_gbuffer(s, t), raycast.render_gbuffer(s, t1)
        for f in ("position", "normal", "geo_normal", "material", "view_dir"):
            np.testing.assert_array_equal(getattr(g1, f), getattr(g, f))
        np.testing.assert_array_equal(raycast.light_visibility(s, t1, g1), raycast.light_visibility(s, t, g))
        for r, r1 in zip(raycast.render_rsms(s, 96, t), raycast.render_rsms(s, 96, t1)):
            np.testing.assert_array_equal(r1.flux, r.flux)
            np.testing.assert_array_equal(r1.position, r.position)
    finally:
        t.close()
        t1.close()
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="threads"):
            raycast.Tracer(s, threads=bad)


def test_share_raises_the_items_error_not_a_cancellation(monkeypatch):
    """An item a worker has taken but not yet started when another item fails gets cancelled;
    the caller still sees the failing item's error, not a CancelledError for the earlier item."""
    import time
    from concurrent.futures import thread as cft

    start = cft._WorkItem.run

    def late_start(self):   # item 5: off the queue, not begun, for 0.2 s
        if self.args and self.args[0] == 5:
            time.sleep(0.2)
        return start(self)

    monkeypatch.setattr(cft._WorkItem, "run", late_start)
    s = vsgl_cl.load_scene(_spheres())
    t = raycast.Tracer(s, threads=2)
    try:
        def f(x):
            if x == 6:
                raise ValueError("item 6")
            return x

        with pytest.raises(ValueError, match="item 6"):
            t._share(f, list(range(10)))
    finally:
        t.close()


def test_smooth_normals_wound_against_the_triangles_face_the_ray():
    """Corner normals opposite to the winding (a mirrored mesh: scale -1 flips the winding, not
    the normals): _surface32 puts the shading normal on the geometric side, as surface() does."""
    s = vsgl_cl.load_scene(_spheres())
    s = dataclasses.replace(s, normals=-s.normals)
    t = raycast.Tracer(s)
    try:
        assert t._table32()[0] == "smooth"
        o, d = raycast.camera_rays(s)
        hit, pos, ns, ng, mat = t.surface(o, d)
        hit32, pos32, ns32, ng32, *_ = t._surface32(o, d)
        np.testing.assert_allclose(ns32.T[hit], ns[hit], atol=4e-7)
        assert np.all(np.sum(ns32.T[hit] * d[hit], 1) < 0)
    finally:
        t.close()
