"""Scene loading and validation (SCENE_FORMAT.md, format 1).

`load_scene(path_or_dict)` returns an immutable `Scene` whose geometry is flattened into
float64 triangle arrays (the tracer converts them to float32 relative to a local origin). Every invalid field raises
`SceneError` naming its JSON path, e.g. ``lights[0].cutoff_deg: must be in (0, 90)``.
"""
from __future__ import annotations

import glob
import json
import math
import os
import warnings
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

import numpy as np

ALPHA_MIN = 2.0 ** -31  # GGX alpha floor (VSGL_MATH.md §1.9): alpha^4 stays a normal float32.
# The range of every coordinate (geometry, camera, lights, animation path) and of every light's
# intensity or irradiance. Coordinates: Embree found no RSM hits in a room scaled by 1e13-1e14
# (all of them at 1e12; measured), so 1e10 leaves it two decades. Light: a VSGL's peak intensity
# is its lobe's flux times up to lam / (2 pi) = 3.5e11 (a mirror's lobe, sharpness 2^41), in
# float32: a spot of 1e27 W/sr over a mirror gave infinite VSGL intensities (RSM 2-4, mip and fis;
# 1e26 rendered), a directional light's E times the scene's extent^2 rendered finite up to 1e28
# (measured). INTENSITY_MAX (point and spot) and FLUX_MAX (directional, E x extent^2) leave those
# three and two decades, and a point or spot light's flux, at most 4 pi I, stays below FLUX_MAX.
# (They were 1e30 and 1e36, bounded by the float32 sums of diffuse scenes only.) Radiance past
# FLT_MAX, e.g. I / d^2 of a light 1e-8 from a surface, saturates there in every kernel.
COORD_MAX = 1e10
INTENSITY_MAX = 1e24
FLUX_MAX = 1e26
assert 4 * math.pi * INTENSITY_MAX < FLUX_MAX   # _check_flux_range checks directional lights only
RESOLUTION_MAX = 8192   # camera.resolution, each side (and render --resolution, bench accuracy --res)

METHODS = ("direct", "vsgl", "vpl", "vpl_visibility", "reference")
SAMPLING_MODES = ("mip", "fis", "modified_fis", "two")
DIFFUSE_METHODS = ("accurate", "sg_cosine")
GLOSSY_METHODS = ("ndf_filtering", "asg")
# The diffuse VSGL lobe's emission: the vMF fit of the paper (VSGL_MATH.md §2.4) or the same lobe
# clipped at its reflectors' horizon (cl_kernels/sg.h sg_emission_of / sg_emission_at).
DIFFUSE_EMISSIONS = ("vmf", "clamped_cosine")
EFFECTS_MODES = ("auto", "all")
REFERENCE_STRATEGIES = ("mis", "camera", "light")   # vsgl_cl.reference's estimators


class SceneError(ValueError):
    """An invalid scene: the message starts with the JSON path of the offending field."""


class SceneWarning(UserWarning):
    """A scene that loads, changed: degenerate triangles dropped (the message names the objects)."""


# --------------------------------------------------------------------------- checks
def _fail(path: str, what: str):
    raise SceneError(f"{path}: {what}" if path else what)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _num(v, path, lo=None, hi=None, lo_open=False, hi_open=False) -> float:
    if not _is_number(v):
        _fail(path, f"must be a number, got {_describe(v)}")
    try:
        v = float(v)
    except OverflowError:   # a huge JSON integer literal
        _fail(path, "must be finite, got a number too large for a float")
    if not math.isfinite(v):
        _fail(path, f"must be finite, got {v}")
    bad_lo = lo is not None and (v <= lo if lo_open else v < lo)
    bad_hi = hi is not None and (v >= hi if hi_open else v > hi)
    if bad_lo or bad_hi:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        lo_s = "-inf" if lo is None else _fmt(lo)
        hi_s = "inf" if hi is None else _fmt(hi)
        _fail(path, f"must be in {left}{lo_s}, {hi_s}{right}, got {_fmt(v)}")
    return v


def _int(v, path, lo=None, hi=None) -> int:
    if not (isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))):
        if isinstance(v, float) and math.isfinite(v) and v.is_integer():
            v = int(v)
        else:
            _fail(path, f"must be an integer, got {_describe(v)}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        _fail(path, f"must be in [{lo}, {hi}], got {v}")
    return int(v)


def _vec(v, path, n=3, **bounds) -> np.ndarray:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        _fail(path, f"must be a list of {n} numbers, got {_describe(v)}")
    return np.array([_num(x, f"{path}[{i}]", **bounds) for i, x in enumerate(v)], dtype=np.float64)


def _position(v, path) -> np.ndarray:
    return _vec(v, path, lo=-COORD_MAX, hi=COORD_MAX)


def _intensity(v, path) -> np.ndarray:
    return _vec(v, path, lo=0.0, hi=INTENSITY_MAX)


def _str(v, path) -> str:
    if not isinstance(v, str) or not v:
        _fail(path, f"must be a non-empty string, got {_describe(v)}")
    return v


def _enum(v, path, choices) -> str:
    if v not in choices:
        _fail(path, f"must be one of {', '.join(map(repr, choices))}, got {_describe(v)}")
    return v


def _bool(v, path) -> bool:
    if not isinstance(v, (bool, np.bool_)):   # numpy's bools too (a mask's element, a comparison)
        _fail(path, f"must be true or false, got {_describe(v)}")
    return bool(v)


def _dict(v, path, required=(), optional=()) -> Mapping[str, Any]:
    if not isinstance(v, Mapping):
        _fail(path, f"must be an object, got {_describe(v)}")
    allowed = set(required) | set(optional)
    for k in required:
        if k not in v:   # a misspelt required field: name the unknown one too
            extra = [repr(x) for x in v if x not in allowed]
            _fail(_join(path, k), "is required" + (f" (unknown field {', '.join(extra)})" if extra else ""))
    for k in v:
        if k not in allowed:
            _fail(_join(path, k), f"unknown field (expected one of {', '.join(sorted(allowed))})")
    return v


def _join(path, key):
    return f"{path}.{key}" if path else str(key)


def _fmt(x):
    return f"{x:g}" if isinstance(x, float) else str(x)


def _describe(v):
    if isinstance(v, bool):
        return str(v).lower()
    if v is None:
        return "null"
    if isinstance(v, (int, float)):
        return _fmt(v)
    if isinstance(v, str):
        return repr(v) if len(v) < 40 else "a string"
    if isinstance(v, (list, tuple)):
        return f"a list of {len(v)}"
    return {dict: "an object"}.get(type(v), type(v).__name__)


def _unit(v: np.ndarray, path: str) -> np.ndarray:
    n = float(np.linalg.norm(v))
    if not n > 1e-12:
        _fail(path, "must be a non-zero vector")
    return v / n


# --------------------------------------------------------------------------- data
@dataclass(frozen=True)
class Camera:
    """Pinhole camera. Row 0 of the image is the top; columns grow toward `right`."""
    position: np.ndarray   # (3,) float64
    forward: np.ndarray    # (3,) unit
    right: np.ndarray      # (3,) unit, cross(forward, up)
    up: np.ndarray         # (3,) unit, cross(right, forward)
    fov_y_deg: float
    width: int
    height: int


@dataclass(frozen=True)
class Material:
    name: str
    diffuse: np.ndarray    # (3,) rho_d
    specular: np.ndarray   # (3,) k_s
    roughness: float       # perceptual r; GGX alpha = max(r^2, ALPHA_MIN)
    smith: str             # "correlated" | "separable"

    @property
    def alpha(self) -> float:
        return max(self.roughness ** 2, ALPHA_MIN)


@dataclass(frozen=True)
class SpotLight:
    position: np.ndarray   # (3,)
    direction: np.ndarray  # (3,) unit axis
    intensity: np.ndarray  # (3,) W/sr on the axis
    cutoff_deg: float
    beam_deg: float
    kind: str = field(default="spot", init=False)


@dataclass(frozen=True)
class PointLight:
    position: np.ndarray   # (3,)
    intensity: np.ndarray  # (3,) W/sr
    kind: str = field(default="point", init=False)


@dataclass(frozen=True)
class DirectionalLight:
    direction: np.ndarray   # (3,) unit, the way the light travels
    irradiance: np.ndarray  # (3,) W/m^2 on a plane facing the light
    kind: str = field(default="directional", init=False)


@dataclass(frozen=True)
class Animation:
    frames: int
    light: int
    path: np.ndarray       # (P, 3) polyline

    def light_position(self, frame: int) -> np.ndarray:
        """Position on the polyline at `frame` (0..frames-1), uniform in arc length."""
        if self.frames <= 1 or len(self.path) == 1:
            return self.path[0].copy()
        seg = np.linalg.norm(np.diff(self.path, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        s = cum[-1] * frame / (self.frames - 1)
        return np.array([np.interp(s, cum, self.path[:, k]) for k in range(3)])


@dataclass(frozen=True)
class Scene:
    """A validated scene. Geometry is a flat triangle soup (float64) with per-corner normals."""
    name: str
    camera: Camera
    materials: tuple            # of Material; triangles index into it
    lights: tuple               # of SpotLight | PointLight | DirectionalLight
    triangles: np.ndarray       # (T, 3, 3) float64 corners
    normals: np.ndarray         # (T, 3, 3) float32 unit shading normals per corner
    tri_material: np.ndarray    # (T,) int32
    render: Mapping[str, Any]   # validated default options
    animation: Animation | None = None
    source: str | None = None   # the file it came from, if any

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float64 min and max corner of all triangles."""
        t = self.triangles.reshape(-1, 3).astype(np.float64)
        return np.stack([t.min(axis=0), t.max(axis=0)])

    def material_arrays(self) -> dict:
        """Per-material float32 arrays for the device: diffuse, specular (M,3), alpha, smith (M,)."""
        m = self.materials
        return {
            "diffuse": np.array([x.diffuse for x in m], np.float32).reshape(-1, 3),
            "specular": np.array([x.specular for x in m], np.float32).reshape(-1, 3),
            "roughness": np.array([x.roughness for x in m], np.float32),
            "alpha": np.array([x.alpha for x in m], np.float32),
            "separable": np.array([x.smith == "separable" for x in m], np.int32),
        }

    def with_light(self, index: int, light) -> "Scene":
        lights = list(self.lights)
        lights[index] = light
        return replace(self, lights=tuple(lights))

    def with_resolution(self, width: int, height: int) -> "Scene":
        """The scene with its camera's image size changed (render --resolution), each
        1..RESOLUTION_MAX as camera.resolution (SceneError naming resolution[0] or [1])."""
        w, h = _int(width, "resolution[0]", 1, RESOLUTION_MAX), _int(height, "resolution[1]", 1, RESOLUTION_MAX)
        return replace(self, camera=replace(self.camera, width=w, height=h))

    def animated(self, frame: int) -> "Scene":
        """The scene at animation frame `frame` (light `animation.light` moved along the path)."""
        if self.animation is None:
            raise ValueError("frame: this scene has no animation block")
        a = self.animation
        if isinstance(frame, bool) or not isinstance(frame, (int, np.integer)):
            raise ValueError(f"frame: must be an integer, got {_describe(frame)}")
        if not 0 <= frame < a.frames:
            raise ValueError(f"frame: must be in [0, {a.frames - 1}], got {frame}")
        light = self.lights[a.light]
        return self.with_light(a.light, replace(light, position=a.light_position(frame)))


# --------------------------------------------------------------------------- options
def validate_options(opts: Mapping[str, Any], path: str = "render", error=SceneError) -> dict:
    """Check render options (the scene's `render` block or Renderer keyword arguments).

    Returns a plain dict of the checked values. Raises `error` naming ``path.key``."""
    out = {}
    try:
        _dict(opts, path, optional=OPTION_NAMES)
        for k, v in opts.items():
            p = _join(path, k)
            if v is None:
                continue
            if k == "rsm_resolution":
                v = _int(v, p, 2, 4096)
                if v & (v - 1):
                    _fail(p, f"must be a power of two, got {v}")
            elif k in ("vsgl_count", "vpl_count"):
                v = _int(v, p, 1, 1 << 24)
            elif k == "reference_spp":
                v = _int(v, p, 1, 1 << 20)
            elif k == "reference_light_paths":
                v = _int(v, p, 1, 1 << 24)
            elif k == "reference_strategy":
                v = _enum(v, p, REFERENCE_STRATEGIES)
            elif k == "seed":
                v = _int(v, p, 0, 2 ** 32 - 1)
            elif k in ("fast_math", "flush_subnormals", "vpl_footprint"):
                v = _bool(v, p)
            elif k == "method":
                v = _enum(v, p, METHODS)
            elif k == "vsgl_sampling":
                v = _enum(v, p, SAMPLING_MODES)
            elif k == "diffuse_method":
                v = _enum(v, p, DIFFUSE_METHODS)
            elif k == "glossy_method":
                v = _enum(v, p, GLOSSY_METHODS)
            elif k == "diffuse_emission":
                v = _enum(v, p, DIFFUSE_EMISSIONS)
            elif k == "effects":
                v = _enum(v, p, EFFECTS_MODES)
            out[k] = v
    except SceneError as e:
        if error is SceneError:
            raise
        raise error(str(e)) from None
    return out


DEFAULT_OPTIONS = {
    "method": "vsgl",   # the paper's method; "direct" for direct light alone
    "rsm_resolution": 128,
    "vsgl_count": 256,
    "vsgl_sampling": "fis",
    "diffuse_method": "accurate",
    "glossy_method": "ndf_filtering",
    "diffuse_emission": "clamped_cosine",
    "vpl_count": None,   # None: every RSM texel is a VPL; N: an importance-sampled subset
    "vpl_footprint": True,   # VPLs as discs of their texel's footprint (False: raw 1/d^2 sum)
    "reference_spp": 256,
    "reference_strategy": "mis",   # reference.py: camera + lit points + light tracing (or one alone)
    "reference_light_paths": None,   # light paths per sample; None: 2 per valid pixel
    "seed": 0,
    "fast_math": False,
    "flush_subnormals": None,   # -cl-denorms-are-zero (faster on x86, no gradual underflow); None: env
                                # VSGL_FLUSH_SUBNORMALS=1, else off (device.Runtime)
    "effects": "auto",
}
OPTION_NAMES = tuple(DEFAULT_OPTIONS)


# --------------------------------------------------------------------------- geometry
def _quad(origin, e1, e2):
    p0, p1, p2, p3 = origin, origin + e1, origin + e1 + e2, origin + e2
    return np.array([[p0, p1, p2], [p0, p2, p3]])


def _box(lo, hi, rotate_y_deg=0.0):
    c = [np.array([x, y, z]) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    v = np.array(c)  # index = 4*ix + 2*iy + iz
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tris = []
    for a, b, cc, d in faces:
        tris += [[v[a], v[b], v[cc]], [v[a], v[cc], v[d]]]
    tris = np.array(tris)
    if rotate_y_deg:
        center = 0.5 * (lo + hi)
        tris = (tris - center) @ _rot_y(rotate_y_deg).T + center
    return tris


def _rot_x(d):
    c, s = math.cos(math.radians(d)), math.sin(math.radians(d))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(d):
    c, s = math.cos(math.radians(d)), math.sin(math.radians(d))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rot_z(d):
    c, s = math.cos(math.radians(d)), math.sin(math.radians(d))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere: (vertices (V,3), faces (F,3) int), counter-clockwise seen from outside."""
    t = (1 + 5 ** 0.5) / 2
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t),
         (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
         (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
         (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    verts = [np.array(p, float) / np.linalg.norm(p) for p in v]
    faces = f
    for _ in range(subdivisions):
        cache = {}

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                cache[key] = len(verts) - 1
            return cache[key]

        new = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new
    return np.array(verts), np.array(faces, dtype=np.int64)


def _face_normals(tris):
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.maximum(ln, 1e-300), ln[:, 0]


def _unit_rows(normals, fallback):
    """(T, 3, 3) corner normals made unit length, each first divided by its largest component so
    that neither huge nor tiny ones overflow or underflow; a zero or non-finite one takes the
    face's `fallback` (T, 3) normal."""
    m = np.max(np.abs(normals), axis=2, keepdims=True)
    ok = np.isfinite(m) & (m > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = normals / np.where(ok, m, 1.0)
        n /= np.linalg.norm(n, axis=2, keepdims=True)   # 1 <= |n| <= sqrt(3) here
    return np.where(ok, n, fallback[:, None, :])


def load_obj(path: str, jpath: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Wavefront OBJ -> (triangles (T,3,3), corner normals (T,3,3) or None). Polygons are fanned."""
    verts, norms, tris, tri_n = [], [], [], []
    has_normals = True
    try:
        fh = open(path, "r", encoding="utf-8", errors="replace")
    except OSError as e:
        _fail(jpath, f"cannot read OBJ file {path!r}: {e.strerror}")
    except ValueError as e:   # a NUL in the path
        _fail(jpath, f"cannot read OBJ file {path!r}: {e}")
    with fh:
        for lineno, line in enumerate(fh, 1):
            parts = line.split()
            if not parts or parts[0].startswith("#"):
                continue
            tag = parts[0]
            try:
                if tag == "v":
                    verts.append([float(x) for x in parts[1:4]])
                    if len(verts[-1]) != 3 or not all(map(math.isfinite, verts[-1])):
                        raise ValueError("a vertex needs three finite coordinates")
                elif tag == "vn":
                    norms.append([float(x) for x in parts[1:4]])
                    if len(norms[-1]) != 3 or not all(map(math.isfinite, norms[-1])):
                        raise ValueError("a normal needs three finite coordinates")
                elif tag == "f":
                    idx = []
                    for tok in parts[1:]:
                        fields = tok.split("/")
                        vi = _obj_index(fields[0], len(verts))
                        ni = _obj_index(fields[2], len(norms)) if len(fields) > 2 and fields[2] else None
                        idx.append((vi, ni))
                    if len(idx) < 3:
                        raise ValueError("a face needs at least three vertices")
                    for k in range(1, len(idx) - 1):
                        corner = (idx[0], idx[k], idx[k + 1])
                        tris.append([verts[c[0]] for c in corner])
                        if all(c[1] is not None for c in corner):
                            tri_n.append([norms[c[1]] for c in corner])
                        else:
                            has_normals = False
            except (ValueError, IndexError) as e:
                _fail(jpath, f"{os.path.basename(path)} line {lineno}: {e}")
    if not tris:
        _fail(jpath, f"OBJ file {path!r} has no faces")
    tris = np.array(tris, float)
    return tris, (np.array(tri_n, float) if has_normals and tri_n else None)


def _obj_index(tok: str, count: int) -> int:
    i = int(tok)
    i = i - 1 if i > 0 else count + i
    if not 0 <= i < count:
        raise ValueError(f"index {tok} is out of range (have {count})")
    return i


# --------------------------------------------------------------------------- loading
def shipped_scenes() -> list[str]:
    """Paths of the shipped scenes (the package's `vsgl_cl.scenes`: a wheel's copy, or the
    checkout's scenes/ folder). Raises FileNotFoundError when there are none."""
    from .device import package_dir

    d = package_dir("scenes", "cornell_glossy.json")
    found = sorted(glob.glob(os.path.join(d, "*.json"))) if d else []
    if not found:
        raise FileNotFoundError("no shipped scenes found (vsgl_cl.scenes); pass scene files, or reinstall vsgl-cl")
    return found


def scene_path(arg) -> str:
    """A scene file's path, or the name of a shipped scene ('cornell_glossy', with or without
    .json) where no such file exists and the name has no folder in it: its path, so an installed
    package renders them from anywhere. Raises SceneError for a name that is neither."""
    arg = os.fspath(arg)
    if os.path.exists(arg) or os.sep in arg or (os.altsep and os.altsep in arg):
        return arg
    try:
        found = {os.path.splitext(os.path.basename(p))[0]: p for p in shipped_scenes()}
    except FileNotFoundError:
        return arg
    stem = arg[:-5] if arg.endswith(".json") else arg
    if stem in found:
        return found[stem]
    raise SceneError(f"cannot read scene file {arg!r}: no such file, and no shipped scene of that name "
                     f"(shipped: {', '.join(found)})")


def load_scene(src, base_dir=None) -> Scene:
    """Load and validate a scene from a JSON file path, a shipped scene's name (scene_path) or a
    dict (SCENE_FORMAT.md). Mesh paths are relative to the file's folder; for a dict, to
    `base_dir` (default: the current directory), e.g. the folder of the file a caller read and
    edited.

    Raises SceneError naming the JSON path of the first invalid field."""
    if isinstance(src, Scene):
        return src
    base = os.fspath(base_dir) if base_dir is not None else os.getcwd()
    source = None
    if isinstance(src, (str, os.PathLike)):
        if base_dir is not None:
            raise SceneError("base_dir: only for a dict scene (a file's mesh paths are relative to its folder)")
        source = scene_path(src)
        try:
            with open(source, "r", encoding="utf-8") as fh:
                data = json.load(fh)
        except OSError as e:
            raise SceneError(f"cannot read scene file {source!r}: {e.strerror}") from None
        except json.JSONDecodeError as e:
            raise SceneError(f"{source}: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
        except ValueError as e:   # not UTF-8, or an integer literal past Python's digit limit
            raise SceneError(f"{source}: invalid JSON: {e}") from None
        except RecursionError:
            raise SceneError(f"{source}: invalid JSON: nested too deeply") from None
        base = os.path.dirname(os.path.abspath(source))
    elif isinstance(src, Mapping):
        data = src
    else:
        raise SceneError(f"scene must be a path or a dict, got {type(src).__name__}")
    return _parse(data, base, source)


def _parse(d, base, source) -> Scene:
    if not isinstance(d, Mapping):
        _fail(f"{source}" if source else "scene", f"must be a JSON object, got {_describe(d)}")
    _dict(d, "", required=("format", "camera", "materials", "lights", "objects"),
          optional=("name", "description", "render", "animation"))
    if d["format"] != 1 or isinstance(d["format"], bool):
        _fail("format", f"must be 1, got {_describe(d['format'])}")
    name = _str(d["name"], "name") if "name" in d else (
        os.path.splitext(os.path.basename(source))[0] if source else "scene")
    if "description" in d and not isinstance(d["description"], str):
        _fail("description", "must be a string")
    camera = _camera(d["camera"])
    materials, mat_index = _materials(d["materials"])
    lights = _lights(d["lights"])
    tris, norms, mats = _objects(d["objects"], mat_index, base)
    render = validate_options(d.get("render", {}), "render")
    anim = _animation(d["animation"], lights) if "animation" in d else None
    _check_flux_range(lights, tris, anim)
    return Scene(name=name, camera=camera, materials=materials, lights=lights,
                 triangles=tris, normals=norms, tri_material=mats, render=render,
                 animation=anim, source=source)


def _camera(c) -> Camera:
    _dict(c, "camera", required=("position", "look_at", "fov_y_deg", "resolution"), optional=("up",))
    pos = _position(c["position"], "camera.position")
    at = _position(c["look_at"], "camera.look_at")
    up = _vec(c.get("up", [0, 1, 0]), "camera.up")
    fov = _num(c["fov_y_deg"], "camera.fov_y_deg", 0, 180, lo_open=True, hi_open=True)
    res = c["resolution"]
    if not isinstance(res, (list, tuple)) or len(res) != 2:
        _fail("camera.resolution", f"must be [width, height], got {_describe(res)}")
    w = _int(res[0], "camera.resolution[0]", 1, RESOLUTION_MAX)
    h = _int(res[1], "camera.resolution[1]", 1, RESOLUTION_MAX)
    # the view direction comes from at - pos in float64: at 1e-10 |pos| apart it is still good to
    # ~2e-6 rad (it was 1e-9, which refused a camera 3 m from its target 5e9 from the origin)
    near = 1e-10 * max(1.0, float(np.linalg.norm(pos)))
    if np.linalg.norm(at - pos) <= near:
        _fail("camera.look_at", "must differ from camera.position" +
              (f" by more than {near:.3g} (1e-10 of its distance from the origin)" if near > 1e-10 else ""))
    fwd = (at - pos) / np.linalg.norm(at - pos)
    up = _unit(up, "camera.up")
    right = np.cross(fwd, up)
    if np.linalg.norm(right) < 1e-6:
        _fail("camera.up", "must not be parallel to the view direction")
    right /= np.linalg.norm(right)
    return Camera(pos, fwd, right, np.cross(right, fwd), fov, w, h)


def _materials(m):
    if not isinstance(m, Mapping) or not m:
        _fail("materials", "must be a non-empty object of named materials")
    out, index = [], {}
    for name, v in m.items():
        p = f"materials.{name}"
        _dict(v, p, required=("diffuse",), optional=("specular", "roughness", "smith"))
        kd = _vec(v["diffuse"], f"{p}.diffuse", lo=0.0, hi=1.0)
        ks = _vec(v.get("specular", [0, 0, 0]), f"{p}.specular", lo=0.0, hi=1.0)
        for i in range(3):
            if kd[i] + ks[i] > 1.0 + 1e-6:
                _fail(f"{p}.specular[{i}]", f"diffuse + specular must be <= 1, got {kd[i] + ks[i]:g}")
        r = _num(v.get("roughness", 1.0), f"{p}.roughness", 0.0, 1.0)
        smith = _enum(v.get("smith", "correlated"), f"{p}.smith", ("correlated", "separable"))
        index[name] = len(out)
        out.append(Material(name, kd, ks, r, smith))
    return tuple(out), index


def _lights(ls):
    if not isinstance(ls, list) or not ls:
        _fail("lights", "must be a non-empty list")
    out = []
    for i, L in enumerate(ls):
        p = f"lights[{i}]"
        if not isinstance(L, Mapping):
            _fail(p, f"must be an object, got {_describe(L)}")
        kind = _enum(L.get("type"), f"{p}.type", ("spot", "point", "directional"))
        if kind == "spot":
            _dict(L, p, required=("type", "position", "intensity", "cutoff_deg"),
                  optional=("direction", "look_at", "beam_deg"))
            pos = _position(L["position"], f"{p}.position")
            if ("direction" in L) == ("look_at" in L):
                _fail(f"{p}.direction", "give exactly one of direction or look_at")
            if "direction" in L:
                axis = _unit(_vec(L["direction"], f"{p}.direction"), f"{p}.direction")
            else:
                at = _position(L["look_at"], f"{p}.look_at")
                if np.array_equal(at, pos):
                    _fail(f"{p}.look_at", f"must differ from {p}.position")
                axis = _unit(at - pos, f"{p}.look_at")
            inten = _intensity(L["intensity"], f"{p}.intensity")
            cutoff = _num(L["cutoff_deg"], f"{p}.cutoff_deg", 0, 90, lo_open=True, hi_open=True)
            beam = _num(L.get("beam_deg", 0.75 * cutoff), f"{p}.beam_deg", 0, cutoff)
            out.append(SpotLight(pos, axis, inten, cutoff, beam))
        elif kind == "point":
            _dict(L, p, required=("type", "position", "intensity"))
            out.append(PointLight(_position(L["position"], f"{p}.position"),
                                  _intensity(L["intensity"], f"{p}.intensity")))
        else:
            _dict(L, p, required=("type", "direction", "irradiance"))
            axis = _unit(_vec(L["direction"], f"{p}.direction"), f"{p}.direction")
            out.append(DirectionalLight(axis, _intensity(L["irradiance"], f"{p}.irradiance")))
    return tuple(out)


def _objects(objs, mat_index, base):
    if not isinstance(objs, list) or not objs:
        _fail("objects", "must be a non-empty list")
    all_t, all_n, all_m = [], [], []
    dropped = []   # "objects[i]: count" of each object that lost triangles
    for i, o in enumerate(objs):
        p = f"objects[{i}]"
        if not isinstance(o, Mapping):
            _fail(p, f"must be an object, got {_describe(o)}")
        kind = _enum(o.get("type"), f"{p}.type", ("quad", "box", "sphere", "mesh"))
        normals = None
        if kind == "quad":
            _dict(o, p, required=("type", "origin", "edge1", "edge2", "material"))
            tris = _quad(_vec(o["origin"], f"{p}.origin"), _vec(o["edge1"], f"{p}.edge1"),
                         _vec(o["edge2"], f"{p}.edge2"))
        elif kind == "box":
            _dict(o, p, required=("type", "min", "max", "material"), optional=("rotate_y_deg",))
            lo, hi = _vec(o["min"], f"{p}.min"), _vec(o["max"], f"{p}.max")
            for k in range(3):
                if not hi[k] > lo[k]:
                    _fail(f"{p}.max[{k}]", f"must be greater than min[{k}] ({lo[k]:g}), got {hi[k]:g}")
            tris = _box(lo, hi, _num(o.get("rotate_y_deg", 0.0), f"{p}.rotate_y_deg"))
        elif kind == "sphere":
            _dict(o, p, required=("type", "center", "radius", "material"), optional=("subdivisions",))
            c = _vec(o["center"], f"{p}.center")
            r = _num(o["radius"], f"{p}.radius", 0, None, lo_open=True)
            v, f = icosphere(_int(o.get("subdivisions", 4), f"{p}.subdivisions", 0, 7))
            tris = c + r * v[f]
            normals = v[f]
        else:
            _dict(o, p, required=("type", "path", "material"), optional=("transform",))
            rel = _str(o["path"], f"{p}.path")
            tris, normals = load_obj(os.path.join(base, rel), f"{p}.path")
            if "transform" in o:
                tris, normals = _transform(o["transform"], f"{p}.transform", tris, normals)
        m = o["material"]
        if not isinstance(m, str) or m not in mat_index:
            _fail(f"{p}.material", f"unknown material {_describe(m)} (defined: {', '.join(mat_index)})")
        if not np.all(np.abs(tris) <= COORD_MAX):   # also catches inf/NaN from a transform
            _fail(p, f"coordinates must be within +-{COORD_MAX:g} (squared distances in float32)")
        fn, area2 = _face_normals(tris)
        edge = np.max(np.linalg.norm(tris - np.roll(tris, 1, axis=1), axis=2), axis=1)
        keep = area2 > 1e-10 * edge ** 2
        if not keep.all():
            dropped.append(f"{p}: {int((~keep).sum())}")
        if normals is None:
            normals = np.repeat(fn[:, None, :], 3, axis=1)
        else:
            normals = _unit_rows(normals, fn)
        all_t.append(tris[keep])
        all_n.append(normals[keep])
        all_m.append(np.full(int(keep.sum()), mat_index[m], np.int32))
    if dropped:
        warnings.warn(f"dropped degenerate (zero-area) triangles: {', '.join(dropped)}", SceneWarning, stacklevel=4)
    tris = np.concatenate(all_t)
    if len(tris) == 0:
        _fail("objects", "no triangle is left after dropping degenerate ones")
    return (np.ascontiguousarray(tris, np.float64), np.ascontiguousarray(np.concatenate(all_n), np.float32),
            np.concatenate(all_m))


def _transform(t, p, tris, normals):
    _dict(t, p, optional=("scale", "rotate_deg", "translate"))
    s = t.get("scale", 1.0)
    if _is_number(s):
        s = np.full(3, _num(s, f"{p}.scale"))
    else:
        s = _vec(s, f"{p}.scale")
    if np.any(s == 0):
        _fail(f"{p}.scale", "must be non-zero")
    rx, ry, rz = _vec(t.get("rotate_deg", [0, 0, 0]), f"{p}.rotate_deg")
    rot = _rot_z(rz) @ _rot_y(ry) @ _rot_x(rx)  # X first, then Y, then Z
    tr = _vec(t.get("translate", [0, 0, 0]), f"{p}.translate")
    tris = (tris * s) @ rot.T + tr
    if normals is not None:   # the inverse transpose of the linear part, diag(1/s), times min |s|:
        normals = (normals * (np.min(np.abs(s)) / s)) @ rot.T   # the same directions, no overflow
    return tris, normals


def _check_flux_range(lights, tris, anim):
    """SceneError naming the directional light whose flux passes FLUX_MAX: E times the squared
    extent of the scene (geometry, light positions, animation path), which its map covers. A point
    or spot light's flux 4 pi I stays below it by INTENSITY_MAX, so only directional lights are checked."""
    directional = [(i, L) for i, L in enumerate(lights) if L.kind == "directional"]
    if not directional:
        return
    pts = [tris.reshape(-1, 3)] + [L.position[None] for L in lights if L.kind != "directional"]
    if anim is not None:
        pts.append(anim.path)
    p = np.concatenate(pts)
    ext2 = float(np.sum((p.max(axis=0) - p.min(axis=0)) ** 2))
    for i, L in directional:
        flux = float(np.max(L.irradiance)) * ext2
        if flux > FLUX_MAX:
            _fail(f"lights[{i}].irradiance", f"too bright for a scene this large: its flux over the scene "
                  f"(irradiance x squared extent) is {flux:.3g}, more than the {FLUX_MAX:g} float32 sums "
                  "can carry")


def _animation(a, lights):
    _dict(a, "animation", required=("frames", "path"), optional=("light",))
    frames = _int(a["frames"], "animation.frames", 1, 100000)
    light = _int(a.get("light", 0), "animation.light", 0, len(lights) - 1)
    if lights[light].kind == "directional":
        _fail("animation.light", f"lights[{light}] is directional and has no position to move")
    path = a["path"]
    if not isinstance(path, list) or not path:
        _fail("animation.path", "must be a non-empty list of [x, y, z] points")
    pts = np.array([_position(q, f"animation.path[{i}]") for i, q in enumerate(path)])
    return Animation(frames, light, pts)
