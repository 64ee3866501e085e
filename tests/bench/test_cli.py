import json

import numpy as np
import pytest
from click.testing import CliRunner

from dmn_bench.cli import main
from dmn_bench.variants import LABELS
from dmn_runtime.registry import DEFAULT_MODEL

from ..helpers import write_static_model

ROW_KEYS = {"resolution", "batch", "provider", "threads", "hz", "hz_end_to_end", "p50_ms", "p90_ms", "p99_ms",
            "claim_hz", "ratio_to_claim", "gflop_per_frame", "gflops_achieved", "variant", "model", "iterations",
            "streams", "backend", "precision"}


def test_dmn_bench_writes_json_and_csv_with_the_promised_fields(tmp_path):
    result = CliRunner().invoke(main, ["--res", "64x32", "--res", "40x24", "--iters", "2", "--warmup", "0",
                                       "--compare", "sgbm", "--no-peak", "--json", str(tmp_path / "b.json"),
                                       "--csv", str(tmp_path / "b.csv")])
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "b.json").read_text())
    assert {"cpu", "cpu_kind", "cpu_flags", "cores", "gpus", "onnxruntime", "openvino", "providers"} <= set(
        report["machine"])
    dmn = report["results"][0]
    label = LABELS[(dmn["backend"], dmn["precision"])]  # the default's variant on this CPU
    assert [(r["resolution"], r["variant"]) for r in report["results"]] == [
        ("64x32", label), ("64x32", "sgbm"), ("40x24", label), ("40x24", "sgbm")]
    assert dmn["extra"]["default"] and dmn["extra"]["choice"] == result.stderr.splitlines()[0].split(": ", 1)[1]
    assert ROW_KEYS <= set(dmn) and dmn["provider"] == "cpu" and dmn["claim_hz"] is None
    assert dmn["gflop_per_frame"] > 0 and dmn["hz_end_to_end"] > 0
    assert (tmp_path / "b.csv").read_text().splitlines()[0].startswith("resolution,batch,provider,threads,variant")


def test_dmn_bench_reports_a_bad_resolution_in_one_line():
    result = CliRunner().invoke(main, ["--res", "12"])
    assert (result.exit_code, result.stderr) == (1, "error: resolution must be WIDTHxHEIGHT (e.g. 1024x436), got '12'\n")


@pytest.mark.openvino
@pytest.mark.parametrize("backend", ["onnxruntime", "openvino"])
def test_profile_prints_a_per_layer_table_for_both_backends_and_writes_them(tmp_path, backend):
    result = CliRunner().invoke(main, ["--res", "48x32", "--iters", "1", "--warmup", "0", "--no-peak", "--backend",
                                       backend, "--precision", "fp32", "--profile", str(tmp_path / "prof")])
    assert result.exit_code == 0, result.output
    prof = tmp_path / "prof"
    assert sorted(path.name for path in prof.iterdir()) == [
        f"{DEFAULT_MODEL}-48x32-onnxruntime-fp32.layers.json", f"{DEFAULT_MODEL}-48x32-onnxruntime-fp32.trace.json",
        f"{DEFAULT_MODEL}-48x32-openvino-fp32.layers.json"]
    titles = [line for line in result.stdout.splitlines() if line.startswith("per-layer profile: ")]
    assert len(titles) == 2
    assert titles[0].startswith(f"per-layer profile: {DEFAULT_MODEL} 48x32, fp32 on ONNX Runtime")
    assert titles[1].startswith(f"per-layer profile: {DEFAULT_MODEL} 48x32, fp32 on OpenVINO")
    assert ("(the default)" in titles[0], "(the default)" in titles[1]) == (backend == "onnxruntime",
                                                                            backend == "openvino")
    header = result.stdout.splitlines()[result.stdout.splitlines().index(titles[0]) + 1].split()
    assert header == ["layer", "op", "kernel", "ms/frame", "GMAC", "GFLOP/s", "share", "%"]
    layers = json.loads((prof / f"{DEFAULT_MODEL}-48x32-openvino-fp32.layers.json").read_text())["layers"]
    assert sum(row["share"] for row in layers) == pytest.approx(100) and any(row["gmac"] > 0 for row in layers)


@pytest.mark.parametrize("args, line", [
    (["--seconds", "inf"], "error: Invalid value for '--seconds': --seconds must be a finite number, got inf."),
    (["--backend", "tvm"], "error: Invalid value for '--backend': 'tvm' is not one of 'auto', 'onnxruntime', "
                           "'openvino'."),
    (["--precision", "fp16"], "error: Invalid value for '--precision': 'fp16' is not one of 'auto', 'fp32', 'bf16', "
                              "'int8'."),
    (["--streams", "0"], "error: Invalid value for '--streams': --streams must be >= 1 and <= 64, got 0."),
    (["--streams", "all"], "error: Invalid value for '--streams': --streams must be auto or a whole number, got "
                           "'all'."),
    (["--compare", "gpu"], "error: Invalid value for '--compare': 'gpu' is not one of 'naive', 'torch', 'sgbm', "
                           "'variants'."),
    (["--seconds", "nan"], "error: Invalid value for '--seconds': --seconds must be a finite number, got nan."),
    (["--seconds", "1e9"], "error: Invalid value for '--seconds': --seconds must be > 0 and <= 3600, got 1e+09."),
    (["--threads", "5000"], "error: Invalid value for '--threads': --threads must be >= 1 and <= 256, got 5000."),
    (["--batch", "0"], "error: Invalid value for '--batch': --batch must be >= 1 and <= 256, got 0."),
    (["--provider", "rocm"], "error: Invalid value for '--provider': 'rocm' is not one of 'auto', 'cpu', 'cuda', "
                             "'tensorrt'."),
])
def test_dmn_bench_refuses_bad_numbers_before_timing(args, line):
    result = CliRunner().invoke(main, ["--res", "64x32", *args])
    assert (result.exit_code, result.stderr) == (2, f"{line}\n")


@pytest.mark.parametrize("option", ["--json", "--csv"])
def test_dmn_bench_checks_its_outputs_before_timing(tmp_path, option):
    out = tmp_path / "no" / f"b.{option[2:]}"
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
def test_dmn_bench_labels_the_rows_fp32_where_the_cpu_lacks_bf16_and_says_so(tmp_path, cpu_with):
    cpu_with("avx2", "avx512f")
    result = CliRunner().invoke(main, ["--res", "64x32", "--model", "sintel", "--precision", "bf16", "--iters", "2",
                                       "--warmup", "0", "--no-peak", "--json", str(tmp_path / "b.json")])
    assert result.exit_code == 0, result.output
    rows = json.loads((tmp_path / "b.json").read_text())["results"]
    assert [(row["variant"], row["precision"]) for row in rows] in ([("dmn", "fp32")], [("dmn-ov", "fp32")])
    assert ("note: --precision bf16: this CPU has no bf16 instructions (avx512_bf16 or amx_bf16); running fp32 "
            "(exact)") in result.stdout.splitlines()


@pytest.mark.parametrize("option", [["--precision", "bf16"], ["--backend", "openvino"], ["--streams", "2"]])
def test_dmn_bench_refuses_a_variant_where_it_times_training(option):
    result = CliRunner().invoke(main, ["--res", "64x32", "--no-peak", "--train", *option])
    assert result.exit_code == 1
    assert result.stderr == ("error: --backend, --precision and --streams choose the inference rows' variant: not "
                             "with --train (its precisions are --train-precision)\n")


def test_dmn_bench_keeps_training_precisions_apart_from_inference_ones():
    result = CliRunner().invoke(main, ["--help"])
    assert "--train-precision [fp32|bf16|fp16]" in result.output
    assert "--precision [auto|fp32|bf16|int8]" in result.output


def test_files_rows_time_dmn_infers_pipeline_on_png_pairs_beside_the_model(tmp_path):
    result = CliRunner().invoke(main, ["--res", "64x32", "--model", "kitti2015", "--iters", "2", "--warmup", "0",
                                       "--files", "--no-peak", "--backend", "onnxruntime", "--json",
                                       str(tmp_path / "b.json")])
    assert result.exit_code == 0, result.output
    rows = json.loads((tmp_path / "b.json").read_text())["results"]
    assert [(r["variant"], r["model"], r["batch"]) for r in rows] == [("dmn", "kitti2015", 1),
                                                                       ("dmn-files", "kitti2015", 1)]
    assert rows[1]["hz"] > 0 and rows[1]["extra"] == {"pairs_per_call": 16, "output": "KITTI 16-bit PNG"}
    assert "64x32: dmn-infer's pipeline on PNG files (dmn) runs at " in result.stdout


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
    assert ROW_KEYS <= set(row) and (row["resolution"], row["model"], row["iterations"]) == ("64x32", DEFAULT_MODEL, 3)
    stream = row["extra"]["stream"]
    assert {key: stream[key] for key in ("source", "sbs", "realtime", "pairs", "frames_dropped", "skew_max_ms",
                                         "end")} == {
        "source": str(tmp_path / "sbs.avi"), "sbs": True, "realtime": False, "pairs": 3, "frames_dropped": 0,
        "skew_max_ms": None, "end": "stopped after 3 pairs"}
    assert 3 <= stream["frames_captured"] <= 6
    assert 0 < stream["latency_p50_ms"] <= stream["latency_p90_ms"] <= stream["latency_p99_ms"] <= \
        stream["latency_max_ms"]
    assert "stream: 3 pairs in " in result.output and f"; {tmp_path / 'sbs.avi'}: " in result.output


def test_dmn_bench_on_live_input_runs_iters_pairs(tmp_path):
    write_sbs_video(tmp_path / "sbs.avi")
    result = CliRunner().invoke(main, ["--capture", str(tmp_path / "sbs.avi"), "--sbs", "--iters", "4", "--warmup",
                                       "0", "--no-peak", "--json", str(tmp_path / "b.json")])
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


@pytest.fixture
def model_copy(tmp_path):
    import shutil

    from dmn_runtime.registry import bundled_file

    shutil.copy(bundled_file("kitti2015"), tmp_path / "m.onnx")
    return tmp_path / "m.onnx"


@pytest.mark.parametrize("args, message", [
    (["--model", "{t}/m.onnx", "--json", "{t}/m.onnx"],
     "{t}/m.onnx: --json output must end in .json"),  # a report ends in .json: never over an input of another kind
    (["--model", "{t}/m.onnx", "--csv", "{t}/m.onnx"],
     "{t}/m.onnx: --csv output must end in .csv"),
    (["--json", "{t}/b.out", "--csv", "{t}/b.out"], "{t}/b.out: --json output must end in .json"),
    (["--profile", "{t}/prof", "--json", "{t}/prof/b.json"],
     "{t}/prof/b.json (--json): lies inside the --profile output folder {t}/prof"),
    (["--model", "{t}/m.onnx", "--profile", "{t}"], "{t} (--profile): the output folder holds the input {t}/m.onnx "
                                                    "(--model)"),
    (["--res", "99999x99999"], "99999x99999 needs about 3725.2 GiB for inference, more than the 1.0 GiB available; "
                               "use a smaller --res or --batch"),
    (["--train", "--batch", "256"], "64x32 x 256 needs about 2.3 GiB for training, more than the 1.0 GiB available; "
                                    "use a smaller --res or --batch"),
])
def test_a_benchmark_that_cannot_run_is_one_line_before_any_work(model_copy, monkeypatch, args, message):
    import dmn_runtime.validation.memory as memory

    monkeypatch.setattr(memory, "available_memory", lambda: 2 ** 30)
    folder = model_copy.parent
    before = model_copy.read_bytes()
    result = CliRunner().invoke(main, ["--res", "64x32", "--iters", "1", "--no-peak",
                                       *[arg.format(t=folder) for arg in args]])
    assert (result.exit_code, result.stderr, result.stdout) == (1, f"error: {message.format(t=folder)}\n", "")
    assert sorted(path.name for path in folder.iterdir()) == ["m.onnx"] and model_copy.read_bytes() == before


@pytest.mark.openvino
def test_compare_variants_times_each_explicit_choice_beside_the_default_within_the_budget(tmp_path):
    result = CliRunner().invoke(main, ["--res", "64x32", "--model", "kitti2015", "--backend", "onnxruntime",
                                       "--precision", "fp32", "--streams", "1", "--compare", "variants", "--compare",
                                       "sgbm", "--iters", "2", "--warmup", "0", "--no-peak", "--json",
                                       str(tmp_path / "b.json")])
    assert result.exit_code == 0, result.output
    assert result.stderr.splitlines()[0] == "kitti2015 at 64x32: fp32 on ONNX Runtime: --backend onnxruntime"
    rows = json.loads((tmp_path / "b.json").read_text())["results"]
    variants = [row["variant"] for row in rows]
    assert variants[:2] == ["dmn", "dmn-ov"] and variants[-1] == "sgbm" and set(variants) <= {
        "dmn", "dmn-ov", "dmn-bf16", "dmn-int8", "sgbm"}
    assert [row["extra"].get("default") for row in rows[:2]] == [True, False]
    assert [(row["backend"], row["precision"], row["streams"]) for row in rows[:2]] == [
        ("onnxruntime", "fp32", 1), ("openvino", "fp32", 1)]
    assert rows[1]["extra"]["accuracy"]["mean_px"] < 1e-3
    assert "64x32 dmn-ov: within the accuracy budget of exact fp32 on the bundled sample (mean 0.000 px" in \
        result.stdout
    assert "64x32 batch 1: dmn (the default) runs at " in result.stdout


@pytest.mark.openvino
def test_a_variant_that_leaves_the_accuracy_budget_is_refused_before_it_is_timed(tmp_path, monkeypatch):
    from dmn_runtime.backends.openvino_session import OpenVinoSession

    run = OpenVinoSession.run
    monkeypatch.setattr(OpenVinoSession, "run",
                        lambda self, left, right, stream=0: run(self, left, right, stream) + np.float32(0.5))
    result = CliRunner().invoke(main, ["--res", "64x32", "--model", "kitti2015", "--backend", "openvino",
                                       "--precision", "fp32", "--iters", "1", "--no-peak", "--json",
                                       str(tmp_path / "b.json")])
    assert (result.exit_code, result.stderr.splitlines()[-1]) == (1, (
        "error: fp32 on OpenVINO: --backend openvino (kitti2015, the sample at 64x32): leaves the accuracy budget "
        "against exact fp32 (mean 0.500 px, 0.00 % off by > 1 px, max 0.50 px; the budget: mean <= 0.1 px, <= 1 % "
        "off by > 1 px)"))
    assert not (tmp_path / "b.json").exists()


def test_streams_time_every_stream_at_once(tmp_path):
    result = CliRunner().invoke(main, ["--res", "64x32", "--model", "kitti2015", "--backend", "onnxruntime",
                                       "--streams", "2", "--threads", "2", "--iters", "2", "--warmup", "0",
                                       "--no-peak", "--json", str(tmp_path / "b.json")])
    assert result.exit_code == 0, result.output
    [row] = json.loads((tmp_path / "b.json").read_text())["results"]
    assert (row["streams"], row["threads"], row["batch"]) == (2, 2, 1) and row["hz_end_to_end"] > 0


def test_a_hang_up_while_timing_removes_the_scratch_folder(tmp_path):
    import os
    import signal
    import subprocess
    import sys

    from ..helpers import wait_for

    process = subprocess.Popen([sys.executable, "-c", "from dmn_bench.cli import main; main()", "--res", "64x64",
                                "--model", "kitti2015", "--seconds", "600"], env={**os.environ, "TMPDIR": str(tmp_path)},
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wait_for(lambda: any(path.name.startswith("dmn-bench-") for path in tmp_path.iterdir()))
    process.send_signal(signal.SIGHUP)  # before, during or after onnxruntime's import
    assert process.wait(timeout=60) == 128 + signal.SIGHUP
    # onnxruntime writes its telemetry session file, $TMPDIR/.ses, when it is imported, and leaves it
    assert [path.name for path in tmp_path.iterdir() if path.name != ".ses"] == []


@pytest.mark.onnx
def test_dmn_bench_refuses_a_static_model_at_another_size_before_timing(tmp_path):
    model = write_static_model(tmp_path / "static.onnx")
    result = CliRunner().invoke(main, ["--model", str(model), "--res", "32x16", "--iters", "1", "--no-peak"])
    assert (result.exit_code, result.stderr.splitlines()[-1]) == (
        1, f"error: {model}: a static model takes 24x16 only, got 32x16 (time it at its own --res and --batch)")
