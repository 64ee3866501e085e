"""Execution provider names, precisions and the thread limit, without importing onnxruntime (the CLIs' choices)."""
from __future__ import annotations

from .errors import InputError

PROVIDERS = {
    "cpu": "CPUExecutionProvider",
    "cuda": "CUDAExecutionProvider",
    "tensorrt": "TensorrtExecutionProvider",
}
PROVIDER_CHOICES = ("auto", *PROVIDERS)
MAX_THREADS = 256
# fp32: ONNX Runtime, exact. bf16: OpenVINO on the CPU's bf16 instructions (the openvino extra). int8: a
# model quantized by dmn-quantize (its metadata says so), in OpenVINO on the CPU's int8 dot-product instructions.
PRECISIONS = ("fp32", "bf16", "int8")
# bf16's error against fp32, measured on Middlebury Cones and the bundled sample at full and half size (the
# budget: mean |d - d_fp32| <= 0.1 px, <= 1 % of pixels off by > 1 px): sintel (RGB, 255 px) 0.03-0.07 px
# mean, within it everywhere; driving (RGB, 355 px) 0.20-0.26 px; the gray models kitti2015 (171 px) and
# synthetic (128 px) 0.05-0.16 px, over it at half size or on a 256x128 crop. So bf16 runs RGB models up to 256 px.
BF16_MAX_DISPARITY = 256.0
BF16_CHANNELS = 3


def check_threads(threads: int | None) -> None:
    """None (onnxruntime's default) or a whole number from 1 to MAX_THREADS; raises InputError otherwise."""
    if threads is None:
        return
    if isinstance(threads, bool) or not isinstance(threads, int) or not 1 <= threads <= MAX_THREADS:
        raise InputError(f"threads must be a whole number from 1 to {MAX_THREADS}, got {threads!r}")


def check_precision(precision: str, provider: str) -> None:
    """Raise InputError unless ``precision`` is one of PRECISIONS and runs on ``provider``."""
    if precision not in PRECISIONS:
        raise InputError(f"{precision!r}: unknown precision (choose from {', '.join(PRECISIONS)})")
    if precision != "fp32" and provider not in ("auto", "cpu"):
        raise InputError(f"--precision {precision} runs on the CPU (OpenVINO), not on provider {provider}")


def check_budget(precision: str, max_disparity: float, in_channels: int) -> None:
    """Raise InputError unless ``precision`` keeps the accuracy budget for a model of ``in_channels`` channels
    whose output is scaled to ``max_disparity`` px."""
    if precision != "bf16":
        return  # fp32 is exact; an int8 model's budget was measured when it was quantized (BUNDLED_INT8)
    if in_channels != BF16_CHANNELS:
        raise InputError(f"--precision {precision}: measured outside the accuracy budget for gray-input models; "
                         "use fp32")
    if max_disparity > BF16_MAX_DISPARITY:
        raise InputError(f"--precision {precision}: a max disparity of {max_disparity:g} px is above "
                         f"{BF16_MAX_DISPARITY:g} px, where bf16 leaves the accuracy budget; use fp32")
