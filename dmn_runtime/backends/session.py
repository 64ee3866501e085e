"""What a backend's session is (``Session``: what ``DisparityModel`` uses of it), how its provider was chosen
(``SessionChoice``), and the one check of a model at load that every backend runs (``check_model``): the graph's
declared inputs and output, the stored max disparity, and a probe at the minimum size.

The graph's last step multiplies a sigmoid by the stored max disparity, but neither ONNX Runtime (1.17 on) nor
the runtime's other dependencies expose a graph's constants, so the scale the graph really multiplies by cannot
be read without the onnx package: the stored value is held to the range of
``validation.numbers.check_max_disparity``, and the probe's output to [0, stored value].
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Protocol, Sequence, runtime_checkable

import numpy as np

from dmn_runtime.backends.profile import Profile
from dmn_runtime.contract import CONFIDENCE_NAME, INPUT_NAMES, MIN_SIZE, OUTPUT_NAME, ModelMetadata
from dmn_runtime.errors import ModelError
from dmn_runtime.validation.messages import one_line

# How far above the stored max disparity a probe's output may lie: one rounding step of bf16 (8 significant bits),
# the coarsest precision a session runs the graph's scale in.
PROBE_TOLERANCE = 2.0 ** -8


@dataclass(frozen=True)
class SessionChoice:
    provider: str   # short name of the provider that actually runs the graph
    note: str = ""  # why, where it is not the one asked for (auto passed over cuda, a precision the CPU lacks)


@runtime_checkable
class Session(Protocol):
    """float32 (left, right) [N, C, H, W] in [0, 1] -> float32 disparity [N, 1, H, W] in px (stored scale)."""
    path: Path
    metadata: ModelMetadata
    backend: str            # "onnxruntime" or "openvino"
    precision: str          # "fp32", "bf16" or "int8": what the graph runs in
    streams: int            # how many callers may run it at once, each on its own stream (fixed at load)
    choice: SessionChoice
    provider: str           # the short name of the provider that runs the graph (``choice.provider``)
    confident: bool         # the graph has the optional confidence output (a dmn-adapt model)
    # (its name, bytes of address space it maps of its own at a new input size): memory.check_memory's reserve
    ADDRESS_SPACE_RESERVE: tuple[str, int]

    def run(self, left: np.ndarray, right: np.ndarray, stream: int = 0) -> np.ndarray:
        """float32 [N, C, H, W] pair in [0, 1] -> float32 [N, 1, H, W] in px on ``stream`` (0 .. streams - 1, one
        caller at a time each); a failing graph: ModelError."""

    def run_confidence(self, left: np.ndarray, right: np.ndarray, stream: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """float32 [N, C, H, W] pair in [0, 1] -> (float32 [N, 1, H, W] disparity px, float32 [N, 1, H, W] confidence
        in [0, 1]) on ``stream``, for a ``confident`` graph; a failing graph: ModelError."""

    def macs(self, shape: tuple[int, ...]) -> dict[str, tuple[str, int]]:
        """Frame shape [N, C, H, W] -> {node name: (op type, multiply-accumulates per run of the whole batch)} of
        every counted node of the graph (``profile.COUNTED``), the figures of ``flops.node_macs``."""

    def end_profiling(self) -> Profile:
        """The per-layer profile of the runs at the last frame shape (a session opened to profile)."""


@dataclass(frozen=True)
class Port:
    """An input or output of a graph as its backend declares it."""
    name: str
    dtype: str                          # numpy's name of the element type ("float32", "int64", ...)
    shape: tuple[int | str, ...] | None  # a size, or a symbolic dimension's name ("?" unnamed); None: unknown rank


def _shape_text(shape: tuple[int | str, ...] | None) -> str:
    return "of unknown rank" if shape is None else f"[{', '.join(str(dim) for dim in shape)}]"


def check_ports(path: Path, metadata: ModelMetadata, inputs: Sequence[Port], outputs: Sequence[Port]) -> None:
    """ModelError naming the model and the tensor unless the graph declares left, right -> disparity (and, for an
    adapted model, confidence), each float32 [N, C, H, W] (C: the metadata's channels for the inputs, 1 for the
    outputs) with symbolic N, H, W, or in a static model N, H, W as its metadata fixes them."""
    names = sorted(port.name for port in inputs), [port.name for port in outputs]
    if names[0] != sorted(INPUT_NAMES) or names[1] not in ([OUTPUT_NAME], [OUTPUT_NAME, CONFIDENCE_NAME]):
        raise ModelError(f"{one_line(path)}: graph has inputs {one_line(names[0])} and outputs {one_line(names[1])}, "
                         "expected left, right -> disparity (and optionally confidence)")
    static = metadata.static_shape
    for port in (*inputs, *outputs):
        channels = 1 if port.name in (OUTPUT_NAME, CONFIDENCE_NAME) else metadata.in_channels
        if port.dtype != "float32":
            raise ModelError(f"{one_line(path)}: {port.name} is {one_line(port.dtype)}, expected float32")
        shape = port.shape
        if static is not None:
            expected = (static[0], channels, *static[1:])
            if shape != expected:
                raise ModelError(f"{one_line(path)}: {port.name} has shape {one_line(_shape_text(shape))}, expected "
                                 f"{_shape_text(expected)} (its metadata's static_batch and static_size)")
        elif shape is None or len(shape) != 4 or shape[1] != channels or any(
                isinstance(dim, int) for dim in (shape[0], shape[2], shape[3])):
            raise ModelError(f"{one_line(path)}: {port.name} has shape {one_line(_shape_text(shape))}, expected "
                             f"[N, {channels}, H, W] with symbolic N, H, W")


def in_disparity_range(low: float, high: float, max_disparity: float) -> bool:
    """Whether a disparity output's least and greatest values lie in the contract's [0, ``max_disparity``] px (within
    float32 rounding of the graph's scale); False for NaN."""
    return 0 <= low and high <= max_disparity * (1 + PROBE_TOLERANCE)


def check_probe(path: Path, metadata: ModelMetadata, output: np.ndarray, input_shape: tuple[int, ...], *,
                name: str = OUTPUT_NAME) -> None:
    """float32 [N, 1, H, W] output ``name`` of a probe of ``input_shape`` [N, C, H, W] -> None; ModelError naming the
    model and the field unless it has the input's N, H, W, is finite and lies in [0, the stored max disparity] (a
    confidence: in [0, 1])."""
    expected = (input_shape[0], 1, *input_shape[2:])
    shown = "x".join(str(dim) for dim in input_shape)
    if output.shape != expected:
        raise ModelError(f"{one_line(path)}: {name} is {'x'.join(str(dim) for dim in output.shape)} for a "
                         f"{shown} input, expected {'x'.join(str(dim) for dim in expected)}")
    if not np.isfinite(output).all():
        raise ModelError(f"{one_line(path)}: {name} holds NaN or inf for a {shown} input (broken weights?)")
    low, high = float(output.min()), float(output.max())
    if name == CONFIDENCE_NAME and not 0 <= low <= high <= 1:
        raise ModelError(f"{one_line(path)}: {name} is {low:.3g} to {high:.3g} for a {shown} input, outside [0, 1]")
    if name == OUTPUT_NAME and not in_disparity_range(low, high, metadata.max_disparity):
        raise ModelError(f"{one_line(path)}: {name} is {low:.3g} to {high:.3g} px for a {shown} input, outside "
                         f"[0, {metadata.max_disparity:g}] px of its metadata max_disparity (an edited scale?)")


def check_model(path: Path, metadata: ModelMetadata, *, inputs: Sequence[Port], outputs: Sequence[Port],
                run: Callable[[np.ndarray, np.ndarray], Mapping[str, np.ndarray]]) -> None:
    """The one check of a model at load, for every backend: its declared ``inputs`` and ``outputs``
    (``check_ports``), then ``run`` (float32 [N, C, H, W] pair -> the graph's outputs by name as they are, each
    [N, 1, H, W]: the disparity, and the confidence where the graph declares one) once on the probe: zeros of the
    smallest input the graph takes, float32 [1, C, MIN_SIZE, MIN_SIZE] (a static model's one shape), each output
    held to ``check_probe``. ModelError naming the model and the field."""
    check_ports(path, metadata, inputs, outputs)
    batch, height, width = metadata.static_shape or (1, MIN_SIZE, MIN_SIZE)
    frame = np.zeros((batch, metadata.in_channels, height, width), np.float32)
    got = run(frame, frame)
    for name in (OUTPUT_NAME, CONFIDENCE_NAME) if CONFIDENCE_NAME in got else (OUTPUT_NAME,):
        check_probe(path, metadata, got[name], frame.shape, name=name)
