"""Scene validation (SCENE_FORMAT.md): every bad field is a SceneError whose message starts with
its JSON path; the geometry a valid scene produces is checked against hand-computed values."""
import json
import math
import os
import re
import warnings

import numpy as np
import pytest

import vsgl_cl
from vsgl_cl import SceneError, load_scene

NAN, INF = float("nan"), float("inf")
_DELETE = object()


# --------------------------------------------------------------------------- mutation helpers
def _walk(d, path):
    for k in path[:-1]:
        d = d[k]
    return d


def setp(path, value):
    """Mutator: set d[path] = value (or delete it when value is _DELETE)."""
    def mutate(d, tmp):
        parent = _walk(d, path)
        if value is _DELETE:
            del parent[path[-1]]
        else:
            parent[path[-1]] = value
    return mutate


def delp(path):
    return setp(path, _DELETE)


def add_object(obj):
    def mutate(d, tmp):
        d["objects"].append(obj(tmp) if callable(obj) else obj)
    return mutate


def add_light(light):
    def mutate(d, tmp):
        d["lights"].append(light)
    return mutate


def chain(*mutators):
    def mutate(d, tmp):
        for m in mutators:
            m(d, tmp)
    return mutate


def _mesh(tmp, text=None, name="m.obj", **extra):
    """A mesh object whose OBJ (absolute path) holds `text`; text None: no file at all."""
    p = tmp / name
    if text is not None:
        p.write_text(text)
    return {"type": "mesh", "path": str(p), "material": "white", **extra}


TRI_OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
BOX = {"type": "box", "min": [-0.3, 0, -0.3], "max": [0.3, 0.6, 0.3], "material": "white"}
SPHERE = {"type": "sphere", "center": [0, 0.5, 0], "radius": 0.25, "material": "white"}
POINT = {"type": "point", "position": [0, 2, 0], "intensity": [1, 1, 1]}
DIRECTIONAL = {"type": "directional", "direction": [0, -1, 0], "irradiance": [1, 1, 1]}
GLOSS = {"diffuse": [0.2, 0.2, 0.2], "specular": [0.6, 0.6, 0.6], "roughness": 0.3}
ANIM = {"frames": 4, "light": 0, "path": [[0, 2, 0], [1, 2, 0]]}


def _box(**kw):
    return {**BOX, **kw}


def _sphere(**kw):
    return {**SPHERE, **kw}


# (id, mutator, expected message prefix)
BAD = [
    # --- top level
    ("missing-camera", delp(("camera",)), "camera:", "required"),
    ("missing-objects", delp(("objects",)), "objects:"),
    ("unknown-top-key", setp(("extra",), 1), "extra:", "unknown field"),
    ("format-2", setp(("format",), 2), "format:"),
    ("format-true", setp(("format",), True), "format:"),
    ("format-string", setp(("format",), "1"), "format:"),
    ("name-empty", setp(("name",), ""), "name:"),
    ("name-number", setp(("name",), 3), "name:"),
    ("description-number", setp(("description",), 5), "description:"),
    # --- camera
    ("camera-not-object", setp(("camera",), [0, 1, 2]), "camera:"),
    ("camera-unknown-key", setp(("camera", "fov"), 40), "camera.fov:"),
    ("camera-missing-position", delp(("camera", "position")), "camera.position:"),
    ("camera-position-len2", setp(("camera", "position"), [0, 1]), "camera.position:"),
    ("camera-position-string", setp(("camera", "position", 1), "1"), "camera.position[1]:"),
    ("camera-position-null", setp(("camera", "position", 2), None), "camera.position[2]:"),
    ("camera-lookat-nan", setp(("camera", "look_at", 0), NAN), "camera.look_at[0]:"),
    ("camera-fov-0", setp(("camera", "fov_y_deg"), 0), "camera.fov_y_deg:"),
    ("camera-fov-180", setp(("camera", "fov_y_deg"), 180), "camera.fov_y_deg:"),
    ("camera-fov-bool", setp(("camera", "fov_y_deg"), True), "camera.fov_y_deg:"),
    ("camera-fov-nan", setp(("camera", "fov_y_deg"), NAN), "camera.fov_y_deg:"),
    ("camera-fov-inf", setp(("camera", "fov_y_deg"), INF), "camera.fov_y_deg:"),
    ("camera-fov-huge-int", setp(("camera", "fov_y_deg"), 10 ** 400), "camera.fov_y_deg:"),
    ("camera-resolution-len1", setp(("camera", "resolution"), [16]), "camera.resolution:"),
    ("camera-resolution-string", setp(("camera", "resolution"), "16x16"), "camera.resolution:"),
    ("camera-resolution-h0", setp(("camera", "resolution", 1), 0), "camera.resolution[1]:"),
    ("camera-resolution-w8193", setp(("camera", "resolution", 0), 8193), "camera.resolution[0]:"),
    ("camera-resolution-fraction", setp(("camera", "resolution", 1), 16.5), "camera.resolution[1]:"),
    ("camera-resolution-bool", setp(("camera", "resolution", 0), True), "camera.resolution[0]:"),
    ("camera-resolution-inf", setp(("camera", "resolution", 1), INF), "camera.resolution[1]:"),
    ("camera-up-parallel-default", chain(setp(("camera", "position"), [0, 3, 0]),
                                         setp(("camera", "look_at"), [0, 0, 0])), "camera.up:", "parallel"),
    ("camera-up-parallel-explicit", setp(("camera", "up"), [0, -2, -6]), "camera.up:", "parallel"),
    ("camera-up-zero", setp(("camera", "up"), [0, 0, 0]), "camera.up:"),
    ("camera-lookat-is-position", setp(("camera", "look_at"), [0, 1, 3]), "camera.look_at:"),
    # --- materials
    ("materials-empty", setp(("materials",), {}), "materials:"),
    ("materials-list", setp(("materials",), [{"diffuse": [0.5] * 3}]), "materials:"),
    ("material-not-object", setp(("materials", "white"), 0.5), "materials.white:"),
    ("material-missing-diffuse", delp(("materials", "white", "diffuse")), "materials.white.diffuse:"),
    ("material-unknown-key", setp(("materials", "white", "ior"), 1.5), "materials.white.ior:"),
    ("material-diffuse-above-1", setp(("materials", "white", "diffuse", 2), 1.5), "materials.white.diffuse[2]:"),
    ("material-diffuse-negative", setp(("materials", "white", "diffuse", 0), -0.1), "materials.white.diffuse[0]:"),
    ("material-diffuse-bool", setp(("materials", "white", "diffuse", 1), False), "materials.white.diffuse[1]:"),
    ("material-diffuse-plus-specular", setp(("materials", "gloss"), GLOSS | {"diffuse": [0.2, 0.2, 0.5]}),
     "materials.gloss.specular[2]:", r"diffuse \+ specular"),
    ("material-specular-infinite", setp(("materials", "gloss"), GLOSS | {"specular": [INF, 0, 0]}),
     "materials.gloss.specular[0]:"),
    ("material-roughness-above-1", setp(("materials", "gloss"), GLOSS | {"roughness": 1.5}),
     "materials.gloss.roughness:"),
    ("material-roughness-string", setp(("materials", "white", "roughness"), "rough"), "materials.white.roughness:"),
    ("material-smith-enum", setp(("materials", "white", "smith"), "schlick"), "materials.white.smith:"),
    # --- lights
    ("lights-empty", setp(("lights",), []), "lights:"),
    ("lights-object", setp(("lights",), POINT), "lights:"),
    ("light-not-object", setp(("lights", 0), 5), "lights[0]:"),
    ("light-type-missing", delp(("lights", 0, "type")), "lights[0].type:"),
    ("light-type-enum", setp(("lights", 0, "type"), "area"), "lights[0].type:"),
    ("spot-unknown-key", setp(("lights", 0, "color"), [1, 1, 1]), "lights[0].color:"),
    ("spot-missing-cutoff", delp(("lights", 0, "cutoff_deg")), "lights[0].cutoff_deg:"),
    ("spot-cutoff-90", setp(("lights", 0, "cutoff_deg"), 90), "lights[0].cutoff_deg:"),
    ("spot-cutoff-0", setp(("lights", 0, "cutoff_deg"), 0), "lights[0].cutoff_deg:"),
    ("spot-cutoff-bool", setp(("lights", 0, "cutoff_deg"), True), "lights[0].cutoff_deg:"),
    ("spot-beam-above-cutoff", setp(("lights", 0, "beam_deg"), 61), "lights[0].beam_deg:", r"\[0, 60\]"),
    ("spot-beam-negative", setp(("lights", 0, "beam_deg"), -1), "lights[0].beam_deg:"),
    ("spot-direction-and-lookat", setp(("lights", 0, "direction"), [0, -1, 0]), "lights[0].direction:", "exactly one"),
    ("spot-neither-direction-nor-lookat", delp(("lights", 0, "look_at")), "lights[0].direction:"),
    ("spot-lookat-is-position", setp(("lights", 0, "look_at"), [0, 2, 0]), "lights[0].look_at:"),
    ("spot-intensity-negative", setp(("lights", 0, "intensity", 1), -1), "lights[0].intensity[1]:"),
    ("spot-intensity-nan", setp(("lights", 0, "intensity", 0), NAN), "lights[0].intensity[0]:"),
    ("spot-position-inf", setp(("lights", 0, "position", 2), -INF), "lights[0].position[2]:"),
    ("point-with-cutoff", add_light(POINT | {"cutoff_deg": 30}), "lights[1].cutoff_deg:"),
    ("point-missing-intensity", add_light({"type": "point", "position": [0, 1, 0]}), "lights[1].intensity:"),
    ("directional-zero-direction", add_light(DIRECTIONAL | {"direction": [0, 0, 0]}), "lights[1].direction:"),
    ("directional-missing-irradiance", add_light({"type": "directional", "direction": [0, -1, 0]}),
     "lights[1].irradiance:"),
    ("directional-intensity-instead", add_light(DIRECTIONAL | {"intensity": [1, 1, 1]}), "lights[1].intensity:"),
    # --- objects
    ("objects-empty", setp(("objects",), []), "objects:"),
    ("object-not-object", setp(("objects", 0), "quad"), "objects[0]:"),
    ("object-type-enum", setp(("objects", 0, "type"), "cone"), "objects[0].type:"),
    ("object-missing-material", delp(("objects", 0, "material")), "objects[0].material:"),
    ("object-unknown-material", add_object(_box(material="nope")), "objects[1].material:"),
    ("object-material-number", add_object(_box(material=1)), "objects[1].material:"),
    ("quad-unknown-key", setp(("objects", 0, "edge3"), [0, 1, 0]), "objects[0].edge3:"),
    ("quad-edge-string", setp(("objects", 0, "edge1", 0), "x"), "objects[0].edge1[0]:"),
    ("box-max-equals-min", add_object(_box(max=[0.3, 0.0, 0.3])), "objects[1].max[1]:"),
    ("box-max-below-min", add_object(_box(max=[-0.5, 0.6, 0.3])), "objects[1].max[0]:"),
    ("box-rotate-inf", add_object(_box(rotate_y_deg=INF)), "objects[1].rotate_y_deg:"),
    ("box-rotate-list", add_object(_box(rotate_y_deg=[0, 20, 0])), "objects[1].rotate_y_deg:"),
    ("sphere-radius-0", add_object(_sphere(radius=0)), "objects[1].radius:"),
    ("sphere-radius-negative", add_object(_sphere(radius=-1.0)), "objects[1].radius:"),
    ("sphere-subdivisions-8", add_object(_sphere(subdivisions=8)), "objects[1].subdivisions:"),
    ("sphere-subdivisions-fraction", add_object(_sphere(subdivisions=1.5)), "objects[1].subdivisions:"),
    ("sphere-missing-center", add_object({k: v for k, v in SPHERE.items() if k != "center"}),
     "objects[1].center:"),
    ("mesh-missing-file", add_object(lambda tmp: _mesh(tmp, None, "absent.obj")), "objects[1].path:", "absent.obj"),
    ("mesh-empty-path", add_object({"type": "mesh", "path": "", "material": "white"}), "objects[1].path:"),
    ("mesh-bad-vertex", add_object(lambda tmp: _mesh(tmp, "v 0 0 0\nv 1 zero 0\nv 0 1 0\nf 1 2 3\n")),
     "objects[1].path:"),
    ("mesh-short-vertex", add_object(lambda tmp: _mesh(tmp, "v 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")),
     "objects[1].path:"),
    ("mesh-index-out-of-range", add_object(lambda tmp: _mesh(tmp, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n")),
     "objects[1].path:"),
    ("mesh-index-zero", add_object(lambda tmp: _mesh(tmp, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n")),
     "objects[1].path:"),
    ("mesh-face-two-vertices", add_object(lambda tmp: _mesh(tmp, "v 0 0 0\nv 1 0 0\nf 1 2\n")),
     "objects[1].path:"),
    ("mesh-no-faces", add_object(lambda tmp: _mesh(tmp, "v 0 0 0\nv 1 0 0\nv 0 1 0\n")), "objects[1].path:"),
    ("mesh-nan-vertex", add_object(lambda tmp: _mesh(tmp, "v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")),
     "objects[1].path:"),
    ("mesh-transform-scale-0", add_object(lambda tmp: _mesh(tmp, TRI_OBJ, transform={"scale": 0})),
     "objects[1].transform.scale:"),
    ("mesh-transform-scale-axis-0", add_object(lambda tmp: _mesh(tmp, TRI_OBJ, transform={"scale": [1, 0, 1]})),
     "objects[1].transform.scale:"),
    ("mesh-transform-unknown-key", add_object(lambda tmp: _mesh(tmp, TRI_OBJ, transform={"shear": 1})),
     "objects[1].transform.shear:"),
    ("mesh-transform-rotate-string",
     add_object(lambda tmp: _mesh(tmp, TRI_OBJ, transform={"rotate_deg": [0, "a", 0]})),
     "objects[1].transform.rotate_deg[1]:"),
    ("mesh-transform-not-object", add_object(lambda tmp: _mesh(tmp, TRI_OBJ, transform=[1, 1, 1])),
     "objects[1].transform:"),
    ("coordinates-overflow-float32", chain(setp(("objects", 0, "edge1"), [0, 0, 1e39]),
                                          setp(("objects", 0, "edge2"), [1e39, 0, 0])), "objects[0]:", "float32"),
    ("coordinates-overflow-float64", add_object(_box(min=[-1e300] * 3, max=[1e300] * 3)), "objects[1]:", "float32"),
    ("mesh-transform-overflow", add_object(lambda tmp: _mesh(tmp, TRI_OBJ, transform={"scale": 1e39})),
     "objects[1]:", "float32"),
    ("coordinates-over-max", setp(("objects", 0, "origin"), [-1e19, 0, -1]), "objects[0]:", "within"),
    ("mesh-path-nul", add_object({"type": "mesh", "path": "a\x00b.obj", "material": "white"}), "objects[1].path:"),
    # --- the float32 range of positions and intensities (scene.COORD_MAX, INTENSITY_MAX)
    ("camera-position-over-float32", setp(("camera", "position"), [0, 1, 1e39]), "camera.position[2]:"),
    ("camera-look-at-over-max", setp(("camera", "look_at"), [0, 0, -1e200]), "camera.look_at[2]:"),
    ("spot-position-over-max", setp(("lights", 0, "position"), [0, 1e19, 0]), "lights[0].position[1]:"),
    ("spot-look-at-over-max", setp(("lights", 0, "look_at"), [0, -1e39, 0]), "lights[0].look_at[1]:"),
    ("spot-intensity-over-max", setp(("lights", 0, "intensity"), [5, 1e31, 5]), "lights[0].intensity[1]:"),
    ("point-position-over-max", add_light({"type": "point", "position": [1e19, 0, 0], "intensity": [1, 1, 1]}),
     "lights[1].position[0]:"),
    ("directional-irradiance-over-max", add_light(DIRECTIONAL | {"irradiance": [1e38, 1, 1]}),
     "lights[1].irradiance[0]:"),
    ("animation-path-over-max", setp(("animation",), ANIM | {"path": [[0, 2, 0], [0, 1e19, 0]]}),
     "animation.path[1][1]:"),
    ("light-too-bright-for-its-scene", chain(add_light({"type": "point", "position": [0, 1e9, 0], "intensity": [1] * 3}),
                                             add_light(DIRECTIONAL | {"irradiance": [1e19] * 3})),
     "lights[2].irradiance:", "too bright for a scene this large"),
    # --- render
    ("render-not-object", setp(("render",), [128]), "render:"),
    ("render-unknown-key", setp(("render",), {"foo": 1}), "render.foo:"),
    ("render-rsm-not-pow2", setp(("render",), {"rsm_resolution": 100}), "render.rsm_resolution:", "power of two"),
    ("render-rsm-1", setp(("render",), {"rsm_resolution": 1}), "render.rsm_resolution:"),
    ("render-rsm-8192", setp(("render",), {"rsm_resolution": 8192}), "render.rsm_resolution:"),
    ("render-rsm-bool", setp(("render",), {"rsm_resolution": True}), "render.rsm_resolution:"),
    ("render-vsgl-count-0", setp(("render",), {"vsgl_count": 0}), "render.vsgl_count:"),
    ("render-sampling-enum", setp(("render",), {"vsgl_sampling": "random"}), "render.vsgl_sampling:"),
    ("render-method-enum", setp(("render",), {"method": "magic"}), "render.method:"),
    ("render-diffuse-method-enum", setp(("render",), {"diffuse_method": "exact"}), "render.diffuse_method:"),
    ("render-glossy-method-enum", setp(("render",), {"glossy_method": "sg"}), "render.glossy_method:"),
    ("render-diffuse-emission-enum", setp(("render",), {"diffuse_emission": "cosine"}), "render.diffuse_emission:"),
    ("render-effects-enum", setp(("render",), {"effects": "some"}), "render.effects:"),
    ("render-fast-math-int", setp(("render",), {"fast_math": 1}), "render.fast_math:"),
    ("render-seed-negative", setp(("render",), {"seed": -1}), "render.seed:"),
    ("render-spp-nan", setp(("render",), {"reference_spp": NAN}), "render.reference_spp:"),
    ("render-strategy-enum", setp(("render",), {"reference_strategy": "bdpt"}), "render.reference_strategy:"),
    ("render-light-paths-0", setp(("render",), {"reference_light_paths": 0}), "render.reference_light_paths:"),
    # --- animation
    ("animation-not-object", setp(("animation",), [1, 2]), "animation:"),
    ("animation-missing-frames", setp(("animation",), {"path": [[0, 2, 0]]}), "animation.frames:"),
    ("animation-frames-0", setp(("animation",), ANIM | {"frames": 0}), "animation.frames:"),
    ("animation-unknown-key", setp(("animation",), ANIM | {"loop": True}), "animation.loop:"),
    ("animation-light-out-of-range", setp(("animation",), ANIM | {"light": 1}), "animation.light:"),
    ("animation-light-negative", setp(("animation",), ANIM | {"light": -1}), "animation.light:"),
    ("animation-light-directional", chain(add_light(DIRECTIONAL), setp(("animation",), ANIM | {"light": 1})),
     "animation.light:"),
    ("animation-path-empty", setp(("animation",), ANIM | {"path": []}), "animation.path:"),
    ("animation-path-point-nan", setp(("animation",), ANIM | {"path": [[0, 2, NAN]]}), "animation.path[0][2]:"),
    ("animation-path-point-len2", setp(("animation",), ANIM | {"path": [[0, 2, 0], [1, 2]]}), "animation.path[1]:"),
]


@pytest.mark.parametrize("mutate, prefix, detail", [(b[1], b[2], b[3] if len(b) > 3 else None) for b in BAD],
                         ids=[b[0] for b in BAD])
def test_malformed_scene_names_json_path(minimal_scene, tmp_path, mutate, prefix, detail):
    mutate(minimal_scene, tmp_path)
    with pytest.raises(SceneError) as ei:
        load_scene(minimal_scene)
    msg = str(ei.value)
    assert msg.startswith(prefix + " "), msg
    assert len(msg) > len(prefix) + 5  # says what is wrong, not only where
    if detail is not None:
        assert re.search(detail, msg), msg


@pytest.mark.parametrize("light", ["spot", "point", "directional"])
def test_the_range_limits_render_finite(minimal_scene, light):
    """Lights at the limits the scene accepts: as bright as INTENSITY_MAX and FLUX_MAX allow (the
    spot in a room scaled by 1e9, the directional light over one scaled by 1e5, the point light
    COORD_MAX away) render finite with direct light, VSGLs (every sampling) and VPLs: the limits
    leave float32 its headroom (at an intensity of 1e38 the sums overflowed; at a flux of 1.2e39
    the VSGL intensities; at flux x extent^2 = 1.5e42 the moment pyramid did, before its weights
    were scaled), and the far point light still gives its I / d^2 (where d^2 overflows float32, it
    gave 0)."""
    from vsgl_cl.scene import COORD_MAX, FLUX_MAX, INTENSITY_MAX

    s = {"spot": 1e9, "directional": 1e5}.get(light, 1.0)   # directional: FLUX_MAX, not INTENSITY_MAX, sets it
    for o in minimal_scene["objects"]:
        for k in ("origin", "edge1", "edge2"):
            o[k] = [s * c for c in o[k]]
    minimal_scene["camera"].update(position=[0, s, 3 * s])
    pos = {"spot": [0, 2 * s, 0], "point": [0, COORD_MAX, 0]}.get(light)
    corners = np.array([[-s, 0, -s], [s, 0, s]] + ([pos] if pos else []), float)
    ext2 = float(np.sum((corners.max(0) - corners.min(0)) ** 2))
    if light == "directional":
        minimal_scene["lights"] = [{"type": "directional", "direction": [0.3, -1, 0.2],
                                    "irradiance": [min(INTENSITY_MAX, 0.99 * FLUX_MAX / ext2)] * 3}]
        assert 0.99 * FLUX_MAX / ext2 < INTENSITY_MAX
    else:
        big = INTENSITY_MAX
        minimal_scene["lights"] = [{"type": "point", "position": pos, "intensity": [big] * 3} if light == "point" else
                                   {"type": "spot", "position": pos, "look_at": [0, 0, 0], "intensity": [big] * 3,
                                    "cutoff_deg": 60}]
    minimal_scene["render"] = {"rsm_resolution": 16, "vsgl_count": 16}
    with vsgl_cl.Renderer(load_scene(minimal_scene)) as r:
        for method, opts in (("direct", {}), ("vsgl", {"vsgl_sampling": "fis"}), ("vsgl", {"vsgl_sampling": "mip"}),
                             ("vsgl", {"vsgl_sampling": "two"}), ("vpl", {})):
            with warnings.catch_warnings():
                warnings.simplefilter("error", RuntimeWarning)   # no overflow on the host either
                f = r.render(method, **opts)
            for k, a in {"image": f.image, **f.aovs}.items():
                assert np.all(np.isfinite(a)), (method, opts, k)
            if light == "point":   # from straight above, far away: E = I / d^2 on the floor, L = rho_d / pi E
                np.testing.assert_allclose(f.aovs["direct"].max(), 0.5 / np.pi * big / COORD_MAX ** 2,
                                           rtol=1e-3, err_msg=method)
            else:   # the spot 2 s above the floor's centre, the directional light's E: ~rho_d / pi E there
                e = big / (2 * s) ** 2 if light == "spot" else minimal_scene["lights"][0]["irradiance"][0]
                assert f.aovs["direct"].max() > 0.05 * e, method


def test_a_far_camera_may_be_near_its_target(minimal_scene):
    """5e9 from the origin (inside COORD_MAX), a camera 3 m from its look_at was refused as 'must
    differ from camera.position' (a tolerance of 1e-9 of its distance from the origin); at 1e-10,
    1 m is fine and 0.1 m is refused, saying by how much it must differ."""
    off = np.array([5e9, 0, 0])
    cam = minimal_scene["camera"]
    for dist, ok in ((3.0, True), (1.0, True), (0.1, False)):
        cam.update(position=(off + [0, 0, dist]).tolist(), look_at=off.tolist())
        if ok:
            c = load_scene(minimal_scene).camera
            np.testing.assert_allclose(c.forward, [0, 0, -1], atol=1e-6)
        else:
            with pytest.raises(SceneError, match=r"camera\.look_at: must differ from camera\.position by more than 0\.5"):
                load_scene(minimal_scene)


def _finite_everywhere(frame):
    for k, a in {"image": frame.image, **frame.aovs}.items():
        assert np.all(np.isfinite(a)), k
    if frame.vsgls is not None:
        for lobe in (frame.vsgls.diffuse, frame.vsgls.specular):
            assert np.all(np.isfinite(lobe.intensity)) and np.all(np.isfinite(lobe.sharpness))


@pytest.mark.parametrize("case", ["light_on_the_surface", "light_in_a_specular_corner", "mirror_under_a_wide_spot"])
def test_valid_extremes_saturate_instead_of_overflowing(case):
    """Found by fuzzing valid scenes (helper 37): a light 1e-20 above a surface (I / d^2 past
    FLT_MAX: direct light was +inf in every method), a light 1e-12 from both walls of a purely
    specular corner (the VPL gather's 0 * inf in a black diffuse channel: NaN), a spot over a
    mirror (peak VSGL intensities lobe flux x 3.5e11: +inf, so the frame raised, up to the old
    INTENSITY_MAX of 1e30). Each at INTENSITY_MAX renders finite with every method; radiance
    past FLT_MAX saturates there."""
    from scenes_util import scene as make
    from vsgl_cl.scene import INTENSITY_MAX

    big = [INTENSITY_MAX] * 3
    floor = {"type": "quad", "origin": [-1, 0, -1], "edge1": [0, 0, 2], "edge2": [2, 0, 0], "material": "m"}
    if case == "light_on_the_surface":   # a black blue channel: 0 * inf would be NaN
        mats = {"m": {"diffuse": [0.5, 0.5, 0], "specular": [0.04, 0.04, 0], "roughness": 0.3}}
        d = make([{"type": "point", "position": [0, 1e-20, 0], "intensity": big}], [floor], mats,
                 camera={"position": [0, 1, 0], "look_at": [0, 0, 0], "up": [0, 0, -1], "fov_y_deg": 1,
                         "resolution": [3, 3]})
    elif case == "light_in_a_specular_corner":
        mats = {"m": {"diffuse": [0, 0, 0], "specular": [1, 1, 1], "roughness": 1.0}}
        wall = {"type": "quad", "origin": [-1, 0, -1], "edge1": [2, 0, 0], "edge2": [0, 1, 0], "material": "m"}
        d = make([{"type": "point", "position": [-1 + 1e-12, 1e-12, -1 + 1e-12], "intensity": big}], [floor, wall],
                 mats, camera={"position": [-0.99999, 1e-5, -0.99997], "look_at": [-1, 0, -1], "fov_y_deg": 120,
                               "resolution": [16, 16]})
    else:
        mats = {"m": {"diffuse": [0, 0, 0], "specular": [1, 1, 1], "roughness": 0.0}}
        d = make([{"type": "spot", "position": [0, 1, 0], "direction": [0, -1, 0], "intensity": big,
                   "cutoff_deg": 89.9}], [floor], mats,
                 camera={"position": [1.6, 0.7, 2.2], "look_at": [0, 0, 0], "fov_y_deg": 60, "resolution": [8, 8]})
    runs = [("direct", {}), ("vpl", {}), ("vpl", {"vpl_footprint": False}), ("vpl_visibility", {}),
            ("reference", {"reference_spp": 2})]
    runs += [("vsgl", {"vsgl_sampling": m, "vsgl_count": n}) for m in ("mip", "fis", "modified_fis", "two") for n in (1, 4)]
    for rsm in (2, 4):
        with vsgl_cl.Renderer(d, rsm_resolution=rsm) as r:
            for method, opts in runs:
                with warnings.catch_warnings():
                    warnings.simplefilter("error", RuntimeWarning)   # no overflow on the host either
                    f = r.render(method, **opts)
                _finite_everywhere(f)
                if case == "light_on_the_surface":   # saturated, not lost: the pixel under the light
                    assert f.aovs["direct"][1, 1, 0] == np.finfo(np.float32).max, method


def test_corner_normals_of_any_magnitude_come_out_unit(minimal_scene, tmp_path):
    """OBJ normals of 1e200, and a transform that scales an axis by 1e-300 (whose inverse
    transpose scales normals by 1e300), give unit normals in the right direction: no overflow
    to a zero normal."""
    tri = "v -0.5 0.2 0\nv 0.5 0.2 0\nv 0 1 0\nvn 0 {y} {z}\nf 1//1 2//1 3//1\n"
    minimal_scene["objects"] += [_mesh(tmp_path, tri.format(y=0, z=1e200), "big.obj"),
                                 _mesh(tmp_path, tri.format(y=0.6, z=0.8), "tilt.obj",
                                       transform={"scale": [1, 1, 1e-300]})]
    s = load_scene(minimal_scene)
    np.testing.assert_allclose(s.normals[-2:].reshape(-1, 3), np.tile([0.0, 0.0, 1.0], (6, 1)), atol=1e-7)


def test_with_resolution_and_animated_check_their_arguments(minimal_scene):
    s = load_scene(minimal_scene)
    for w, h, path in ((0, 16, r"resolution\[0\]"), (16, 9000, r"resolution\[1\]"), (16.5, 16, r"resolution\[0\]"),
                       (True, 16, r"resolution\[0\]")):
        with pytest.raises(SceneError, match=path):
            s.with_resolution(w, h)
    assert s.with_resolution(np.int64(8), 4.0).camera.width == 8
    minimal_scene["animation"] = ANIM
    a = load_scene(minimal_scene)
    for frame in (1.5, True, "1"):
        with pytest.raises(ValueError, match="frame: must be an integer"):
            a.animated(frame)
    np.testing.assert_allclose(a.animated(np.int32(3)).lights[0].position, [1, 2, 0])


def test_bad_ids_are_unique_and_many():
    ids = [b[0] for b in BAD]
    assert len(ids) == len(set(ids))
    assert len(ids) >= 30


def test_minimal_scene_is_valid(minimal_scene):
    s = load_scene(minimal_scene)
    assert isinstance(s, vsgl_cl.Scene)
    assert s.name == "tiny"
    assert s.triangles.shape == (2, 3, 3) and s.triangles.dtype == np.float64   # float64 world space; the tracer goes to float32 locally
    assert s.normals.shape == (2, 3, 3) and s.normals.dtype == np.float32
    assert s.tri_material.tolist() == [0, 0]
    assert (s.camera.width, s.camera.height) == (16, 16)
    assert s.render == {}
    assert s.animation is None


def test_scene_error_is_value_error():
    assert issubclass(SceneError, ValueError)


def test_not_a_path_or_dict():
    with pytest.raises(SceneError, match="scene must be a path or a dict"):
        load_scene(42)


# --------------------------------------------------------------------------- files
def test_file_with_nan_literal(tmp_path, minimal_scene):
    text = json.dumps(minimal_scene).replace('"fov_y_deg": 40', '"fov_y_deg": NaN')
    assert "NaN" in text
    p = tmp_path / "nan.json"
    p.write_text(text)
    with pytest.raises(SceneError) as ei:
        load_scene(p)
    assert str(ei.value).startswith("camera.fov_y_deg: "), str(ei.value)


def test_file_with_infinity_literal(tmp_path, minimal_scene):
    text = json.dumps(minimal_scene).replace('"intensity": [5, 5, 5]', '"intensity": [5, Infinity, 5]')
    assert "Infinity" in text
    p = tmp_path / "inf.json"
    p.write_text(text)
    with pytest.raises(SceneError) as ei:
        load_scene(str(p))
    assert str(ei.value).startswith("lights[0].intensity[1]: "), str(ei.value)


def test_invalid_json_text(tmp_path):
    p = tmp_path / "broken.json"
    p.write_text('{"format": 1,\n "camera": {,}\n}')
    with pytest.raises(SceneError) as ei:
        load_scene(p)
    msg = str(ei.value)
    assert "invalid JSON" in msg and "line 2" in msg and "broken.json" in msg, msg


def test_non_utf8_file(tmp_path):
    p = tmp_path / "latin.json"
    p.write_bytes(b'{"name": "caf\xe9"}')
    with pytest.raises(SceneError, match="invalid JSON"):
        load_scene(p)


def test_deeply_nested_json_file(tmp_path):
    p = tmp_path / "deep.json"
    p.write_text('{"format": 1, "camera": ' + "[" * 100000 + "]" * 100000 + "}")
    with pytest.raises(SceneError, match="nested too deeply"):
        load_scene(p)


def test_huge_integer_literal_in_file(tmp_path):
    p = tmp_path / "digits.json"
    p.write_text('{"format": ' + "9" * 5000 + "}")
    with pytest.raises(SceneError, match="invalid JSON"):
        load_scene(p)


def test_missing_scene_file(tmp_path):
    with pytest.raises(SceneError, match="cannot read scene file .*nope.json"):
        load_scene(tmp_path / "nope.json")


def test_top_level_not_an_object(tmp_path):
    p = tmp_path / "list.json"
    p.write_text("[1, 2, 3]")
    with pytest.raises(SceneError, match=r"list\.json: must be a JSON object, got a list of 3$"):
        load_scene(p)


def test_name_defaults_to_file_stem(tmp_path, minimal_scene):
    del minimal_scene["name"]
    p = tmp_path / "my_room.json"
    p.write_text(json.dumps(minimal_scene))
    s = load_scene(p)
    assert s.name == "my_room"
    assert s.source == str(p)


def test_mesh_path_is_relative_to_scene_file(tmp_path, minimal_scene, monkeypatch):
    sub = tmp_path / "scenes"
    sub.mkdir()
    (sub / "tri.obj").write_text(TRI_OBJ)
    minimal_scene["objects"].append({"type": "mesh", "path": "tri.obj", "material": "white"})
    p = sub / "with_mesh.json"
    p.write_text(json.dumps(minimal_scene))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    s = load_scene(p)
    assert len(s.triangles) == 3
    np.testing.assert_array_equal(s.triangles[2], [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    # and a dict is relative to the working directory, where there is no tri.obj
    with pytest.raises(SceneError) as ei:
        load_scene(minimal_scene)
    assert str(ei.value).startswith("objects[1].path: ")
    # unless the caller names the folder (a dict read from that file and edited)
    np.testing.assert_array_equal(load_scene(minimal_scene, base_dir=sub).triangles, s.triangles)
    with pytest.raises(SceneError, match="^base_dir: only for a dict"):
        load_scene(p, base_dir=sub)


def test_malformed_obj_message_names_file_and_line(tmp_path, minimal_scene):
    minimal_scene["objects"].append(_mesh(tmp_path, "# x\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "bad.obj"))
    with pytest.raises(SceneError) as ei:
        load_scene(minimal_scene)
    msg = str(ei.value)
    assert msg.startswith("objects[1].path: ") and "bad.obj" in msg and "line 5" in msg, msg


# --------------------------------------------------------------------------- defaults
def test_defaults_applied(minimal_scene):
    minimal_scene["materials"]["gloss"] = {"diffuse": [0.1, 0.2, 0.3]}
    s = load_scene(minimal_scene)
    spot = s.lights[0]
    assert spot.kind == "spot"
    assert spot.cutoff_deg == 60
    assert spot.beam_deg == pytest.approx(0.75 * 60, abs=0)
    np.testing.assert_allclose(spot.direction, [0, -1, 0], atol=1e-15)
    white, gloss = s.materials
    assert white.smith == "correlated" and gloss.smith == "correlated"
    assert white.roughness == 1.0
    np.testing.assert_array_equal(gloss.specular, [0, 0, 0])
    np.testing.assert_array_equal(gloss.diffuse, [0.1, 0.2, 0.3])
    # camera.up defaults to +y: right = normalize(cross(forward, +y)), up = cross(right, forward)
    cam = s.camera
    fwd = np.array([0, -1, -3]) / math.sqrt(10)
    np.testing.assert_allclose(cam.forward, fwd, atol=1e-12)
    right = np.cross(fwd, [0, 1, 0])
    right /= np.linalg.norm(right)
    np.testing.assert_allclose(cam.right, right, atol=1e-12)
    np.testing.assert_allclose(cam.right, [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(cam.up, np.cross(right, fwd), atol=1e-12)
    assert cam.up[1] > 0.9


def test_explicit_up_same_as_default(minimal_scene):
    a = load_scene(minimal_scene).camera
    minimal_scene["camera"]["up"] = [0, 5, 0]
    b = load_scene(minimal_scene).camera
    np.testing.assert_allclose(a.up, b.up, atol=1e-15)
    np.testing.assert_allclose(a.right, b.right, atol=1e-15)


def test_explicit_beam_and_direction(minimal_scene):
    L = minimal_scene["lights"][0]
    del L["look_at"]
    L["direction"] = [0, -2, 0]
    L["beam_deg"] = 60  # beam == cutoff is allowed
    s = load_scene(minimal_scene)
    assert s.lights[0].beam_deg == 60
    np.testing.assert_allclose(s.lights[0].direction, [0, -1, 0])


def test_render_block_and_smith(minimal_scene):
    minimal_scene["render"] = {"rsm_resolution": 256, "vsgl_sampling": "two", "fast_math": False}
    minimal_scene["materials"]["white"]["smith"] = "separable"
    s = load_scene(minimal_scene)
    assert s.render == {"rsm_resolution": 256, "vsgl_sampling": "two", "fast_math": False}
    assert s.materials[0].smith == "separable"
    assert s.material_arrays()["separable"].tolist() == [1]


def test_roughness_zero_alpha_floor(minimal_scene):
    minimal_scene["materials"]["white"]["roughness"] = 0
    s = load_scene(minimal_scene)
    assert s.materials[0].alpha == 2.0 ** -31


def test_diffuse_plus_specular_exactly_one_allowed(minimal_scene):
    minimal_scene["materials"]["white"] = {"diffuse": [0.4, 0.4, 0.4], "specular": [0.6, 0.6, 0.6]}
    s = load_scene(minimal_scene)
    np.testing.assert_array_equal(s.materials[0].specular, [0.6, 0.6, 0.6])


def test_integer_valued_float_resolution_accepted(minimal_scene):
    minimal_scene["camera"]["resolution"] = [32.0, 8]
    cam = load_scene(minimal_scene).camera
    assert (cam.width, cam.height) == (32, 8)
    assert isinstance(cam.width, int)


# --------------------------------------------------------------------------- geometry
def _rot_y(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rows(a, decimals=5):
    return sorted(map(tuple, np.round(np.asarray(a, np.float64).reshape(-1, 3), decimals) + 0.0))


def test_quad_corners(minimal_scene):
    s = load_scene(minimal_scene)
    assert _rows(np.unique(s.triangles.reshape(-1, 3), axis=0)) == _rows(
        [[-1, 0, -1], [-1, 0, 1], [1, 0, 1], [1, 0, -1]])
    # flat shading normals: unit, perpendicular to the quad (the y axis, either side)
    np.testing.assert_allclose(np.abs(s.normals[..., 1]), 1, atol=1e-7)


def test_box_rotated_about_its_centre(minimal_scene):
    lo, hi, deg = np.array([1.0, 0.0, 1.0]), np.array([3.0, 2.0, 2.0]), 30.0
    minimal_scene["objects"] = [{"type": "box", "min": lo.tolist(), "max": hi.tolist(),
                                 "rotate_y_deg": deg, "material": "white"}]
    s = load_scene(minimal_scene)
    assert s.triangles.shape == (12, 3, 3)
    centre = (lo + hi) / 2
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    expected = (corners - centre) @ _rot_y(deg).T + centre
    got = np.unique(np.round(s.triangles.reshape(-1, 3).astype(np.float64), 5), axis=0)
    assert _rows(got) == _rows(expected)
    # the rotation is right-handed about +y: +x goes toward -z (a -30 degree turn gives other corners)
    assert _rows(got) != _rows((corners - centre) @ _rot_y(-deg).T + centre)
    # centre unchanged, surface area of the 2 x 2 x 1 box, each triangle half a face
    np.testing.assert_allclose(s.triangles.reshape(-1, 3).mean(axis=0), centre, atol=1e-5)
    t = s.triangles.astype(np.float64)
    area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    assert area.sum() == pytest.approx(2 * (2 * 2 + 2 * 1 + 2 * 1), rel=1e-6)
    assert sorted(np.round(area, 5)) == sorted([1.0] * 8 + [2.0] * 4)
    # flat normals, perpendicular to their triangle
    n = s.normals.astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(n, axis=2), 1, atol=1e-6)
    np.testing.assert_allclose(np.einsum("tk,tck->tc", t[:, 1] - t[:, 0], n), 0, atol=1e-5)


def test_box_without_rotation_is_axis_aligned(minimal_scene):
    minimal_scene["objects"] = [BOX]
    s = load_scene(minimal_scene)
    assert s.triangles.shape == (12, 3, 3)
    np.testing.assert_allclose(s.bounds, [[-0.3, 0, -0.3], [0.3, 0.6, 0.3]], atol=1e-7)
    assert len(np.unique(s.triangles.reshape(-1, 3), axis=0)) == 8


@pytest.mark.parametrize("subdivisions", [0, 1, 2, 3])
def test_sphere_subdivisions(minimal_scene, subdivisions):
    c, r = np.array([0.5, 1.0, -2.0]), 0.75
    minimal_scene["objects"] = [{"type": "sphere", "center": c.tolist(), "radius": r,
                                 "subdivisions": subdivisions, "material": "white"}]
    s = load_scene(minimal_scene)
    assert s.triangles.shape == (20 * 4 ** subdivisions, 3, 3)
    d = s.triangles.astype(np.float64) - c
    np.testing.assert_allclose(np.linalg.norm(d, axis=2), r, rtol=1e-6)
    # smooth normals: the unit radial direction at each corner
    np.testing.assert_allclose(s.normals, d / r, atol=1e-6)
    # no duplicated triangles
    assert len(np.unique(np.round(s.triangles.reshape(len(s.triangles), -1), 5), axis=0)) == len(s.triangles)


def test_sphere_default_subdivisions_is_4(minimal_scene):
    minimal_scene["objects"] = [SPHERE]
    assert load_scene(minimal_scene).triangles.shape == (20 * 4 ** 4, 3, 3)


def test_sphere_area_converges(minimal_scene):
    areas = []
    for sub in (1, 3):
        minimal_scene["objects"] = [{"type": "sphere", "center": [0, 0, 0], "radius": 1.0,
                                     "subdivisions": sub, "material": "white"}]
        t = load_scene(minimal_scene).triangles.astype(np.float64)
        areas.append(0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum())
    assert areas[0] < areas[1] < 4 * math.pi
    assert areas[1] == pytest.approx(4 * math.pi, rel=0.01)


def _only_mesh(minimal_scene, tmp_path, text, **extra):
    minimal_scene["objects"] = [_mesh(tmp_path, text, **extra)]
    return load_scene(minimal_scene)


def test_obj_polygons_fan_triangulated_with_corner_normals(minimal_scene, tmp_path):
    text = """# a quad and a pentagon, with texture coordinates and vertex normals
o thing
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
vt 0 0
vt 1 0
vn 0 0 1
vn 0 0.6 0.8
vn 0 0 3
vn 0.6 0 0.8
s off
f 1/1/1 2/2/2 3/1/3 4/2/4
v 2 0 0
v 3 0 0
v 3.5 1 0
v 2.5 2 0
v 1.5 1 0
f 5//1 6//1 7//1 8//1 9//1
"""
    s = _only_mesh(minimal_scene, tmp_path, text)
    assert s.triangles.shape == (2 + 3, 3, 3)
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                  [2, 0, 0], [3, 0, 0], [3.5, 1, 0], [2.5, 2, 0], [1.5, 1, 0]])
    fan = [(0, 1, 2), (0, 2, 3), (4, 5, 6), (4, 6, 7), (4, 7, 8)]
    np.testing.assert_array_equal(s.triangles, v[np.array(fan)])
    n = np.array([[0, 0, 1], [0, 0.6, 0.8], [0, 0, 1], [0.6, 0, 0.8]])  # vn 0 0 3 normalized
    np.testing.assert_allclose(s.normals[0], n[[0, 1, 2]], atol=1e-7)
    np.testing.assert_allclose(s.normals[1], n[[0, 2, 3]], atol=1e-7)
    np.testing.assert_allclose(s.normals[2:], np.broadcast_to([0, 0, 1], (3, 3, 3)), atol=1e-7)


def test_obj_negative_indices(minimal_scene, tmp_path):
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\nv 0 0 1\nf -4 -2 -1\n"
    s = _only_mesh(minimal_scene, tmp_path, text)
    np.testing.assert_array_equal(s.triangles, [[[0, 0, 0], [1, 0, 0], [0, 1, 0]],
                                                [[0, 0, 0], [0, 1, 0], [0, 0, 1]]])
    # no vertex normals: flat face normals
    np.testing.assert_allclose(np.abs(s.normals[0]), [[0, 0, 1]] * 3, atol=1e-7)
    np.testing.assert_allclose(np.abs(s.normals[1]), [[1, 0, 0]] * 3, atol=1e-7)


def test_obj_transform_points_and_normals(minimal_scene, tmp_path):
    # a triangle in the plane x + y = 1 whose vertex normal (1, 1, 0) is not unit
    text = "v 1 0 0\nv 0 1 0\nv 1 0 1\nvn 1 1 0\nf 1//1 2//1 3//1\n"
    tf = {"scale": [2, 1, 1], "rotate_deg": [0, 0, 90], "translate": [1, 2, 3]}
    s = _only_mesh(minimal_scene, tmp_path, text, transform=tf)
    # p' = Rz(90) (S p) + t, Rz(90): (x, y, z) -> (-y, x, z)
    np.testing.assert_allclose(s.triangles[0], [[1, 4, 3], [0, 2, 3], [1, 4, 4]], atol=1e-6)
    # normals by the inverse transpose R S^-1: (1,1,0) -> (0.5,1,0) -> (-1,0.5,0), normalized;
    # transforming with R S instead would give (-1, 2, 0)/sqrt(5)
    expected = np.array([-1, 0.5, 0]) / math.sqrt(1.25)
    np.testing.assert_allclose(s.normals[0], [expected] * 3, atol=1e-6)
    t = s.triangles[0].astype(np.float64)
    np.testing.assert_allclose(np.dot(t[1] - t[0], expected), 0, atol=1e-6)
    np.testing.assert_allclose(np.dot(t[2] - t[0], expected), 0, atol=1e-6)


def test_obj_transform_rotation_order_x_then_z(minimal_scene, tmp_path):
    # rotate X by 90 then Z by 90: (1,0,0) -X-> (1,0,0) -Z-> (0,1,0); (0,1,0) -X-> (0,0,1) -Z-> (0,0,1)
    text = "v 1 0 0\nv 0 1 0\nv 0 0 0\nf 1 2 3\n"
    s = _only_mesh(minimal_scene, tmp_path, text, transform={"rotate_deg": [90, 0, 90]})
    np.testing.assert_allclose(s.triangles[0], [[0, 1, 0], [0, 0, 1], [0, 0, 0]], atol=1e-6)


def test_obj_uniform_scale_number(minimal_scene, tmp_path):
    s = _only_mesh(minimal_scene, tmp_path, TRI_OBJ, transform={"scale": 2.5})
    np.testing.assert_allclose(s.triangles[0], [[0, 0, 0], [2.5, 0, 0], [0, 2.5, 0]])


def test_degenerate_triangles_dropped_with_warning(minimal_scene, tmp_path):
    # a zero-area quad (edge2 parallel to edge1) and an OBJ with one collapsed triangle
    minimal_scene["objects"].append({"type": "quad", "origin": [0, 1, 0], "edge1": [1, 0, 0],
                                     "edge2": [2, 0, 0], "material": "white"})
    minimal_scene["objects"].append(_mesh(tmp_path, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 2\n"))
    n = len(minimal_scene["objects"])
    with pytest.warns(UserWarning, match=rf"degenerate.*: objects\[{n - 2}\]: 2, objects\[{n - 1}\]: 1$"):
        s = load_scene(minimal_scene)
    assert s.triangles.shape == (3, 3, 3)
    assert s.normals.shape == (3, 3, 3) and s.tri_material.shape == (3,)
    np.testing.assert_array_equal(s.triangles[2], [[0, 0, 0], [1, 0, 0], [0, 1, 0]])


def test_no_warning_without_degenerate_triangles(minimal_scene):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_scene(minimal_scene)


def test_all_degenerate_is_an_error(minimal_scene):
    minimal_scene["objects"] = [{"type": "quad", "origin": [0, 0, 0], "edge1": [1, 0, 0],
                                 "edge2": [0, 0, 0], "material": "white"}]
    with pytest.warns(UserWarning, match="degenerate"):
        with pytest.raises(SceneError) as ei:
            load_scene(minimal_scene)
    assert str(ei.value).startswith("objects: ")


def test_triangle_materials_follow_objects(minimal_scene):
    minimal_scene["materials"]["gloss"] = GLOSS
    minimal_scene["objects"].append(_box(material="gloss"))
    minimal_scene["objects"].append(_sphere(subdivisions=0))
    s = load_scene(minimal_scene)
    assert [m.name for m in s.materials] == ["white", "gloss"]
    assert s.tri_material.dtype == np.int32
    assert s.tri_material.tolist() == [0] * 2 + [1] * 12 + [0] * 20
    arr = s.material_arrays()
    np.testing.assert_allclose(arr["specular"][1], [0.6] * 3)
    assert arr["alpha"][1] == pytest.approx(0.09)


# --------------------------------------------------------------------------- animation
def test_animation_moves_light_along_path(minimal_scene):
    minimal_scene["lights"].append(POINT)
    minimal_scene["animation"] = {"frames": 5, "light": 1, "path": [[0, 2, 0], [2, 2, 0], [2, 2, 2]]}
    s = load_scene(minimal_scene)
    assert s.animation.frames == 5 and s.animation.light == 1
    np.testing.assert_allclose(s.animated(0).lights[1].position, [0, 2, 0])
    np.testing.assert_allclose(s.animated(2).lights[1].position, [2, 2, 0])
    np.testing.assert_allclose(s.animated(3).lights[1].position, [2, 2, 1])
    np.testing.assert_allclose(s.animated(4).lights[1].position, [2, 2, 2])
    np.testing.assert_allclose(s.animated(3).lights[0].position, [0, 2, 0])  # others stay
    with pytest.raises(ValueError, match="frame"):
        s.animated(5)


def test_animation_error_message_for_directional(minimal_scene):
    minimal_scene["lights"] = [DIRECTIONAL, POINT]
    minimal_scene["animation"] = {"frames": 2, "path": [[0, 1, 0]]}   # light defaults to 0
    with pytest.raises(SceneError, match=re.escape("animation.light: ") + ".*directional"):
        load_scene(minimal_scene)


def test_load_scene_takes_a_shipped_scenes_name(tmp_path, monkeypatch):
    """load_scene (so Renderer and render too) reads a shipped scene by its name, as the CLI does;
    an unknown name lists the shipped ones; a file of that name in the folder wins, and a name
    with a folder in it is only ever a path."""
    from vsgl_cl.scene import shipped_scenes

    monkeypatch.chdir(tmp_path)
    path = next(p for p in shipped_scenes() if p.endswith("diffuse_only.json"))
    want = vsgl_cl.load_scene(path)
    for name in ("diffuse_only", "diffuse_only.json"):
        got = vsgl_cl.load_scene(name)
        assert got.name == want.name and np.array_equal(got.triangles, want.triangles)
    with pytest.raises(SceneError, match=r"no shipped scene of that name \(shipped: .*cornell_glossy"):
        vsgl_cl.load_scene("difuse_only")
    (tmp_path / "diffuse_only").write_text("{")
    with pytest.raises(SceneError, match="invalid JSON"):
        vsgl_cl.load_scene("diffuse_only")
    with pytest.raises(SceneError, match="No such file"):
        vsgl_cl.load_scene(os.path.join("nowhere", "diffuse_only.json"))
