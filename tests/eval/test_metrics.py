import numpy as np
import pytest

from dmn_eval.metrics import ImageErrors, image_averaged, image_errors, pooled

TRUTH = np.array([[10.0, 10.0, 100.0, 2.0], [50.0, 1.0, 0.0, 40.0]], np.float32)
VALID = np.array([[True, True, True, True], [True, True, False, True]])
# errors on valid pixels: 0.5, 1.5, 4.0, 2.5, 2.5, hole, -, 3.5
PREDICTION = np.array([[10.5, 8.5, 104.0, 4.5], [52.5, np.nan, 7.0, 43.5]], np.float32)


def test_hand_computed_metrics_of_one_image():
    errors = image_errors(PREDICTION, TRUTH, VALID)
    assert (errors.pixels, errors.bad_counts, errors.d1_count) == (7, (6, 5, 3), 2)
    metrics = errors.metrics()
    # EPE: (0.5 + 1.5 + 4.0 + 2.5 + 2.5 + 1.0 (hole: |0 - 1|) + 3.5) / 7
    assert metrics["epe"] == pytest.approx(15.5 / 7)
    # D1: 104 vs 100 is > 3 px but only 4 %, 43.5 vs 40 is > 3 px and 8.75 %, the hole always counts
    assert metrics["d1"] == pytest.approx(100 * 2 / 7)
    assert (metrics["bad1"], metrics["bad2"], metrics["bad3"]) == pytest.approx(
        (100 * 6 / 7, 100 * 5 / 7, 100 * 3 / 7))


def test_pixel_weighted_and_image_averaged_aggregates_differ_as_they_should():
    small = ImageErrors(pixels=1, abs_error_sum=10.0, d1_count=1, bad_counts=(1, 1, 1))
    large = ImageErrors(pixels=9, abs_error_sum=0.0, d1_count=0, bad_counts=(0, 0, 0))
    assert pooled([small, large]).metrics()["epe"] == pytest.approx(1.0)
    assert image_averaged([small, large])["epe"] == pytest.approx(5.0)
    assert image_averaged([small, large])["bad3"] == pytest.approx(50.0)


def test_an_image_without_valid_pixels_has_nan_metrics_and_no_weight():
    empty = image_errors(np.zeros((2, 2), np.float32), np.zeros((2, 2), np.float32), np.zeros((2, 2), bool))
    assert np.isnan(empty.metrics()["epe"])
    assert image_averaged([empty, ImageErrors(1, 2.0, 0, (1, 0, 0))])["epe"] == 2.0


def test_shapes_must_agree():
    with pytest.raises(ValueError, match="differ"):
        image_errors(np.zeros((2, 3)), np.zeros((2, 2)), np.ones((2, 2), bool))
