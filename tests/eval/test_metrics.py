import numpy as np
import pytest

from dmn_eval.metrics import ImageErrors, end_point_errors, image_averaged, image_errors, pooled, scored_pixels

TRUTH = np.array([[10.0, 10.0, 100.0, 2.0], [50.0, 1.0, 0.0, 40.0]], np.float32)
VALID = np.array([[True, True, True, True], [True, True, False, True]])
# errors on valid pixels: 0.5, 1.5, 4.0, 2.5, 2.5, hole, -, 3.5
PREDICTION = np.array([[10.5, 8.5, 104.0, 4.5], [52.5, np.nan, 7.0, 43.5]], np.float32)


def test_hand_computed_metrics_of_one_image():
    errors = image_errors(PREDICTION, TRUTH, VALID)
    assert (errors.pixels, errors.bad_counts, errors.d1_count) == (7, (6, 5, 3), 2)
    assert (errors.candidates, errors.predicted, errors.density()) == (7, 6, 6 / 7)
    metrics = errors.metrics()
    # EPE: (0.5 + 1.5 + 4.0 + 2.5 + 2.5 + 1.0 (hole: |0 - 1|) + 3.5) / 7
    assert metrics["epe"] == pytest.approx(15.5 / 7)
    # D1: 104 vs 100 is > 3 px but only 4 %, 43.5 vs 40 is > 3 px and 8.75 %, the hole always counts
    assert metrics["d1"] == pytest.approx(100 * 2 / 7)
    assert (metrics["bad1"], metrics["bad2"], metrics["bad3"]) == pytest.approx(
        (100 * 6 / 7, 100 * 5 / 7, 100 * 3 / 7))


def test_pixel_weighted_and_image_averaged_aggregates_differ_as_they_should():
    small = ImageErrors(pixels=1, abs_error_sum=10.0, d1_count=1, bad_counts=(1, 1, 1), candidates=1, predicted=1)
    large = ImageErrors(pixels=9, abs_error_sum=0.0, d1_count=0, bad_counts=(0, 0, 0), candidates=9, predicted=9)
    assert pooled([small, large]).metrics()["epe"] == pytest.approx(1.0)
    assert image_averaged([small, large])["epe"] == pytest.approx(5.0)
    assert image_averaged([small, large])["bad3"] == pytest.approx(50.0)


def test_an_image_without_valid_pixels_has_nan_metrics_and_no_weight():
    empty = image_errors(np.zeros((2, 2), np.float32), np.zeros((2, 2), np.float32), np.zeros((2, 2), bool))
    assert np.isnan(empty.metrics()["epe"])
    assert np.isnan(empty.density())
    assert image_averaged([empty, ImageErrors(1, 2.0, 0, (1, 0, 0), 1, 1)])["epe"] == 2.0


def test_shapes_must_agree():
    with pytest.raises(ValueError, match="differ"):
        image_errors(np.zeros((2, 3)), np.zeros((2, 2)), np.ones((2, 2), bool))


def test_skipping_holes_scores_the_predicted_pixels_only_and_keeps_the_density():
    errors = image_errors(PREDICTION, TRUTH, VALID, skip_holes=True)
    assert (errors.pixels, errors.bad_counts, errors.d1_count) == (6, (5, 4, 2), 1)
    assert (errors.candidates, errors.predicted, errors.density()) == (7, 6, 6 / 7)
    # EPE: (0.5 + 1.5 + 4.0 + 2.5 + 2.5 + 3.5) / 6, the hole left out
    assert errors.metrics()["epe"] == pytest.approx(14.5 / 6)


@pytest.mark.parametrize("skip_holes, expected", [
    (False, [0.5, 1.5, 4.0, 2.5, 2.5, 1.0, 3.5]),
    (True, [0.5, 1.5, 4.0, 2.5, 2.5, 3.5]),
])
def test_end_point_errors_are_the_scored_pixels_in_row_major_order(skip_holes, expected):
    scored = scored_pixels(PREDICTION, TRUTH, VALID, skip_holes=skip_holes)
    np.testing.assert_array_equal(end_point_errors(PREDICTION, TRUTH, scored), expected)


def test_pooled_density_is_pixel_weighted():
    first = ImageErrors(4, 0.0, 0, (0, 0, 0), candidates=4, predicted=1)
    second = ImageErrors(6, 0.0, 0, (0, 0, 0), candidates=6, predicted=6)
    assert pooled([first, second]).density() == 0.7
