"""The refinement head written as ONNX nodes, op for op as ``head.RefineHead.forward``, and merged with a base
DenseMapNet ONNX model into one adapted model: inputs ``left``, ``right`` -> outputs ``disparity`` and
``confidence``.

Writing the nodes directly takes milliseconds, where ``torch.onnx.export`` of the head's 48-shift cost volume with
symbolic sizes takes minutes on two cores: an adaptation with a five-minute budget cannot spend them. The base
graph is taken as it is (a bundled or dmn-export file, already verified against PyTorch); ``verify`` holds the
merged graph to ``RefineHead`` on the base's own output.
"""
from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import torch

from dmn_runtime.contract import CONFIDENCE_NAME, INPUT_NAMES, OUTPUT_NAME

from dmn_export.adapt.head import BOX, COST_GAIN, LUMA, PEAK_CLAMP, QUARTER, RESIDUAL_GAIN, RefineHead

BASE_PREFIX = "base/"
HEAD_PREFIX = "head/"
BASE_OUTPUT = BASE_PREFIX + OUTPUT_NAME
INT64_MAX = np.iinfo(np.int64).max
NORMALIZE_EPS = 1e-12  # torch.nn.functional.normalize's default


class _Builder:
    """Accumulates nodes and initializers under one name prefix."""

    def __init__(self, prefix: str):
        import onnx

        self.helper, self.numpy_helper = onnx.helper, onnx.numpy_helper
        self.prefix, self.nodes, self.initializers = prefix, [], []
        self._names = itertools.count()

    def name(self, hint: str) -> str:
        return f"{self.prefix}{hint}_{next(self._names)}"

    def constant(self, value: np.ndarray | float | list, hint: str = "const", dtype=np.float32) -> str:
        name = self.name(hint)
        self.initializers.append(self.numpy_helper.from_array(np.asarray(value, dtype=dtype), name))
        return name

    def op(self, op_type: str, inputs: list[str], hint: str | None = None, outputs: int = 1,
           output_names: list[str] | None = None, **attributes: Any) -> str | list[str]:
        names = output_names or [self.name(hint or op_type.lower()) for _ in range(outputs)]
        self.nodes.append(self.helper.make_node(op_type, inputs, names, name=self.name(op_type), **attributes))
        return names[0] if outputs == 1 else names

    def conv(self, layer: torch.nn.Conv2d, x: str, relu: bool = False) -> str:
        weight = self.constant(layer.weight.detach().numpy(), "weight")
        bias = self.constant(layer.bias.detach().numpy(), "bias")
        pad_h, pad_w = layer.padding
        y = self.op("Conv", [x, weight, bias], kernel_shape=list(layer.kernel_size), strides=list(layer.stride),
                    dilations=list(layer.dilation), pads=[pad_h, pad_w, pad_h, pad_w])
        return self.op("Relu", [y]) if relu else y

    def sequential(self, layers: torch.nn.Sequential, x: str) -> str:
        modules = list(layers)
        for index, module in enumerate(modules):
            if isinstance(module, torch.nn.Conv2d):
                following = modules[index + 1] if index + 1 < len(modules) else None
                x = self.conv(module, x, relu=isinstance(following, torch.nn.ReLU))
        return x

    def shape_dim(self, x: str, axis: int) -> str:
        """int64 [1]: dimension ``axis`` of ``x``."""
        shape = self.op("Shape", [x])
        return self.op("Gather", [shape, self.constant([axis], "axis", np.int64)], axis=0)

    def reduce(self, op_type: str, x: str) -> str:
        """ReduceSum/Max/L2 over the channel axis, kept."""
        return self.op(op_type, [x, self.constant([1], "axes", np.int64)], keepdims=1)


def _gray(builder: _Builder, image: str, channels: int) -> str:
    if channels == 1:
        return image
    weight = builder.constant(np.asarray(LUMA, np.float32).reshape(1, 3, 1, 1), "luma")
    return builder.op("Conv", [image, weight], kernel_shape=[1, 1])


def _features(builder: _Builder, head: RefineHead, gray: str) -> str:
    patches = builder.conv(head.embed, gray)
    x = builder.op("Add", [patches, builder.sequential(head.feature_convs, builder.op("Relu", [patches]))])
    norm = builder.op("Max", [builder.reduce("ReduceL2", x), builder.constant(NORMALIZE_EPS)])
    return builder.op("Div", [x, norm])


def _volume(builder: _Builder, head: RefineHead, left: str, right: str) -> str:
    """The correlation at every shift: per shift, the right features' window times the left features, summed over
    the channels, then the shifts' maps concatenated. Small tensors that stay in cache: one large product of every
    shift (64 MB at 1024x436) was 5 % slower in ONNX Runtime and OpenVINO, whose reference Concat copied it."""
    config = head.config
    span = (config.cells - 1) * head.step
    padded = builder.op("Pad", [right, builder.constant([0, 0, 0, span, 0, 0, 0, 0], "pads", np.int64)])
    maps = []
    for shift in range(0, span + 1, head.step):
        window = builder.op("Slice", [padded, builder.constant([span - shift], "start", np.int64),
                                      builder.constant([-shift if shift else INT64_MAX], "end", np.int64),
                                      builder.constant([3], "axis", np.int64)])
        maps.append(builder.reduce("ReduceSum", builder.op("Mul", [window, left])))
    return builder.op("Concat", maps, axis=1)


def _softmax(builder: _Builder, logits: str) -> str:
    """Softmax over the channel axis as its arithmetic (ONNX Runtime's Softmax on a non-last axis transposes)."""
    exponent = builder.op("Exp", [builder.op("Sub", [logits, builder.reduce("ReduceMax", logits)])])
    return builder.op("Div", [exponent, builder.reduce("ReduceSum", exponent)])


def _coarse(builder: _Builder, head: RefineHead, left_features: str, volume: str, base: str) -> tuple[str, str]:
    config = head.config
    scale = config.max_disparity
    base_quarter = builder.op("AveragePool", [base], kernel_shape=[QUARTER, QUARTER], strides=[QUARTER, QUARTER])
    shifts = builder.constant((np.arange(config.cells, dtype=np.float32) * config.cell_px).reshape(1, -1, 1, 1),
                              "shifts")
    box = builder.op("AveragePool", [volume], kernel_shape=[BOX, BOX], strides=[1, 1], pads=[BOX // 2] * 4,
                     count_include_pad=0)
    normalised_base = builder.op("Mul", [base_quarter, builder.constant(1 / scale)])
    correction = builder.sequential(head.aggregate,
                                    builder.op("Concat", [volume, left_features, normalised_base], axis=1))
    prior = builder.op("Mul", [builder.op("Abs", [builder.op("Sub", [shifts, base_quarter])]),
                               builder.constant(float(head.prior_weight.detach()))])
    matched = builder.op("Mul", [box, builder.constant(float(head.gain.detach()))])
    logits = builder.op("Add", [builder.op("Sub", [matched, prior]), correction])
    probability = _softmax(builder, logits)
    coarse = builder.reduce("ReduceSum", builder.op("Mul", [probability, shifts]))
    return coarse, builder.reduce("ReduceMax", probability)


def _upsampled(builder: _Builder, left_gray: str, coarse: str, peak: str) -> tuple[str, str]:
    """x4 bilinear (half-pixel, as torch's align_corners=False), then edge-padded to the input's H x W."""
    both = builder.op("Concat", [coarse, peak], axis=1)
    scales = builder.constant([1, 1, QUARTER, QUARTER], "scales")
    up = builder.op("Resize", [both, "", scales], mode="linear", coordinate_transformation_mode="half_pixel")
    four = builder.constant([QUARTER], "four", np.int64)
    extra = [builder.op("Sub", [builder.shape_dim(left_gray, axis),
                                builder.op("Mul", [builder.shape_dim(coarse, axis), four])]) for axis in (2, 3)]
    zeros = builder.constant([0, 0, 0, 0, 0, 0], "zeros", np.int64)
    pads = builder.op("Concat", [zeros, *extra], axis=0)
    padded = builder.op("Pad", [up, pads], mode="edge")
    return builder.op("Split", [padded, builder.constant([1, 1], "split", np.int64)], outputs=2, axis=1)


def _grid(builder: _Builder, left_gray: str, coarse: str) -> str:
    """-> GridSample's grid [N, H, W, 2]: (x - coarse, y) normalised to [-1, 1] (align_corners)."""
    as_float = lambda x: builder.op("Cast", [x], to=1)  # noqa: E731
    height, width = (as_float(builder.shape_dim(left_gray, axis)) for axis in (2, 3))
    one, two = builder.constant([1.0]), builder.constant([2.0])
    zero = builder.constant(0.0)
    columns = builder.op("Range", [zero, builder.op("Squeeze", [width]), builder.constant(1.0)])
    rows = builder.op("Range", [zero, builder.op("Squeeze", [height]), builder.constant(1.0)])
    columns = builder.op("Reshape", [columns, builder.constant([1, 1, 1, -1], "shape", np.int64)])
    rows = builder.op("Reshape", [rows, builder.constant([1, 1, -1, 1], "shape", np.int64)])
    x_step = builder.op("Div", [two, builder.op("Sub", [width, one])])
    y_step = builder.op("Div", [two, builder.op("Sub", [height, one])])
    grid_x = builder.op("Sub", [builder.op("Mul", [builder.op("Sub", [columns, coarse]), x_step]), one])
    grid_y = builder.op("Sub", [builder.op("Mul", [rows, y_step]), one])
    grid_y = builder.op("Expand", [grid_y, builder.op("Shape", [grid_x])])
    return builder.op("Transpose", [builder.op("Concat", [grid_x, grid_y], axis=1)], perm=[0, 2, 3, 1])


def _shifted(builder: _Builder, image: str, offset: int) -> str:
    """``head.shifted``: the image at (x - offset, y), its edge column repeated."""
    if offset == 0:
        return image
    start, end, pads = ((0, -offset, [0, 0, 0, offset, 0, 0, 0, 0]) if offset > 0
                        else (-offset, INT64_MAX, [0, 0, 0, 0, 0, 0, 0, -offset]))
    cut = builder.op("Slice", [image, builder.constant([start], "start", np.int64),
                               builder.constant([end], "end", np.int64), builder.constant([3], "axis", np.int64)])
    return builder.op("Pad", [cut, builder.constant(pads, "pads", np.int64)], mode="edge")


def _costs(builder: _Builder, head: RefineHead, left_gray: str, right_gray: str, coarse: str) -> list[str]:
    warped = builder.op("GridSample", [right_gray, _grid(builder, left_gray, coarse)], mode="bilinear",
                        padding_mode="border", align_corners=1)
    costs = []
    for offset in head.config.offsets:
        error = builder.op("Abs", [builder.op("Sub", [left_gray, _shifted(builder, warped, offset)])])
        pooled = builder.op("AveragePool", [error], kernel_shape=[3, 3], strides=[1, 1], pads=[1, 1, 1, 1],
                            count_include_pad=0)
        costs.append(builder.op("Mul", [pooled, builder.constant(COST_GAIN)]))
    return costs


def head_nodes(head: RefineHead, channels: int, base: str) -> _Builder:
    """The head's nodes reading ``left``, ``right`` and the base disparity ``base`` (px) and writing
    ``disparity`` and ``confidence``; ``RefineHead.forward`` op for op (eval mode)."""
    builder = _Builder(HEAD_PREFIX)
    scale = head.config.max_disparity
    left_gray, right_gray = (_gray(builder, name, channels) for name in INPUT_NAMES)
    left_features, right_features = (_features(builder, head, gray) for gray in (left_gray, right_gray))
    volume = _volume(builder, head, left_features, right_features)
    coarse, peak = _coarse(builder, head, left_features, volume, base)
    coarse, peak = _upsampled(builder, left_gray, coarse, peak)
    costs = _costs(builder, head, left_gray, right_gray, coarse)
    inverse_scale = builder.constant(1 / scale)
    fine_in = builder.op("Concat", [builder.op("Sub", [left_gray, builder.constant(0.5)]),
                                    builder.op("Mul", [coarse, inverse_scale]), *costs, peak,
                                    builder.op("Mul", [base, inverse_scale])], axis=1)
    refined = builder.sequential(head.refine, fine_in)
    residual, correction = builder.op("Split", [refined, builder.constant([1, 1], "split", np.int64)], outputs=2,
                                      axis=1)
    certain = builder.op("Clip", [peak, builder.constant(PEAK_CLAMP), builder.constant(1 - PEAK_CLAMP)])
    odds = builder.op("Sub", [builder.op("Log", [certain]),
                              builder.op("Log", [builder.op("Sub", [builder.constant(1.0), certain])])])
    logit = builder.op("Add", [odds, correction])
    disparity = builder.op("Add", [coarse, builder.op("Mul", [residual, builder.constant(RESIDUAL_GAIN)])])
    builder.op("Clip", [disparity, builder.constant(0.0), builder.constant(scale)], output_names=[OUTPUT_NAME])
    builder.op("Sigmoid", [logit], output_names=[CONFIDENCE_NAME])
    return builder


def _renamed_base(base: Any) -> tuple[list, list]:
    """The base graph's nodes and initializers with every tensor but the inputs under BASE_PREFIX."""
    import onnx

    keep = set(INPUT_NAMES)
    rename = lambda name: name if name in keep or not name else BASE_PREFIX + name  # noqa: E731
    nodes = []
    for node in base.graph.node:
        copy = onnx.NodeProto()
        copy.CopyFrom(node)
        copy.input[:] = [rename(name) for name in node.input]
        copy.output[:] = [rename(name) for name in node.output]
        copy.name = rename(node.name)
        nodes.append(copy)
    initializers = []
    for tensor in base.graph.initializer:
        copy = onnx.TensorProto()
        copy.CopyFrom(tensor)
        copy.name = rename(tensor.name)
        initializers.append(copy)
    return nodes, initializers


def adapted_graph(base: Any, head: RefineHead, channels: int) -> Any:
    """A base DenseMapNet ModelProto and a trained head -> the adapted ModelProto (no metadata yet): inputs as the
    base's, outputs ``disparity`` and ``confidence``, float32 [N, 1, H, W] with the inputs' symbolic N, H, W."""
    import onnx

    head = head.eval()
    nodes, initializers = _renamed_base(base)
    built = head_nodes(head, channels, BASE_OUTPUT)
    dims = [dim.dim_param for dim in base.graph.input[0].type.tensor_type.shape.dim]
    outputs = [onnx.helper.make_tensor_value_info(name, onnx.TensorProto.FLOAT, [dims[0], 1, dims[2], dims[3]])
               for name in (OUTPUT_NAME, CONFIDENCE_NAME)]
    graph = onnx.helper.make_graph([*nodes, *built.nodes], "densemapnet_adapted", list(base.graph.input), outputs,
                                   [*initializers, *built.initializers])
    model = onnx.helper.make_model(graph, opset_imports=list(base.opset_import), producer_name="dmn-adapt")
    model.ir_version = base.ir_version
    return model
