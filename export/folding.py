"""Constant folding of a static graph: what a fixed input shape makes constant is computed once, at export.

With N, H and W fixed, the shape arithmetic of the graph (sizes, paddings, the gather indices of the fast
rewrite, the masks of the padded border) has only constant inputs. torch's exporter folds most of it; what it
leaves (``ConstantOfShape`` and what follows from it) is evaluated here with ONNX's reference evaluator, so that
runtimes which cannot evaluate constant subgraphs themselves (OpenCV 4's DNN importer, a TensorRT engine's
builder) see none. A node is folded when its outputs are vectors (at most one dimension above 1): a map of
H x W values stays a node to compute at run time rather than bloat the file.
"""
from __future__ import annotations

from typing import Any

import numpy as np

# Ops that compute a shape, or from one: none may remain in a static graph.
SHAPE_OPS = frozenset({"Shape", "Size", "Range", "ConstantOfShape"})


def _is_vector(value: np.ndarray) -> bool:
    return sum(dim > 1 for dim in value.shape) <= 1


def _evaluate(node: Any, constants: dict[str, np.ndarray], opsets: Any) -> list[np.ndarray]:
    """One node on constant inputs -> its outputs, by ONNX's reference evaluator."""
    import onnx
    from onnx.reference import ReferenceEvaluator

    names = [name for name in node.input if name]
    graph = onnx.helper.make_graph(
        [node], "fold", [onnx.helper.make_tensor_value_info(name, onnx.TensorProto.UNDEFINED, None) for name in names],
        [onnx.helper.make_tensor_value_info(name, onnx.TensorProto.UNDEFINED, None) for name in node.output])
    evaluator = ReferenceEvaluator(onnx.helper.make_model(graph, opset_imports=opsets))
    return [np.asarray(value) for value in evaluator.run(None, {name: constants[name] for name in names})]


def fold_constants(model_proto: Any) -> None:
    """Fold, in place, every node of ``model_proto`` (onnx.ModelProto, nodes in topological order) whose inputs are
    all constants and whose outputs are vectors into initializers; drop the initializers nothing reads then."""
    from onnx import numpy_helper

    graph = model_proto.graph
    constants = {tensor.name: numpy_helper.to_array(tensor) for tensor in graph.initializer}
    kept = []
    for node in graph.node:
        if node.op_type == "Constant" and len(node.attribute) == 1 and node.attribute[0].name == "value":
            constants[node.output[0]] = numpy_helper.to_array(node.attribute[0].t)
            continue
        if all(not name or name in constants for name in node.input):
            outputs = _evaluate(node, constants, model_proto.opset_import)
            if all(_is_vector(value) for value in outputs):
                constants.update(zip(node.output, outputs))
                continue
        kept.append(node)
    read = {name for node in kept for name in node.input} | {value.name for value in graph.output}
    del graph.node[:]
    graph.node.extend(kept)
    del graph.initializer[:]
    graph.initializer.extend(numpy_helper.from_array(value, name) for name, value in constants.items() if name in read)
