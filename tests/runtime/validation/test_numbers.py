import numpy as np
import pytest

from dmn_runtime.errors import InputError
from dmn_runtime.validation.numbers import (FLOAT32_MAX, FLOAT32_TINY, check_max_disparity, check_number, check_scale,
                                            shown)


@pytest.mark.parametrize("number, text", [(8.0, "8"), (0.5, "0.5"), (1e39, "1e+39"), (1e-300, "1e-300"),
                                          (8.0000001, "8.0000001"), (1e6 + 0.5, "1000000.5"),
                                          (123456789.0, "123456789"), (2.0 ** 31, "2147483648"), (np.float32(0.1), "0.1"),
                                          (float("nan"), "nan"), (float("inf"), "inf")])
def test_a_number_is_shown_with_the_digits_that_read_back_as_it(number, text):
    assert shown(number) == text


@pytest.mark.parametrize("check, value, message", [
    (check_scale, 8.0000001, "scale must be > 0 and <= 8, got 8.0000001"),
    (check_scale, 1e39, "scale must be > 0 and <= 8, got 1e+39"),
    (check_max_disparity, 1e-30, "max disparity must be >= 0.00390625 and <= 1e+06, got 1e-30"),
    (check_max_disparity, 0.00390624, "max disparity must be >= 0.00390625 and <= 1e+06, got 0.00390624"),
    (lambda value: check_number(value, "count", whole=True), 2.0000001, "count must be a whole number, got 2.0000001"),
    (check_scale, 10 ** 400, "scale must be a finite number, got an integer of 401 digits"),
])
def test_a_refused_number_is_shown_apart_from_its_bound(check, value, message):
    with pytest.raises(InputError) as raised:
        check(value)
    assert str(raised.value) == message


def test_the_float32_limits_written_out_are_numpys():
    assert (FLOAT32_MAX, FLOAT32_TINY) == (float(np.finfo(np.float32).max), float(np.finfo(np.float32).tiny))
