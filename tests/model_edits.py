"""Edited copies of a bundled model's graph, as a fuzzer made them: each edit (proto, onnx) -> None changes the
proto in place."""


def _retype(proto, onnx, elem_type: int) -> None:
    """Append a Cast of the graph's output to ``elem_type``."""
    _append(proto, onnx, onnx.helper.make_node("Cast", ["scaled"], ["disparity"], to=elem_type))
    proto.graph.output[0].type.tensor_type.elem_type = elem_type


def _halve(proto, onnx) -> None:
    """Append a 2x2 MaxPool of stride 2: the output is half the input's size."""
    _append(proto, onnx, onnx.helper.make_node("MaxPool", ["scaled"], ["disparity"], kernel_shape=[2, 2],
                                               strides=[2, 2]))
    dims = proto.graph.output[0].type.tensor_type.shape.dim
    dims[2].dim_param, dims[3].dim_param = "half_height", "half_width"


def _append(proto, onnx, node) -> None:
    for old in proto.graph.node:
        old.output[:] = ["scaled" if name == "disparity" else name for name in old.output]
    proto.graph.node.append(node)


def _set_metadata(proto, onnx, **change) -> None:
    properties = {entry.key: entry.value for entry in proto.metadata_props}
    del proto.metadata_props[:]
    onnx.helper.set_model_props(proto, {**properties, **{key: str(value) for key, value in change.items()}})


def _scale(proto, onnx, factor: float) -> None:
    """Append a Mul of the graph's output by ``factor`` (NaN: every output NaN)."""
    proto.graph.initializer.append(onnx.helper.make_tensor("factor", onnx.TensorProto.FLOAT, [], [factor]))
    _append(proto, onnx, onnx.helper.make_node("Mul", ["scaled", "factor"], ["disparity"]))


def _rename(proto, onnx) -> None:
    """Name the graph's output "depth" instead of the contract's "disparity"."""
    for node in proto.graph.node:
        node.output[:] = ["depth" if name == "disparity" else name for name in node.output]
    proto.graph.output[0].name = "depth"


def _flatten_by_64(proto, onnx) -> None:
    """Reshape the output to [-1, 64] and back: the graph runs where N x H x W is a multiple of 64 (8x8, the probe
    at load), and fails at run time elsewhere."""
    proto.graph.initializer.append(onnx.helper.make_tensor("by_64", onnx.TensorProto.INT64, [2], [-1, 64]))
    _append(proto, onnx, onnx.helper.make_node("Shape", ["scaled"], ["shape"]))
    proto.graph.node.extend([onnx.helper.make_node("Reshape", ["scaled", "by_64"], ["flat"]),
                             onnx.helper.make_node("Reshape", ["flat", "shape"], ["disparity"])])


# Edits of the bundled kitti2015 model (gray input, max disparity 171.43 px) that a fuzzer made
EDITS = {
    "nan": lambda proto, onnx: _scale(proto, onnx, float("nan")),
    "times_1000": lambda proto, onnx: _scale(proto, onnx, 1000.0),
    "renamed": _rename,
    "int64": lambda proto, onnx: _retype(proto, onnx, onnx.TensorProto.INT64),
    "float16": lambda proto, onnx: _retype(proto, onnx, onnx.TensorProto.FLOAT16),
    "half_size": _halve,
    "fails_off_64": _flatten_by_64,
    "max_disparity_3": lambda proto, onnx: _set_metadata(proto, onnx, max_disparity=3),
    "max_disparity_1e-30": lambda proto, onnx: _set_metadata(proto, onnx, max_disparity="1e-30"),
    "max_disparity_1e38": lambda proto, onnx: _set_metadata(proto, onnx, max_disparity="1e38"),
}
