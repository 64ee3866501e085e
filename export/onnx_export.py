"""Export to ONNX with symbolic N, H, W (or, static, at one fixed N x H x W with its shape arithmetic folded into
constants), then verify the file against PyTorch before it is kept.

The graph contract (names, minimum size, IR version and opset, the metadata schema in ``metadata_props``) is
``dmn_runtime.contract``; the disparity is in pixels (sigmoid x max_disparity inside the graph).
"""
from __future__ import annotations

import dataclasses
import logging
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from dmn_runtime.contract import (INPUT_NAMES, MIN_SIZE, ONNX_IR_VERSION, ONNX_OPSET, OUTPUT_NAME, ModelMetadata, Stage,
                                  parse_bf16_stages)
from dmn_runtime.io.atomic import atomic_output
from dmn_runtime.running.signals import raise_stop
from dmn_runtime.validation.messages import library_reason

from dmn_export.errors import ExportError, VerificationError
from dmn_export.fast import FastDenseMapNet
from dmn_export.folding import SHAPE_OPS, fold_constants
from dmn_export.model import DenseMapNet
# Tolerance on the normalised output (sigmoid units), the same bound the Keras parity tests use.
TOLERANCE = 1e-4
Shape = tuple[int, int, int]  # (N, H, W) of a static export


class PixelDisparity(nn.Module):
    """(left, right) [N, C, H, W] in [0, 1] -> disparity [N, 1, H, W] in px."""

    def __init__(self, network: nn.Module, max_disparity: float):
        super().__init__()
        self.network = network
        self.max_disparity = float(max_disparity)

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        return self.network(left, right) * self.max_disparity


def verification_sizes() -> list[tuple[int, int, int]]:
    """(N, H, W) covering every (H % 8, W % 8) pair, the 8x8 minimum, a very wide strip and a batch of 2."""
    sizes = [(1, 16 + h_rem, 24 + w_rem) for h_rem in range(8) for w_rem in range(8)]
    return sizes + [(1, MIN_SIZE, MIN_SIZE), (1, 12, 1240), (2, 37, 45), (1, 97, 131)]


def metadata_props(metadata: ModelMetadata, graph: str, static: Shape | None = None) -> dict[str, str]:
    """A checkpoint's metadata -> ONNX ``metadata_props`` by the contract's schema, plus the graph, the static shape
    (N, H, W) if any, and the exporter."""
    meta = dataclasses.replace(metadata, graph=graph)
    if static is not None:
        meta = dataclasses.replace(meta, static_size=f"{static[2]}x{static[1]}", static_batch=static[0])
    return {**meta.to_properties(), "exporter": f"torch {torch.__version__}", "opset": str(ONNX_OPSET)}


def set_ir_version(proto: Any) -> None:
    """Declare the contract's IR version: the exporter writes the newest, which older onnxruntime refuses."""
    if proto.ir_version < ONNX_IR_VERSION:
        raise VerificationError(f"exported IR version {proto.ir_version} is below the contract's {ONNX_IR_VERSION}")
    proto.ir_version = ONNX_IR_VERSION


@dataclass(frozen=True)
class VerificationReport:
    sizes: int
    max_error_px: float
    max_error_normalised: float


def _example(in_channels: int, static: Shape | None) -> tuple[tuple[torch.Tensor, torch.Tensor], dict | None]:
    """The example inputs and dynamic shapes of an export: symbolic N, H, W, or none at the static shape."""
    if static is not None:
        batch, height, width = static
        return (torch.rand(batch, in_channels, height, width), torch.rand(batch, in_channels, height, width)), None
    batch = torch.export.Dim("batch", min=1)
    height = torch.export.Dim("height", min=MIN_SIZE)
    width = torch.export.Dim("width", min=MIN_SIZE)
    # Batch 2, not 1: torch.export specialises a dimension whose example size is 0 or 1.
    example = (torch.rand(2, in_channels, 44, 60), torch.rand(2, in_channels, 44, 60))
    return example, {"left": {0: batch, 2: height, 3: width}, "right": {0: batch, 2: height, 3: width}}


def _export(module: nn.Module, in_channels: int, path: str, static: Shape | None) -> None:
    example, shapes = _example(in_channels, static)
    with warnings.catch_warnings():
        # A size baked into the graph must fail the export, not ship.
        warnings.filterwarnings("error", category=torch.jit.TracerWarning)
        warnings.filterwarnings("error", message=r".*(specializ|static shape|constant).*")
        # torch.onnx notes that left and right share their dimension names: expected, not a problem.
        warnings.filterwarnings("ignore", message=r".*will not be used, since it shares the same shape constraints")
        warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\)", category=FutureWarning)
        logging.getLogger("torch.onnx").setLevel(logging.ERROR)
        try:
            torch.onnx.export(module, example, path, input_names=list(INPUT_NAMES), output_names=[OUTPUT_NAME],
                              dynamic_shapes=shapes, dynamo=True, opset_version=ONNX_OPSET, verbose=False,
                              external_data=False)
        except MemoryError:
            raise
        except Exception as error:  # torch.export and torch.onnx raise many unrelated types, a stop signal wrapped too
            raise_stop(error)
            raise VerificationError(f"torch.onnx.export failed: {library_reason(error)}") from error


def name_nodes(model_proto: Any) -> None:
    """Name every node after its first output ("node_conv2d_15"), in place: the tensor names follow the network's
    code, while the exporter numbers the nodes its rewrites make ("node_Conv_355") by a count that shifts with any
    change elsewhere in the graph, and dmn-quantize's node lists and the int8 metadata hold nodes by name."""
    for node in model_proto.graph.node:
        node.name = f"node_{node.output[0]}"


def check_graph(model_proto: Any) -> None:
    """The ONNX checker (full check) on ``model_proto``; VerificationError with its first line where it fails."""
    import onnx

    try:
        onnx.checker.check_model(model_proto, full_check=True)
    except (onnx.checker.ValidationError, onnx.shape_inference.InferenceError) as error:
        raise VerificationError(f"the ONNX checker refuses the graph: {library_reason(error)}") from None


def _check_contract(model_proto: Any, in_channels: int, static: Shape | None = None) -> None:
    """VerificationError unless the graph passes the checker and declares left, right -> disparity, float32
    [N, C, H, W] with symbolic N, H, W, or (``static``) exactly those sizes, and nothing left to compute its shapes."""
    check_graph(model_proto)
    inputs = {value.name: value for value in model_proto.graph.input}
    outputs = {value.name: value for value in model_proto.graph.output}
    if set(inputs) != set(INPUT_NAMES) or set(outputs) != {OUTPUT_NAME}:
        raise VerificationError(f"graph has inputs {sorted(inputs)} and outputs {sorted(outputs)}")
    for value, channels in [*((inputs[name], in_channels) for name in INPUT_NAMES), (outputs[OUTPUT_NAME], 1)]:
        dims = value.type.tensor_type.shape.dim
        shown = [d.dim_param or d.dim_value for d in dims]
        if static is not None:
            if shown != [static[0], channels, *static[1:]]:
                raise VerificationError(f"{value.name}: shape {shown} is not {[static[0], channels, *static[1:]]}")
        elif len(dims) != 4 or dims[1].dim_value != channels or any(not dims[i].dim_param for i in (0, 2, 3)):
            raise VerificationError(f"{value.name}: shape {shown} is not [N, {channels}, H, W] with symbolic N, H, W")
    shape_ops = sorted({node.op_type for node in model_proto.graph.node} & SHAPE_OPS)
    if static is not None and shape_ops:
        raise VerificationError(f"a static graph still computes shapes ({', '.join(shape_ops)})")


def verify(path: Path, reference: DenseMapNet, max_disparity: float, *,
           sizes: list[tuple[int, int, int]] | None = None) -> VerificationReport:
    """ONNX Runtime (CPU) against the plain PyTorch network on ``sizes``; raises past ``TOLERANCE``."""
    import onnxruntime

    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    generator = torch.Generator().manual_seed(0)
    worst = 0.0
    sizes = sizes or verification_sizes()
    for batch, height, width in sizes:
        left, right = (torch.rand(batch, reference.in_channels, height, width, generator=generator)
                       for _ in range(2))
        with torch.no_grad():
            expected = reference(left, right).numpy() * max_disparity
        (got,) = session.run([OUTPUT_NAME], {"left": left.numpy(), "right": right.numpy()})
        if got.shape != expected.shape:
            raise VerificationError(f"at {batch}x{height}x{width}: output {got.shape}, expected {expected.shape}")
        error = float(np.abs(got - expected).max())
        if not error / max_disparity <= TOLERANCE:
            raise VerificationError(f"at {batch}x{height}x{width}: ONNX differs from PyTorch by {error:.3g} px "
                                    f"({error / max_disparity:.3g} normalised, bound {TOLERANCE})")
        worst = max(worst, error)
    return VerificationReport(len(sizes), worst, worst / max_disparity)


def export_onnx(model: DenseMapNet, metadata: ModelMetadata, out_path: Path, *, fast: bool = True,
                sizes: list[tuple[int, int, int]] | None = None, static: Shape | None = None) -> VerificationReport:
    """Export (``static``: at that (N, H, W) alone, constants folded), check the graph contract (and that the tensors
    of any ``bf16_stages`` in ``metadata`` are there), verify against PyTorch (a static graph at its shape), then
    move into ``out_path`` atomically."""
    import onnx

    model = model.eval()
    network = FastDenseMapNet(model) if fast else model
    max_disparity = metadata.max_disparity
    with atomic_output(Path(out_path)) as temporary:
        _export(PixelDisparity(network, max_disparity).eval(), model.in_channels, str(temporary), static)
        proto = onnx.load(temporary)
        if static is not None:
            fold_constants(proto)
        name_nodes(proto)
        _check_contract(proto, model.in_channels, static)
        onnx.helper.set_model_props(proto, metadata_props(metadata, "fast" if fast else "plain", static))
        if metadata.bf16_stages is not None:
            check_stage_tensors(proto.graph, parse_bf16_stages(metadata.bf16_stages), out_path)
        set_ir_version(proto)
        check_graph(proto)
        proto.producer_name = "dmn-export"
        onnx.save(proto, temporary)
        report = verify(temporary, model, max_disparity, sizes=[static] if static is not None else sizes)
    return report


def check_stage_tensors(graph: "onnx.GraphProto", stages: tuple[Stage, ...], origin: Path | str) -> None:
    """Raise ExportError naming ``origin`` unless ``graph`` has every tensor ``stages`` cut it at."""
    names = {value.name for value in graph.input} | {name for node in graph.node for name in node.output}
    missing = sorted({name for stage in stages for name in (*stage.inputs, *stage.outputs)} - names)
    if missing:
        raise ExportError(f"{origin}: the graph lacks the tensors {', '.join(missing)} that its bf16 stages cut it at "
                          "(the exporter renamed them? measure the budget again and update its card in dmn_runtime/registry.py)")
