import itertools

import numpy as np
import pytest

from dmn_eval.sparsification import DENSITIES, auc, optimal_sparsification, sparsification
from dmn_runtime.errors import InputError

ERRORS = np.array([[4.0, 1.0], [0.0, 3.0]], np.float32)
CONFIDENCE = np.array([[0.1, 0.9], [0.5, 0.2]], np.float32)  # ranks 1.0, 0.0, 3.0, 4.0


def test_the_curve_keeps_the_most_confident_pixels():
    assert sparsification(ERRORS, CONFIDENCE, (1.0, 0.75, 0.5, 0.25)) == [
        (1.0, 2.0), (0.75, 4.0 / 3.0), (0.5, 0.5), (0.25, 1.0)]


def test_the_optimal_curve_ranks_by_the_true_error():
    assert optimal_sparsification(ERRORS, (1.0, 0.75, 0.5, 0.25)) == [
        (1.0, 2.0), (0.75, 4.0 / 3.0), (0.5, 0.5), (0.25, 0.0)]


def test_a_density_keeps_the_rounded_share_and_at_least_one_pixel():
    errors = np.arange(10, dtype=np.float32)
    # 0.25 of 10 keeps 3 (2.5 rounded half up), 0.01 keeps 1
    assert optimal_sparsification(errors, (0.25, 0.01)) == [(0.25, 1.0), (0.01, 0.0)]


def test_equal_confidences_keep_the_row_major_order():
    assert sparsification(np.array([5.0, 1.0]), np.array([0.5, 0.5]), (0.5,)) == [(0.5, 5.0)]


def test_auc_is_the_trapezoid_over_density_in_any_order():
    assert auc([(1.0, 2.0), (0.5, 1.0), (0.25, 0.0)]) == pytest.approx(0.5 * 1.5 + 0.25 * 0.5)
    assert auc([(0.25, 0.0), (1.0, 2.0), (0.5, 1.0)]) == pytest.approx(0.875)


@pytest.mark.parametrize("order", list(itertools.permutations(range(4))))
def test_the_optimal_auc_is_at_most_that_of_any_ordering(order):
    confidence = np.empty(4, np.float32)
    confidence[list(order)] = [4, 3, 2, 1]
    errors = ERRORS.ravel()
    densities = (1.0, 0.75, 0.5, 0.25)
    assert auc(optimal_sparsification(errors, densities)) <= auc(sparsification(errors, confidence, densities))


def test_the_default_densities_run_from_all_pixels_to_a_tenth():
    curve = sparsification(np.arange(10, dtype=np.float32), -np.arange(10, dtype=np.float32))
    assert [density for density, _ in curve] == list(DENSITIES)
    assert curve[-1] == (0.1, 0.0) and curve[0] == (1.0, 4.5)


@pytest.mark.parametrize("errors, confidence, densities, message", [
    (ERRORS, CONFIDENCE[0], DENSITIES, "errors has shape (2, 2) but confidence has shape (2,)"),
    (-ERRORS - 1, CONFIDENCE, DENSITIES, "errors must be >= 0, got -5"),
    (ERRORS * np.nan, CONFIDENCE, DENSITIES, "errors holds NaN or inf at 4 of 4 elements"),
    (ERRORS, CONFIDENCE * np.inf, DENSITIES, "confidence holds NaN or inf at 4 of 4 elements"),
    (ERRORS, CONFIDENCE, (1.0, 0.0), "density must be > 0 and <= 1, got 0"),
    (ERRORS, CONFIDENCE, (1.5,), "density must be > 0 and <= 1, got 1.5"),
    (ERRORS, CONFIDENCE, (), "sparsification needs at least one density"),
    (np.zeros(0), np.zeros(0), DENSITIES, "sparsification needs at least one pixel"),
])
def test_bad_inputs_are_refused_in_one_line(errors, confidence, densities, message):
    with pytest.raises(InputError) as raised:
        sparsification(errors, confidence, densities)
    assert str(raised.value) == message


@pytest.mark.parametrize("curve", [[(1.0, 2.0)], [(0.5, 1.0), (0.5, 2.0)]])
def test_auc_needs_two_different_densities(curve):
    with pytest.raises(InputError, match="^an area under a curve needs two or more different densities"):
        auc(curve)
