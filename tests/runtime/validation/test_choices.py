import pytest

from dmn_runtime.errors import InputError
from dmn_runtime.validation.choices import check_choice, check_given_once, first_repeated


def test_a_known_choice_is_returned():
    assert check_choice("ray", "--engine", ("local", "ray")) == "ray"


@pytest.mark.parametrize("value, message", [
    ("spark", "--engine spark: one of local, ray"),
    ("a\x1bb", "--engine a\\x1bb: one of local, ray"),
    (None, "--engine None: one of local, ray"),
])
def test_an_unknown_choice_is_one_line_naming_the_choices(value, message):
    with pytest.raises(InputError) as raised:
        check_choice(value, "--engine", ("local", "ray"))
    assert str(raised.value) == message


@pytest.mark.parametrize("values, repeated", [((), None), (("a", "b"), None), (("a", "b", "a", "b"), "a"),
                                              ((4, 8, 8), 8), ((("1x1", "m"), ("1x1", "m")), ("1x1", "m"))])
def test_the_first_repeated_value_is_found(values, repeated):
    assert first_repeated(values) == repeated


def test_a_value_given_twice_is_one_line_naming_the_option():
    check_given_once(("a", "b"), "--model")
    with pytest.raises(InputError, match=r"^--model a\\nb is given twice$"):
        check_given_once(("x", "a\nb", "a\nb"), "--model")
