#!/usr/bin/env bash
# GPU check on a machine with an NVIDIA GPU, in one command from the repository root:
#
#   bash bench/gpu_check.sh [FOLDER]   # results land in FOLDER (default ./gpu_out)
#
# It installs onnxruntime-gpu from wheels in .wheels/ (for a machine that reaches no package index: fetch
# them first with `bash bench/fetch_gpu_wheels.sh` and copy .wheels/ along with the checkout). Without them
# it still times the same network in PyTorch on the GPU (a torch with CUDA), fp32 and fp16, so every run
# gives GPU figures. Everything it prints also goes to FOLDER/gpu_check.log.
set -uo pipefail
out=${1:-gpu_out}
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

# The host's CPU, another CPU kind to measure: the default beside every explicit backend and precision that runs
# there, and StereoSGBM, one stream each (docs/PERFORMANCE.md, *By CPU kind*; OpenVINO's rows need the openvino
# extra, and say so where it is missing).
PYTHONUNBUFFERED=1 timeout 240 dmn-bench --preset all --provider cpu --compare variants --compare sgbm --streams 1 \
  --seconds 6 --warmup 1 --json "$out/cpu_variants.json" || echo "the CPU variants failed"

# The same network in PyTorch eager on the GPU: layer-for-layer and the exported rewrite, fp32 and fp16.
PYTHONUNBUFFERED=1 timeout 240 python3 -m dmn_bench.torch_timing --device cuda --dtype float32 --dtype float16 \
  --json "$out/torch_gpu.json" || echo "PyTorch timings failed"

# TensorRT itself, not through ONNX Runtime: an engine of a static export (dmn-export --static; docs/PORTABILITY.md)
# at the sintel preset, fp32 and fp16, by TensorRT's Python API (checked against ONNX Runtime, timed) or trtexec.
static="$out/sintel_static_1024x436.onnx"
if ! python3 -c "import tensorrt" 2>/dev/null && ! command -v trtexec >/dev/null 2>&1; then
  echo "TensorRT: neither the tensorrt module nor trtexec is here: skipped"
elif ! dmn-export export/models/sintel.pt "$static" --static 1024x436; then
  echo "TensorRT: dmn-export --static failed (it needs the export extra): skipped"
elif python3 -c "import tensorrt" 2>/dev/null; then
  for precision in fp32 fp16; do
    PYTHONUNBUFFERED=1 timeout 300 python3 -m dmn_bench.tensorrt_check "$static" --precision "$precision" \
      || echo "TensorRT $precision failed"
  done
else
  for flag in "" --fp16; do
    timeout 300 trtexec --onnx="$static" $flag --duration=5 > "$out/trtexec${flag:-_fp32}.log" 2>&1 \
      || echo "trtexec ${flag:-fp32} failed"
    grep -E "TensorRT version|Throughput|GPU Compute Time|PASSED|FAILED" "$out/trtexec${flag:-_fp32}.log"
  done
fi
