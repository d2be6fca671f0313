"""Output files, written atomically: a temporary file in the same folder, then os.replace, so a
failed or interrupted render never leaves a half-written file over an earlier good one."""
from __future__ import annotations

import contextlib
import errno
import os
import secrets

import numpy as np

AOV_NAMES = ("direct", "indirect", "indirect_diffuse", "indirect_glossy")


def check_writable(path: str, field: str):
    """ValueError naming `field` (the option that gave `path`) unless `path` can be written: its
    folder exists and it is no folder. For checks before long work, so it fails first."""
    d = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(d):
        raise ValueError(f"{field}: folder {d!r} does not exist")
    if os.path.isdir(path):
        raise ValueError(f"{field}: {path!r} is a folder")


@contextlib.contextmanager
def atomic_path(path: str):
    """Yield a temporary path beside `path`; on success rename it over `path`, else delete it."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ValueError(f"output: folder {folder!r} does not exist")
    stem, ext = os.path.splitext(os.path.basename(path))
    # Not tempfile.mkstemp: its 0600 mode would end up on the output. Mode 0666 & ~umask is
    # what a plain open() gives; O_EXCL keeps the name ours.
    for _ in range(100):
        tmp = os.path.join(folder, f".{stem}.{secrets.token_hex(4)}.tmp{ext}")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            break
        except FileExistsError:
            continue
        except OSError as e:
            raise OSError(e.errno, e.strerror, path) from None
    else:
        raise OSError(errno.EEXIST, "cannot create a temporary file", path)
    os.close(fd)
    try:
        yield tmp
        try:
            os.replace(tmp, path)
        except OSError as e:   # name the output, not the temporary file
            raise OSError(e.errno, e.strerror, path) from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _check_image(name, a, shape=None):
    a = np.asarray(a)
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{name}: must be (H, W, 3) with H, W >= 1, got shape {a.shape}")
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name}: must have the image's shape {shape}, got {a.shape}")
    return np.ascontiguousarray(a, np.float32)   # OpenEXR writes non-contiguous arrays wrongly


def write_exr(path: str, image: np.ndarray, aovs: dict | None = None, metadata: dict | None = None):
    """EXR with the image as R, G, B and one layer per AOV (`direct.R`, `direct.G`, ...)."""
    import OpenEXR

    channels = {"RGB": _check_image("image", image)}
    for k, v in (aovs or {}).items():
        channels[k] = _check_image(f"aovs[{k!r}]", v, channels["RGB"].shape)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for k, v in (metadata or {}).items():
        header[k] = str(v)
    with atomic_path(path) as tmp:
        with OpenEXR.File(header, channels) as f:
            try:
                f.write(tmp)
            except RuntimeError as e:   # OpenEXR reports I/O failures (disk full, ...) this way
                raise OSError(errno.EIO, str(e), path) from None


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
    from PIL import Image

    data = tonemap(_check_image("image", image), white)
    with atomic_path(path) as tmp:
        Image.fromarray(data, "RGB").save(tmp, format="PNG")
