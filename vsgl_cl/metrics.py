"""Image-error metrics with fixed definitions (docs: shared/design/EVALUATION.md, "Metrics" and
"Temporal stability"). They are implemented here once; everything that reports accuracy calls
these functions.

Conventions used by every function:

* ``I`` is the method's image and ``R`` the reference image, both (H, W, 3) arrays of linear
  RGB radiance (any real dtype). They are converted to float64 and every sum or mean is taken
  in float64.
* ``m = mean(R)`` over all pixels and channels. Metrics that divide by ``m`` (all of them here)
  require ``m > 0``.
* Invalid arguments raise ``ValueError`` whose message starts with the argument's name
  (``"I: ..."``, ``"R: ..."``, ``"frames_I: ..."``).

Definitions:

* ``relmse``     = mean over pixels and channels of ((I - R)/m)^2 / ((R/m)^2 + 0.01)
* ``rmse_rel``   = sqrt(mean((I - R)^2)) / m
* ``energy``     = sum(I) / sum(R)
* ``spike_rate`` = fraction of pixels where luminance(I) > 4 * luminance(R) + 0.05 * m, with
  luminance(c) = 0.2126 r + 0.7152 g + 0.0722 b (Rec. 709 / sRGB primaries, linear RGB).
* ``flip``       = mean FLIP (``flip_evaluator.evaluate(reference, test, "LDR")``) between the
  LDR tone mappings of R (reference) and I (test), both with the same fixed exposure
  1 / (2 m): ldr(x) = srgb_encode(clip(x / (2 m), 0, 1)), where srgb_encode is the IEC 61966-2-1
  transfer function 12.92 x for x <= 0.0031308 and 1.055 x^(1/2.4) - 0.055 otherwise. The
  images are handed to FLIP as float32 (H, W, 3) arrays in [0, 1].
* ``flicker_index`` = mean over t = 1..F-1 of mean(|(I_t - I_{t-1}) - (R_t - R_{t-1})|) / m,
  where, for a sequence, m is the mean over *all* reference frames, pixels and channels
  (EVALUATION.md says m = mean(R); over a sequence we take R to be all its frames).
"""
import math

import numpy as np

#: Rec. 709 (sRGB primaries) luminance weights for linear RGB.
LUMINANCE_WEIGHTS = (0.2126, 0.7152, 0.0722)

#: The 0.01 in relmse's denominator, and spike_rate's factor and offset (times m).
RELMSE_EPSILON = 0.01
SPIKE_FACTOR = 4.0
SPIKE_OFFSET = 0.05

__all__ = ["LUMINANCE_WEIGHTS", "luminance", "srgb_encode", "tonemap_ldr",
           "relmse", "rmse_rel", "energy", "spike_rate", "flip", "flicker_index", "score"]


# --------------------------------------------------------------------------- validation

def _as_image(x, name):
    """``x`` as a finite float64 (H, W, 3) array with H, W >= 1, else ValueError naming ``name``."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: must be a numeric (H, W, 3) array ({e})") from None
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"{name}: must have shape (H, W, 3), got {a.shape}")
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{name}: must have at least one pixel, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: contains non-finite values (NaN or inf)")
    return a


def _pair(I, R):  # noqa: E741 - names follow EVALUATION.md
    """Validated float64 (I, R, m)."""
    I = _as_image(I, "I")  # noqa: E741
    R = _as_image(R, "R")
    if I.shape != R.shape:
        raise ValueError(f"I: shape {I.shape} differs from R's shape {R.shape}")
    m = float(np.mean(R))
    if not m > 0.0:
        raise ValueError(f"R: mean over all pixels and channels must be > 0, got {m!r}")
    return I, R, m


# --------------------------------------------------------------------------- helpers

def luminance(x):
    """Rec. 709 luminance of linear RGB: (..., 3) -> (...), float64."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim < 1 or a.shape[-1] != 3:
        raise ValueError(f"x: last axis must have 3 channels, got shape {a.shape}")
    wr, wg, wb = LUMINANCE_WEIGHTS
    return wr * a[..., 0] + wg * a[..., 1] + wb * a[..., 2]


def srgb_encode(x):
    """IEC 61966-2-1 sRGB transfer function on linear values in [0, 1] (float64)."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def tonemap_ldr(x, exposure):
    """LDR image for FLIP: srgb_encode(clip(x * exposure, 0, 1)) as contiguous float32."""
    ldr = srgb_encode(np.clip(np.asarray(x, dtype=np.float64) * float(exposure), 0.0, 1.0))
    return np.ascontiguousarray(np.clip(ldr, 0.0, 1.0), dtype=np.float32)


# --------------------------------------------------------------------------- single-image metrics

def relmse(I, R):  # noqa: E741
    """mean over pixels and channels of ((I - R)/m)^2 / ((R/m)^2 + 0.01), m = mean(R)."""
    I, R, m = _pair(I, R)  # noqa: E741
    d = (I - R) / m
    r = R / m
    return float(np.mean(d * d / (r * r + RELMSE_EPSILON)))


def rmse_rel(I, R):  # noqa: E741
    """sqrt(mean((I - R)^2)) / m, m = mean(R)."""
    I, R, m = _pair(I, R)  # noqa: E741
    return float(math.sqrt(np.mean((I - R) ** 2)) / m)


def energy(I, R):  # noqa: E741
    """sum(I) / sum(R)."""
    I, R, _ = _pair(I, R)  # noqa: E741
    return float(np.sum(I) / np.sum(R))


def spike_rate(I, R):  # noqa: E741
    """Fraction of pixels with luminance(I) > 4 luminance(R) + 0.05 m (Rec. 709 luminance)."""
    I, R, m = _pair(I, R)  # noqa: E741
    spikes = luminance(I) > SPIKE_FACTOR * luminance(R) + SPIKE_OFFSET * m
    return float(np.mean(spikes))


def flip(I, R):  # noqa: E741
    """Mean LDR FLIP between tone-mapped R (reference) and I (test), exposure 1/(2m) for both."""
    I, R, m = _pair(I, R)  # noqa: E741
    import flip_evaluator  # lazy: only this metric needs the package

    exposure = 1.0 / (2.0 * m)
    ref = tonemap_ldr(R, exposure)
    test = tonemap_ldr(I, exposure)
    _, mean_error, _ = flip_evaluator.evaluate(ref, test, "LDR", applyMagma=False)
    return float(mean_error)


def score(I, R, include_flip=True):  # noqa: E741
    """All single-image metrics as a dict: relmse, rmse_rel, energy, spike_rate[, flip]."""
    I, R, _ = _pair(I, R)  # noqa: E741 - validate once, with the caller's argument names
    out = {
        "relmse": relmse(I, R),
        "rmse_rel": rmse_rel(I, R),
        "energy": energy(I, R),
        "spike_rate": spike_rate(I, R),
    }
    if include_flip:
        out["flip"] = flip(I, R)
    return out


# --------------------------------------------------------------------------- temporal stability

def _as_frames(frames, name):
    """A sequence of (H, W, 3) frames as a validated float64 (F, H, W, 3) array."""
    if isinstance(frames, (str, bytes)):
        raise ValueError(f"{name}: must be a sequence of (H, W, 3) frames")
    try:
        seq = list(frames)
    except TypeError:
        raise ValueError(f"{name}: must be a sequence of (H, W, 3) frames") from None
    if len(seq) < 2:
        raise ValueError(f"{name}: needs at least 2 frames, got {len(seq)}")
    out = [_as_image(f, f"{name}[{t}]") for t, f in enumerate(seq)]
    for t, f in enumerate(out):
        if f.shape != out[0].shape:
            raise ValueError(f"{name}[{t}]: shape {f.shape} differs from {name}[0]'s {out[0].shape}")
    return np.stack(out)


def flicker_index(frames_I, frames_R):  # noqa: N803
    """mean over t >= 1 of mean(|(I_t - I_{t-1}) - (R_t - R_{t-1})|) / m.

    m is the mean over all reference frames, pixels and channels (must be > 0). Both sequences
    must have the same length (>= 2) and the same frame shape.
    """
    Is = _as_frames(frames_I, "frames_I")
    Rs = _as_frames(frames_R, "frames_R")
    if Is.shape[0] != Rs.shape[0]:
        raise ValueError(f"frames_I: {Is.shape[0]} frames, but frames_R has {Rs.shape[0]}")
    if Is.shape[1:] != Rs.shape[1:]:
        raise ValueError(f"frames_I: frame shape {Is.shape[1:]} differs from frames_R's {Rs.shape[1:]}")
    m = float(np.mean(Rs))
    if not m > 0.0:
        raise ValueError(f"frames_R: mean over all frames, pixels and channels must be > 0, got {m!r}")
    per_frame = np.mean(np.abs(np.diff(Is, axis=0) - np.diff(Rs, axis=0)), axis=(1, 2, 3))
    return float(np.mean(per_frame) / m)
