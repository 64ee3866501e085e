#!/usr/bin/env bash
# Download onnxruntime-gpu into .wheels/ (git-ignored) for bench/gpu_check.sh on a GPU machine that reaches
# no package index. PYTHON_VERSION is that machine's Python (check with `python3 --version` there). The
# onnxruntime-gpu 1.32.0 wheel is 251 MB; where it cannot be copied there, gpu_check.sh times PyTorch only.
set -euo pipefail
python_version=${PYTHON_VERSION:-3.11}
mkdir -p .wheels
python3 -m pip download --only-binary=:all: --no-deps --python-version "$python_version" \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 -d .wheels onnxruntime-gpu
ls -la .wheels
