from pathlib import Path

import pytest

from dmn_export.errors import CheckpointError
from dmn_export.plan import ConvertOptions, ExportOptions, plan_convert, plan_export, plan_static
from dmn_runtime.errors import InputError
from dmn_runtime.options import OptionError
from dmn_runtime.validation import memory


@pytest.mark.parametrize("size, batch, shape", [(None, None, None), ("64x32", None, (1, 32, 64)),
                                                ("64x32", 3, (3, 32, 64))])
def test_static_and_batch_plan_the_shape_of_the_export(size, batch, shape):
    assert plan_static(size, batch) == shape


def test_the_export_plan_holds_typed_values(tmp_path):
    (tmp_path / "w.pt").write_bytes(b"")
    plan = plan_export(ExportOptions(weights=str(tmp_path / "w.pt"), output=str(tmp_path / "w.onnx"),
                                     static_size="64x32", batch=3.0, max_disparity="64"))
    assert (plan.static, plan.options.weights, plan.options.batch, plan.options.max_disparity) == (
        (3, 32, 64), tmp_path / "w.pt", 3, 64.0)
    assert type(plan.options.batch) is int


@pytest.mark.parametrize("changes, message", [
    ({"batch": 0}, "--batch must be >= 1 and <= 256, got 0"),
    ({"batch": 257}, "--batch must be >= 1 and <= 256, got 257"),
    ({"batch": 1.5}, "--batch must be a whole number, got 1.5"),
    ({"max_disparity": 1e39}, "--max-disparity must be >= 0.00390625 and <= 1e+06, got 1e+39"),
    ({"trained_on": " \t"}, "--trained-on must be a non-empty text, got ' \\t'"),
])
def test_an_export_option_out_of_bounds_is_refused_by_its_spec(changes, message):
    with pytest.raises(OptionError) as error:
        plan_export(ExportOptions(weights=Path("w.pt"), output=Path("w.onnx"), static_size="64x32", **changes))
    assert str(error.value) == message


def test_a_static_size_that_does_not_fit_in_memory_is_refused(monkeypatch):
    monkeypatch.setattr(memory, "available_memory", lambda: 2 ** 30)
    with pytest.raises(InputError) as error:
        plan_static("4096x4096")
    assert str(error.value) == ("4096x4096 needs about 6.2 GiB for inference, more than the 1.0 GiB available; the "
                                "export runs the network at its static size; choose a smaller --static or --batch")


@pytest.mark.parametrize("changes, message", [
    ({"trained_on": ""}, "--trained-on must be a non-empty text, got ''"),
    ({"trained_on": " \t"}, "--trained-on must be a non-empty text, got ' \\t'"),
    ({"name": ""}, "--name must be a non-empty text, got ''"),
    ({"max_disparity": 1e39}, "--max-disparity must be >= 0.00390625 and <= 1e+06, got 1e+39"),
    ({"max_disparity": float("nan")}, "--max-disparity must be a finite number, got nan"),
    ({"max_disparity": float("inf")}, "--max-disparity must be a finite number, got inf"),
])
def test_convert_options_refuse_empty_text_and_bad_numbers(changes, message):
    with pytest.raises(OptionError) as error:
        plan_convert(ConvertOptions(weights=Path("w.h5"), output=Path("w.pt"), **changes))
    assert str(error.value) == message


def test_convert_takes_a_keras_file_only():
    with pytest.raises(CheckpointError) as error:
        plan_convert(ConvertOptions(weights=Path("w.pt"), output=Path("o.pt")))
    assert str(error.value) == "w.pt: expected a Keras .h5 file"


@pytest.mark.parametrize("plan, given", [(plan_export, ExportOptions), (plan_convert, ConvertOptions)])
def test_a_folder_as_weights_is_named_as_a_folder_not_as_the_outputs_place(tmp_path, plan, given):
    (tmp_path / "w.h5").mkdir()
    suffix = ".onnx" if plan is plan_export else ".pt"
    with pytest.raises(InputError) as raised:
        plan(given(weights=tmp_path / "w.h5", output=tmp_path / "w.h5" / f"out{suffix}"))
    assert str(raised.value) == f"{tmp_path / 'w.h5'}: is a folder, not a regular file"
