import math

import numpy as np
import pytest

from dmn_runtime import load_model
from dmn_runtime.confidence import (CONSISTENCY_PX, consistency_error, lr_confidence, mask_below,
                                    predict_left_right, predict_with_confidence)
from dmn_runtime.errors import InputError
from dmn_runtime.io.formats import read_pfm
from ..helpers import EXACT, SAMPLES


def constant(value: float, width: int = 6, height: int = 2) -> np.ndarray:
    return np.full((height, width), value, np.float32)


def test_a_constant_disparity_is_fully_consistent_where_its_match_is_inside():
    # x - 2 falls outside for x = 0, 1 only
    expected = np.array([[0, 0, 1, 1, 1, 1]] * 2, np.float32)
    np.testing.assert_array_equal(lr_confidence(constant(2.0), constant(2.0)), expected)


@pytest.mark.parametrize("left, right, error", [(2.0, 3.0, 1.0), (2.0, 2.5, 0.5), (1.5, 0.0, 1.5)])
def test_a_known_disagreement_gives_its_error_and_confidence(left, right, error):
    errors, inside = consistency_error(constant(left), constant(right))
    assert errors[0, 3:].tolist() == [error] * 3
    assert inside[0].tolist() == [False] * math.ceil(left) + [True] * (6 - math.ceil(left))
    confidence = lr_confidence(constant(left), constant(right))
    assert confidence[0, 5] == np.float32(math.exp(-error / CONSISTENCY_PX))


def test_the_right_disparity_is_sampled_with_linear_interpolation():
    left = constant(1.5, width=4, height=1)
    right = np.array([[0.0, 1.0, 3.0, 5.0]], np.float32)
    # x = 2 matches 0.5 (right 0.5), x = 3 matches 1.5 (right 2.0); x = 0, 1 are outside
    errors, inside = consistency_error(left, right)
    assert errors.tolist() == [[0.0, 0.0, 1.0, 0.5]]
    assert inside.tolist() == [[False, False, True, True]]


def test_a_match_on_the_last_column_is_inside():
    errors, inside = consistency_error(constant(-5.0), constant(-5.0))
    assert inside[0].tolist() == [True] + [False] * 5
    assert errors[0, 0] == 0.0


def test_tolerance_sets_the_error_at_which_confidence_is_one_over_e():
    assert lr_confidence(constant(2.0), constant(4.0), tolerance=2.0)[0, 5] == np.float32(math.exp(-1.0))


@pytest.mark.parametrize("left, right, message", [
    (np.zeros((2, 3), np.float32), np.zeros((2, 4), np.float32),
     "left disparity has shape (2, 3) but right disparity has shape (2, 4)"),
    (np.array([[1.0, np.nan]], np.float32), np.zeros((1, 2), np.float32),
     "left disparity holds NaN or inf at 1 of 2 elements"),
    (np.zeros((1, 2), np.float32), np.array([[np.inf, -np.inf]], np.float32),
     "right disparity holds NaN or inf at 2 of 2 elements"),
    (np.zeros((1, 2, 1), np.float32), np.zeros((1, 2), np.float32),
     "left disparity must have 2 dimensions, got shape (1, 2, 1)"),
    ([[1.0]], np.zeros((1, 1), np.float32), "left disparity must be a numpy array, got list"),
])
def test_bad_disparities_are_refused_in_one_line(left, right, message):
    with pytest.raises(InputError) as raised:
        lr_confidence(left, right)
    assert str(raised.value) == message


@pytest.mark.parametrize("tolerance, message", [
    (0, "tolerance must be > 0, got 0"), (float("nan"), "tolerance must be a finite number, got nan"),
    ("1", "tolerance must be a number, got '1'")])
def test_a_bad_tolerance_is_refused(tolerance, message):
    with pytest.raises(InputError) as raised:
        lr_confidence(constant(1.0), constant(1.0), tolerance=tolerance)
    assert str(raised.value) == message


CONFIDENCE = np.array([[0.0, 0.5, 0.7, 1.0]], np.float32)
DISPARITY = np.array([[1.0, 2.0, 3.0, 4.0]], np.float32)


@pytest.mark.parametrize("threshold, expected", [
    (0.0, [1.0, 2.0, 3.0, 4.0]), (0.5, [np.inf, 2.0, 3.0, 4.0]), (0.6, [np.inf, np.inf, 3.0, 4.0]),
    (1.0, [np.inf, np.inf, np.inf, 4.0]), (np.float32(0.7), [np.inf, np.inf, 3.0, 4.0])])
def test_mask_below_marks_less_confident_pixels_invalid(threshold, expected):
    masked = mask_below(DISPARITY, CONFIDENCE, threshold)
    assert masked.dtype == np.float32 and masked.tolist() == [expected]
    assert DISPARITY.tolist() == [[1.0, 2.0, 3.0, 4.0]]


@pytest.mark.parametrize("disparity, confidence, threshold, message", [
    (DISPARITY, CONFIDENCE, 1.5, "min confidence must be >= 0 and <= 1, got 1.5"),
    (DISPARITY, CONFIDENCE, -0.1, "min confidence must be >= 0 and <= 1, got -0.1"),
    (DISPARITY, CONFIDENCE, float("inf"), "min confidence must be a finite number, got inf"),
    (DISPARITY, CONFIDENCE, None, "min confidence must be a number, got None"),
    (DISPARITY, CONFIDENCE[:, :3], 0.5, "disparity has shape (1, 4) but confidence has shape (1, 3)"),
    (DISPARITY, CONFIDENCE * 2, 0.5, "confidence must lie in [0, 1], got values from 0 to 2"),
    (DISPARITY * np.nan, CONFIDENCE, 0.5, "disparity holds NaN or inf at 4 of 4 elements"),
])
def test_mask_below_refuses_bad_inputs(disparity, confidence, threshold, message):
    with pytest.raises(InputError) as raised:
        mask_below(disparity, confidence, threshold)
    assert str(raised.value) == message


class MirrorRecorder:
    """Stands in for a model: records its calls, answers each pair with its left image's first channel."""

    def __init__(self):
        self.calls = []

    def predict_batch(self, lefts, rights, scale=1.0):
        self.calls.append((lefts, rights, scale))
        return np.stack([left[..., 0].astype(np.float32) for left in lefts])


def test_both_views_come_from_one_batch_of_the_pair_and_its_mirrored_swap():
    left = np.arange(12, dtype=np.uint8).reshape(2, 6, 1)
    right = left + 100
    recorder = MirrorRecorder()
    left_disparity, right_disparity = predict_left_right(recorder, left, right, scale=0.5)
    (lefts, rights, scale), = recorder.calls
    assert scale == 0.5 and len(lefts) == len(rights) == 2
    np.testing.assert_array_equal(lefts[1], right[:, ::-1])
    np.testing.assert_array_equal(rights[1], left[:, ::-1])
    # mirrored back, the second prediction lines up with the right view
    np.testing.assert_array_equal(left_disparity, left[..., 0])
    np.testing.assert_array_equal(right_disparity, right[..., 0])


@pytest.fixture(scope="module")
def kitti2015():
    return load_model("kitti2015", **EXACT)  # exact ONNX Runtime: the same bits at batch 1 and 2


def test_the_disparity_with_confidence_is_the_plain_prediction(kitti2015, sample_pair):
    disparity, confidence = predict_with_confidence(kitti2015, *sample_pair)
    np.testing.assert_array_equal(disparity, kitti2015.predict(*sample_pair))
    assert confidence.dtype == np.float32 and confidence.shape == disparity.shape
    assert 0.0 <= confidence.min() and confidence.max() <= 1.0


def test_the_most_confident_half_has_a_lower_error_on_the_sample(kitti2015, sample_pair):
    disparity, confidence = predict_with_confidence(kitti2015, *sample_pair)
    truth = read_pfm(SAMPLES / "disparity.pfm")
    valid = np.isfinite(truth)
    errors, certainty = np.abs(disparity - truth)[valid], confidence[valid]
    confident = certainty >= np.median(certainty)
    assert errors[confident].mean() < errors.mean()


def test_predict_with_confidence_true_is_the_confidence_modules_pair(kitti2015, sample_pair):
    model = kitti2015
    left, right = (image[:96, :160] for image in sample_pair)
    disparity, confidence = model.predict(left, right, confidence=True)
    expected = predict_with_confidence(model, left, right)
    assert np.array_equal(disparity, expected[0]) and np.array_equal(confidence, expected[1])
    assert np.array_equal(disparity, model.predict(left, right))


@pytest.fixture(scope="module")
def confident_file(tmp_path_factory):
    pytest.importorskip("onnx")
    from ..helpers import write_confident_model

    return write_confident_model(tmp_path_factory.mktemp("confident") / "confident.onnx")


@pytest.mark.onnx
@pytest.mark.parametrize("variant", [EXACT, pytest.param({"backend": "openvino", "precision": "fp32"},
                                                         marks=pytest.mark.openvino)])
@pytest.mark.parametrize("scale", [1.0, 0.5])
def test_a_model_with_its_own_confidence_gives_it_in_one_run(confident_file, variant, scale):
    """Its confidence is the graph's second output (here the right image's mean), not a left-right check."""
    model = load_model(confident_file, **variant)
    left = np.full((16, 24, 3), 51, np.uint8)
    right = np.full((16, 24, 3), 204, np.uint8)
    disparity, confidence = model.predict(left, right, scale=scale, confidence=True)
    assert model.confident and disparity.shape == confidence.shape == (16, 24)
    np.testing.assert_allclose(disparity, 20.0 * (1 / scale), rtol=1e-5)
    np.testing.assert_allclose(confidence, 0.8, rtol=1e-5)


@pytest.mark.onnx
def test_a_confidence_outside_0_1_is_refused_at_load(tmp_path):
    from dmn_runtime.errors import ModelError

    from ..helpers import write_confident_model

    path = write_confident_model(tmp_path / "bad.onnx", confidence_offset=1.5)
    with pytest.raises(ModelError) as raised:
        load_model(path, **EXACT)
    assert str(raised.value) == f"{path}: confidence is 1.5 to 1.5 for a 1x3x8x8 input, outside [0, 1]"
