"""A number option's spec takes what the API takes (Python and numpy numbers, the command line's text) and refuses a
bad value in ``check_number``'s words, naming its option; an option of ``nargs`` values takes that many; a
choice takes its choices (its default checked where it is declared) and ``auto`` where its spec allows it."""
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from dmn_runtime.errors import InputError
from dmn_runtime.options import Option, OptionError, checked, choice, disparity_scale, number

ENGINE = choice("--engine", ("local", "ray"), default="local")
POSITIVE = number("--value", minimum=0, min_open=True)
WHOLE = number("--value", minimum=1, maximum=8, whole=True)
MAX_DISPARITY = disparity_scale("--value", "")


def take(spec: Option, value):
    """``value`` given to a record of the one option ``spec`` -> what ``checked`` makes of it."""
    record = dataclasses.make_dataclass("Record", [("value", object, spec.field())], frozen=True, kw_only=True)
    return checked(record(value=value)).value


def test_a_choice_whose_default_is_not_one_of_its_choices_is_refused_where_it_is_declared():
    with pytest.raises(InputError) as raised:
        choice("--engine", ("local", "ray"), default="remote")
    assert str(raised.value) == "--engine remote: one of local, ray"


def test_a_number_whose_default_is_out_of_its_bounds_is_refused_where_it_is_declared():
    with pytest.raises(InputError) as raised:
        number("--scale", minimum=0, maximum=8, default=9.0)
    assert str(raised.value) == "--scale must be >= 0 and <= 8, got 9"


@pytest.mark.parametrize("spec, value, typed", [
    pytest.param(number("--scale", minimum=0, maximum=8, default=1.0), "1.0", 1.0, id="text_of_the_default"),
    pytest.param(number("--scale", minimum=0, maximum=8, default=1.0), 1.0, 1.0, id="the_default"),
    pytest.param(number("--streams", minimum=1, whole=True, auto=True, default="auto"), "auto", None, id="auto"),
    pytest.param(ENGINE, "local", "local", id="choice"),
])
def test_a_value_left_at_its_default_is_the_default_typed_where_it_was_declared(spec, value, typed):
    assert spec.typed == take(spec, value) == typed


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
    assert take(Option(flag="--pair", nargs=2, metavar="A B"), value) == expected


@pytest.mark.parametrize("value", [("l/",), "l/ r/", ("a", "b", "c")])
def test_an_option_of_two_values_refuses_another_count(value):
    with pytest.raises(OptionError) as raised:
        take(Option(flag="--pair", nargs=2, metavar="A B"), value)
    assert str(raised.value) == f"--pair takes 2 values (A B), got {value!r}"


@pytest.mark.parametrize("spec, value, expected", [
    pytest.param(Option(flag="LEFT"), "l.png", "l.png", id="text"),
    pytest.param(Option(flag="--sbs", kind="flag", default=False), True, True, id="flag"),
    pytest.param(Option(flag="-o", kind="path"), "d.pfm", Path("d.pfm"), id="path"),
    pytest.param(Option(flag="--camera", kind="number", whole=True, multiple=True), ("0", 1.0), (0, 1), id="multiple"),
])
def test_a_record_takes_text_and_flags_as_given_a_path_as_a_path_and_checks_each_of_many(spec, value, expected):
    assert take(spec, value) == expected


def test_the_model_option_is_resolved_where_it_is_declared_and_a_given_one_once_with_its_file_checked(tmp_path):
    from dmn_runtime.errors import ModelError
    from dmn_runtime.options import MODEL
    from dmn_runtime.registry import DEFAULT_MODEL, RESOLVED

    assert MODEL.typed is RESOLVED[DEFAULT_MODEL] is take(MODEL, DEFAULT_MODEL)
    assert take(MODEL, "sintel") is RESOLVED["sintel"] is take(MODEL, RESOLVED["sintel"])  # resolved once
    model = tmp_path / "m.onnx"
    model.write_bytes(b"")
    assert take(MODEL, str(model)).path == model
    with pytest.raises(ModelError) as raised:  # the model's refusal, not a usage error
        take(MODEL, str(tmp_path / "none.onnx"))
    assert str(raised.value).startswith(f"{tmp_path / 'none.onnx'}: neither a bundled model (")
