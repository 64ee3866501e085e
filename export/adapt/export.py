"""The adapted model's file: the base ONNX graph with the trained head's nodes (``onnx_head``), its metadata, checked
by the ONNX checker and verified against ``RefineHead`` on the base's own output before it is kept."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from dmn_runtime.contract import CONFIDENCE_NAME, MIN_SIZE, ONNX_IR_VERSION, OUTPUT_NAME, ModelMetadata
from dmn_runtime.io.atomic import atomic_output

from dmn_export.adapt.head import RefineHead
from dmn_export.adapt.onnx_head import adapted_graph
from dmn_export.errors import VerificationError
from dmn_export.onnx_export import TOLERANCE, VerificationReport, check_graph

# (N, H, W): the minimum, odd remainders of 4 and 8, a batch of 2, a strip
VERIFICATION_SIZES = ((1, MIN_SIZE, MIN_SIZE), (2, 13, 21), (1, 36, 64), (1, 97, 131), (1, 12, 300))


def _session(path: Path):
    import onnxruntime

    options = onnxruntime.SessionOptions()
    options.log_severity_level = 3
    return onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def verify_adapted(path: Path, base_path: Path, head: RefineHead, channels: int,
                   sizes: tuple[tuple[int, int, int], ...] = VERIFICATION_SIZES) -> VerificationReport:
    """ONNX Runtime's run of the adapted file against ``head`` on the base file's output, on ``sizes`` of random
    images; VerificationError past TOLERANCE of the head's range (disparity) or of 1 (confidence)."""
    adapted, base = _session(path), _session(base_path)
    scale = head.config.max_disparity
    generator = np.random.default_rng(0)
    worst = 0.0
    for batch, height, width in sizes:
        left, right = (generator.random((batch, channels, height, width), dtype=np.float32) for _ in range(2))
        base_disparity = base.run([OUTPUT_NAME], {"left": left, "right": right})[0]
        with torch.no_grad():
            expected, _, logit = head.eval()(*(torch.from_numpy(x) for x in (left, right, base_disparity)))
        disparity, confidence = adapted.run([OUTPUT_NAME, CONFIDENCE_NAME], {"left": left, "right": right})
        errors = (np.abs(disparity - expected.numpy()).max() / scale,
                  np.abs(confidence - torch.sigmoid(logit).numpy()).max())
        if not max(errors) <= TOLERANCE:
            raise VerificationError(f"at {batch}x{height}x{width}: the adapted ONNX differs from PyTorch by "
                                    f"{errors[0] * scale:.3g} px, {errors[1]:.3g} in confidence (bound {TOLERANCE})")
        worst = max(worst, float(errors[0]))
    return VerificationReport(len(sizes), worst * scale, worst)


def write_adapted(base_path: Path, head: RefineHead, metadata: ModelMetadata, out_path: Path) -> VerificationReport:
    """The base ``.onnx`` and a trained head -> the adapted model at ``out_path`` (atomically), its
    ``metadata`` in ``metadata_props``, checked and verified first."""
    import onnx

    base = onnx.load(str(base_path))
    proto = adapted_graph(base, head, metadata.in_channels)
    onnx.helper.set_model_props(proto, {**metadata.to_properties(), "producer": "dmn-adapt"})
    proto.ir_version = ONNX_IR_VERSION
    check_graph(proto)
    with atomic_output(Path(out_path)) as temporary:
        onnx.save(proto, str(temporary))
        report = verify_adapted(temporary, base_path, head, metadata.in_channels)
    return report
