import sys
import types
from pathlib import Path

import numpy as np
import pytest

from dmn_eval.plan import EvalOptions, plan_eval
from dmn_runtime.errors import InputError, OutputError
from dmn_runtime.registry import DEFAULT_MODEL, bundled_file
from dmn_runtime.validation.paths import Input, Output, check_paths


@pytest.mark.parametrize("options, message", [
    (dict(format_name="middlebury", noc=True),
     "--noc: the middlebury layout has no non-occluded masks (those that do: kitti2015, sintel, middeval3)"),
    (dict(format_name="list", noc=True),
     "--noc: the list layout has no non-occluded masks (those that do: kitti2015, sintel, middeval3)"),
    (dict(format_name="kitti2015", render_pass="final"),
     "--pass: the kitti2015 layout has one rendering pass (--pass goes with sceneflow, sintel)"),
    (dict(format_name="list", render_pass="clean"),
     "--pass: the list layout has one rendering pass (--pass goes with sceneflow, sintel)"),
    (dict(format_name="sintel", models=("sintel", "driving", "sintel")), "--model sintel is given twice"),
    (dict(format_name="list", models=("m\x1b.onnx", "m\x1b.onnx")), "--model m\\x1b.onnx is given twice"),
    (dict(format_name="middlebury", baselines=("sgbm", "sgbm-valid", "sgbm")), "--baseline sgbm is given twice"),
    (dict(format_name="middlebury", baselines=("sgbm-holes",)),
     "--baseline sgbm-holes: one of sgbm, sgbm-filled, sgbm-valid"),
    (dict(format_name="kitti2012"), "--format kitti2012: one of kitti2015, sceneflow, sintel, middlebury, middeval3, "
     "list"),
    (dict(format_name="sintel", render_pass="albedo"), "--pass albedo: one of clean, final"),
    (dict(format_name="list", scale=float("nan")), "--scale must be a finite number, got nan"),
    (dict(format_name="list", scale=9.0), "--scale must be > 0 and <= 8, got 9"),
    (dict(format_name="list", threads=0), "--threads must be >= 1 and <= 256, got 0"),
    (dict(format_name="list", backend="tvm"), "--backend tvm: one of auto, onnxruntime, openvino"),
    (dict(format_name="list", precision="fp8"), "--precision fp8: one of auto, fp32, bf16, int8"),
    (dict(format_name="list", backend="openvino", provider="cuda"),
     "--backend openvino runs on the CPU, not on provider cuda"),
    (dict(format_name="list", backend="onnxruntime", precision="int8"),
     "--precision int8 runs on OpenVINO, not on --backend onnxruntime"),
    (dict(format_name="list", max_images=0), "--max-images must be >= 1 and <= 1e+09, got 0"),
    (dict(format_name="list", max_images=2.5), "--max-images must be a whole number, got 2.5"),
    (dict(format_name="list", max_images=float("inf")), "--max-images must be a finite number, got inf"),
    (dict(format_name="middlebury", plot_path=Path("s.png")),
     "--plot draws the sparsification curves of --confidence: give --confidence"),
    (dict(format_name="middlebury", confidence=True, plot_path=Path("s.png"), matplotlib=None),
     "--plot needs matplotlib, from the plot extra (pip install 'densemapnet-runtime[plot]')"),
])
def test_options_that_contradict_each_other_are_refused(options, message, monkeypatch):
    if "matplotlib" in options:  # as where the plot extra is not installed
        monkeypatch.setitem(sys.modules, "matplotlib", options.pop("matplotlib"))
    from dmn_runtime.validation.messages import to_commands

    with pytest.raises(InputError) as raised, to_commands():  # dmn-eval's plan, as its command line runs it
        plan_eval(EvalOptions(root=Path("data"), **options))
    assert str(raised.value) == message


ROOT = Input("--root", Path("data"))


def bundled(name, kind="onnx"):
    return Input("--model", bundled_file(name, kind))


@pytest.mark.parametrize("options, models, render_pass, inputs, outputs", [
    (dict(format_name="kitti2015"), (DEFAULT_MODEL,), "clean", [ROOT, bundled(DEFAULT_MODEL)], []),
    (dict(format_name="sintel", render_pass="final", models=("sintel", "my.onnx"), json_path=Path("e.json")),
     ("sintel", "my.onnx"), "final", [ROOT, bundled("sintel"), bundled("sintel", "int8"),
                                      Input("--model", Path("my.onnx"))], [Output("--json", Path("e.json"), suffixes=(".json",))]),
    (dict(format_name="sintel", models=("sintel",), precision="fp32"), ("sintel",), "clean",
     [ROOT, bundled("sintel"), bundled("sintel", "int8")], []),  # every file of a model, whatever the precision
    (dict(format_name="sceneflow", noc=False), (DEFAULT_MODEL,), "clean", [ROOT, bundled(DEFAULT_MODEL)], []),
    (dict(format_name="middlebury", confidence=True, plot_path=Path("s.png"), json_path=Path("e.json")),
     (DEFAULT_MODEL,), "clean", [ROOT, bundled(DEFAULT_MODEL)],
     [Output("--json", Path("e.json"), suffixes=(".json",)), Output("--plot", Path("s.png"), suffixes=(".png",))]),
])
def test_a_plan_names_its_models_pass_inputs_and_outputs(options, models, render_pass, inputs, outputs, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", types.ModuleType("matplotlib"))  # the plot extra, installed
    plan = plan_eval(EvalOptions(root=Path("data"), **options))
    assert (plan.models, plan.render_pass, list(plan.inputs), list(plan.outputs)) == (
        models, render_pass, inputs, outputs)


def test_the_plan_keeps_the_baselines_in_their_order():
    plan = plan_eval(EvalOptions(format_name="middlebury", root=Path("data"),
                                 baselines=("sgbm-valid", "sgbm", "sgbm-filled")))
    assert plan.baselines == ("sgbm-valid", "sgbm", "sgbm-filled")


@pytest.mark.parametrize("models, model", [
    (("driving",), "driving"), ((), DEFAULT_MODEL), (("my.onnx", "sintel"), "sintel")])
def test_a_report_onto_a_model_named_by_name_is_refused(models, model):
    path = bundled_file(model)
    plan = plan_eval(EvalOptions(format_name="list", root=Path("ok.txt"), models=models, json_path=path))
    with pytest.raises(OutputError) as raised:
        check_paths(plan.inputs, plan.outputs)
    # a report ends in .json: it is refused by its suffix before its place is compared with the inputs'
    assert str(raised.value) == f"{path}: --json output must end in .json"


def test_numbers_given_as_whole_floats_or_numpy_numbers_are_planned_as_their_types():
    plan = plan_eval(EvalOptions(format_name="list", root=Path("ok.txt"), max_images=np.int64(3), threads=2.0,
                                 scale=np.float32(0.5)))
    assert (plan.max_images, plan.threads, plan.scale) == (3, 2, 0.5)
    assert [type(value) for value in (plan.max_images, plan.threads, plan.scale)] == [int, int, float]
