"""Execution provider names, precisions and the thread limit, without importing onnxruntime (the CLIs' choices)."""
from __future__ import annotations

from .contract import ModelMetadata
from .errors import InputError

PROVIDERS = {
    "cpu": "CPUExecutionProvider",
    "cuda": "CUDAExecutionProvider",
    "tensorrt": "TensorrtExecutionProvider",
}
PROVIDER_CHOICES = ("auto", *PROVIDERS)
MAX_THREADS = 256
# fp32: ONNX Runtime, exact. bf16: OpenVINO on the CPU's bf16 instructions (the openvino extra).
PRECISIONS = ("fp32", "bf16")
# The weights (sha256 of the source file, ModelMetadata.source_sha256) that each reduced precision keeps the
# accuracy budget for (mean |d - d_fp32| <= 0.1 px, <= 1 % of pixels off by > 1 px), measured on Middlebury Cones
# and the bundled sample at full size, half size (320x180) and a 256x128 crop (docs/PERFORMANCE.md, "Accuracy
# budget"), with the part of the graph that runs in it (openvino_session.STAGES): "all", or "tail" (the
# full-resolution refine and output convolutions; the rest in fp32). bf16 over the whole graph keeps it for sintel
# only (0.03-0.07 px mean); driving 0.20-0.42 px, kitti2015 0.14-0.16 and synthetic 0.11 at the small sizes, but
# with the tail alone 0.02-0.04, 0.07-0.08 and 0.04-0.09 px, no pixel off by 1 px. The error follows the weights,
# not the max disparity or the channels. flying and monkaa (1.1-4.6 px over the whole graph, 0.2-1.1 px with the
# tail alone) stay outside it.
WITHIN_BUDGET = {
    "bf16": {
        "f8fe4b90c7c67ec813f99ec33a327a6e9a62f378d012d8adf90e33792c57c0d3": ("sintel", "all"),
        "65b40c813d9eae79f9e7387f5ed80c15a9264e39f39cabce6280e779f6037062": ("driving", "tail"),
        "c02bd4417f7051b8ce25d7f379312837560b1524fe8b64d9217266d59efd5d92": ("kitti2015", "tail"),
        "22ddb0243b0dfcae1ae1f16d0e31f7bafdc26ccb08b12b5726e03d6d63206d58": ("synthetic", "tail"),
    },
}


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


def check_budget(precision: str, metadata: ModelMetadata, max_disparity: float) -> str:
    """The part of the graph that runs in ``precision`` ("all" or "tail"; "" for fp32) for the model of
    ``metadata`` with its output scaled to ``max_disparity`` px; InputError where it leaves the accuracy budget
    (the error scales with the output: measured at the stored max disparity)."""
    if precision == "fp32":
        return ""
    measured = WITHIN_BUDGET[precision]
    if metadata.source_sha256 not in measured:
        names = ", ".join(sorted(name for name, _ in measured.values()))
        raise InputError(f"--precision {precision}: {metadata.name} is not among the models measured within the "
                         f"accuracy budget ({names}); use fp32")
    if max_disparity > metadata.max_disparity:
        raise InputError(f"--precision {precision}: a max disparity of {max_disparity:g} px is above the "
                         f"{metadata.max_disparity:g} px its accuracy budget was measured at; use fp32")
    return measured[metadata.source_sha256][1]
