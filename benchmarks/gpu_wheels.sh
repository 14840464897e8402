#!/usr/bin/env bash
# Wheels that the GPU machine's image lacks (it has torch, transformers, peft, numpy, pytest, safetensors,
# pyyaml, tqdm, absl-py, etils, imageio, cloudpickle ... but no gymnasium, mujoco or gguf -- which transformers
# needs to read SmolLM2's GGUF file for benchmarks/gpu_study.sh), for CPython 3.12 on
# x86-64 Linux, into .whl/ (git-ignored). Made here once; benchmarks/gpu_check.sh installs them there.
#   bash benchmarks/gpu_wheels.sh        # then: run(command="bash benchmarks/gpu_check.sh", carry=[".whl"])
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
PLAT=(--platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64
      --platform manylinux2014_x86_64 --platform manylinux1_x86_64)
"$PY" -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp "${PLAT[@]}" -d .whl \
  gymnasium==1.4.0 farama-notifications==0.0.4 mujoco==3.3.0 glfw==2.11.1 PyOpenGL==3.1.10 gguf==0.19.0
ls -la .whl
