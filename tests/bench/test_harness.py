import json

import numpy as np
import onnx
import pytest
from click.testing import CliRunner

from dmn_bench.claims import PRESETS, claim_for, parse_resolution
from dmn_runtime.errors import InputError
from dmn_bench.cli import main
from dmn_bench.report import format_table, plan
from dmn_bench.flops import graph_macs
from dmn_bench.harness import Budget, latency_summary, make_row, time_alternating, time_calls

ROW_KEYS = {"resolution", "batch", "provider", "threads", "hz", "hz_end_to_end", "p50_ms", "p90_ms", "p99_ms",
            "claim_hz", "ratio_to_claim", "gflop_per_frame", "gflops_achieved", "variant", "model", "iterations"}


def test_latency_percentiles_interpolate_between_order_statistics():
    seconds = np.arange(1, 101) / 1000  # 1 .. 100 ms
    assert latency_summary(seconds) == pytest.approx({"p50_ms": 50.5, "p90_ms": 90.1, "p99_ms": 99.01})


def test_a_row_turns_timings_into_throughput_claim_ratio_and_gflops():
    row = make_row("1024x436", 2, "cpu", 2, "dmn", "sintel", np.array([0.1, 0.1, 0.2, 0.1]),
                   np.array([0.2, 0.2]), macs_per_frame=5_000_000_000)
    assert row.hz == pytest.approx(2 * 4 / 0.5)
    assert row.hz_end_to_end == pytest.approx(2 * 2 / 0.4)
    assert (row.claim_hz, row.ratio_to_claim) == (35.0, pytest.approx(16 / 35))
    assert (row.gflop_per_frame, row.gflops_achieved) == (10.0, pytest.approx(160.0))


def test_a_resolution_without_a_claim_has_null_claim_fields():
    row = make_row("1280x720", 1, "cpu", 2, "dmn", "driving", np.array([0.5]), None, None)
    assert (row.claim_hz, row.ratio_to_claim, row.gflop_per_frame, row.hz_end_to_end) == (None, None, None, None)


@pytest.mark.parametrize("resolution, hz, model", [("960x540", 30, "driving"), ("1024x436", 35, "sintel"),
                                                   ("1224x200", 66, "kitti2015")])
def test_the_papers_claims(resolution, hz, model):
    assert (claim_for(resolution).claim_hz, claim_for(resolution).model) == (hz, model)


@pytest.mark.parametrize("text, message", [("1024", "WIDTHxHEIGHT"), ("axb", "WIDTHxHEIGHT"),
                                           ("4x100", "below the model's minimum")])
def test_bad_resolutions_are_refused(text, message):
    with pytest.raises(InputError, match=message):
        parse_resolution(text)


def test_plan_uses_the_papers_model_for_its_sizes_and_driving_elsewhere():
    assert plan(("1224x200", "1280x720"), None, None) == [("1224x200", "kitti2015"), ("1280x720", "driving")]
    assert plan((), "all", None) == [(p.resolution, p.model) for p in PRESETS.values()]
    assert plan((), None, "flying") == [("1024x436", "flying")]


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
    row = make_row("64x32", 1, "cpu", 2, "sgbm", "StereoSGBM", np.array([0.01]), None, None).as_dict()
    lines = format_table([row]).splitlines()
    assert lines[0].split()[:4] == ["resolution", "variant", "model", "provider"]
    assert lines[1].split()[:7] == ["64x32", "sgbm", "StereoSGBM", "cpu", "1", "2", "100.00"]
    assert lines[1].split()[7] == "-"


def test_dmn_bench_writes_json_and_csv_with_the_promised_fields(tmp_path):
    result = CliRunner().invoke(main, ["--res", "64x32", "--res", "40x24", "--iters", "2", "--warmup", "0",
                                       "--compare", "sgbm", "--no-peak", "--json", str(tmp_path / "b.json"),
                                       "--csv", str(tmp_path / "b.csv")])
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "b.json").read_text())
    assert {"cpu", "cores", "gpus", "onnxruntime", "providers"} <= set(report["machine"])
    assert [(r["resolution"], r["variant"]) for r in report["results"]] == [
        ("64x32", "dmn"), ("64x32", "sgbm"), ("40x24", "dmn"), ("40x24", "sgbm")]
    dmn = report["results"][0]
    assert ROW_KEYS <= set(dmn) and dmn["provider"] == "cpu" and dmn["claim_hz"] is None
    assert dmn["gflop_per_frame"] > 0 and dmn["hz_end_to_end"] > 0
    assert (tmp_path / "b.csv").read_text().splitlines()[0].startswith("resolution,batch,provider,threads,variant")


def test_dmn_bench_reports_a_bad_resolution_in_one_line():
    result = CliRunner().invoke(main, ["--res", "12"])
    assert (result.exit_code, result.stderr) == (1, "error: resolution must be WIDTHxHEIGHT, got '12'\n")


def test_profile_writes_the_trace_and_names_the_slowest_nodes(tmp_path):
    result = CliRunner().invoke(main, ["--res", "48x32", "--iters", "1", "--warmup", "0", "--no-peak",
                                       "--profile", str(tmp_path / "prof")])
    assert result.exit_code == 0, result.output
    trace = tmp_path / "prof" / "driving-48x32.json"
    assert trace.is_file()
    assert f"profile 48x32 -> {trace}; slowest nodes per run: " in result.stdout


@pytest.mark.parametrize("args, line", [
    (["--seconds", "inf"], "Error: Invalid value for '--seconds': inf is not a finite number."),
    (["--seconds", "nan"], "Error: Invalid value for '--seconds': nan is not a finite number."),
    (["--seconds", "1e9"], "Error: Invalid value for '--seconds': 1e9 must be <= 3600."),
    (["--threads", "5000"], "Error: Invalid value for '--threads': 5000 is not in the range 1<=x<=256."),
    (["--batch", "0"], "Error: Invalid value for '--batch': 0 is not in the range 1<=x<=256."),
    (["--provider", "rocm"], "Error: Invalid value for '--provider': 'rocm' is not one of 'auto', 'cpu', 'cuda', "
                             "'tensorrt'."),
])
def test_dmn_bench_refuses_bad_numbers_before_timing(args, line):
    result = CliRunner().invoke(main, ["--res", "64x32", *args])
    assert (result.exit_code, result.stderr.splitlines()[-1]) == (2, line)


@pytest.mark.parametrize("option", ["--json", "--csv"])
def test_dmn_bench_checks_its_outputs_before_timing(tmp_path, option):
    out = tmp_path / "no" / "b.json"
    result = CliRunner().invoke(main, ["--res", "64x32", "--iters", "1", option, str(out)])
    assert (result.exit_code, result.stderr, result.stdout) == (
        1, f"error: {out}: cannot write (No such file or directory)\n", "")


def test_dmn_bench_json_is_strict_with_nulls(tmp_path):
    from dmn_bench.report import write_json

    write_json(tmp_path / "r.json", {"a": float("nan"), "b": [1.0, float("inf")], "c": {"d": -float("inf")}})
    assert json.loads((tmp_path / "r.json").read_text()) == {"a": None, "b": [1.0, None], "c": {"d": None}}


def test_dmn_bench_times_bf16_beside_sgbm_and_says_how_it_compares(tmp_path):
    from tests.runtime.test_openvino_session import needs_bf16

    if needs_bf16.args[0]:
        pytest.skip(needs_bf16.kwargs["reason"])
    result = CliRunner().invoke(main, ["--res", "64x32", "--model", "sintel", "--precision", "bf16", "--iters", "2",
                                       "--warmup", "0", "--compare", "sgbm", "--no-peak", "--json",
                                       str(tmp_path / "b.json")])
    assert result.exit_code == 0, result.output
    rows = json.loads((tmp_path / "b.json").read_text())["results"]
    assert [(r["variant"], r["model"], r["provider"]) for r in rows] == [
        ("dmn-bf16", "sintel", "cpu"), ("sgbm", "StereoSGBM", "opencv")]
    assert rows[0]["hz_end_to_end"] > 0
    assert "64x32 batch 1: dmn-bf16 runs at " in result.stdout and "x StereoSGBM's throughput" in result.stdout


@pytest.mark.parametrize("option", [["--profile", "prof"], ["--train"]])
def test_dmn_bench_refuses_bf16_where_it_times_onnx_runtime_or_torch(tmp_path, option):
    result = CliRunner().invoke(main, ["--res", "64x32", "--precision", "bf16", "--no-peak", *option])
    assert result.exit_code == 1
    assert result.stderr == (f"error: --precision bf16 times inference with OpenVINO: not with --train or "
                             f"--profile\n")


def test_dmn_bench_keeps_training_precisions_apart_from_inference_ones():
    result = CliRunner().invoke(main, ["--help"])
    assert "--train-precision [fp32|bf16|fp16]" in result.output and "--precision [fp32|bf16|int8]" in result.output
