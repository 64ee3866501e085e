"""backends.profile: the one reader of ONNX Runtime's trace, multiply-accumulates from shapes, per-layer tables."""
import json
import tempfile
from pathlib import Path

import numpy as np
import pytest

from dmn_runtime import load_model
from dmn_runtime.backends.flops import graph_macs, node_macs as graph_node_macs
from dmn_runtime.backends.profile import Layer, NodeEvent, aggregate, node_macs, read_trace
from dmn_runtime.registry import bundled_file

from ...helpers import EXACT


def node(name, ts, dur, op="Conv", inputs=([1, 3, 8, 8], [16, 3, 5, 5]), output=(1, 16, 8, 8)):
    return {"cat": "Node", "name": f"{name}_kernel_time", "ts": ts, "dur": dur,
            "args": {"op_name": op, "input_type_shape": [{"float": list(shape)} for shape in inputs],
                     "output_type_shape": [{"float": list(output)}]}}


def test_a_trace_is_read_as_each_runs_node_events_in_order(tmp_path):
    events = [{"cat": "Session", "name": "model_loading_uri", "ts": 0, "dur": 5},
              {"cat": "Session", "name": "model_run", "ts": 100, "dur": 50}, node("a", 110, 7), node("b", 120, 3),
              {"cat": "Session", "name": "model_run", "ts": 200, "dur": 50}, node("a", 210, 9),
              node("stray", 400, 1)]  # outside every run: not one of them
    (tmp_path / "trace.json").write_text(json.dumps(events))
    runs = read_trace(tmp_path / "trace.json")
    assert [[(event.name, event.microseconds) for event in run] for run in runs] == [[("a", 7.0), ("b", 3.0)],
                                                                                     [("a", 9.0)]]
    assert runs[0][0] == NodeEvent("a", "Conv", 7.0, ((1, 3, 8, 8), (16, 3, 5, 5)), ((1, 16, 8, 8),))


@pytest.mark.parametrize("op, inputs, outputs, macs", [
    ("Conv", ((1, 3, 8, 8), (16, 3, 5, 5)), ((1, 16, 8, 8),), 16 * 64 * 75),
    ("Conv", ((1, 16, 8, 8), (16, 1, 3, 3)), ((1, 16, 8, 8),), 16 * 64 * 9),  # depthwise: weight [O, I/group, ...]
    ("ConvTranspose", ((1, 4, 8, 8), (4, 2, 3, 3)), ((1, 2, 10, 10),), 4 * 64 * 18),
    ("MatMul", ((2, 5, 7),), ((2, 5, 3),), 30 * 7),
    ("Relu", ((1, 16, 8, 8),), ((1, 16, 8, 8),), 0),
])
def test_multiply_accumulates_follow_the_shapes(op, inputs, outputs, macs):
    assert node_macs(op, inputs, outputs) == macs


def test_a_profile_leaves_out_its_first_run_and_ranks_its_layers():
    runs = [[Layer("a", "Conv", "k", 100.0, 10 ** 9), Layer("b", "Relu", "k", 100.0, 0)],
            [Layer("a", "Conv", "k", 30.0, 10 ** 9), Layer("b", "Relu", "k", 10.0, 0)],
            [Layer("a", "Conv", "k", 30.0, 10 ** 9), Layer("b", "Relu", "k", 10.0, 0)]]
    profile = aggregate("onnxruntime", (1, 3, 64, 64), runs)
    assert (profile.runs, profile.frame_ms) == (2, 40.0)
    rows = profile.rows()
    assert [(row["layer"], row["ms"], row["share"]) for row in rows] == [("a", 30.0, 75.0), ("b", 10.0, 25.0)]
    assert rows[0]["gmac"] == 1.0 and rows[0]["gflops"] == pytest.approx(2 / 0.030)
    assert rows[1]["gflops"] is None
    assert [row["layer"] for row in profile.rows(top=1)] == ["a", "(1 more)"]


def test_the_graphs_count_is_the_sum_of_its_nodes():
    path = bundled_file("kitti2015")
    counted = graph_node_macs(path, 1, 1, 32, 48)
    assert {op for op, _ in counted.values()} == {"Conv"}
    assert graph_macs(path, 1, 1, 32, 48) == sum(count for _, count in counted.values()) > 0


def test_an_onnxruntime_profile_covers_the_runs_at_the_last_shape():
    model = load_model("kitti2015", provider="cpu", profile=True, **EXACT)
    small, frame = np.zeros((1, 1, 16, 16), np.float32), np.zeros((1, 1, 32, 48), np.float32)
    model.run_arrays(small, small)
    for _ in range(3):
        model.run_arrays(frame, frame)
    profile = model.session.end_profiling()
    assert (profile.backend, profile.shape, profile.runs) == ("onnxruntime", (1, 1, 32, 48), 2)
    assert profile.trace.is_file() and sum(layer.macs for layer in profile.layers) > 0
    # ONNX Runtime's trace lies in the temporary folder, not in the caller's working folder
    assert profile.trace.parent == Path(tempfile.gettempdir())
    profile.trace.unlink()
    assert sum(row["share"] for row in profile.rows()) == pytest.approx(100)
