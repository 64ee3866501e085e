"""Multiply-accumulates of an ONNX graph at a given input size, from ONNX Runtime's own record of every
node's input and output shapes (one profiled run, graph optimisations off); needs no ``onnx`` package."""
from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

COUNTED = ("Conv", "ConvTranspose", "MatMul", "Gemm")


def _node_macs(op: str, inputs: list[tuple[int, ...]], output: tuple[int, ...]) -> int:
    """inputs = [data, weight, ...] as ONNX Runtime records them (MatMul's constant operand may be left out)."""
    data = inputs[0]
    if op in ("MatMul", "Gemm"):
        return int(np.prod(output)) * int(data[-1])  # K = last dim of A
    weight = inputs[1]
    if op == "Conv":
        return int(np.prod(output)) * int(np.prod(weight[1:]))  # weight [O, I/group, kh, kw]
    return int(np.prod(data)) * int(np.prod(weight[1:]))  # ConvTranspose: weight [I, O/group, kh, kw]


def node_macs(model_path: Path, batch: int, channels: int, height: int, width: int) -> dict[str, tuple[str, int]]:
    """Model file and input size -> {node name: (op type, multiply-accumulates per run of the whole batch)} of
    every counted node (COUNTED)."""
    import onnxruntime

    from dmn_runtime.backends.onnxruntime_session import LOG_SEVERITY

    with tempfile.TemporaryDirectory(prefix="dmn-flops-") as scratch:
        options = onnxruntime.SessionOptions()
        options.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_DISABLE_ALL
        options.enable_profiling = True
        options.profile_file_prefix = str(Path(scratch) / "macs")
        options.log_severity_level = LOG_SEVERITY
        session = onnxruntime.InferenceSession(str(model_path), options, providers=["CPUExecutionProvider"])
        frame = np.zeros((batch, channels, height, width), np.float32)
        session.run(None, {"left": frame, "right": frame})
        with open(session.end_profiling()) as handle:
            events = json.load(handle)
    macs = {}
    for event in events:
        args = event.get("args", {})
        if event.get("cat") != "Node" or args.get("op_name") not in COUNTED or "output_type_shape" not in args:
            continue
        inputs = [tuple(next(iter(entry.values()))) for entry in args["input_type_shape"]]
        output = tuple(next(iter(args["output_type_shape"][0].values())))
        macs[event["name"].removesuffix("_kernel_time")] = (args["op_name"],
                                                            _node_macs(args["op_name"], inputs, output))
    return macs


def graph_macs(model_path: Path, batch: int, channels: int, height: int, width: int) -> int:
    """Model file and input size -> multiply-accumulates per run of the whole batch."""
    return sum(count for _, count in node_macs(model_path, batch, channels, height, width).values())
