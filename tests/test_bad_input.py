"""Bad input at the boundaries: the CLI refuses every malformed scene and option set with exit
code 2 and one `error:` line naming the field, writes nothing, and the API raises ValueError /
SceneError / DeviceError naming the argument."""
import copy
import json

import numpy as np
import pytest
import pyopencl as cl

import vsgl_cl
from vsgl_cl import cli, sgmath
from vsgl_cl.device import DeviceError, Runtime
from conftest import MINIMAL_SCENE
from test_scene_validation import BAD


def _run(argv, capsys):
    rc = cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    return rc, err


@pytest.mark.parametrize("mutate, prefix", [(b[1], b[2]) for b in BAD], ids=[b[0] for b in BAD])
def test_cli_refuses_malformed_scenes(tmp_path, capsys, mutate, prefix):
    d = copy.deepcopy(MINIMAL_SCENE)
    mutate(d, tmp_path)
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(d))
    out = tmp_path / "out.exr"
    rc, err = _run(["render", str(path), "-o", str(out)], capsys)
    assert rc == 2 and len(err) == 1 and err[0].startswith("error: ") and prefix in err[0], err
    assert not out.exists()


BAD_OPTIONS = [
    (["--rsm", "0"], "--rsm"), (["--rsm", "100"], "--rsm"), (["--rsm", "8192"], "--rsm"), (["--vsgls", "0"], "--vsgls"),
    (["--vsgls", "many"], "--vsgls"), (["--method", "radiosity"], "--method"), (["--sampling", "random"], "--sampling"),
    (["--diffuse", "lambert"], "--diffuse"), (["--glossy", "phong"], "--glossy"), (["--spp", "0"], "--spp"),
    (["--seed", "-1"], "--seed"), (["--effects", "some"], "--effects"), (["-o", "out.txt"], "--output"),
    (["--reference-strategy", "bdpt"], "--reference-strategy"),
    (["--device", "99:9"], "device"), (["--bogus"], "bogus"),
]


@pytest.mark.parametrize("args, needle", BAD_OPTIONS, ids=[" ".join(a) for a, _ in BAD_OPTIONS])
def test_cli_refuses_bad_options(tmp_path, capsys, args, needle):
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(MINIMAL_SCENE))
    argv = ["render", str(path)] + (args if "-o" in args else ["-o", str(tmp_path / "o.exr")] + args)
    rc, err = _run(argv, capsys)
    assert rc == 2 and len(err) == 1 and err[0].startswith("error: ") and needle in err[0], err
    assert not (tmp_path / "o.exr").exists()


def test_at_least_thirty_refusals():
    assert len(BAD) + len(BAD_OPTIONS) >= 30


def test_renderer_options_are_validated():
    for opts, name in [({"rsm_resolution": 3}, "rsm_resolution"), ({"vsgl_count": 0}, "vsgl_count"),
                       ({"vsgl_sampling": "x"}, "vsgl_sampling"), ({"fast_math": 1}, "fast_math"),
                       ({"flush_subnormals": "yes"}, "flush_subnormals"),
                       ({"no_such_option": 1}, "no_such_option"), ({"vpl_count": -5}, "vpl_count"),
                       ({"reference_strategy": "bdpt"}, "reference_strategy"),
                       ({"reference_light_paths": 0}, "reference_light_paths")]:
        with pytest.raises(ValueError, match=name):
            vsgl_cl.Renderer(MINIMAL_SCENE, **opts)
    # numpy's bools are bools (they were refused as "got bool"), kept as Python bools
    with vsgl_cl.Renderer(MINIMAL_SCENE, fast_math=np.False_, flush_subnormals=np.bool_(False)) as r:
        assert r.options["fast_math"] is False and r.options["flush_subnormals"] is False
    with vsgl_cl.Renderer(MINIMAL_SCENE) as r:
        with pytest.raises(ValueError, match="method"):
            r.render("magic")
        with pytest.raises(ValueError, match="frame"):
            r.render("direct", frame=0)   # the scene has no animation


def test_sgmath_arguments_are_validated():
    with pytest.raises(ValueError, match="lam"):
        sgmath.sg_integral([-1.0])
    with pytest.raises(ValueError, match="cos_theta"):
        sgmath.sg_clamped_cosine_integral([1.5], [1.0])
    with pytest.raises(ValueError, match="lam"):
        sgmath.sg_clamped_cosine_integral([0.5], [np.nan])
    with pytest.raises(ValueError, match="axis2"):
        sgmath.sg_product([[0, 0, 1.0]], [1.0], [[0, 0, 1.0], [0, 1.0, 0]], [1.0, 2.0])
    with pytest.raises(ValueError, match="method"):
        sgmath.sg_clamped_cosine_integral([0.5], [1.0], method="exact")


def test_out_of_device_memory_is_a_device_error():
    rt = Runtime()
    too_big = int(rt.device.max_mem_alloc_size) + 16
    with pytest.raises(DeviceError, match="lower the resolution"):
        rt.buffer(nbytes=too_big)


def test_allocation_failure_is_a_device_error(monkeypatch):
    rt = Runtime()

    def fail(*a, **k):
        raise cl.MemoryError("clCreateBuffer failed: MEM_OBJECT_ALLOCATION_FAILURE")
    monkeypatch.setattr(cl, "Buffer", fail)
    with pytest.raises(DeviceError, match="lower the resolution"):
        rt.buffer(np.zeros(16, np.float32))
