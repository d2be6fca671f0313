"""bench/gpu/check.sh, the one-call GPU check a session runs when a GPU is lent (README, Status),
in its DRY_RUN mode here: the same steps on the default CPU device (bench kernels --quick, a
render, a test file), so the script cannot rot between the rare sessions that have a GPU."""
import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _has_cpu_device() -> bool:
    import pyopencl as cl

    from vsgl_cl.device import is_simulator, platform_devices

    return any(d.type & cl.device_type.CPU and not is_simulator(d) for *_, d in platform_devices())


# The dry run is the CPU stand-in for the GPU run; on the GPU machine itself (no PoCL there) the
# real run is what happens, so there is nothing to stand in for.
@pytest.mark.skipif(not _has_cpu_device(), reason="no CPU OpenCL device: the dry run uses --device cpu")
def test_gpu_check_script_dry_run(tmp_path):
    out = tmp_path / "out"
    env = dict(os.environ, DRY_RUN="1", OUT=str(out), TESTS="tests/test_io.py",
               PATH=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""))
    p = subprocess.run(["bash", os.path.join(ROOT, "bench", "gpu", "check.sh")], env=env, capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    files = sorted(os.listdir(out))
    assert files == ["bench_stderr.txt", "cornell_glossy_gpu.exr", "env.txt", "kernels_compare.md", "kernels_gpu.json",
                     "kernels_gpu.md", "pytest_gpu.txt"], files
    assert len(files) <= 8   # what a device call brings back
    env_txt = (out / "env.txt").read_text()
    assert "dry run" in env_txt and "bench rc=0" in env_txt and "pytest rc=0" in env_txt, env_txt
    res = json.loads((out / "kernels_gpu.json").read_text())
    assert res["quick"] is True and res["preset"]["pixels"] == 48 and set(res["ratios"]) == set(res["ratio_range"])
    assert "## Ratios" in (out / "kernels_gpu.md").read_text()
    assert "compare rc=0" in env_txt and "| `kernels_gpu.json` |" in (out / "kernels_compare.md").read_text()
    assert " passed" in (out / "pytest_gpu.txt").read_text()
