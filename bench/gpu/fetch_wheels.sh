#!/usr/bin/env bash
# Here, before a GPU check: the wheels bench/gpu/check.sh installs on the lent NVIDIA machine, which
# reaches no package index. Its image has Python 3.12 with numpy, scipy, pytest, hypothesis,
# matplotlib, Pillow and tqdm; this fetches the rest of vsgl-cl's dependencies (~18 MB) into .whl/
# (git-ignored), which the device call carries: run(command="bash bench/gpu/check.sh", carry=[".whl"]).
set -euo pipefail
cd "$(dirname "$0")/../.."
rm -rf .whl && mkdir .whl
plat=""
for p in manylinux_2_17_x86_64 manylinux2014_x86_64 manylinux_2_24_x86_64 manylinux_2_27_x86_64 \
         manylinux_2_28_x86_64 manylinux_2_31_x86_64 manylinux_2_34_x86_64 manylinux_2_35_x86_64; do
  plat="$plat --platform $p"
done
# pyopencl and what it needs (platformdirs, pytools, siphash24, typing_extensions: the image lists
# the last, carried anyway since pyopencl imports it), Embree, OpenEXR, FLIP
for n in pyopencl pytools platformdirs siphash24 typing_extensions embreex OpenEXR flip-evaluator; do
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
    $plat -d .whl "$n"
done
ls -l .whl
du -sh .whl
