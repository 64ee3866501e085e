"""Multiply-accumulates of an ONNX graph at a given input size, from ONNX Runtime's own record of every
node's input and output shapes (one profiled run, graph optimisations off, read by ``profile.read_trace``); needs
no ``onnx`` package."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from dmn_runtime.backends.profile import COUNTED, node_macs as macs_of, read_trace
from dmn_runtime.io.scratch import Scratch


def node_macs(model_path: Path, batch: int, channels: int, height: int, width: int) -> dict[str, tuple[str, int]]:
    """Model file and input size -> {node name: (op type, multiply-accumulates per run of the whole batch)} of
    every counted node (COUNTED), by the graph's own node names."""
    import onnxruntime

    from dmn_runtime.backends.onnxruntime_session import LOG_SEVERITY

    with Scratch("flops") as scratch:
        options = onnxruntime.SessionOptions()
        options.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_DISABLE_ALL
        options.enable_profiling = True
        options.profile_file_prefix = str(Path(scratch) / "macs")
        options.log_severity_level = LOG_SEVERITY
        session = onnxruntime.InferenceSession(str(model_path), options, providers=["CPUExecutionProvider"])
        frame = np.zeros((batch, channels, height, width), np.float32)
        session.run(None, {"left": frame, "right": frame})
        [run] = read_trace(Path(session.end_profiling()))
    return {event.name: (event.op, macs_of(event.op, event.inputs, event.outputs)) for event in run
            if event.op in COUNTED and event.outputs}


def graph_macs(model_path: Path, batch: int, channels: int, height: int, width: int) -> int:
    """Model file and input size -> multiply-accumulates per run of the whole batch."""
    return sum(count for _, count in node_macs(model_path, batch, channels, height, width).values())
