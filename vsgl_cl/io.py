"""Output files, written atomically: a temporary file in the same folder, then os.replace, so a
failed or interrupted render never leaves a half-written file over an earlier good one."""
from __future__ import annotations

import contextlib
import errno
import os
import secrets

import numpy as np

AOV_NAMES = ("direct", "indirect", "indirect_diffuse", "indirect_glossy")


def check_writable(path: str, field: str, create_folders: bool = False):
    """ValueError naming `field` (the option that gave `path`) unless `path` can be written: a file
    name (not a folder, at most NAME_MAX bytes) whose folder exists and takes a new file (probed
    with an empty temporary file: permission bits do not tell, e.g. root in /proc or on a
    read-only mount). With `create_folders`, a missing folder is fine where the nearest folder
    above it that exists takes a new one (the writer makes the rest; nothing is left here). For
    checks before long work, so it fails first."""
    name = os.path.basename(path)
    if os.path.isdir(path):
        raise ValueError(f"{field}: {path!r} is a folder")
    if not name:
        raise ValueError(f"{field}: {path!r} names a folder, not a file")
    if len(os.fsencode(name)) > NAME_MAX:   # the temporary name is shortened to fit, the output's is not
        raise ValueError(f"{field}: file name longer than {NAME_MAX} bytes: {name[:40]!r}...")
    d = os.path.dirname(os.path.abspath(path))
    while create_folders and not os.path.lexists(d) and os.path.dirname(d) != d:
        d = os.path.dirname(d)
    if os.path.exists(d) and not os.path.isdir(d):
        raise ValueError(f"{field}: {d!r} is not a folder")
    if not os.path.isdir(d):
        raise ValueError(f"{field}: folder {d!r} does not exist")
    try:   # the empty temporary file an atomic write would start with, removed at once
        os.unlink(_temporary(os.path.join(d, name)))
    except OSError as e:
        raise ValueError(f"{field}: cannot write in folder {d!r}: {e.strerror or e}") from None


NAME_MAX = 255   # bytes in one file name on Linux, macOS and Windows file systems


@contextlib.contextmanager
def atomic_path(path: str):
    """Yield a temporary path beside `path`; on success rename it over `path`, else delete it."""
    with atomic_paths(path) as (tmp,):
        yield tmp


@contextlib.contextmanager
def atomic_paths(*paths: str):
    """atomic_path for several outputs (an EXR and its PNG preview): yield their temporary paths;
    only once all are written is each renamed over its output, so a failure while writing any of
    them leaves every earlier file as it was."""
    tmps = []
    try:
        for p in paths:
            tmps.append(_temporary(os.fspath(p)))
        yield tuple(tmps)
        for tmp, p in zip(tmps, paths):
            try:
                os.replace(tmp, p)
            except OSError as e:   # name the output, not the temporary file
                raise OSError(e.errno, e.strerror, os.fspath(p)) from None
    except BaseException:
        for tmp in tmps:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        raise


def _temporary(path: str) -> str:
    """Create an empty temporary file beside `path` and return its name: hidden, random, and no
    longer than NAME_MAX bytes where `path`'s own name is not (its stem is shortened to fit)."""
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ValueError(f"output: folder {folder!r} does not exist")
    if os.path.isdir(path):   # found before anything is written, not when the rename fails
        raise OSError(errno.EISDIR, "Is a directory", path)
    stem, ext = os.path.splitext(os.path.basename(path))
    room = max(0, NAME_MAX - len(os.fsencode(f"..12345678.tmp{ext}")))
    while len(os.fsencode(stem)) > room:   # whole characters off the end
        stem = stem[:-1]
    # Not tempfile.mkstemp: its 0600 mode would end up on the output. Mode 0666 & ~umask is
    # what a plain open() gives; O_EXCL keeps the name ours.
    for _ in range(100):
        tmp = os.path.join(folder, f".{stem}.{secrets.token_hex(4)}.tmp{ext}")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        except OSError as e:
            raise OSError(e.errno, e.strerror, path) from None
        os.close(fd)
        return tmp
    raise OSError(errno.EEXIST, "cannot create a temporary file", path)


def _check_image(name, a, shape=None):
    a = np.asarray(a)
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{name}: must be (H, W, 3) with H, W >= 1, got shape {a.shape}")
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name}: must have the image's shape {shape}, got {a.shape}")
    return np.ascontiguousarray(a, np.float32)   # OpenEXR writes non-contiguous arrays wrongly


def write_exr(path: str, image: np.ndarray, aovs: dict | None = None, metadata: dict | None = None,
              preview: str | None = None):
    """EXR with the image as R, G, B and one layer per AOV (`direct.R`, `direct.G`, ...).
    `preview`: also a tone-mapped PNG of the image at that path, the two replaced together once
    both are written (atomic_paths)."""
    import OpenEXR

    image = _check_image("image", image)
    channels = {"RGB": image}   # OpenEXR.File turns the values into its Channel objects
    for k, v in (aovs or {}).items():
        channels[k] = _check_image(f"aovs[{k!r}]", v, image.shape)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for k, v in (metadata or {}).items():
        header[k] = str(v)
    with atomic_paths(path, *([preview] if preview is not None else [])) as tmps:
        with OpenEXR.File(header, channels) as f:
            try:
                f.write(tmps[0])
            except RuntimeError as e:   # OpenEXR reports I/O failures (disk full, ...) this way
                raise OSError(errno.EIO, str(e), os.fspath(path)) from None
        if preview is not None:
            _png(tmps[1], image, None)


def read_exr(path: str) -> dict:
    """{layer: (H, W, 3) float32}; the unnamed R, G, B layer is returned as "image"."""
    import OpenEXR

    with OpenEXR.File(os.fspath(path), separate_channels=True) as f:
        ch = {k: v.pixels for k, v in f.channels().items()}
    layers = {}
    for name in ch:
        layer, _, c = name.rpartition(".")
        if c in "RGB" and c:
            layers.setdefault(layer or "image", {})[c] = ch[name]
    return {k: np.stack([v["R"], v["G"], v["B"]], axis=-1).astype(np.float32)
            for k, v in layers.items() if set(v) == {"R", "G", "B"}}


def tonemap(image: np.ndarray, white: float | None = None) -> np.ndarray:
    """Linear HDR -> 8-bit sRGB. Exposure maps luminance `white` to 1 (default: the 99.5th
    percentile of lit pixels), so a preview is neither black nor blown out whatever the units."""
    img = np.nan_to_num(np.asarray(image, np.float64), nan=0.0, posinf=0.0, neginf=0.0).clip(0, None)
    lum = img @ np.array([0.2126, 0.7152, 0.0722])
    if white is None:
        lit = lum[lum > 0]
        white = float(np.percentile(lit, 99.5)) if lit.size else 1.0
    mapped = np.clip(img / (white if white > 0 else 1.0), 0, 1)
    srgb = np.where(mapped <= 0.0031308, 12.92 * mapped, 1.055 * mapped ** (1 / 2.4) - 0.055)
    return (srgb * 255 + 0.5).astype(np.uint8)


def write_png(path: str, image: np.ndarray, white: float | None = None):
    """Tone-mapped 8-bit PNG preview of a linear (H, W, 3) image."""
    image = _check_image("image", image)
    with atomic_path(path) as tmp:
        _png(tmp, image, white)


def _png(tmp: str, image: np.ndarray, white: float | None):
    from PIL import Image

    Image.fromarray(tonemap(image, white), "RGB").save(tmp, format="PNG")
