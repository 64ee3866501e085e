import json

import numpy as np
from ..helpers import onnx
import pytest
from click.testing import CliRunner

from dmn_runtime.registry import PRESETS, claim_for
from dmn_runtime.validation.sizes import parse_size
from dmn_runtime.errors import InputError
from dmn_bench.cli import main
from dmn_bench.harness import plan
from dmn_runtime.io.reports import format_table
from dmn_runtime.backends.flops import graph_macs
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
        parse_size(text)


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
    assert (result.exit_code, result.stderr) == (1, "error: resolution must be WIDTHxHEIGHT (e.g. 1024x436), got '12'\n")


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
    from dmn_runtime.io.reports import write_json

    write_json(tmp_path / "r.json", {"a": float("nan"), "b": [1.0, float("inf")], "c": {"d": -float("inf")}})
    assert json.loads((tmp_path / "r.json").read_text()) == {"a": None, "b": [1.0, None], "c": {"d": None}}


@pytest.mark.bf16
def test_dmn_bench_times_bf16_beside_sgbm_and_says_how_it_compares(tmp_path):
    result = CliRunner().invoke(main, ["--res", "64x32", "--model", "sintel", "--precision", "bf16", "--iters", "2",
                                       "--warmup", "0", "--compare", "sgbm", "--no-peak", "--json",
                                       str(tmp_path / "b.json")])
    assert result.exit_code == 0, result.output
    rows = json.loads((tmp_path / "b.json").read_text())["results"]
    assert [(r["variant"], r["model"], r["provider"]) for r in rows] == [
        ("dmn-bf16", "sintel", "cpu"), ("sgbm", "StereoSGBM", "opencv")]
    assert rows[0]["hz_end_to_end"] > 0
    assert "64x32 batch 1: dmn-bf16 runs at " in result.stdout and "x StereoSGBM's throughput" in result.stdout


@pytest.mark.openvino
def test_dmn_bench_labels_the_rows_fp32_where_the_cpu_lacks_bf16_and_says_so(tmp_path, monkeypatch):
    import dmn_runtime.backends.openvino_session as openvino_session

    monkeypatch.setattr(openvino_session, "cpu_flags", lambda: {"avx2", "avx512f"})
    result = CliRunner().invoke(main, ["--res", "64x32", "--model", "sintel", "--precision", "bf16", "--iters", "2",
                                       "--warmup", "0", "--no-peak", "--json", str(tmp_path / "b.json")])
    assert result.exit_code == 0, result.output
    assert [row["variant"] for row in json.loads((tmp_path / "b.json").read_text())["results"]] == ["dmn"]
    assert ("note: --precision bf16: this CPU has no bf16 instructions (avx512_bf16 or amx_bf16); running fp32 "
            "(exact)") in result.stdout.splitlines()


@pytest.mark.parametrize("option", [["--profile", "prof"], ["--train"]])
def test_dmn_bench_refuses_bf16_where_it_times_onnx_runtime_or_torch(tmp_path, option):
    result = CliRunner().invoke(main, ["--res", "64x32", "--precision", "bf16", "--no-peak", *option])
    assert result.exit_code == 1
    assert result.stderr == ("error: --precision bf16 times inference with OpenVINO: not with --train or "
                             "--profile\n")


def test_dmn_bench_keeps_training_precisions_apart_from_inference_ones():
    result = CliRunner().invoke(main, ["--help"])
    assert "--train-precision [fp32|bf16|fp16]" in result.output and "--precision [fp32|bf16|int8]" in result.output


def test_files_rows_time_dmn_infers_pipeline_on_png_pairs_beside_the_model(tmp_path):
    result = CliRunner().invoke(main, ["--res", "64x32", "--model", "kitti2015", "--iters", "2", "--warmup", "0",
                                       "--files", "--no-peak", "--json", str(tmp_path / "b.json")])
    assert result.exit_code == 0, result.output
    rows = json.loads((tmp_path / "b.json").read_text())["results"]
    assert [(r["variant"], r["model"], r["batch"]) for r in rows] == [("dmn", "kitti2015", 1),
                                                                       ("dmn-files", "kitti2015", 1)]
    assert rows[1]["hz"] > 0 and rows[1]["extra"] == {"pairs_per_call": 16, "output": "KITTI 16-bit PNG"}
    assert "64x32: dmn-infer's pipeline on PNG files (dmn) runs at " in result.stdout


@pytest.mark.parametrize("channels", [1, 3])
def test_the_files_benchmark_writes_distinct_pairs_of_the_size_and_channels(tmp_path, channels):
    from dmn_bench.files_timing import write_pairs

    pairs = write_pairs(tmp_path, 40, 24, channels, count=3)
    assert [pair.name for pair in pairs] == ["pair_000", "pair_001", "pair_002"]
    images = [pair.load() for pair in pairs]
    assert {(left.shape, right.shape) for left, right in images} == {
        ((24, 40), (24, 40)) if channels == 1 else ((24, 40, 3), (24, 40, 3))}
    assert not np.array_equal(images[0][0], images[1][0])


@pytest.mark.parametrize("args, line", [
    (["--files", "--batch", "2"], "error: --files runs dmn-infer's pipeline, one pair at a time: not with --batch "
                                  "above 1"),
    (["--files", "--train"], "error: --train times training steps alone: no --compare, --preset, --profile, --model "
                             "or --files"),
])
def test_files_mistakes_are_one_line(args, line):
    result = CliRunner().invoke(main, ["--res", "64x32", "--no-peak", *args])
    assert (result.exit_code, result.stderr) == (1, line + "\n")


def write_sbs_video(path, frames=6):
    """A side-by-side MJPG video of 64x32 views, the same frame ``frames`` times."""
    import cv2

    frame = np.random.default_rng(0).integers(0, 256, (32, 128, 3), np.uint8)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25, (128, 32))
    for _ in range(frames):
        writer.write(frame)
    writer.release()


def test_dmn_bench_on_live_input_reports_latency_and_frames_in_its_row(tmp_path):
    write_sbs_video(tmp_path / "sbs.avi")
    result = CliRunner().invoke(main, ["--capture", str(tmp_path / "sbs.avi"), "--sbs", "--iters", "3", "--warmup",
                                       "0", "--no-peak", "--json", str(tmp_path / "b.json")])
    assert result.exit_code == 0, result.output
    [row] = json.loads((tmp_path / "b.json").read_text())["results"]
    assert ROW_KEYS <= set(row) and (row["resolution"], row["model"], row["iterations"]) == ("64x32", "driving", 3)
    stream = row["extra"]["stream"]
    assert {key: stream[key] for key in ("source", "sbs", "realtime", "pairs", "frames_dropped", "skew_max_ms",
                                         "end")} == {
        "source": str(tmp_path / "sbs.avi"), "sbs": True, "realtime": False, "pairs": 3, "frames_dropped": 0,
        "skew_max_ms": None, "end": "stopped after 3 pairs"}
    assert 3 <= stream["frames_captured"] <= 6
    assert 0 < stream["latency_p50_ms"] <= stream["latency_p90_ms"] <= stream["latency_p99_ms"] <= \
        stream["latency_max_ms"]
    assert "stream: 3 pairs in " in result.output and f"; {tmp_path / 'sbs.avi'}: " in result.output


def test_dmn_bench_on_live_input_runs_iters_pairs_whatever_seconds_says(tmp_path):
    write_sbs_video(tmp_path / "sbs.avi")
    result = CliRunner().invoke(main, ["--capture", str(tmp_path / "sbs.avi"), "--sbs", "--iters", "4", "--seconds",
                                       "1e-6", "--warmup", "0", "--no-peak", "--json", str(tmp_path / "b.json")])
    assert result.exit_code == 0, result.output
    [row] = json.loads((tmp_path / "b.json").read_text())["results"]
    assert (row["iterations"], row["extra"]["stream"]["end"]) == (4, "stopped after 4 pairs")


@pytest.mark.parametrize("args, line", [
    (["--capture", "x.avi", "--sbs", "--res", "64x32"],
     "error: live input is timed alone: no --res, --preset, --compare, --batch, --profile, --train or --files"),
    (["--res", "64x32", "--realtime"],
     "error: --realtime, --sbs and --timeout go with live input (--camera, --capture)"),
    (["--camera", "99", "--sbs"], "error: camera 99: does not open (no such camera, or it is busy)"),
])
def test_dmn_bench_live_input_mistakes_are_one_line(args, line):
    result = CliRunner().invoke(main, [*args, "--no-peak"])
    assert (result.exit_code, result.output.splitlines()[-1]) == (1, line)
