"""Command line (ARCHITECTURE.md, "Command line"): exit 0 on success; exit 2 with exactly one
line `error: ...` on stderr, no traceback and no output file for bad input; a failed render
never replaces an earlier good output."""
import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

import vsgl_cl.renderer
from vsgl_cl import io
from vsgl_cl.cli import main

AOVS = {"direct", "indirect", "indirect_diffuse", "indirect_glossy"}


def _listing(folder):
    return sorted(os.listdir(folder))


def _run_inproc(capsys, args):
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def _assert_one_error_line(err, *needles):
    assert err.endswith("\n"), repr(err)
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, err)
    return lines[0]


def _cli(*args, cwd=None, timeout=120):
    env = dict(os.environ)
    env.pop("PYTHONWARNINGS", None)
    return subprocess.run([sys.executable, "-m", "vsgl_cl.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=timeout)


def _write_scene(folder, d, name="s.json"):
    p = folder / name
    p.write_text(json.dumps(d))
    return p


@pytest.fixture
def out_dir(tmp_path):
    d = tmp_path / "out"
    d.mkdir()
    return d


# --------------------------------------------------------------------------- bad input, in-process
def test_missing_scene_file(capsys, tmp_path, out_dir):
    rc, out, err = _run_inproc(capsys, ["render", tmp_path / "nope.json", "-o", out_dir / "x.exr"])
    assert rc == 2
    _assert_one_error_line(err, "nope.json", "cannot read")
    assert out == ""
    assert _listing(out_dir) == []


def test_invalid_json(capsys, tmp_path, out_dir):
    p = tmp_path / "broken.json"
    p.write_text('{"format": 1, "camera": ')
    rc, out, err = _run_inproc(capsys, ["render", p, "-o", out_dir / "x.exr"])
    assert rc == 2
    _assert_one_error_line(err, "invalid JSON", "broken.json")
    assert _listing(out_dir) == []


@pytest.mark.parametrize("field, value, path", [
    (("lights", 0, "cutoff_deg"), 95, "lights[0].cutoff_deg: "),
    (("camera", "resolution", 1), 0, "camera.resolution[1]: "),
    (("materials", "white", "diffuse", 0), float("nan"), "materials.white.diffuse[0]: "),
    (("render",), {"rsm_resolution": 100}, "render.rsm_resolution: "),
], ids=["cutoff", "resolution", "nan-diffuse", "render-rsm"])
def test_invalid_scene_field_names_json_path(capsys, tmp_path, out_dir, minimal_scene, field, value, path):
    d = minimal_scene
    for k in field[:-1]:
        d = d[k]
    d[field[-1]] = value
    p = _write_scene(tmp_path, minimal_scene)
    rc, out, err = _run_inproc(capsys, ["render", p, "-o", out_dir / "x.exr"])
    assert rc == 2
    line = _assert_one_error_line(err, path)
    assert line.startswith("error: " + path), line
    assert _listing(out_dir) == []


def test_unknown_method(capsys, scene_file, out_dir):
    rc, out, err = _run_inproc(capsys, ["render", scene_file, "--method", "magic", "-o", out_dir / "x.exr"])
    assert rc == 2
    _assert_one_error_line(err, "--method", "magic")
    assert _listing(out_dir) == []


@pytest.mark.parametrize("flag, value", [
    ("--rsm", "0"), ("--rsm", "abc"), ("--rsm", "100"), ("--rsm", "-8"), ("--rsm", "8192"),
    ("--vsgls", "0"), ("--spp", "1.5"), ("--seed", "-1"), ("--seed", "x"), ("--emission", "cosine"),
    ("--resolution", "0"), ("--resolution", "8x"), ("--resolution", "8x8x8"), ("--resolution", "9000x8"),
], ids=["rsm-0", "rsm-abc", "rsm-100", "rsm-negative", "rsm-too-big", "vsgls-0", "spp-fraction",
        "seed-negative", "seed-abc", "emission-unknown", "res-0", "res-8x", "res-3d", "res-too-big"])
def test_bad_option_names_the_flag(capsys, scene_file, out_dir, flag, value):
    rc, out, err = _run_inproc(capsys, ["render", scene_file, flag, value, "-o", out_dir / "x.exr"])
    assert rc == 2
    _assert_one_error_line(err, flag)
    assert _listing(out_dir) == []


def test_rsm_not_power_of_two_says_so(capsys, scene_file, out_dir):
    rc, out, err = _run_inproc(capsys, ["render", scene_file, "--rsm", "100", "-o", out_dir / "x.exr"])
    assert rc == 2
    _assert_one_error_line(err, "--rsm", "power of two", "100")


@pytest.mark.parametrize("name", ["x.jpg", "x.tiff", "x"])
def test_bad_output_extension(capsys, scene_file, out_dir, name):
    rc, out, err = _run_inproc(capsys, ["render", scene_file, "-o", out_dir / name])
    assert rc == 2
    _assert_one_error_line(err, "--output", ".exr")
    assert _listing(out_dir) == []


def test_output_folder_missing(capsys, scene_file, out_dir):
    rc, out, err = _run_inproc(capsys, ["render", scene_file, "-o", out_dir / "sub" / "x.exr"])
    assert rc == 2
    _assert_one_error_line(err, "--output", "does not exist")
    assert _listing(out_dir) == []


def test_output_path_is_a_directory(capsys, scene_file, out_dir):
    (out_dir / "d.exr").mkdir()
    rc, out, err = _run_inproc(capsys, ["render", scene_file, "-q", "-o", out_dir / "d.exr"])
    assert rc == 2
    _assert_one_error_line(err, "d.exr")
    assert _listing(out_dir) == ["d.exr"] and (out_dir / "d.exr").is_dir()


def test_no_command(capsys):
    rc, out, err = _run_inproc(capsys, [])
    assert rc == 2
    _assert_one_error_line(err)


def test_unknown_command_and_argument(capsys, scene_file):
    rc, _, err = _run_inproc(capsys, ["paint", scene_file])
    assert rc == 2
    _assert_one_error_line(err, "paint")
    rc, _, err = _run_inproc(capsys, ["render", scene_file, "--bogus"])
    assert rc == 2
    _assert_one_error_line(err, "--bogus")


# --------------------------------------------------------------------------- success
def test_render_writes_exr_and_png_and_prints_timings(capsys, scene_file, out_dir):
    exr = out_dir / "r.exr"
    rc, out, err = _run_inproc(capsys, ["render", scene_file, "-o", exr, "--png"])
    assert rc == 0, err
    assert _listing(out_dir) == ["r.exr", "r.png"]
    layers = io.read_exr(exr)
    assert set(layers) == {"image"} | AOVS
    img = layers["image"]
    assert img.shape == (16, 16, 3) and img.dtype == np.float32
    assert np.all(np.isfinite(img)) and img.max() > 0       # the spot lights the quad
    np.testing.assert_array_equal(layers["direct"] + layers["indirect"], img)   # the default method, vsgl
    with Image.open(out_dir / "r.png") as im:
        assert im.format == "PNG" and im.mode == "RGB" and im.size == (16, 16)
        assert np.asarray(im).max() > 0
    assert "timings (ms):" in out and "total" in out
    assert "tiny: vsgl on" in out and "VSGLs: 256 (fis)" in out
    assert f"wrote {exr}" in out
    assert err == ""


def test_render_png_output_only(capsys, scene_file, out_dir):
    rc, out, err = _run_inproc(capsys, ["render", scene_file, "-q", "-o", out_dir / "p.png"])
    assert rc == 0, err
    assert out == "" and err == ""        # -q: nothing but errors
    assert _listing(out_dir) == ["p.png"]
    with Image.open(out_dir / "p.png") as im:
        assert im.size == (16, 16) and im.mode == "RGB"


def test_render_default_output_name(capsys, scene_file, out_dir, monkeypatch):
    monkeypatch.chdir(out_dir)
    rc, out, err = _run_inproc(capsys, ["render", scene_file, "-q"])
    assert rc == 0, err
    assert _listing(out_dir) == ["tiny.exr"]   # the scene's name


def test_render_with_options(capsys, scene_file, out_dir):
    rc, out, err = _run_inproc(capsys, ["render", scene_file, "--method", "direct", "--rsm", "64",
                                        "--vsgls", "16", "--seed", "3", "--effects", "all", "-o",
                                        out_dir / "o.exr"])
    assert rc == 0, err
    assert io.read_exr(out_dir / "o.exr")["image"].shape == (16, 16, 3)


@pytest.mark.parametrize("spec, size", [("8", (8, 8)), ("12x5", (12, 5))])
def test_render_resolution_overrides_the_camera(capsys, scene_file, out_dir, spec, size):
    rc, out, err = _run_inproc(capsys, ["render", scene_file, "--resolution", spec, "-q", "-o", out_dir / "s.exr"])
    assert rc == 0, err
    img = io.read_exr(out_dir / "s.exr")["image"]
    assert img.shape == (size[1], size[0], 3) and img.max() > 0   # (H, W, 3); the scene's own is 16 x 16


def test_devices_lists_one(capsys):
    rc, out, err = _run_inproc(capsys, ["devices"])
    assert rc == 0, err
    rows = [ln for ln in out.splitlines() if re.match(r"^[* ] \d+:\d+ +\S", ln)]
    assert len(rows) >= 1, out
    assert sum(ln.startswith("* ") for ln in rows) == 1, out     # exactly one default device
    assert out.splitlines()[-1].startswith("* = default"), out


def test_devices_names_installed_but_unlisted_implementations(capsys, monkeypatch):
    """An OpenCL implementation the ICD loader lists only when named (Intel's pip runtime,
    Oclgrind) gets a line saying how to list it, unless OCL_ICD_FILENAMES already names it."""
    from vsgl_cl import device

    fake = [("Intel's OpenCL CPU runtime (intel-opencl-rt)", "/opt/x/lib/libintelocl.so", {"LD_LIBRARY_PATH": "/opt/x/lib"})]
    monkeypatch.setattr(device, "optional_icds", lambda: fake)
    monkeypatch.delenv("OCL_ICD_FILENAMES", raising=False)
    rc, out, err = _run_inproc(capsys, ["devices"])
    assert rc == 0, err
    assert ("also installed, not listed: Intel's OpenCL CPU runtime (intel-opencl-rt); to list it: export "
            "OCL_ICD_FILENAMES=/opt/x/lib/libintelocl.so LD_LIBRARY_PATH=/opt/x/lib") in out
    monkeypatch.setenv("OCL_ICD_FILENAMES", "/opt/x/lib/libintelocl.so")   # named (and not found: ignored)
    rc, out, err = _run_inproc(capsys, ["devices"])
    assert rc == 0 and "not listed" not in out


def test_devices_with_stale_pyopencl_ctx_still_lists(capsys, monkeypatch):
    monkeypatch.setenv("PYOPENCL_CTX", "99")
    rc, out, err = _run_inproc(capsys, ["devices"])
    assert rc == 0, err
    rows = [ln for ln in out.splitlines() if re.match(r"^[* ] \d+:\d+ +\S", ln)]
    assert rows and not any(ln.startswith("* ") for ln in rows), out
    assert "no default device" in out and "99" in out


def test_render_unknown_device(capsys, scene_file, out_dir):
    rc, out, err = _run_inproc(capsys, ["render", scene_file, "--device", "99:0", "-o", out_dir / "x.exr"])
    assert rc == 2
    _assert_one_error_line(err, "99:0")
    assert _listing(out_dir) == []


@pytest.mark.parametrize("args", [["--help"], ["render", "--help"], ["devices", "--help"], ["-h"]],
                         ids=["top", "render", "devices", "top-short"])
def test_help(capsys, args):
    with pytest.raises(SystemExit) as ei:
        main(args)
    assert ei.value.code == 0
    out, err = capsys.readouterr()
    assert out.startswith("usage: vsgl-cl")
    assert err == ""
    if args[0] == "render":
        for opt in ("--output", "--method", "--rsm", "--png", "--device"):
            assert opt in out
    elif args[0] != "devices":
        assert "render" in out and "devices" in out


# --------------------------------------------------------------------------- data safety
@pytest.fixture
def good_output(capsys, scene_file, out_dir):
    """out_dir/out.exr from a successful render, and its bytes."""
    p = out_dir / "out.exr"
    rc, _, err = _run_inproc(capsys, ["render", scene_file, "-q", "-o", p, "--png"])
    assert rc == 0, err
    return p, p.read_bytes(), (out_dir / "out.png").read_bytes()


def _unchanged(good):
    p, exr, png = good
    assert p.read_bytes() == exr
    assert p.with_suffix(".png").read_bytes() == png
    assert _listing(p.parent) == ["out.exr", "out.png"]   # and no temporary file is left


def test_invalid_scene_does_not_touch_earlier_output(capsys, tmp_path, minimal_scene, good_output):
    minimal_scene["lights"][0]["beam_deg"] = 80
    bad = _write_scene(tmp_path, minimal_scene, "bad.json")
    rc, _, err = _run_inproc(capsys, ["render", bad, "-o", good_output[0], "--png"])
    assert rc == 2
    _assert_one_error_line(err, "lights[0].beam_deg: ")
    _unchanged(good_output)


def test_failed_render_does_not_touch_earlier_output(capsys, scene_file, good_output, monkeypatch):
    def boom(self, *a, **k):
        raise ValueError("simulated render failure")
    monkeypatch.setattr(vsgl_cl.renderer.Renderer, "render", boom)
    rc, _, err = _run_inproc(capsys, ["render", scene_file, "-o", good_output[0], "--png"])
    assert rc == 2
    _assert_one_error_line(err, "simulated render failure")
    _unchanged(good_output)


def test_failed_write_does_not_touch_earlier_output(capsys, scene_file, good_output, monkeypatch):
    import OpenEXR

    class HalfWriter:   # writes half a file to the temporary name, then fails like a full disk
        def __init__(self, header, channels):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def write(self, path):
            with open(path, "wb") as fh:
                fh.write(b"\x76\x2f\x31\x01" + b"\0" * 100)
            raise RuntimeError("simulated: cannot write, disk full")

    monkeypatch.setattr(OpenEXR, "File", HalfWriter)
    rc, _, err = _run_inproc(capsys, ["render", scene_file, "-o", good_output[0], "--png"])
    monkeypatch.undo()
    assert rc == 2
    _assert_one_error_line(err, "out.exr", "disk full")
    _unchanged(good_output)


def test_interrupted_render_does_not_touch_earlier_output(capsys, scene_file, good_output, monkeypatch):
    def interrupt(self, *a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(vsgl_cl.renderer.Renderer, "render", interrupt)
    rc, _, err = _run_inproc(capsys, ["render", scene_file, "-o", good_output[0]])
    assert rc == 130
    _assert_one_error_line(err, "interrupted")
    _unchanged(good_output)


def test_second_good_render_replaces_output(capsys, tmp_path, minimal_scene, good_output):
    minimal_scene["lights"][0]["intensity"] = [50, 50, 50]
    brighter = _write_scene(tmp_path, minimal_scene, "bright.json")
    rc, _, err = _run_inproc(capsys, ["render", brighter, "-q", "-o", good_output[0]])
    assert rc == 0, err
    assert good_output[0].read_bytes() != good_output[1]
    img = io.read_exr(good_output[0])["image"]
    assert _listing(good_output[0].parent) == ["out.exr", "out.png"]
    assert img.max() > 0


# --------------------------------------------------------------------------- real processes
def test_subprocess_invalid_scene(tmp_path, minimal_scene, out_dir):
    minimal_scene["camera"]["fov_y_deg"] = float("inf")   # json.dumps writes Infinity
    p = _write_scene(tmp_path, minimal_scene)
    assert "Infinity" in p.read_text()
    r = _cli("render", p, "-o", out_dir / "x.exr")
    assert r.returncode == 2, r.stderr
    _assert_one_error_line(r.stderr, "camera.fov_y_deg: ")
    assert r.stdout == ""
    assert _listing(out_dir) == []


def test_subprocess_bad_rsm_and_missing_file(tmp_path, scene_file, out_dir):
    r = _cli("render", scene_file, "--rsm", "100", "-o", out_dir / "x.exr")
    assert r.returncode == 2
    _assert_one_error_line(r.stderr, "--rsm")
    r = _cli("render", tmp_path / "missing.json")
    assert r.returncode == 2
    _assert_one_error_line(r.stderr, "missing.json")
    r = _cli("render", scene_file, "-o", out_dir / "x.bmp")
    assert r.returncode == 2
    _assert_one_error_line(r.stderr, "--output")
    assert _listing(out_dir) == []


def test_subprocess_unwritable_output(scene_file, out_dir):
    (out_dir / "d.exr").mkdir()
    r = _cli("render", scene_file, "-o", out_dir / "d.exr")
    assert r.returncode == 2
    _assert_one_error_line(r.stderr, "d.exr")
    assert _listing(out_dir) == ["d.exr"]


def test_subprocess_success(scene_file, out_dir):
    r = _cli("render", scene_file, "-o", "o.exr", "--png", cwd=out_dir)
    assert r.returncode == 0, r.stderr
    assert "timings (ms):" in r.stdout
    assert _listing(out_dir) == ["o.exr", "o.png"]
    assert io.read_exr(out_dir / "o.exr")["image"].shape == (16, 16, 3)


def test_subprocess_help_and_devices():
    r = _cli("--help")
    assert r.returncode == 0 and r.stdout.startswith("usage: vsgl-cl") and r.stderr == ""
    r = _cli("render", "--help")
    assert r.returncode == 0 and "--output" in r.stdout and r.stderr == ""
    r = _cli("devices")
    assert r.returncode == 0, r.stderr
    # one device line marked default (not necessarily the first: PYOPENCL_CTX may pick another)
    lines = r.stdout.splitlines()
    assert sum(ln.startswith("* ") and ":" in ln[:8] for ln in lines) == 1 and len(lines) >= 2, r.stdout


def test_failed_preview_does_not_touch_earlier_output(capsys, scene_file, good_output, monkeypatch):
    """The PNG preview fails after the EXR is written: neither earlier file is replaced (before,
    the new EXR had already replaced the old one)."""
    def fail(tmp, image, white):
        raise OSError(28, "No space left on device", tmp)
    monkeypatch.setattr(io, "_png", fail)
    rc, _, err = _run_inproc(capsys, ["render", scene_file, "-o", good_output[0], "--png"])
    assert rc == 2
    _assert_one_error_line(err, "No space left")
    _unchanged(good_output)


def test_preview_path_is_a_folder_fails_before_the_render(capsys, scene_file, out_dir, monkeypatch):
    (out_dir / "x.exr").write_bytes(b"OLD")
    (out_dir / "x.png").mkdir()
    monkeypatch.setattr(vsgl_cl.renderer.Renderer, "render", lambda *a, **k: pytest.fail("rendered"))
    rc, _, err = _run_inproc(capsys, ["render", scene_file, "-o", out_dir / "x.exr", "--png"])
    assert rc == 2
    _assert_one_error_line(err, "--png", "is a folder")
    assert (out_dir / "x.exr").read_bytes() == b"OLD"
    assert _listing(out_dir) == ["x.exr", "x.png"]


@pytest.mark.parametrize("name, file", [("../escaped", "_escaped.exr"), ("/tmp/abs", "_tmp_abs.exr"),
                                        ("sub/x y", "sub_x_y.exr"), (".hidden", "hidden.exr"),
                                        ("café.v2", "caf_.v2.exr")])
def test_default_output_stays_in_the_current_folder(capsys, tmp_path, minimal_scene, monkeypatch, name, file):
    """The default output is SCENE_NAME.exr in the current folder whatever the scene's name
    holds: no path separators, no hidden file."""
    work = tmp_path / "work"
    work.mkdir()
    minimal_scene["name"] = name
    p = _write_scene(tmp_path, minimal_scene)
    monkeypatch.chdir(work)
    rc, _, err = _run_inproc(capsys, ["render", p, "-q"])
    assert rc == 0, err
    assert _listing(work) == [file]
    assert _listing(tmp_path) == ["s.json", "work"]


@pytest.mark.parametrize("flag, value, needle", [("--res", "9000", "--res"), ("--spp", "99999999", "--spp")])
def test_bench_accuracy_errors_name_the_flag(capsys, scene_file, out_dir, flag, value, needle):
    rc, _, err = _run_inproc(capsys, ["bench", "accuracy", scene_file, flag, value, "--out", out_dir])
    assert rc == 2
    _assert_one_error_line(err, needle)
    assert _listing(out_dir) == []


def test_boolean_flags_switch_the_scenes_options_both_ways(capsys, tmp_path, minimal_scene, out_dir, monkeypatch):
    """--no-fast-math / --no-flush-subnormals turn off what a scene's render block turns on (the
    flags could only turn them on; '--fast-math=false' was a usage error)."""
    import vsgl_cl.renderer

    seen = []

    class Spy(vsgl_cl.renderer.Renderer):
        def __init__(self, scene, device=None, **opts):
            seen.append(opts)
            super().__init__(scene, device, **opts)
    monkeypatch.setattr(vsgl_cl.renderer, "Renderer", Spy)
    minimal_scene["render"] = {"fast_math": True, "flush_subnormals": True, "rsm_resolution": 16, "vsgl_count": 8}
    p = _write_scene(tmp_path, minimal_scene)
    for flags, want in (([], None), (["--no-fast-math", "--no-flush-subnormals"], False),
                        (["--fast-math", "--flush-subnormals"], True)):
        rc, out, err = _run_inproc(capsys, ["render", p, "-q", "-o", out_dir / "x.exr", *flags])
        assert rc == 0, err
        got = seen[-1]
        assert got.get("fast_math") is want and got.get("flush_subnormals") is want, (flags, got)


def test_warnings_are_one_line_each_and_quiet_with_q(capsys, tmp_path, minimal_scene, out_dir):
    """A scene that loads with a warning (degenerate triangles) prints 'warning: ...' naming the
    object, not a Python warning with its source line; -q prints nothing."""
    minimal_scene["objects"].append({"type": "quad", "origin": [0, 0, 0], "edge1": [1, 0, 0], "edge2": [0, 0, 0],
                                     "material": minimal_scene["objects"][0]["material"]})
    n = len(minimal_scene["objects"]) - 1
    p = _write_scene(tmp_path, minimal_scene)
    rc, out, err = _run_inproc(capsys, ["render", p, "-o", out_dir / "x.exr", "--method", "direct"])
    assert rc == 0 and err == f"warning: dropped degenerate (zero-area) triangles: objects[{n}]: 2\n", err
    rc, out, err = _run_inproc(capsys, ["render", p, "-q", "-o", out_dir / "y.exr", "--method", "direct"])
    assert rc == 0 and out == "" and err == ""


def test_render_prints_the_vsgl_count_mip_sampling_makes(capsys, scene_file, out_dir):
    """--sampling mip takes whole pyramid levels: 100 asked of a 16^2 RSM gives its 8^2 level."""
    rc, out, err = _run_inproc(capsys, ["render", scene_file, "-o", out_dir / "x.exr", "--rsm", "16",
                                        "--vsgls", "100", "--sampling", "mip"])
    assert rc == 0, err
    assert "VSGLs: 64 (mip)" in out


@pytest.mark.parametrize("edit,msg", [
    (lambda d: d["camera"].update(resoluton=d["camera"].pop("resolution")),
     r"camera\.resolution: is required \(unknown field 'resoluton'\)"),
    (lambda d: d["lights"][0].update(look_at=d["lights"][0]["position"]),
     r"lights\[0\]\.look_at: must differ from lights\[0\]\.position"),
    (lambda d: d["lights"][0].update(intensity=[9, 9]), r"lights\[0\]\.intensity: must be a list of 3 numbers, got a list of 2")])
def test_scene_errors_say_what_is_wrong(capsys, tmp_path, minimal_scene, out_dir, edit, msg):
    edit(minimal_scene)
    rc, out, err = _run_inproc(capsys, ["render", _write_scene(tmp_path, minimal_scene), "-o", out_dir / "x.exr"])
    assert rc == 2
    assert re.search(msg, _assert_one_error_line(err)), err


def test_every_render_flag_reaches_the_renderer(capsys, scene_file, out_dir, monkeypatch):
    """Each flag arrives as its option (a dropped one rendered the scene's default silently)."""
    import vsgl_cl.renderer

    seen = {}

    class Spy(vsgl_cl.renderer.Renderer):
        def __init__(self, scene, device=None, **opts):
            seen["opts"] = opts
            super().__init__(scene, device, **opts)

        def render(self, method=None, frame=None, progress=False, **over):
            seen["method"] = method
            return super().render("direct", frame, progress, **over)   # fast: the options are what is tested
    monkeypatch.setattr(vsgl_cl.renderer, "Renderer", Spy)
    flags = ["--method", "reference", "--rsm", "32", "--vsgls", "7", "--sampling", "modified_fis",
             "--diffuse", "sg_cosine", "--glossy", "asg", "--emission", "vmf", "--spp", "3",
             "--reference-strategy", "camera", "--seed", "5", "--no-fast-math", "--flush-subnormals",
             "--effects", "all"]
    rc, out, err = _run_inproc(capsys, ["render", scene_file, "-q", "-o", out_dir / "x.exr", *flags])
    assert rc == 0, err
    assert seen["method"] == "reference"
    assert seen["opts"] == {"rsm_resolution": 32, "vsgl_count": 7, "vsgl_sampling": "modified_fis",
                            "diffuse_method": "sg_cosine", "glossy_method": "asg", "diffuse_emission": "vmf",
                            "reference_spp": 3, "reference_strategy": "camera", "seed": 5, "fast_math": False,
                            "flush_subnormals": True, "effects": "all"}
    # every option flag of render is in `flags` (a new flag gets checked here too)
    ns = vars(vsgl_cl.cli.build_parser().parse_args(["render", "x.json", *flags]))
    unset = [k for k, v in ns.items() if v is None and k not in ("output", "device", "resolution")]
    assert unset == [], unset


def test_shipped_scenes_render_by_name(capsys, tmp_path, out_dir, monkeypatch):
    """'vsgl-cl render diffuse_only' anywhere renders the installed scene; a name that is neither a
    file nor a shipped scene lists the shipped ones; a file of that name in the folder wins."""
    monkeypatch.chdir(tmp_path)
    rc, out, err = _run_inproc(capsys, ["render", "diffuse_only", "--resolution", "8", "--method", "direct",
                                        "-o", out_dir / "a.exr"])
    assert rc == 0 and "diffuse_only: direct on" in out, err
    rc, out, err = _run_inproc(capsys, ["render", "difuse_only", "-o", out_dir / "b.exr"])
    assert rc == 2 and "cornell_glossy" in _assert_one_error_line(err, "difuse_only", "no shipped scene")
    (tmp_path / "diffuse_only").write_text("{")   # a local file of that name is the one read
    rc, out, err = _run_inproc(capsys, ["render", "diffuse_only", "-o", out_dir / "c.exr"])
    assert rc == 2 and "invalid JSON" in _assert_one_error_line(err)
    assert _listing(out_dir) == ["a.exr"]
