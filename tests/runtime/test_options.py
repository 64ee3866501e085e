import pytest

from dmn_runtime.errors import InputError
from dmn_runtime.options import Option, OptionError, choice

ENGINE = choice("--engine", ("local", "ray"), default="local")


def test_a_choice_whose_default_is_not_one_of_its_choices_is_refused_where_it_is_declared():
    with pytest.raises(InputError) as raised:
        choice("--engine", ("local", "ray"), default="remote")
    assert str(raised.value) == "--engine remote: one of local, ray"


@pytest.mark.parametrize("value, typed", [("local", "local"), ("ray", "ray")])
def test_a_choice_takes_its_default_and_each_of_its_choices(value, typed):
    assert ENGINE.check(value) == typed


@pytest.mark.parametrize("value", ["remote", ["local"], 1])
def test_a_choice_refuses_what_is_none_of_its_choices_naming_the_option(value):
    with pytest.raises(OptionError) as raised:
        ENGINE.check(value)
    assert (str(raised.value), raised.value.flag, raised.value.choices) == (
        f"--engine {value}: one of local, ray", "--engine", ("local", "ray"))


@pytest.mark.parametrize("value, typed", [("auto", None), (" 3 ", 3), (3.0, 3), ("2e0", 2)])
def test_a_number_option_with_auto_reads_auto_and_whole_numbers(value, typed):
    assert Option(flag="--streams", kind="number", minimum=1, whole=True, auto=True).check(value) == typed


@pytest.mark.parametrize("value, message", [
    ("many", "--streams must be auto or a whole number, got 'many'"),
    ("2.5", "--streams must be a whole number, got 2.5"),
])
def test_a_number_option_with_auto_refuses_other_text(value, message):
    with pytest.raises(OptionError) as raised:
        Option(flag="--streams", kind="number", minimum=1, whole=True, auto=True).check(value)
    assert str(raised.value) == message


def test_a_number_option_without_auto_names_text_that_is_no_number():
    with pytest.raises(OptionError) as raised:
        Option(flag="--scale", kind="number", minimum=0, min_open=True).check("big")
    assert str(raised.value) == "--scale must be a number, got 'big'"
