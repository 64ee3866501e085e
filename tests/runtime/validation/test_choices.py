import pytest

from dmn_runtime.errors import InputError
from dmn_runtime.validation.choices import check_choice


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
