"""The shipped scenes (scenes/*.json): each loads, renders (direct light, at reduced resolution)
to a finite, non-negative, visibly lit image, and keeps the conventions of SCENE_FORMAT.md."""
from __future__ import annotations

import copy
import glob
import importlib.util
import json
import os

import numpy as np
import pytest

import vsgl_cl

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES_DIR = os.path.join(ROOT, "scenes")
SCENE_FILES = sorted(glob.glob(os.path.join(SCENES_DIR, "*.json")))
SCENE_IDS = [os.path.splitext(os.path.basename(p))[0] for p in SCENE_FILES]

REQUIRED = ("cornell_glossy", "flashlight", "caustic_ring", "mirror_floor", "diffuse_only",
            "point_room", "sun_room", "mesh_torus_knot")
TEST_RES = 48
LUMA = np.array([0.2126, 0.7152, 0.0722])


def _raw(path):
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


def _small(path, res=TEST_RES, height=None):
    """The scene as a dict at res x res (res x height), with mesh paths made absolute (a dict
    scene resolves relative paths against the working directory, not the scene file)."""
    d = copy.deepcopy(_raw(path))
    d["camera"]["resolution"] = [res, res if height is None else height]
    base = os.path.dirname(os.path.abspath(path))
    for o in d["objects"]:
        if o["type"] == "mesh":
            o["path"] = os.path.join(base, o["path"])
    return d


def _check_image(img, name):
    assert img.ndim == 3 and img.shape[2] == 3, name
    assert np.all(np.isfinite(img)), f"{name}: non-finite pixels"
    assert np.all(img >= 0), f"{name}: negative pixels (min {img.min()})"
    lum = img.astype(np.float64) @ LUMA
    peak = float(lum.max())
    assert peak > 0, f"{name}: image is black"
    lit = lum > 1e-3 * peak
    assert lit.mean() > 0.05, f"{name}: only {lit.mean():.1%} of pixels are lit"
    return lum, lit


@pytest.fixture(scope="module")
def renders():
    """{scene id: (Scene, direct image at TEST_RES)}, rendered once for the module."""
    out = {}
    for sid, path in zip(SCENE_IDS, SCENE_FILES):
        with vsgl_cl.Renderer(_small(path)) as r:
            frame = r.render(method="direct")
            out[sid] = (r.scene, frame.image)
    return out


def test_required_scenes_exist():
    missing = [n for n in REQUIRED if n not in SCENE_IDS]
    assert not missing, f"missing scenes: {missing}"


@pytest.mark.parametrize("path", SCENE_FILES, ids=SCENE_IDS)
def test_scene_file_conventions(path):
    raw = _raw(path)
    sid = os.path.splitext(os.path.basename(path))[0]
    scene = vsgl_cl.load_scene(path)           # validates every field, resolves mesh paths
    assert raw["format"] == 1
    assert scene.name == sid
    assert (scene.camera.width, scene.camera.height) == (128, 128)
    assert scene.render.get("vsgl_count") == 256
    assert scene.render.get("rsm_resolution") in (64, 128)
    for m in scene.materials:
        assert np.all(m.diffuse + m.specular <= 1.0 + 1e-9), m.name
    assert len(scene.triangles) > 0


@pytest.mark.parametrize("sid", SCENE_IDS)
def test_direct_render_is_finite_and_lit(renders, sid):
    scene, img = renders[sid]
    assert img.shape == (TEST_RES, TEST_RES, 3)
    lum, lit = _check_image(img, sid)
    # Intensities are chosen so brightly lit surfaces have radiance of order 0.3..1.5: the 90th
    # percentile of lit pixels must be in a sensible range (catches a light off by 10x).
    p90 = float(np.percentile(lum[lit], 90))
    assert 0.15 < p90 < 3.0, f"{sid}: 90th percentile radiance of lit pixels is {p90:.3g}"


def test_scene_features_are_covered():
    kinds = {"light": set(), "object": set()}
    animated = []
    for sid, path in zip(SCENE_IDS, SCENE_FILES):
        raw = _raw(path)
        kinds["light"] |= {L["type"] for L in raw["lights"]}
        kinds["object"] |= {o["type"] for o in raw["objects"]}
        if "animation" in raw:
            animated.append(sid)
    assert kinds["light"] >= {"spot", "point", "directional"}
    assert kinds["object"] >= {"quad", "box", "sphere", "mesh"}
    assert animated, "no scene has an animation block"


def test_diffuse_only_has_no_specular():
    scene = vsgl_cl.load_scene(os.path.join(SCENES_DIR, "diffuse_only.json"))
    assert all(np.all(m.specular == 0) for m in scene.materials)


def test_mirror_floor_is_near_specular():
    scene = vsgl_cl.load_scene(os.path.join(SCENES_DIR, "mirror_floor.json"))
    assert min(m.roughness for m in scene.materials) <= 0.05


def test_animated_scene_renders_last_frame():
    path = os.path.join(SCENES_DIR, "cornell_glossy.json")
    with vsgl_cl.Renderer(_small(path, 32)) as r:
        a = r.scene.animation
        assert a is not None and a.frames > 1
        first = r.render(method="direct", frame=0).image
        last = r.render(method="direct", frame=a.frames - 1).image
    _check_image(first, "frame 0")
    _check_image(last, f"frame {a.frames - 1}")
    assert not np.allclose(first, last), "the animated light does not change the image"


# --------------------------------------------------------------------------- meshes
def _make_meshes():
    spec = importlib.util.spec_from_file_location("make_meshes", os.path.join(SCENES_DIR, "make_meshes.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _parse_obj(path):
    v, vn, f = [], [], []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            p = line.split()
            if not p or p[0].startswith("#"):
                continue
            if p[0] == "v":
                v.append([float(x) for x in p[1:4]])
            elif p[0] == "vn":
                vn.append([float(x) for x in p[1:4]])
            elif p[0] == "f":
                assert len(p) == 4 and all("//" in t for t in p[1:]), f"face is not 'f a//n b//n c//n': {line!r}"
                f.append([tuple(int(x) for x in t.split("//")) for t in p[1:]])
    return np.array(v), np.array(vn), np.array(f)


@pytest.mark.parametrize("name,builder", [("ring.obj", "ring"), ("torus_knot.obj", "torus_knot")])
def test_meshes_are_regenerated_by_make_meshes(tmp_path, name, builder):
    committed = os.path.join(SCENES_DIR, "meshes", name)
    fresh = tmp_path / name
    getattr(_make_meshes(), builder)().write(str(fresh), "test")
    v0, n0, f0 = _parse_obj(committed)
    v1, n1, f1 = _parse_obj(str(fresh))
    assert f0.shape == f1.shape and np.array_equal(f0, f1)
    np.testing.assert_allclose(v0, v1, atol=2e-6)
    np.testing.assert_allclose(n0, n1, atol=2e-6)
    # normals are unit and agree with each triangle's winding
    np.testing.assert_allclose(np.linalg.norm(n0, axis=1), 1.0, atol=1e-5)
    tri = v0[f0[:, :, 0] - 1]
    ng = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(np.sum(ng * n0[f0[:, :, 1] - 1].sum(axis=1), axis=1) > 0)


def test_ring_mesh_is_small():
    _, _, f = _parse_obj(os.path.join(SCENES_DIR, "meshes", "ring.obj"))
    assert 100 < len(f) <= 2000
