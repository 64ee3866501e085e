import numpy as np
from ..helpers import onnx
import pytest

from dmn_bench.presets import claim_for
from dmn_runtime.io.reports import format_table
from dmn_runtime.backends.flops import graph_macs
from dmn_bench.harness import ROW_COLUMNS, Budget, make_row, time_alternating, time_calls


def test_a_rows_latency_percentiles_interpolate_between_order_statistics():
    row = make_row("64x32", np.arange(1, 101) / 1000, batch=1, provider="cpu", threads=1, variant="dmn",
                   model="driving")  # 1 .. 100 ms
    assert (row.p50_ms, row.p90_ms, row.p99_ms) == (pytest.approx(50.5), pytest.approx(90.1), pytest.approx(99.01))


def test_a_row_turns_timings_into_throughput_claim_ratio_and_gflops():
    row = make_row("1024x436", np.array([0.1, 0.1, 0.2, 0.1]), batch=2, provider="cpu", threads=2, variant="dmn",
                   model="sintel", end_to_end=np.array([0.2, 0.2]), macs_per_frame=5_000_000_000)
    assert row.hz == pytest.approx(2 * 4 / 0.5)
    assert row.hz_end_to_end == pytest.approx(2 * 2 / 0.4)
    assert (row.claim_hz, row.ratio_to_claim) == (35.0, pytest.approx(16 / 35))
    assert (row.gflop_per_frame, row.gflops_achieved) == (10.0, pytest.approx(160.0))


def test_a_resolution_without_a_claim_has_null_claim_fields():
    row = make_row("1280x720", np.array([0.5]), batch=1, provider="cpu", threads=2, variant="dmn", model="driving")
    assert (row.claim_hz, row.ratio_to_claim, row.gflop_per_frame, row.hz_end_to_end) == (None, None, None, None)


@pytest.mark.parametrize("resolution, hz, model", [("960x540", 30, "driving"), ("1024x436", 35, "sintel"),
                                                   ("1224x200", 66, "kitti2015")])
def test_the_papers_claims(resolution, hz, model):
    assert (claim_for(resolution).claim_hz, claim_for(resolution).model) == (hz, model)


def test_time_calls_counts_iterations_after_warmup():
    calls = []
    seconds = time_calls(lambda: calls.append(1), Budget(warmup=2, iterations=5))
    assert (len(seconds), len(calls)) == (5, 7)


def test_time_alternating_gives_each_variant_its_share_in_turns():
    order = []
    times = time_alternating({"a": lambda: order.append("a"), "b": lambda: order.append("b")},
                             Budget(warmup=0, iterations=2), rounds=2)
    assert {name: len(value) for name, value in times.items()} == {"a": 2, "b": 2}
    assert order == ["a", "b", "a", "b"]


@pytest.mark.onnx
def test_graph_macs_counts_conv_and_matmul_work(tmp_path):
    helper = onnx.helper
    weight = helper.make_tensor("w", onnx.TensorProto.FLOAT, [4, 3, 3, 3], np.zeros(108, np.float32))
    matrix = helper.make_tensor("m", onnx.TensorProto.FLOAT, [4, 5], np.zeros(20, np.float32))
    nodes = [helper.make_node("Conv", ["left", "w"], ["c"], pads=[1, 1, 1, 1]),
             helper.make_node("Conv", ["right", "w"], ["right_c"], pads=[1, 1, 1, 1]),
             helper.make_node("Add", ["c", "right_c"], ["s"]),
             helper.make_node("Transpose", ["s"], ["t"], perm=[0, 2, 3, 1]),
             helper.make_node("MatMul", ["t", "m"], ["disparity"])]
    value = lambda name, shape: helper.make_tensor_value_info(name, onnx.TensorProto.FLOAT, shape)  # noqa: E731
    graph = helper.make_graph(nodes, "g", [value("left", ["n", 3, "h", "w"]), value("right", ["n", 3, "h", "w"])],
                              [value("disparity", None)], [weight, matrix])
    proto = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    proto.ir_version = 8
    onnx.save(proto, tmp_path / "g.onnx")
    # two 3x3 convs 3->4 over 8x10 pixels, then [8*10, 4] x [4, 5]
    assert graph_macs(tmp_path / "g.onnx", 1, 3, 8, 10) == 2 * 8 * 10 * 4 * 27 + 8 * 10 * 4 * 5


def test_format_table_prints_missing_values_as_dashes():
    row = make_row("64x32", np.array([0.01]), batch=1, provider="cpu", threads=2, variant="sgbm",
                   model="StereoSGBM").as_dict()
    lines = format_table([row], ROW_COLUMNS).splitlines()
    assert lines[0].split()[:4] == ["resolution", "variant", "model", "provider"]
    assert lines[1].split()[:8] == ["64x32", "sgbm", "StereoSGBM", "cpu", "1", "1", "2", "100.00"]
    assert lines[1].split()[8] == "-"




def test_a_timed_call_of_several_streams_counts_a_batch_on_each():
    row = make_row("64x32", np.array([0.5, 0.5]), batch=3, streams=2, provider="cpu", threads=2, variant="dmn",
                   model="kitti2015", end_to_end=np.array([1.0]))
    assert (row.hz, row.hz_end_to_end, row.streams, row.p50_ms) == (12.0, 6.0, 2, 500.0)
