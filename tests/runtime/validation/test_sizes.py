import pytest

from dmn_runtime.errors import InputError
from dmn_runtime.validation.sizes import MAX_SIDE, parse_size

BIG = "9" * 400


@pytest.mark.parametrize("text, message", [
    ("1024", "size must be WIDTHxHEIGHT (e.g. 1024x436), got '1024'"),
    ("7x8", "size 7x8 is below the model's minimum of 8x8"),
    (f"{MAX_SIDE + 1}x8", f"size must be at most {MAX_SIDE} px a side, got '{MAX_SIDE + 1}x8'"),
    (f"{BIG}x8", f"size must be at most {MAX_SIDE} px a side, got '{BIG[:30]}...'"),
    (f"8x{BIG}", f"size must be at most {MAX_SIDE} px a side, got '8x{BIG[:28]}...'"),
])
def test_a_size_outside_what_can_run_is_one_line(text, message):
    with pytest.raises(InputError) as raised:
        parse_size(text)
    assert str(raised.value) == message


def test_the_largest_side_parses():
    assert parse_size(f"{MAX_SIDE}x8") == (MAX_SIDE, 8)
