"""A number option's spec takes what the API takes (Python and numpy numbers, the command line's text) and refuses a
bad value in ``check_number``'s words, naming its option; an option of ``nargs`` values takes that many."""
import numpy as np
import pytest

from dmn_runtime.options import Option, OptionError, disparity_scale, number

POSITIVE = number("--value", minimum=0, min_open=True)
WHOLE = number("--value", minimum=1, maximum=8, whole=True)
MAX_DISPARITY = disparity_scale("--value", "")


@pytest.mark.parametrize("spec, value, expected", [
    pytest.param(POSITIVE, "2.5", 2.5, id="text"),
    pytest.param(POSITIVE, np.float32(0.5), 0.5, id="numpy_float32"),
    pytest.param(WHOLE, np.int64(3), 3, id="numpy_int64"),
    pytest.param(WHOLE, "4", 4, id="whole_text"),
])
def test_a_number_option_takes_what_the_api_takes(spec, value, expected):
    checked = spec.check(value)
    assert (checked, type(checked)) == (expected, type(expected))


@pytest.mark.parametrize("spec, value, message", [
    pytest.param(POSITIVE, "0", "--value must be > 0, got 0", id="zero"),
    pytest.param(POSITIVE, np.float64("nan"), "--value must be a finite number, got nan", id="numpy_nan"),
    pytest.param(POSITIVE, True, "--value must be a number, got True", id="bool"),
    pytest.param(WHOLE, "2.5", "--value must be a whole number, got 2.5", id="not_whole"),
    pytest.param(WHOLE, "9", "--value must be >= 1 and <= 8, got 9", id="above"),
    pytest.param(MAX_DISPARITY, "1e-30", "--value must be >= 0.00390625 and <= 1e+06, got 1e-30",
                 id="max_disparity_below"),
    pytest.param(MAX_DISPARITY, "1000000.5", "--value must be >= 0.00390625 and <= 1e+06, got 1000000.5",
                 id="max_disparity_above"),
])
def test_a_bad_number_is_refused_in_check_numbers_words(spec, value, message):
    with pytest.raises(OptionError) as raised:
        spec.check(value)
    assert (str(raised.value), raised.value.flag) == (message, "--value")


@pytest.mark.parametrize("value, expected", [(("l/", "r/"), ("l/", "r/")), (["l/", "r/"], ("l/", "r/")),
                                             (None, None)])
def test_an_option_of_two_values_is_a_tuple_of_them(value, expected):
    assert Option(flag="--pair", nargs=2, metavar="A B").check(value) == expected


@pytest.mark.parametrize("value", [("l/",), "l/ r/", ("a", "b", "c")])
def test_an_option_of_two_values_refuses_another_count(value):
    with pytest.raises(OptionError) as raised:
        Option(flag="--pair", nargs=2, metavar="A B").check(value)
    assert str(raised.value) == f"--pair takes 2 values (A B), got {value!r}"
