from pathlib import Path

import numpy as np
import pytest

from dmn_bench.plan import BenchOptions, Run, plan_bench, plan_runs
from dmn_runtime.errors import InputError, OutputError
from dmn_bench.presets import PRESETS
from dmn_runtime.registry import BUNDLED, BUNDLED_INT8, DEFAULT_MODEL, bundled_file
from dmn_runtime.validation.paths import Input, Output, check_paths

GIB = 2 ** 30


def bundled(name, kind="onnx"):
    """A bundled model's file as the plan's input: an output may not be written over it."""
    return Input("--model", bundled_file(name, kind))


@pytest.mark.parametrize("options, message", [
    (dict(captures=("x.avi",), resolutions=("64x32",)),
     "live input is timed alone: no --res, --preset, --compare, --batch, --profile, --train or --files"),
    (dict(cameras=(0,), batches=(2,)),
     "live input is timed alone: no --res, --preset, --compare, --batch, --profile, --train or --files"),
    (dict(realtime=True), "--realtime, --sbs and --timeout go with live input (--camera, --capture)"),
    (dict(timeout=3.0), "--realtime, --sbs and --timeout go with live input (--camera, --capture)"),
    (dict(train=True, files=True),
     "--train times training steps alone: no --compare, --preset, --profile, --model or --files"),
    (dict(train=True, model="sintel"),
     "--train times training steps alone: no --compare, --preset, --profile, --model or --files"),
    (dict(train_precisions=("bf16",)),
     "--train-precision goes with --train (the inference rows' precision is --precision)"),
    (dict(files=True, batches=(1, 2)), "--files runs dmn-infer's pipeline, one pair at a time: not with --batch above 1"),
    (dict(precision="bf16", train=True), "--backend, --precision and --streams choose the inference rows' variant: "
                                         "not with --train (its precisions are --train-precision)"),
    (dict(backend="jax"), "--backend jax: one of auto, onnxruntime, openvino"),
    (dict(precision="fp64"), "--precision fp64: one of auto, fp32, bf16, int8"),
    (dict(backend="openvino", provider="tensorrt"), "--backend openvino runs on the CPU, not on provider tensorrt"),
    (dict(streams=0), "--streams must be >= 1 and <= 64, got 0"),
    (dict(streams=3, threads=2), "--streams 3 with --threads 2: each stream needs a thread of its own"),
    (dict(cameras=(0,), streams=2), "--streams 2: live input is timed one pair at a time"),
    (dict(train=True, provider="tensorrt"), "--train runs in torch: --provider auto, cpu or cuda, not tensorrt"),
    (dict(resolutions=("12",)), "resolution must be WIDTHxHEIGHT (e.g. 1024x436), got '12'"),
    (dict(resolutions=("4x100",)), "resolution 4x100 is below the model's minimum of 8x8"),
    (dict(train=True, resolutions=("64x3x2",)), "resolution must be WIDTHxHEIGHT (e.g. 1024x436), got '64x3x2'"),
    (dict(resolutions=("1024x436",), preset="sintel"),
     "1024x436 with sintel is in the plan twice (--res and --preset sintel)"),
    (dict(resolutions=("64x32", "64X32")), "--res 64x32 is given twice"),
    (dict(resolutions=("16x16", "16x16")), "--res 16x16 is given twice"),
    (dict(resolutions=("64x32", "64x32"), preset="sintel"), "--res 64x32 is given twice"),
    (dict(resolutions=("64x32", "64x32"), train=True), "--res 64x32 is given twice"),
    (dict(batches=(2, 4, 2)), "--batch 2 is given twice"),
    (dict(batches=(0,)), "--batch must be >= 1 and <= 256, got 0"),
    (dict(batches=(1, 1.5)), "--batch must be a whole number, got 1.5"),
    (dict(threads=0), "--threads must be >= 1 and <= 256, got 0"),
    (dict(warmup=-1), "--warmup must be >= 0 and <= 10000, got -1"),
    (dict(warmup=float("nan")), "--warmup must be a finite number, got nan"),
    (dict(iters=0), "--iters must be >= 1 and <= 1e+06, got 0"),
    (dict(seconds=float("nan")), "--seconds must be a finite number, got nan"),
    (dict(seconds=0.0), "--seconds must be > 0 and <= 3600, got 0"),
    (dict(seconds="five"), "--seconds must be a number, got 'five'"),
    # --iters is "instead of --seconds": the pair was run silently, --seconds ignored
    (dict(iters=1, seconds=1.0), "--iters 1 and --seconds 1: give one (--iters times that many calls, --seconds as "
                                 "many as fit in that time)"),
    (dict(cameras=(0,), timeout=float("inf")), "--timeout must be a finite number, got inf"),
    (dict(preset="nope"), f"--preset nope: one of {', '.join(PRESETS)}, all"),
    (dict(compare=("gpu",)), "--compare gpu: one of naive, torch, sgbm, variants"),
    (dict(resolutions=("99999x99999",)), "99999x99999 needs about 3725.2 GiB for inference, more than the 8.0 GiB "
                                         "available; use a smaller --res or --batch"),
    (dict(resolutions=("1920x1080",), batches=(1, 16)), "1920x1080 x 16 needs about 12.4 GiB for inference, more "
                                                        "than the 8.0 GiB available; use a smaller --res or --batch"),
    (dict(train=True, resolutions=("1024x1024",), batches=(2,)), "1024x1024 x 2 needs about 9.4 GiB for training, "
                                                                 "more than the 8.0 GiB available; use a smaller "
                                                                 "--res or --batch"),
])
def test_options_that_cannot_run_are_refused_before_anything_is_loaded(options, message):
    from dmn_runtime.validation.messages import to_commands

    with pytest.raises(InputError) as raised, to_commands():  # dmn-bench's plan, as its command line runs it
        plan_bench(BenchOptions(**options), available=8 * GIB)
    assert str(raised.value) == message


@pytest.mark.parametrize("options, mode, runs, batches, inputs, outputs", [
    (dict(), "rows", [Run("1024x436", 1024, 436, "sintel")], (1,), [bundled("sintel"), bundled("sintel", "int8")],
     []),
    (dict(precision="fp32"), "rows", [Run("1024x436", 1024, 436, "sintel")], (1,),
     [bundled("sintel"), bundled("sintel", "int8")], []),  # every file of a model, whatever the precision
    (dict(resolutions=("1024x436", "1280x720"), batches=(1, 8), precision="fp32"), "rows",
     [Run("1024x436", 1024, 436, "sintel"), Run("1280x720", 1280, 720, DEFAULT_MODEL)], (1, 8),
     [bundled("sintel"), bundled("sintel", "int8"), bundled(DEFAULT_MODEL)], []),
    (dict(resolutions=("1024x436", "512x218"), model="sintel", precision="int8"), "rows",
     [Run("1024x436", 1024, 436, "sintel"), Run("512x218", 512, 218, "sintel")], (1,),
     [bundled("sintel"), bundled("sintel", "int8")], []),
    (dict(model="m.onnx", json_path=Path("b.json"), csv_path=Path("b.csv"), profile_dir=Path("prof")), "rows",
     [Run("1024x436", 1024, 436, "m.onnx")], (1,), [Input("--model", Path("m.onnx"))],
     [Output("--json", Path("b.json"), suffixes=(".json",)), Output("--csv", Path("b.csv"), suffixes=(".csv",)), Output("--profile", Path("prof"), True)]),
    (dict(train=True), "train", [Run("512x256", 512, 256, "DenseMapNet")], (4,), [], []),
    (dict(captures=("rtsp://camera",), sbs=True, model="kitti2015"), "live", [], (1,), [bundled("kitti2015")], []),
    (dict(captures=("rtsp://camera",), sbs=True), "live", [], (1,),
     [bundled(name, kind) for name in BUNDLED for kind in ("onnx", "int8") if kind == "onnx" or name in BUNDLED_INT8],
     []),
])
def test_a_plan_lists_its_runs_batches_and_paths(options, mode, runs, batches, inputs, outputs):
    plan = plan_bench(BenchOptions(**options), available=8 * GIB)
    assert (plan.mode, list(plan.runs), plan.batches, list(plan.inputs), list(plan.outputs)) == (
        mode, runs, batches, inputs, outputs)


def test_a_capture_file_is_an_input(tmp_path):
    video = tmp_path / "sbs.avi"
    video.write_bytes(b"")
    plan = plan_bench(BenchOptions(captures=(str(video),), sbs=True, model="m.onnx"), available=8 * GIB)
    assert list(plan.inputs) == [Input("--model", Path("m.onnx")), Input("--capture", video)]


def test_runs_use_the_papers_model_for_its_sizes_and_the_default_model_elsewhere():
    assert plan_runs(("1024x436", "1280x720"), None, None) == [Run("1024x436", 1024, 436, "sintel"),
                                                               Run("1280x720", 1280, 720, DEFAULT_MODEL)]
    assert [(run.resolution, run.model) for run in plan_runs((), "all", None)] == [
        (p.resolution, p.model) for p in PRESETS.values()]
    assert plan_runs((), None, "flying") == [Run("1024x436", 1024, 436, "flying")]


@pytest.mark.parametrize("options, model", [
    (dict(model="kitti2015", resolutions=("64x48",)), "kitti2015"),
    (dict(resolutions=("1224x200",)), "kitti2015"),
    (dict(captures=("rtsp://camera",), sbs=True), "sintel"),
])
def test_a_report_onto_a_model_the_run_reads_is_refused(options, model):
    path = bundled_file(model)
    plan = plan_bench(BenchOptions(**options, json_path=path), available=8 * GIB)
    with pytest.raises(OutputError) as raised:
        check_paths(plan.inputs, plan.outputs)
    # a report ends in .json: it is refused by its suffix before its place is compared with the inputs'
    assert str(raised.value) == f"{path}: --json output must end in .json"


def test_numbers_given_as_whole_floats_numpy_numbers_or_command_line_text_are_planned_as_ints():
    plan = plan_bench(BenchOptions(resolutions=("64x32",), batches=(np.int64(2),), warmup=np.int32(1), iters="5"),
                      available=8 * GIB)
    assert (plan.batches, plan.budget.warmup, plan.budget.iterations) == ((2,), 1, 5)
    assert [type(value) for value in (plan.batches[0], plan.budget.warmup, plan.budget.iterations)] == [int] * 3
