"""Execution provider names and precisions, without importing onnxruntime (the CLIs' choices), and the accuracy
budget of the reduced precisions."""
from __future__ import annotations

from dmn_runtime.contract import WHOLE_GRAPH, ModelMetadata, Stage
from dmn_runtime.errors import InputError
from dmn_runtime.validation.messages import one_line

PROVIDERS = {
    "cpu": "CPUExecutionProvider",
    "cuda": "CUDAExecutionProvider",
    "tensorrt": "TensorrtExecutionProvider",
}
PROVIDER_CHOICES = ("auto", *PROVIDERS)
# fp32: ONNX Runtime, exact. bf16: OpenVINO on the CPU's bf16 instructions (the openvino extra). int8: a
# model quantized by dmn-quantize (its metadata says so), in OpenVINO on the CPU's int8 dot-product instructions.
PRECISIONS = ("fp32", "bf16", "int8")


def check_precision(precision: str, provider: str) -> None:
    """Raise InputError unless ``precision`` is one of PRECISIONS and runs on ``provider``."""
    if precision not in PRECISIONS:
        raise InputError(f"{precision!r}: unknown precision (choose from {', '.join(PRECISIONS)})")
    if precision != "fp32" and provider not in ("auto", "cpu"):
        raise InputError(f"--precision {precision} runs on the CPU (OpenVINO), not on provider {one_line(provider)}")


def check_budget(precision: str, metadata: ModelMetadata, max_disparity: float) -> tuple[Stage, ...]:
    """The stages the model of ``metadata`` runs ``precision`` in (bf16: its ``bf16_stages``, where the accuracy
    budget was measured to hold; int8: the whole graph), its output scaled to ``max_disparity`` px; () for fp32.
    InputError where the model carries none, or the scale is above the stored one that the budget was measured at."""
    if precision == "fp32":
        return ()
    # An int8 model (dmn-quantize's, which the session checks it is) runs whole: its budget was measured when it
    # was quantized, and its fp32 nodes are in the graph itself.
    stages = WHOLE_GRAPH if precision == "int8" else metadata.stages(precision)
    if stages is None:
        raise InputError(f"--precision {precision}: {one_line(metadata.name)} was not measured within the accuracy "
                         f"budget (its metadata holds no {precision}_stages); use fp32")
    if max_disparity > metadata.max_disparity:
        raise InputError(f"--precision {precision}: a max disparity of {max_disparity:g} px is above the "
                         f"{metadata.max_disparity:g} px its accuracy budget was measured at; use fp32")
    return stages
