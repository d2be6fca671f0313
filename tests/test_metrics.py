"""vsgl_cl.metrics against hand-computed values, properties and argument validation.

Expected numbers are worked out by hand in comments; none comes from the function under test.
"""
import sys
import types

import numpy as np
import pytest

from vsgl_cl import metrics
from vsgl_cl.metrics import energy, flicker_index, flip, relmse, rmse_rel, score, spike_rate


def grey(*values):
    """A 1 x N image whose pixel j has all three channels equal to values[j]."""
    return np.array([[[v, v, v] for v in values]], dtype=np.float64)


def rand_image(seed, shape=(16, 16)):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.2, 1.5, size=shape + (3,))


# --------------------------------------------------------------------------- hand-computed values

# R = [1, 3] (grey), I = [2, 3] (grey): m = mean(R) = (3*1 + 3*3) / 6 = 2.
R_HAND = grey(1.0, 3.0)
I_HAND = grey(2.0, 3.0)


def test_relmse_hand():
    # pixel 0, each channel: ((2 - 1)/2)^2 = 0.25, (R/m)^2 + 0.01 = (1/2)^2 + 0.01 = 0.26
    # pixel 1: I == R, term 0. Mean over 2 pixels x 3 channels = 3 * 0.25/0.26 / 6 = 0.4807692...
    assert relmse(I_HAND, R_HAND) == pytest.approx(3 * 0.25 / 0.26 / 6, rel=1e-12)
    assert relmse(I_HAND, R_HAND) == pytest.approx(0.480769230769, rel=1e-10)


def test_relmse_hand_weights_dark_pixels_more():
    # R = [1, 3], I = [1, 4]: only pixel 1 differs, (1/2)^2 = 0.25 over (3/2)^2 + 0.01 = 2.26,
    # so relmse = 3 * 0.25/2.26 / 6 = 0.0553097..., smaller than the same error on pixel 0 above.
    assert relmse(grey(1.0, 4.0), R_HAND) == pytest.approx(0.25 / 2.26 / 2, rel=1e-12)


def test_relmse_coloured_hand():
    # One pixel, R = (1, 2, 3): m = 2. I = (1, 2, 5): only blue differs, ((5-3)/2)^2 = 1,
    # (3/2)^2 + 0.01 = 2.26; mean over 3 channels = 1/2.26/3 = 0.1474926...
    R = np.array([[[1.0, 2.0, 3.0]]])
    I = np.array([[[1.0, 2.0, 5.0]]])  # noqa: E741
    assert relmse(I, R) == pytest.approx(1 / 2.26 / 3, rel=1e-12)


def test_rmse_rel_hand():
    # squared differences: pixel 0 -> 1 in each channel, pixel 1 -> 0: mean = 3/6 = 0.5
    # sqrt(0.5) / m = 0.70710678 / 2 = 0.35355339
    assert rmse_rel(I_HAND, R_HAND) == pytest.approx(np.sqrt(0.5) / 2, rel=1e-12)
    assert rmse_rel(I_HAND, R_HAND) == pytest.approx(0.353553390593, rel=1e-10)


def test_energy_hand():
    # sum(I) = 3*2 + 3*3 = 15, sum(R) = 3*1 + 3*3 = 12: 15/12 = 1.25
    assert energy(I_HAND, R_HAND) == pytest.approx(1.25, rel=1e-12)


def test_luminance_rec709_weights():
    eye = np.eye(3).reshape(1, 3, 3)  # pixels pure red, pure green, pure blue
    np.testing.assert_allclose(metrics.luminance(eye), [[0.2126, 0.7152, 0.0722]], rtol=0, atol=1e-15)
    # the weights sum to 1: a grey pixel's luminance is its value
    assert metrics.luminance(grey(2.5))[0, 0] == pytest.approx(2.5, rel=1e-12)


def test_spike_rate_hand():
    # R = 1 everywhere (2x2): m = 1, luminance(R) = 1, threshold = 4*1 + 0.05*1 = 4.05.
    R = np.ones((2, 2, 3))
    I = np.zeros((2, 2, 3))  # noqa: E741
    I[0, 0] = (0.0, 5.7, 0.0)  # luminance 0.7152 * 5.7 = 4.07664 > 4.05: a spike
    I[0, 1] = (0.0, 5.6, 0.0)  # luminance 0.7152 * 5.6 = 4.00512 < 4.05: not a spike
    I[1, 0] = (19.0, 0.0, 0.0)  # luminance 0.2126 * 19 = 4.0394 < 4.05: not a spike
    I[1, 1] = (0.0, 0.0, 56.5)  # luminance 0.0722 * 56.5 = 4.0793 > 4.05: a spike
    assert spike_rate(I, R) == 2 / 4


def test_spike_rate_offset_uses_m():
    # R = [0, 2] (grey): m = 1. Pixel 0 has luminance(R) = 0, threshold 0 + 0.05*1 = 0.05.
    R = grey(0.0, 2.0)
    assert spike_rate(grey(0.049, 2.0), R) == 0.0
    assert spike_rate(grey(0.051, 2.0), R) == 0.5
    # pixel 1: threshold 4*2 + 0.05 = 8.05
    assert spike_rate(grey(0.0, 8.04), R) == 0.0
    assert spike_rate(grey(0.0, 8.06), R) == 0.5


def test_spike_rate_is_strict():
    # R = [0, 40] (grey): m = 20, pixel 0 threshold = 4*0 + 0.05*20 = 1.0 exactly (in floats too).
    # I = [1, 40]: luminance(1, 1, 1) = 0.2126 + 0.7152 + 0.0722 = 1.0, equal to the threshold,
    # so not a spike ("greater than"); just above it is.
    R = grey(0.0, 40.0)
    assert spike_rate(grey(1.0, 40.0), R) == 0.0
    assert spike_rate(grey(1.0 + 1e-9, 40.0), R) == 0.5


def test_srgb_encode_hand():
    # linear branch: 12.92 * 0.001 = 0.01292; power branch: 1.055 * 0.5^(1/2.4) - 0.055
    # = 1.055 * 0.7491535 - 0.055 = 0.7353569; endpoints 0 -> 0 and 1 -> 1.055 - 0.055 = 1.
    np.testing.assert_allclose(metrics.srgb_encode([0.0, 0.001, 0.5, 1.0]),
                               [0.0, 0.01292, 0.7353569, 1.0], rtol=0, atol=1e-7)


def test_tonemap_ldr_exposure_hand():
    # exposure 1/(2m) with m = 2 is 0.25: pixel value 2 -> 0.5 linear -> 0.7353569 sRGB,
    # 8 -> 2 -> clipped to 1, -1 -> clipped to 0.
    ldr = metrics.tonemap_ldr(grey(2.0, 8.0, -1.0), 0.25)
    assert ldr.dtype == np.float32 and ldr.shape == (1, 3, 3) and ldr.flags.c_contiguous
    np.testing.assert_allclose(ldr[0, :, 0], [0.7353569, 1.0, 0.0], rtol=0, atol=1e-6)


def test_flip_passes_reference_first_as_ldr_float32(monkeypatch):
    calls = []

    def fake_evaluate(reference, test, dynamic_range, **kwargs):
        calls.append((reference, test, dynamic_range))
        return np.zeros(reference.shape[:2] + (1,), np.float32), 0.125, {}

    monkeypatch.setitem(sys.modules, "flip_evaluator", types.SimpleNamespace(evaluate=fake_evaluate))
    # R = [2, 2] grey: m = 2, exposure 1/4. I = [2, 4]: LDR linear 0.5 and 1.0.
    assert flip(grey(2.0, 4.0), grey(2.0, 2.0)) == 0.125
    (ref, test, dr), = calls
    assert dr == "LDR"
    for a in (ref, test):
        assert a.dtype == np.float32 and a.shape == (1, 2, 3) and a.flags.c_contiguous
        assert a.min() >= 0.0 and a.max() <= 1.0
    np.testing.assert_allclose(ref[0, :, 0], [0.7353569, 0.7353569], atol=1e-6)  # the reference
    np.testing.assert_allclose(test[0, :, 0], [0.7353569, 1.0], atol=1e-6)  # the method


def test_flicker_index_hand():
    # 1x1 grey frames. R = 2, 2, 2: m = 2, R changes 0, 0.
    # I = 2, 3, 3: I changes 1, 0 -> |1 - 0| = 1, |0 - 0| = 0; mean 0.5; / m = 0.25
    R = [grey(2.0), grey(2.0), grey(2.0)]
    I = [grey(2.0), grey(3.0), grey(3.0)]  # noqa: E741
    assert flicker_index(I, R) == pytest.approx(0.25, rel=1e-12)


def test_flicker_index_m_is_mean_over_all_reference_frames():
    # R = 1, 3 (1x1 grey): m over all reference frames = (1 + 3)/2 = 2 (not 1 or 3).
    # I = 1, 1: I change 0, R change 2 -> |0 - 2| = 2; / m = 1.0
    assert flicker_index([grey(1.0), grey(1.0)], [grey(1.0), grey(3.0)]) == pytest.approx(1.0, rel=1e-12)


def test_flicker_index_per_pixel_hand():
    # 1x2 frames, two frames. R: [1, 1] -> [1, 3]: m = (1+1+1+3)/4 = 1.5, R change [0, 2].
    # I: [1, 1] -> [2, 2]: I change [1, 1]. |1-0| = 1, |1-2| = 1: mean 1; / 1.5 = 0.6667
    assert flicker_index([grey(1.0, 1.0), grey(2.0, 2.0)],
                         [grey(1.0, 1.0), grey(1.0, 3.0)]) == pytest.approx(1 / 1.5, rel=1e-12)


# --------------------------------------------------------------------------- properties

def test_identical_images():
    R = rand_image(1)
    assert relmse(R, R) == 0.0
    assert rmse_rel(R, R) == 0.0
    assert energy(R, R) == 1.0
    assert spike_rate(R, R) == 0.0
    assert flip(R, R) == pytest.approx(0.0, abs=1e-6)


def test_identical_sequences_flicker_zero():
    frames = [rand_image(s) for s in range(4)]
    assert flicker_index(frames, frames) == 0.0


def test_flicker_zero_when_method_changes_like_truth():
    # a constant bias (and a static error pattern) is not flicker
    R = [rand_image(s) for s in range(4)]
    bias = 0.3 * rand_image(99)
    assert flicker_index([r + bias for r in R], R) == pytest.approx(0.0, abs=1e-15)
    # but a method that stays still while the truth moves flickers relative to it
    assert flicker_index([R[0]] * 4, R) > 0.1


def test_flicker_accepts_stacked_array():
    R = np.stack([rand_image(s) for s in range(3)])
    I = R * 1.1  # noqa: E741
    assert flicker_index(I, R) == pytest.approx(flicker_index(list(I), list(R)), rel=1e-15)


def test_energy_scales_with_I():
    R = rand_image(2)
    assert energy(2.0 * R, R) == pytest.approx(2.0, rel=1e-12)
    I = rand_image(3)  # noqa: E741
    assert energy(2.0 * I, R) == pytest.approx(2.0 * energy(I, R), rel=1e-12)


def test_relative_metrics_are_scale_invariant():
    # scaling both images by k scales m by k: relmse, rmse_rel, energy, spike_rate, flip unchanged
    R, I = rand_image(4), rand_image(5)
    for f in (relmse, rmse_rel, energy, spike_rate):
        assert f(7.0 * I, 7.0 * R) == pytest.approx(f(I, R), rel=1e-12)
    assert flip(7.0 * I, 7.0 * R) == pytest.approx(flip(I, R), abs=1e-5)


def test_single_spike_pixel_counted_exactly():
    R = rand_image(6)  # 16 x 16 = 256 pixels
    I = R.copy()  # noqa: E741
    I[3, 5] = 100.0
    assert spike_rate(I, R) == 1 / 256
    I[10, 0] = (0.0, 50.0, 0.0)  # noqa: E741
    assert spike_rate(I, R) == 2 / 256


def test_flip_increases_with_noise():
    R = rand_image(7, (32, 32))
    m = R.mean()
    rng = np.random.default_rng(8)
    noise = rng.standard_normal(R.shape)
    scores = [flip(R + s * m * noise, R) for s in (0.0, 0.05, 0.2, 0.6)]
    assert scores[0] == pytest.approx(0.0, abs=1e-6)
    assert all(a < b for a, b in zip(scores, scores[1:])), scores
    assert 0.0 <= scores[-1] <= 1.0


def test_flip_exposure_is_fixed_by_reference_mean():
    # a method twice as bright as the reference is an error (no auto-exposure per image)
    R = rand_image(9)
    assert flip(2.0 * R, R) > 0.05


def test_score_has_every_single_image_metric():
    R, I = rand_image(10), rand_image(11)
    s = score(I, R)
    assert set(s) == {"relmse", "rmse_rel", "energy", "spike_rate", "flip"}
    assert s["relmse"] == relmse(I, R)
    assert s["rmse_rel"] == rmse_rel(I, R)
    assert s["energy"] == energy(I, R)
    assert s["spike_rate"] == spike_rate(I, R)
    assert s["flip"] == flip(I, R)
    assert all(isinstance(v, float) for v in s.values())
    assert "flip" not in score(I, R, include_flip=False)


def test_float32_inputs_computed_in_float64():
    R32, I32 = rand_image(12).astype(np.float32), rand_image(13).astype(np.float32)
    R64, I64 = R32.astype(np.float64), I32.astype(np.float64)
    for f in (relmse, rmse_rel, energy, spike_rate):
        v = f(I32, R32)
        assert isinstance(v, float) and v == f(I64, R64)

# --------------------------------------------------------------------------- validation

SINGLE = [relmse, rmse_rel, energy, spike_rate, flip, score]
GOOD = np.ones((2, 2, 3))


@pytest.mark.parametrize("f", SINGLE, ids=lambda f: f.__name__)
@pytest.mark.parametrize("I, R, name", [
    (np.ones((2, 3, 3)), GOOD, "I"),          # shapes differ
    (np.ones((2, 2, 4)), np.ones((2, 2, 4)), "I"),  # not 3 channels
    (GOOD, np.ones((2, 2, 1)), "R"),
    (np.ones((2, 2)), np.ones((2, 2)), "I"),  # 2-D
    (np.ones((0, 2, 3)), np.ones((0, 2, 3)), "I"),  # no pixels
    (np.where(np.eye(2)[..., None] > 0, np.nan, 1.0) * np.ones(3), GOOD, "I"),  # NaN in I
    (GOOD, np.full((2, 2, 3), np.inf), "R"),  # inf in R
    (GOOD, np.zeros((2, 2, 3)), "R"),  # mean(R) == 0
    (GOOD, -np.ones((2, 2, 3)), "R"),  # mean(R) < 0
    ("abc", GOOD, "I"),  # not numeric
], ids=["shape", "channels", "R-channels", "2d", "empty", "nan", "inf", "zero-mean", "neg-mean", "str"])
def test_single_image_validation(f, I, R, name):  # noqa: E741
    with pytest.raises(ValueError, match=rf"^{name}: "):
        f(I, R)


def test_score_validation_names_argument():
    with pytest.raises(ValueError, match=r"^R: "):
        score(GOOD, np.zeros((2, 2, 3)))


@pytest.mark.parametrize("frames_I, frames_R, name", [
    ([GOOD], [GOOD], "frames_I"),  # one frame
    ([GOOD, GOOD], [GOOD], "frames_R"),  # one reference frame
    ([GOOD, GOOD, GOOD], [GOOD, GOOD], "frames_I"),  # lengths differ
    ([GOOD, np.ones((2, 3, 3))], [GOOD, GOOD], r"frames_I\[1\]"),  # frame shapes differ
    ([np.ones((2, 3, 3))] * 2, [GOOD, GOOD], "frames_I"),  # sequences' shapes differ
    ([GOOD, GOOD * np.nan], [GOOD, GOOD], r"frames_I\[1\]"),  # NaN
    ([GOOD, GOOD], [GOOD, np.ones((2, 2, 2))], r"frames_R\[1\]"),  # 2 channels
    ([GOOD, GOOD], [GOOD * 0, GOOD * 0], "frames_R"),  # mean 0
    (5, [GOOD, GOOD], "frames_I"),  # not a sequence
    ("ab", [GOOD, GOOD], "frames_I"),
], ids=["one", "one-ref", "lengths", "frame-shape", "seq-shape", "nan", "channels", "zero-mean",
        "int", "str"])
def test_flicker_validation(frames_I, frames_R, name):  # noqa: N803
    with pytest.raises(ValueError, match=rf"^{name}"):
        flicker_index(frames_I, frames_R)
