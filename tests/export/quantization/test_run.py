import pytest

from dmn_export.quantization.plan import QuantizeOptions, plan_quantize
from dmn_export.quantization.run import run_quantize
from dmn_runtime.errors import InputError, ModelError

from ...helpers import write_static_model


@pytest.mark.parametrize("edit, message", [
    ("nan", "disparity holds NaN or inf for a 1x1x8x8 input (broken weights?)"),
    ("times_1000", "disparity is 5.13e+04 to 6.5e+04 px for a 1x1x8x8 input, outside [0, 171.434] px of its "
                   "metadata max_disparity (an edited scale?)"),
    ("max_disparity_3", "disparity is 51.3 to 65 px for a 1x1x8x8 input, outside [0, 3] px of its metadata "
                        "max_disparity (an edited scale?)"),
    ("renamed", "graph has inputs ['left', 'right'] and outputs ['depth'], expected left, right -> disparity (and "
                "optionally confidence)"),
    ("float16", "disparity is float16, expected float32"),
    ("half_size", "disparity is 1x1x4x4 for a 1x1x8x8 input, expected 1x1x8x8"),
])
def test_a_model_the_runtime_refuses_is_refused_before_calibration(edited_model, tmp_path, edit, message):
    path = edited_model(edit)
    output = tmp_path / "out.int8.onnx"
    with pytest.raises(ModelError) as error:
        run_quantize(plan_quantize(QuantizeOptions(model=str(path), output=output)), report=print)
    assert str(error.value) == f"{path}: {message}"
    assert not output.exists()


def test_a_static_model_is_calibrated_at_its_own_size_or_refused_before_calibration(tmp_path):
    model = write_static_model(tmp_path / "static.onnx")
    with pytest.raises(InputError) as error:
        run_quantize(plan_quantize(QuantizeOptions(model=str(model), output=tmp_path / "out.int8.onnx")), report=print)
    assert str(error.value) == (f"{model}: a static model takes 24x16 only, got 448x256 (calibrate a static model at "
                                "its size: --calibration-size 24x16)")
    assert not (tmp_path / "out.int8.onnx").exists()
