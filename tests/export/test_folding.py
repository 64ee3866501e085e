import numpy as np
import onnx
import onnxruntime
from onnx import TensorProto, helper, numpy_helper

from dmn_export.folding import SHAPE_OPS, fold_constants


def border_graph() -> onnx.ModelProto:
    """x [1, 1, 4, 6] + the border of a 2x2 map padded to 4x6 (1, 1 rows and 2, 2 columns): what a static export of
    the fast graph leaves, ConstantOfShape and Pad of vectors and their outer Max."""
    vector = lambda name, values: numpy_helper.from_array(np.array(values, np.int64), name)
    nodes = [helper.make_node("ConstantOfShape", ["two"], ["zeros"]),
             helper.make_node("Pad", ["zeros", "rows_pad", "one"], ["rows"]),
             helper.make_node("Pad", ["zeros", "columns_pad", "one"], ["columns"]),
             helper.make_node("Unsqueeze", ["rows", "last"], ["rows_2d"]),
             helper.make_node("Max", ["rows_2d", "columns"], ["border"]),
             helper.make_node("Add", ["x", "border"], ["y"])]
    value = helper.make_tensor_value_info
    graph = helper.make_graph(nodes, "border", [value("x", TensorProto.FLOAT, [1, 1, 4, 6])],
                              [value("y", TensorProto.FLOAT, [1, 1, 4, 6])],
                              [vector("two", [2]), vector("rows_pad", [1, 1]), vector("columns_pad", [2, 2]),
                               vector("last", [1]), numpy_helper.from_array(np.array(1, np.float32), "one")])
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)], ir_version=9)


def run(proto: onnx.ModelProto, x: np.ndarray) -> np.ndarray:
    session = onnxruntime.InferenceSession(proto.SerializeToString(), providers=["CPUExecutionProvider"])
    return session.run(None, {"x": x})[0]


def test_vectors_of_constants_are_folded_and_a_map_is_left_to_compute():
    proto, x = border_graph(), np.random.default_rng(0).random((1, 1, 4, 6), np.float32)
    expected = run(proto, x)
    fold_constants(proto)
    assert [node.op_type for node in proto.graph.node] == ["Max", "Add"]
    assert not {node.op_type for node in proto.graph.node} & SHAPE_OPS
    assert sorted(tensor.name for tensor in proto.graph.initializer) == ["columns", "rows_2d"]
    np.testing.assert_array_equal(run(proto, x), expected)
