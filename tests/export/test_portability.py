"""Every bundled model exported with a static shape (dmn-export --static) runs in OpenCV's DNN module (OpenCV 4
too) as dmn-infer runs the bundled dynamic model; the dynamic files themselves: tests/runtime/test_portability.py."""
import numpy as np
import pytest

from dmn_export.checkpoint import load_checkpoint
from dmn_export.onnx_export import export_onnx
from dmn_runtime import load_model
from dmn_runtime.io.images import read_image
from dmn_runtime.preprocess import prepare_pair
from dmn_runtime.registry import BUNDLED, CARDS

from ..helpers import EXACT, PORTABLE_TOLERANCE, SAMPLES, opencv_dnn
from .helpers import BUNDLED_PT

# A 165x99 crop of the sample (H % 8 = 3, W % 8 = 5: the padded border on every side): a quick static size.
CROP = (slice(40, 139), slice(100, 265))


@pytest.fixture(scope="module")
def crop_pair():
    return tuple(np.ascontiguousarray(read_image(SAMPLES / name)[CROP]) for name in ("left.png", "right.png"))


@pytest.mark.parametrize("name", BUNDLED)
def test_every_bundled_model_exported_static_runs_in_opencv_dnn_as_dmn_infer_does(tmp_path, name, crop_pair):
    model, metadata = load_checkpoint(BUNDLED_PT / f"{name}.pt")
    static = tmp_path / f"{name}.static.onnx"
    export_onnx(model, metadata, static, static=(1, 99, 165))
    expected = load_model(name, provider="cpu", **EXACT).predict(*crop_pair)
    inputs = prepare_pair(*crop_pair, model.in_channels)
    bound = PORTABLE_TOLERANCE * CARDS[name].max_disparity
    assert np.abs(opencv_dnn(static, inputs[0][None], inputs[1][None])[0, 0] - expected).max() <= bound
    assert np.abs(load_model(static, provider="cpu", **EXACT).predict(*crop_pair) - expected).max() <= bound
