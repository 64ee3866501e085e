"""backends.budget: the accuracy budget against exact fp32, the one check of an output against it."""
import numpy as np
import pytest

from dmn_runtime.backends.budget import MEAN_PX, OFF_SHARE, Accuracy, check_accuracy, measure_accuracy
from dmn_runtime.errors import InputError, ModelError

EXACT = np.full((10, 100), 50.0, np.float32)


def test_an_output_is_measured_by_its_mean_its_share_off_by_a_pixel_and_its_largest_error():
    shifted = EXACT.copy()
    shifted[0, :3] += 2.0  # 3 of 1000 pixels off by 2 px
    shifted[1] += 0.05
    accuracy = measure_accuracy(shifted, EXACT)
    assert accuracy == Accuracy(pytest.approx((6 + 5) / 1000, abs=1e-6), 0.003, 2.0)
    assert accuracy.within() and not accuracy.within(0.05)
    assert accuracy.words() == "mean 0.011 px, 0.30 % off by > 1 px, max 2.00 px"


@pytest.mark.parametrize("offset, pixels, words", [
    (0.11, 1000, "mean 0.110 px, 0.00 % off by > 1 px, max 0.11 px"),     # the mean leaves it
    (1.5, 11, "mean 0.017 px, 1.10 % off by > 1 px, max 1.50 px"),        # the share off by > 1 px leaves it
])
def test_the_budget_check_refuses_a_variant_that_leaves_it_in_one_line(offset, pixels, words):
    reduced = EXACT.copy()
    reduced.reshape(-1)[:pixels] += offset
    with pytest.raises(ModelError) as raised:
        check_accuracy(reduced, EXACT, "bf16 on OpenVINO: AMX (sintel, the sample)")
    assert str(raised.value) == (f"bf16 on OpenVINO: AMX (sintel, the sample): leaves the accuracy budget against "
                                 f"exact fp32 ({words}; the budget: mean <= 0.1 px, <= 1 % off by > 1 px)")


def test_the_budgets_edges_are_inside_it():
    reduced = EXACT.copy()
    reduced.reshape(-1)[:10] += 1.5  # exactly 1 % off by > 1 px, mean 0.015
    assert check_accuracy(reduced, EXACT, "x").off_share == OFF_SHARE
    assert check_accuracy(EXACT + np.float32(MEAN_PX / 2), EXACT, "x").within()


def test_outputs_of_two_shapes_are_no_comparison():
    with pytest.raises(InputError, match=r"disparity has shape \(10, 99\) but exact disparity has shape \(10, 100\)"):
        measure_accuracy(EXACT[:, :99], EXACT)
