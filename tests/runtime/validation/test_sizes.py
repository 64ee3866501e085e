import pytest

from dmn_runtime.errors import InputError
from dmn_runtime.validation.sizes import MAX_SIDE, check_static_shape, parse_size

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


@pytest.mark.parametrize("static, shape", [(None, (3, 20, 10)), ((1, 16, 24), (1, 24, 16)), ((2, 16, 24), (2, 24, 16))])
def test_a_static_model_takes_its_own_shape_and_a_dynamic_one_any(static, shape):
    check_static_shape(static, *shape, "m.onnx")


@pytest.mark.parametrize("static, shape, message", [
    ((1, 16, 24), (1, 32, 16), "a static model takes 24x16 only, got 32x16 (run a model exported without --static, "
                               "or export one with --static 32x16)"),
    ((1, 16, 24), (2, 24, 16), "a static model takes 24x16 only, got 24x16 x 2 (run a model exported without "
                               "--static, or export one with --static 24x16 --batch 2)"),
    ((4, 16, 24), (1, 24, 16), "a static model takes 24x16 x 4 only, got 24x16 (run a model exported without "
                               "--static, or export one with --static 24x16)"),
])
def test_another_shape_than_a_static_models_is_one_line(static, shape, message):
    with pytest.raises(InputError) as raised:
        check_static_shape(static, *shape, "m.onnx")
    assert str(raised.value) == f"m.onnx: {message}"
