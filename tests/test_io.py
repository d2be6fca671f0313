"""Output files (vsgl_cl.io, Frame.save): bit-exact EXR layers, atomic writes, PNG preview."""
import os
import stat

import numpy as np
import OpenEXR
import pytest
from PIL import Image

from vsgl_cl import io
from vsgl_cl.frame import Frame

AOVS = ("direct", "indirect", "indirect_diffuse", "indirect_glossy")
H, W = 7, 11   # not square, so a transposed image is caught


def _wild(rng, shape=(H, W, 3)):
    """float32 over the whole range: tiny, huge, subnormal, signed zero, inf, NaN."""
    a = (rng.standard_normal(shape) * 10.0 ** rng.uniform(-37, 37, shape)).astype(np.float32)
    flat = a.reshape(-1)
    flat[:8] = [0.0, -0.0, np.inf, -np.inf, np.nan, 1e-45, np.finfo(np.float32).max,
                -np.finfo(np.float32).tiny]
    return a


def _bits(a):
    return np.ascontiguousarray(a, np.float32).view(np.uint32)


def _layers(rng):
    return {k: _wild(rng) for k in AOVS}


def _channels(path):
    with OpenEXR.File(os.fspath(path), separate_channels=True) as f:
        return {k: v.pixels.copy() for k, v in f.channels().items()}


def _expected_channel_names():
    return {"R", "G", "B"} | {f"{a}.{c}" for a in AOVS for c in "RGB"}


def _listing(folder):
    return sorted(os.listdir(folder))


# --------------------------------------------------------------------------- EXR
def test_exr_round_trip_bit_exact(tmp_path):
    rng = np.random.default_rng(1)
    image, aovs = _wild(rng), _layers(rng)
    p = tmp_path / "out.exr"
    io.write_exr(p, image, aovs)
    back = io.read_exr(p)
    assert set(back) == {"image", *AOVS}
    np.testing.assert_array_equal(_bits(back["image"]), _bits(image))
    for k in AOVS:
        assert back[k].dtype == np.float32 and back[k].shape == (H, W, 3)
        np.testing.assert_array_equal(_bits(back[k]), _bits(aovs[k]), err_msg=k)
    # layers are distinct data, not one array written five times
    assert not np.array_equal(_bits(back["direct"]), _bits(back["indirect"]))


def test_exr_channel_names_and_values(tmp_path):
    rng = np.random.default_rng(2)
    image, aovs = _wild(rng), _layers(rng)
    p = tmp_path / "names.exr"
    io.write_exr(p, image, aovs)
    ch = _channels(p)
    assert set(ch) == _expected_channel_names()
    for i, c in enumerate("RGB"):
        np.testing.assert_array_equal(_bits(ch[c]), _bits(image[..., i]))
        for k in AOVS:
            assert ch[f"{k}.{c}"].shape == (H, W)
            np.testing.assert_array_equal(_bits(ch[f"{k}.{c}"]), _bits(aovs[k][..., i]), err_msg=f"{k}.{c}")


def test_exr_image_only(tmp_path):
    img = np.random.default_rng(3).random((H, W, 3), dtype=np.float32)
    io.write_exr(tmp_path / "a.exr", img)
    assert set(_channels(tmp_path / "a.exr")) == {"R", "G", "B"}
    np.testing.assert_array_equal(io.read_exr(tmp_path / "a.exr")["image"], img)


def test_exr_metadata(tmp_path):
    img = np.zeros((2, 3, 3), np.float32)
    io.write_exr(tmp_path / "m.exr", img, metadata={"vsgl_method": "direct", "vsgl_count": 256})
    with OpenEXR.File(str(tmp_path / "m.exr")) as f:
        hdr = dict(f.header())   # copy: OpenEXR clears the header when the file is closed
    assert hdr["vsgl_method"] == "direct"
    assert hdr["vsgl_count"] == "256"


@pytest.mark.parametrize("view", ["strided", "transposed", "reversed", "float64", "fortran"])
def test_exr_non_contiguous_input(tmp_path, view):
    rng = np.random.default_rng(4)
    base = rng.standard_normal((2 * H, 2 * W, 3)).astype(np.float32)
    a = {
        "strided": lambda: base[::2, 1::2, :],
        "transposed": lambda: np.transpose(base[:W, :H, :], (1, 0, 2)),
        "reversed": lambda: base[:H, :W][::-1, ::-1, ::-1],
        "float64": lambda: base[:H, :W].astype(np.float64) * 1.5,
        "fortran": lambda: np.asfortranarray(base[:H, :W]),
    }[view]()
    assert a.shape == (H, W, 3)
    if view != "float64":
        assert not a.flags.c_contiguous
    aov = a[::-1]          # a non-contiguous AOV too
    io.write_exr(tmp_path / "v.exr", a, {"direct": aov})
    back = io.read_exr(tmp_path / "v.exr")
    np.testing.assert_array_equal(back["image"], np.asarray(a, np.float32))
    np.testing.assert_array_equal(back["direct"], np.asarray(aov, np.float32))


@pytest.mark.parametrize("image, aovs, name", [
    (np.zeros((H, W)), None, "image"),
    (np.zeros((H, W, 4)), None, "image"),
    (np.zeros((H, W, 3, 1)), None, "image"),
    (np.zeros((0, W, 3)), None, "image"),
    (np.zeros((H, W, 3)), {"direct": np.zeros((H, W, 2))}, "aovs['direct']"),
    (np.zeros((H, W, 3)), {"indirect": np.zeros((W, H, 3))}, "aovs['indirect']"),
    (np.zeros((H, W, 3)), {"direct": np.zeros((H, W, 3)), "indirect_glossy": np.zeros(3)}, "aovs['indirect_glossy']"),
], ids=["2d", "4-channels", "4d", "empty", "aov-2-channels", "aov-other-shape", "aov-1d"])
def test_exr_shape_errors_name_the_argument(tmp_path, image, aovs, name):
    p = tmp_path / "bad.exr"
    with pytest.raises(ValueError) as ei:
        io.write_exr(p, image, aovs)
    assert str(ei.value).startswith(name + ": "), str(ei.value)
    assert _listing(tmp_path) == []


def test_exr_write_replaces_earlier_file(tmp_path):
    p = tmp_path / "o.exr"
    io.write_exr(p, np.zeros((2, 2, 3), np.float32))
    io.write_exr(p, np.ones((3, 4, 3), np.float32))
    assert io.read_exr(p)["image"].shape == (3, 4, 3)
    assert _listing(tmp_path) == ["o.exr"]


def test_exr_failed_write_keeps_old_file(tmp_path, monkeypatch):
    p = tmp_path / "keep.exr"
    io.write_exr(p, np.full((2, 2, 3), 7, np.float32))
    before = p.read_bytes()

    class HalfWriter:   # writes a partial file, then fails like a full disk
        def __init__(self, header, channels):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def write(self, path):
            with open(path, "wb") as fh:
                fh.write(before[: len(before) // 2])
            raise RuntimeError("simulated: no space left on device")

    monkeypatch.setattr(OpenEXR, "File", HalfWriter)
    with pytest.raises(OSError, match="no space left"):
        io.write_exr(p, np.zeros((2, 2, 3), np.float32))
    monkeypatch.undo()
    assert p.read_bytes() == before
    assert _listing(tmp_path) == ["keep.exr"]


# --------------------------------------------------------------------------- Frame.save
def _frame(rng):
    aovs = _layers(rng)
    return Frame(image=_wild(rng), aovs=aovs, timings={"total": 1.0}, method="direct",
                 device={"name": "Test Device"})


def test_frame_save_exr_round_trip(tmp_path):
    fr = _frame(np.random.default_rng(5))
    p = tmp_path / "frame.exr"
    fr.save(p)
    assert _listing(tmp_path) == ["frame.exr"]   # no PNG unless asked
    assert set(_channels(p)) == _expected_channel_names()
    back = io.read_exr(p)
    np.testing.assert_array_equal(_bits(back["image"]), _bits(fr.image))
    for k in AOVS:
        np.testing.assert_array_equal(_bits(back[k]), _bits(fr.aovs[k]), err_msg=k)
    with OpenEXR.File(str(p)) as f:
        assert f.header()["vsgl_method"] == "direct"
        assert f.header()["vsgl_device"] == "Test Device"


def test_frame_save_exr_with_png(tmp_path):
    fr = _frame(np.random.default_rng(6))
    fr.save(str(tmp_path / "both.EXR"), png=True)
    assert _listing(tmp_path) == ["both.EXR", "both.png"]
    with Image.open(tmp_path / "both.png") as im:
        assert im.format == "PNG" and im.mode == "RGB" and im.size == (W, H)
        np.testing.assert_array_equal(np.asarray(im), io.tonemap(fr.image))


def test_frame_save_png_only(tmp_path):
    fr = _frame(np.random.default_rng(7))
    fr.save(tmp_path / "only.png")
    assert _listing(tmp_path) == ["only.png"]
    with Image.open(tmp_path / "only.png") as im:
        assert im.format == "PNG" and im.size == (W, H)


@pytest.mark.parametrize("name", ["x.jpg", "x", "x.exr.tmp"])
def test_frame_save_bad_extension(tmp_path, name):
    with pytest.raises(ValueError, match="^output: "):
        _frame(np.random.default_rng(8)).save(tmp_path / name)
    assert _listing(tmp_path) == []


def test_frame_save_missing_folder(tmp_path):
    with pytest.raises(ValueError, match="^output: folder"):
        _frame(np.random.default_rng(9)).save(tmp_path / "nowhere" / "x.exr")
    assert _listing(tmp_path) == []


# --------------------------------------------------------------------------- atomic_path
def test_atomic_path_success(tmp_path):
    p = tmp_path / "a.bin"
    p.write_bytes(b"old")
    with io.atomic_path(p) as tmp:
        assert os.path.dirname(tmp) == str(tmp_path)     # same folder: the rename is atomic
        assert os.path.abspath(tmp) != str(p)
        assert tmp.endswith(".bin")                       # writers that look at the extension still work
        assert p.read_bytes() == b"old"                   # untouched until the body is done
        with open(tmp, "wb") as fh:
            fh.write(b"new")
    assert p.read_bytes() == b"new"
    assert _listing(tmp_path) == ["a.bin"]


def test_atomic_path_body_raises_keeps_old_file(tmp_path):
    p = tmp_path / "a.exr"
    p.write_bytes(b"good")
    with pytest.raises(RuntimeError, match="boom"):
        with io.atomic_path(str(p)) as tmp:
            with open(tmp, "wb") as fh:
                fh.write(b"half")
            raise RuntimeError("boom")
    assert p.read_bytes() == b"good"
    assert _listing(tmp_path) == ["a.exr"]


def test_atomic_path_keyboard_interrupt_leaves_nothing(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with io.atomic_path(tmp_path / "new.exr"):
            raise KeyboardInterrupt
    assert _listing(tmp_path) == []


def test_atomic_path_body_deletes_tmp_is_ok(tmp_path):
    p = tmp_path / "x.exr"
    p.write_bytes(b"good")
    with pytest.raises(ValueError):
        with io.atomic_path(p) as tmp:
            os.unlink(tmp)
            raise ValueError("x")
    assert p.read_bytes() == b"good"


def test_atomic_path_missing_folder(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        with io.atomic_path(tmp_path / "no" / "x.exr"):
            pass
    assert _listing(tmp_path) == []


def test_atomic_path_file_mode_follows_umask(tmp_path):
    old = os.umask(0o027)
    try:
        p = tmp_path / "m.exr"
        with io.atomic_path(p) as tmp:
            open(tmp, "wb").close()
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(p).st_mode) == 0o640   # 0666 & ~umask, like a plain open()


def test_atomic_path_unwritable_target_names_it(tmp_path):
    d = tmp_path / "is_a_dir.exr"
    d.mkdir()
    with pytest.raises(OSError) as ei:
        with io.atomic_path(d) as tmp:
            open(tmp, "wb").close()
    assert ei.value.filename == str(d)   # the output, not the temporary name
    assert d.is_dir()
    assert _listing(tmp_path) == ["is_a_dir.exr"]


# --------------------------------------------------------------------------- PNG / tonemap
def test_png_is_8bit_rgb_of_right_size(tmp_path):
    img = np.random.default_rng(10).random((H, W, 3), dtype=np.float32) * 5
    p = tmp_path / "p.png"
    io.write_png(p, img)
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(p) as im:
        assert im.format == "PNG" and im.mode == "RGB" and im.size == (W, H)
        data = np.asarray(im)
    assert data.dtype == np.uint8 and data.shape == (H, W, 3)
    np.testing.assert_array_equal(data, io.tonemap(img))
    assert _listing(tmp_path) == ["p.png"]


def test_png_shape_error(tmp_path):
    with pytest.raises(ValueError, match=r"^image: "):
        io.write_png(tmp_path / "p.png", np.zeros((H, W, 4)))
    assert _listing(tmp_path) == []


def test_png_preview_orientation(tmp_path):
    img = np.zeros((H, W, 3), np.float32)
    img[0, W - 1] = [1, 0, 0]         # top right: red
    img[H - 1, 0] = [0, 0, 1]         # bottom left: blue
    io.write_png(tmp_path / "o.png", img, white=1.0)
    with Image.open(tmp_path / "o.png") as im:
        assert im.getpixel((W - 1, 0)) == (255, 0, 0)
        assert im.getpixel((0, H - 1)) == (0, 0, 255)
        assert im.getpixel((0, 0)) == (0, 0, 0)


def _srgb8(x):
    s = 12.92 * x if x <= 0.0031308 else 1.055 * x ** (1 / 2.4) - 0.055
    return int(s * 255 + 0.5)


def test_tonemap_zero_to_zero_and_known_values():
    ramp = np.array([0.0, 0.001, 0.25, 0.5, 1.0, 2.0, 1e30], np.float64)
    img = np.repeat(ramp[None, :, None], 3, axis=2)
    out = io.tonemap(img, white=2.0)
    assert out.dtype == np.uint8 and out.shape == img.shape
    expected = [_srgb8(min(v / 2.0, 1.0)) for v in ramp]
    assert out[0, :, 0].tolist() == expected
    assert out[0, 0].tolist() == [0, 0, 0]
    assert out[0, -1].tolist() == [255, 255, 255]


def test_tonemap_monotonic():
    rng = np.random.default_rng(11)
    vals = np.sort(np.concatenate([rng.random(500) * 10, 10.0 ** rng.uniform(-8, 3, 500), [0.0]]))
    img = np.stack([vals, vals * 0.5, vals * 2], axis=-1)[None]
    for white in (None, 1.0, 37.0):
        out = io.tonemap(img, white=white).astype(int)
        assert np.all(np.diff(out, axis=1) >= 0), white
        assert out[0, 0].tolist() == [0, 0, 0]      # the 0 value
        assert out.max() == 255 and len(np.unique(out[0, :, 0])) > 50


def test_tonemap_auto_exposure_and_bad_values():
    # default exposure: the 99.5th percentile of lit luminance maps to 1, whatever the units
    a = io.tonemap(np.full((4, 4, 3), 1e-6))
    b = io.tonemap(np.full((4, 4, 3), 1e6))
    assert a.min() == 255 and b.min() == 255
    assert io.tonemap(np.zeros((3, 3, 3))).max() == 0            # all black: no division by zero
    bad = np.array([[[np.nan, -1.0, np.inf], [-np.inf, 0.5, 1.0]]])
    out = io.tonemap(bad, white=1.0)
    assert out[0, 0].tolist() == [0, 0, 0]                        # NaN, negative, inf -> black
    assert out[0, 1].tolist() == [0, _srgb8(0.5), 255]


def test_tonemap_auto_white_is_the_995th_percentile_of_lit_luminance():
    """Pinned against a hand computation: 1000 lit grey pixels 1..1000 (and black ones, which do
    not count) put white at numpy's 99.5th percentile, 995.005; a coloured pixel's luminance uses
    the Rec. 709 weights (0.2126, 0.7152, 0.0722)."""
    vals = np.concatenate([np.arange(1.0, 1001.0), np.zeros(500)])
    img = np.repeat(vals[:, None], 3, axis=1)[None]
    white = 995.005
    out = io.tonemap(img)[0, :, 0]
    for i in (0, 499, 994, 995, 999):
        assert out[i] == _srgb8(min(vals[i] / white, 1.0)), i
    assert 180 < out[499] < 195   # 500 / 995.005 -> sRGB 0.73: mid-grey, not white
    # a pure red and a pure blue pixel beside grey ones: luminances 0.2126 r and 0.0722 b set white
    for c, k in ((0, 0.2126), (2, 0.0722)):
        px = [0.0, 0.0, 0.0]
        px[c] = 20.0
        got = io.tonemap(np.array([[px] + [[1.0, 1.0, 1.0]] * 3]))
        w = float(np.percentile([20.0 * k, 1.0, 1.0, 1.0], 99.5))
        assert got[0, 1, 0] == _srgb8(min(1.0 / w, 1.0)) and got[0, 0, c] == _srgb8(min(20.0 / w, 1.0)), c


def test_atomic_path_long_name(tmp_path):
    """A file name the file system takes (255 bytes) is written, though the temporary name
    would be 14 bytes longer: its stem is shortened (by whole characters), not the output's."""
    for name in ("a" * 251 + ".exr", "é" * 125 + ".exr"):   # 255 bytes each
        p = tmp_path / name
        io.write_exr(p, np.ones((2, 2, 3), np.float32), preview=tmp_path / "p.png")
        assert io.read_exr(p)["image"].shape == (2, 2, 3)
        assert _listing(tmp_path) == sorted([name, "p.png"])
        p.unlink()


def test_exr_preview_written_together(tmp_path, monkeypatch):
    """write_exr(preview=...): the EXR and its PNG are replaced only once both are written; a
    failing preview leaves both earlier files and no temporary file."""
    p, q = tmp_path / "o.exr", tmp_path / "o.png"
    io.write_exr(p, np.full((2, 2, 3), 7, np.float32), preview=q)
    before = p.read_bytes(), q.read_bytes()

    def fail(tmp, image, white):
        raise OSError(28, "No space left on device", tmp)
    monkeypatch.setattr(io, "_png", fail)
    with pytest.raises(OSError, match="No space"):
        io.write_exr(p, np.zeros((2, 2, 3), np.float32), preview=q)
    assert (p.read_bytes(), q.read_bytes()) == before
    assert _listing(tmp_path) == ["o.exr", "o.png"]
    monkeypatch.undo()
    q.unlink()
    q.mkdir()   # a folder where the preview goes: found before either file is replaced
    with pytest.raises(IsADirectoryError):
        io.write_exr(p, np.zeros((2, 2, 3), np.float32), preview=q)
    assert p.read_bytes() == before[0]
    assert _listing(tmp_path) == ["o.exr", "o.png"]


def test_check_writable_probes_the_folder(tmp_path, monkeypatch):
    """A folder that exists but takes no file (root in /proc, a read-only mount: permission bits do
    not tell) failed only after the render; the probe (io._temporary's file) leaves nothing behind."""
    io.check_writable(str(tmp_path / "x.exr"), "--output")
    assert _listing(tmp_path) == []
    if os.path.isdir("/proc/self"):
        with pytest.raises(ValueError, match="^--output: cannot write in folder '/proc'"):
            io.check_writable("/proc/x.exr", "--output")
    real_open = os.open

    def refuse(path, *a, **k):
        if ".tmp" in str(path):   # io._temporary's names
            raise PermissionError(13, "Read-only file system")
        return real_open(path, *a, **k)
    monkeypatch.setattr(os, "open", refuse)
    with pytest.raises(ValueError, match="^-o: cannot write in folder .*Read-only file system"):
        io.check_writable(str(tmp_path / "x.md"), "-o")


def test_check_writable_refuses_names_the_rename_would_refuse(tmp_path):
    """A file name past NAME_MAX bytes passed (the probe's temporary name is shortened to fit) and
    the render failed at the final rename; a path that names a folder ('out/') passed too."""
    with pytest.raises(ValueError, match=r"--output: file name longer than 255 bytes"):
        io.check_writable(str(tmp_path / ("a" * 252 + ".exr")), "--output")
    io.check_writable(str(tmp_path / ("a" * 251 + ".exr")), "--output")   # 255 bytes: fine
    with pytest.raises(ValueError, match=r"--out: .* names a folder, not a file"):
        io.check_writable(str(tmp_path / "sub") + os.sep, "--out")
    afile = tmp_path / "f"
    afile.write_text("x")
    with pytest.raises(ValueError, match=r"-o: .*/f' is not a folder"):
        io.check_writable(str(afile / "x.md"), "-o")
    assert sorted(os.listdir(tmp_path)) == ["f"]
