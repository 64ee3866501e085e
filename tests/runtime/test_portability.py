"""The bundled models in another runtime than ONNX Runtime, with nothing of this package: OpenCV's DNN module
(docs/PORTABILITY.md). Static exports in OpenCV: tests/export/test_portability.py."""
import numpy as np
import pytest

from dmn_runtime import load_model
from dmn_runtime.preprocess import prepare_pair
from dmn_runtime.registry import BUNDLED, CARDS, bundled_file

from ..helpers import EXACT, OPENCV_DYNAMIC, PORTABLE_TOLERANCE, opencv_dnn


@pytest.mark.skipif(not OPENCV_DYNAMIC, reason="OpenCV 4's DNN importer takes static shapes only "
                                               "(dmn-export --static; tests/export/test_portability.py)")
@pytest.mark.parametrize("name", BUNDLED)
def test_every_bundled_model_runs_in_opencv_dnn_at_any_size_as_dmn_infer_does(name, sample_pair):
    model, net_file = load_model(name, provider="cpu", **EXACT), bundled_file(name)
    crop = tuple(np.ascontiguousarray(image[40:139, 100:265]) for image in sample_pair)  # 165x99: H, W % 8 = 3, 5
    for left, right in (sample_pair, crop):
        inputs = prepare_pair(left, right, model.metadata.in_channels)
        got = opencv_dnn(net_file, inputs[0][None], inputs[1][None])[0, 0]
        error = float(np.abs(got - model.predict(left, right)).max())
        assert error <= PORTABLE_TOLERANCE * CARDS[name].max_disparity, f"{name} at {left.shape[1]}x{left.shape[0]}"
