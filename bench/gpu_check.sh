#!/usr/bin/env bash
# GPU check for a lent machine (one call of the device tool), from the repository root:
#
#   bash bench/gpu_check.sh            # results land in $OUT (or ./gpu_out)
#
# It needs onnxruntime-gpu as wheels in .wheels/ (the machine reaches no registry); fetch them here first
# with `bash bench/fetch_gpu_wheels.sh` and name .wheels in the run's carry. Without them it still times
# the same network in PyTorch on the GPU (the image has CUDA torch), fp32 and fp16, so a lease is never
# wasted. Everything it prints also goes to $OUT/gpu_check.log.
set -uo pipefail
out=${OUT:-gpu_out}
mkdir -p "$out"
exec > >(tee "$out/gpu_check.log") 2>&1
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader
python3 -m pip install --quiet --no-deps -e . || exit 1

if ls .wheels/onnxruntime_gpu-*.whl >/dev/null 2>&1; then
  python3 -m pip uninstall --quiet -y onnxruntime
  python3 -m pip install --quiet --no-index --find-links .wheels onnxruntime-gpu
  python3 -c "import onnxruntime as ort; ort.preload_dlls(); print('providers:', ort.get_available_providers())"
  for provider in cuda tensorrt; do
    PYTHONUNBUFFERED=1 timeout 240 dmn-bench --preset all --provider "$provider" --batch 1 --batch 8 \
      --seconds 8 --no-peak --json "$out/bench_$provider.json" || echo "dmn-bench on $provider failed"
  done
else
  echo "no onnxruntime-gpu wheels in .wheels/: PyTorch timings only"
fi

# The same network in PyTorch eager on the GPU: layer-for-layer and the exported rewrite, fp32 and fp16.
PYTHONUNBUFFERED=1 timeout 240 python3 -m dmn_bench.torch_timing --device cuda --dtype float32 --dtype float16 \
  --json "$out/torch_gpu.json" || echo "PyTorch timings failed"
