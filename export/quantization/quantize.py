"""Static int8 quantization of an exported DenseMapNet ONNX model (``dmn-quantize``).

ONNX Runtime's static QDQ quantizer: per-channel int8 weights and uint8 activations at the inputs of the
convolutions, calibrated on real-looking pairs (procedural scenes by default, or the user's own unlabelled
pairs; never the Middlebury or bundled-sample images the accuracy budget is measured on). Convolution
outputs stay fp32 (``OpTypesToExcludeOutputQuantization``): quantizing them too put every model 0.3-3 px off
fp32. ``default_fp32_nodes`` keep fp32 weights and inputs: the per-node sweep (``node_sensitivity``) found
each of them alone moves the output by 0.1-0.65 px mean. The int8 file carries ``precision`` and its
``calibration`` provenance in its metadata; dmn_runtime runs it with ``--precision int8`` (OpenVINO).
"""
from __future__ import annotations

import contextlib
import io
import json
import logging
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from dmn_runtime.backends.budget import MEAN_PX, OFF_SHARE
from dmn_runtime.contract import ModelMetadata
from dmn_runtime.io.atomic import write_bytes
from dmn_runtime.io.digest import sha256_of
from dmn_runtime.errors import InputError
from dmn_runtime.preprocess import check_pair, prepare_pair
from dmn_runtime.validation.messages import library_reason, one_line
from dmn_runtime.validation.memory import check_memory
from dmn_runtime.validation.numbers import check_max_disparity, check_number
from dmn_runtime.validation.sizes import check_size
from dmn_runtime.validation.paths import Output, check_readable_file, check_writable
from dmn_runtime.inputs.pairs import StereoPair
from dmn_runtime.io.scratch import Scratch

from dmn_export.errors import ExportError
from dmn_export.training.synthetic_stereo import render_sample

if TYPE_CHECKING:
    import onnx  # imported where used: dmn-quantize's options are read without it

METHODS = ("minmax", "entropy", "percentile")
# The head's 1x1 convolution and the convolutions over its upsampled output (1/8 resolution -> full): their
# inputs and outputs scale with the disparity, so 8 bits cost 0.1-0.65 px mean each (sintel, half-size sample).
# Held by their weights' names, which every graph the project writes keeps (node names differ between graphs):
# dmn-export's fast graph (node_conv2d_14 to _19), its --plain graph (head_squeeze and refine; its output
# ConvTranspose is no Conv and stays fp32) and dmn-adapt's base graph under its prefix.
DEFAULT_FP32_WEIGHTS = ("network.head_weight", "network.refine_upsampled.", "network.output_upsampled.",
                        "network.head_squeeze.", "network.refine.")
MAX_CALIBRATION_PAIRS = 10_000
# select_int8_nodes' limits on held-out procedural scenes: half the accuracy budget (dmn_runtime.backends.budget),
# a margin for real images, which the selection never sees.
SELECT_MEAN_PX, SELECT_OFF_BY_1PX = MEAN_PX / 2, OFF_SHARE / 2
# dmn-quantize's defaults (and the bundled int8 artifacts'): procedural scenes to calibrate on and their size
CALIBRATION_COUNT, CALIBRATION_WIDTH, CALIBRATION_HEIGHT = 32, 448, 256
MEMORY_HINT = "use a smaller --calibration-size or --calibration-count"
HELD_OUT_COUNT = 8  # procedural scenes (the next seed) that select_int8_nodes and --sensitivity measure on


class QuantizationError(ExportError):
    """Quantization options, a source model or calibration data that cannot be used."""


@dataclass(frozen=True)
class CalibrationSet:
    """Network inputs to calibrate on and where they came from (the ``calibration`` metadata's source)."""
    inputs: list[tuple[np.ndarray, np.ndarray]]  # float32 (left, right) [1, C, H, W] in [0, 1]
    provenance: dict                             # source, count, size "WxH", seed (synthetic) ...


@dataclass(frozen=True)
class QuantizeReport:
    quantized_nodes: tuple[str, ...]
    fp32_nodes: tuple[str, ...]
    mean_error_px: float  # mean |d_int8 - d_fp32| over the calibration inputs (ONNX Runtime's CPU EP)


def _check_calibration_size(count: int, width: int, height: int) -> None:
    """Before a calibration set is made: its count and size, and the memory of ``count`` network inputs at
    width x height (the quantizer runs the fp32 model on each and keeps what it records)."""
    check_number(count, "calibration count", minimum=1, maximum=MAX_CALIBRATION_PAIRS, whole=True)
    check_size(width, height, "calibration size")
    check_memory("inference", width, height, batch=count, hint=MEMORY_HINT)


def synthetic_calibration(channels: int, count: int, width: int, height: int, max_disparity: float, *,
                          seed: int = 0) -> CalibrationSet:
    """``count`` procedural scenes (dmn_export.training.synthetic_stereo) at width x height, disparities up to
    ``max_disparity`` px, drawn from ``seed``."""
    _check_calibration_size(count, width, height)
    check_max_disparity(max_disparity, "calibration max disparity")
    rng = np.random.default_rng(seed)
    inputs = []
    for _ in range(count):
        sample = render_sample(rng, height, width, max_disparity, channels)
        left, right = prepare_pair(sample.left, sample.right, channels)
        inputs.append((left[None], right[None]))
    return CalibrationSet(inputs, {"source": "synthetic (dmn_export.training.synthetic_stereo)", "count": count,
                                   "size": f"{width}x{height}", "seed": seed,
                                   "max_disparity": float(max_disparity)})


def scene_disparity(max_disparity: float, width: int) -> float:
    """Largest disparity of the procedural calibration scenes: the model's, up to a quarter of the width."""
    return min(max_disparity, width / 4)


def held_out_scenes(channels: int, width: int, height: int, max_disparity: float, *, seed: int) -> CalibrationSet:
    """The procedural scenes the calibration never sees (seed + 1), to measure int8 against fp32 on."""
    return synthetic_calibration(channels, HELD_OUT_COUNT, width, height, max_disparity, seed=seed + 1)


def pairs_calibration(pairs: list[StereoPair], origin: str, channels: int, width: int,
                      height: int) -> CalibrationSet:
    """Unlabelled pairs (a list file or two folders), each checked as a pair (``preprocess.check_pair``: one size)
    and resized (area) to width x height."""
    _check_calibration_size(len(pairs), width, height)
    inputs = []
    for pair in pairs:
        left, right = pair.load()
        try:
            check_pair(left, right)
        except InputError as error:
            raise QuantizationError(f"{one_line(pair.label)}: {error}") from None
        left, right = (cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA) for image in (left, right))
        left, right = prepare_pair(left, right, channels)
        inputs.append((left[None], right[None]))
    return CalibrationSet(inputs, {"source": f"pairs ({origin})", "count": len(pairs), "size": f"{width}x{height}"})


def read_fp32_model(path: Path) -> tuple[onnx.ModelProto, ModelMetadata]:
    """An fp32 DenseMapNet .onnx -> (its proto, its metadata); an int8 file or a non-model is refused."""
    import onnx
    from google.protobuf.message import DecodeError

    path = Path(path)
    check_readable_file(path, "model file")
    try:
        proto = onnx.load(str(path))
    except (onnx.onnx_cpp2py_export.checker.ValidationError, DecodeError, ValueError, OSError) as error:
        raise QuantizationError(f"{path}: not an ONNX model ({library_reason(error, 120)})") from None
    metadata = ModelMetadata.from_properties({entry.key: entry.value for entry in proto.metadata_props}, str(path))
    if metadata.precision is not None:
        raise QuantizationError(f"{path}: already quantized ({metadata.precision}); start from the fp32 model")
    return proto, metadata


def conv_nodes(proto: onnx.ModelProto) -> tuple[str, ...]:
    """Names of the graph's Conv nodes, in graph order."""
    return tuple(node.name for node in proto.graph.node if node.op_type == "Conv")


def default_fp32_nodes(proto: onnx.ModelProto) -> tuple[str, ...]:
    """The Conv nodes kept fp32 where none are named, in graph order: those whose weights are
    ``DEFAULT_FP32_WEIGHTS`` (a dmn-adapt model's base graph's under its prefix), and a dmn-adapt model's head,
    which refines the disparity itself; so every fp32 model the project writes quantizes by default."""
    from dmn_export.adapt.onnx_head import BASE_PREFIX, HEAD_PREFIX

    return tuple(node.name for node in proto.graph.node if node.op_type == "Conv" and (
        node.name.startswith(HEAD_PREFIX)
        or node.input[1].removeprefix(BASE_PREFIX).startswith(DEFAULT_FP32_WEIGHTS)))


class _Reader:
    """onnxruntime.quantization's CalibrationDataReader over a CalibrationSet."""

    def __init__(self, calibration: CalibrationSet):
        self._inputs = calibration.inputs
        self._next = iter(self._inputs)

    def get_next(self) -> dict[str, np.ndarray] | None:
        pair = next(self._next, None)
        return None if pair is None else {"left": pair[0], "right": pair[1]}

    def rewind(self) -> None:
        self._next = iter(self._inputs)


def _quantize_graph(source: Path, target: Path, calibration: CalibrationSet, method: str,
                    nodes: tuple[str, ...]) -> None:
    """Write ``source`` with the Conv nodes ``nodes`` quantized (QDQ) to ``target``; metadata not yet updated."""
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static

    import onnx

    # The quantizer writes '<model>-inferred.onnx' beside its input: give it a copy in target's (scratch) folder,
    # one file with its weights inside (a model stored with external data names files beside the source).
    copy = target.parent / f"{target.stem}.fp32.onnx"
    onnx.save(onnx.load(str(source)), str(copy))

    methods = {"minmax": CalibrationMethod.MinMax, "entropy": CalibrationMethod.Entropy,
               "percentile": CalibrationMethod.Percentile}
    # The quantizer logs advice (pre-processing) at WARNING and prints its histogram progress; the report says
    # what ran.
    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            quantize_static(str(copy), str(target), _Reader(calibration), quant_format=QuantFormat.QDQ,
                            per_channel=True, activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                            calibrate_method=methods[method], op_types_to_quantize=["Conv"],
                            nodes_to_quantize=list(nodes),
                            extra_options={"OpTypesToExcludeOutputQuantization": ["Conv"]})
    finally:
        root.setLevel(level)  # the process's logging as it was


def _disparities(path: Path, calibration: CalibrationSet) -> list[np.ndarray]:
    """float32 [H, W] disparity (px) per calibration input, by ONNX Runtime's CPU EP."""
    import onnxruntime

    from dmn_runtime.backends.onnxruntime_session import LOG_SEVERITY

    options = onnxruntime.SessionOptions()
    options.log_severity_level = LOG_SEVERITY
    session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    return [session.run(None, {"left": left, "right": right})[0][0, 0] for left, right in calibration.inputs]


def check_options(proto: onnx.ModelProto, method: str, fp32_nodes: tuple[str, ...]) -> tuple[str, ...]:
    """-> the Conv nodes to quantize; raises QuantizationError for an unknown method or node name, and for a graph
    without a Conv node to quantize."""
    if method not in METHODS:
        raise QuantizationError(f"{method!r}: unknown calibration method (choose from {', '.join(METHODS)})")
    convs = conv_nodes(proto)
    if not convs:  # not "every Conv node is kept fp32": there is none
        raise QuantizationError("the graph has no Conv node: nothing to quantize (dmn-quantize quantizes the "
                                "convolutions of a DenseMapNet model dmn-export wrote)")
    if "" in convs:  # dmn-export names every node (onnx_export.name_nodes); a hand-made graph may not
        raise QuantizationError(f"{convs.count('')} of the graph's {len(convs)} Conv nodes have no name, and the "
                                "quantizer picks nodes by name; name them (or export the model with dmn-export)")
    unknown = [name for name in fp32_nodes if name not in convs]
    if unknown:
        raise QuantizationError(f"{', '.join(unknown)}: not a Conv node of this graph (its Conv nodes: "
                                f"{', '.join(convs)})")
    quantized = tuple(name for name in convs if name not in fp32_nodes)
    if not quantized:
        raise QuantizationError("every Conv node is kept fp32: nothing to quantize")
    return quantized


def quantize_model(source: Path, output: Path, calibration: CalibrationSet, *, method: str = "minmax",
                   fp32_nodes: tuple[str, ...] | None = None) -> QuantizeReport:
    """fp32 DenseMapNet .onnx -> int8 QDQ .onnx at ``output`` (written atomically), its metadata extended by
    ``precision`` = int8 and the ``calibration`` provenance."""
    import onnx
    import onnxruntime

    source, output = Path(source), Path(output)
    proto, metadata = read_fp32_model(source)
    fp32_nodes = default_fp32_nodes(proto) if fp32_nodes is None else tuple(fp32_nodes)
    quantized = check_options(proto, method, fp32_nodes)
    channels = calibration.inputs[0][0].shape[1]
    if channels != metadata.in_channels:
        raise QuantizationError(f"calibration inputs have {channels} channel(s), the model takes "
                                f"{metadata.in_channels}")
    check_writable(Output("output", output))
    provenance = {**calibration.provenance, "method": method, "per_channel": True, "weights": "int8",
                  "activations": "uint8 (Conv inputs; Conv outputs stay fp32)", "fp32_nodes": list(fp32_nodes),
                  "fp32_sha256": sha256_of(source),
                  "onnxruntime": onnxruntime.__version__}
    with Scratch("quantize") as scratch:
        graph = Path(scratch) / "int8.onnx"
        _quantize_graph(source, graph, calibration, method, quantized)
        result = onnx.load(str(graph))
        result.ir_version = proto.ir_version  # the contract's IR, which the oldest declared onnxruntime reads
        # The source's bf16 stages were measured on its fp32 graph: they say nothing of this one.
        properties = {**replace(metadata, bf16_stages=None).to_properties(), "precision": "int8",
                      "calibration": json.dumps(provenance, sort_keys=True)}
        ModelMetadata.from_properties(properties, str(output))  # the one schema checks what is written
        del result.metadata_props[:]
        for key, value in properties.items():
            result.metadata_props.add(key=key, value=value)
        onnx.save(result, str(graph))
        errors = [np.abs(int8 - fp32).mean() for int8, fp32 in
                  zip(_disparities(graph, calibration), _disparities(source, calibration))]
        write_bytes(output, graph.read_bytes())
    return QuantizeReport(quantized, tuple(fp32_nodes), float(np.mean(errors)))


def conv_macs(source: Path, channels: int, width: int = 64, height: int = 64) -> dict[str, int]:
    """Multiply-accumulates of each Conv node at width x height, from one profiled ONNX Runtime run."""
    from dmn_runtime.backends.flops import node_macs

    return {name: count for name, (op, count) in node_macs(source, 1, channels, height, width).items()
            if op == "Conv"}


def select_int8_nodes(source: Path, calibration: CalibrationSet, held_out: CalibrationSet, *, method: str = "minmax",
                      mean_limit: float = SELECT_MEAN_PX, off_limit: float = SELECT_OFF_BY_1PX,
                      fp32_nodes: tuple[str, ...] | None = None) -> tuple[str, ...]:
    """Greedy, the costliest Conv node first: quantize it too where the ``held_out`` inputs' error against fp32
    stays within ``mean_limit`` px mean and ``off_limit`` share of pixels off by > 1 px -> the nodes kept int8."""
    source = Path(source)
    proto, metadata = read_fp32_model(source)
    candidates = check_options(proto, method, default_fp32_nodes(proto) if fp32_nodes is None else fp32_nodes)
    macs = conv_macs(source, metadata.in_channels)
    chosen: list[str] = []
    with Scratch("quantize") as scratch:
        exact = _disparities(source, held_out)
        graph = Path(scratch) / "trial.onnx"
        for node in sorted(candidates, key=lambda name: -macs[name]):
            _quantize_graph(source, graph, calibration, method, (*chosen, node))
            errors = np.stack([np.abs(int8 - fp32) for int8, fp32 in zip(_disparities(graph, held_out), exact)])
            if errors.mean() <= mean_limit and (errors > 1).mean() <= off_limit:
                chosen.append(node)
    return tuple(name for name in candidates if name in chosen)


def quantize_selected(source: Path, output: Path, calibration: CalibrationSet, held_out: CalibrationSet, *,
                      method: str = "minmax",
                      fp32_nodes: tuple[str, ...] | None = None) -> tuple[tuple[str, ...], QuantizeReport]:
    """``select_int8_nodes``, then ``quantize_model`` with every other Conv node fp32 -> (the int8 nodes, its
    report); QuantizationError where no node keeps the held-out scenes within the limits."""
    chosen = select_int8_nodes(source, calibration, held_out, method=method, fp32_nodes=fp32_nodes)
    if not chosen:
        raise QuantizationError(f"{source}: no Conv node keeps the held-out scenes within half the budget alone")
    proto, _ = read_fp32_model(source)
    others = tuple(name for name in conv_nodes(proto) if name not in chosen)
    return chosen, quantize_model(source, output, calibration, method=method, fp32_nodes=others)


def node_sensitivity(source: Path, calibration: CalibrationSet, evaluation: CalibrationSet, *, method: str = "minmax",
                     nodes: tuple[str, ...] | None = None) -> list[tuple[str, float, float]]:
    """Quantize one Conv node at a time (``nodes``, default every one) -> (node, mean |d - d_fp32| px, share of
    pixels off by > 1 px) on the ``evaluation`` inputs, in graph order."""
    proto, _ = read_fp32_model(source)
    convs = conv_nodes(proto)
    check_options(proto, method, tuple(name for name in nodes or () if name not in convs))
    rows = []
    with Scratch("quantize") as scratch:
        exact = _disparities(Path(source), evaluation)
        for node in (name for name in convs if nodes is None or name in nodes):
            graph = Path(scratch) / "one.onnx"
            _quantize_graph(Path(source), graph, calibration, method, (node,))
            errors = np.stack([np.abs(int8 - fp32) for int8, fp32 in zip(_disparities(graph, evaluation), exact)])
            rows.append((node, float(errors.mean()), float((errors > 1).mean())))
    return rows
