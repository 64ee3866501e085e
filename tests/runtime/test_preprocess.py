import numpy as np
import pytest

from dmn_runtime.errors import InputError
from dmn_runtime.preprocess import check_batch, check_image, check_pair, prepare_pair, resize, to_network


@pytest.mark.parametrize("shape, channels, expected", [
    ((4, 5), 3, (3, 4, 5)), ((4, 5, 1), 3, (3, 4, 5)), ((4, 5, 3), 3, (3, 4, 5)), ((4, 5, 4), 3, (3, 4, 5)),
    ((4, 5), 1, (1, 4, 5)), ((4, 5, 3), 1, (1, 4, 5)), ((4, 5, 4), 1, (1, 4, 5)),
])
def test_to_network_converts_to_the_models_channels(shape, channels, expected):
    assert to_network(np.zeros(shape, np.uint8), channels).shape == expected


def test_gray_to_rgb_replicates_and_rgb_to_gray_is_bt601_luma():
    gray = np.array([[10, 200]], np.uint8)
    np.testing.assert_allclose(to_network(gray, 3) * 255, np.repeat(gray[None].astype(np.float32), 3, 0), rtol=1e-6)
    rgb = np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255]]], np.uint8)
    np.testing.assert_allclose(to_network(rgb, 1)[0, 0] * 255, [76, 150, 29], rtol=1e-6)  # 0.299, 0.587, 0.114


@pytest.mark.parametrize("dtype, top", [(np.uint8, 255), (np.uint16, 65535)])
def test_to_network_scales_by_the_dtype_maximum_to_chw(dtype, top):
    image = np.array([[[0, top // 2, top]]], dtype)
    out = to_network(image, 3)
    assert (out.shape, out.dtype) == ((3, 1, 1), np.float32)
    np.testing.assert_allclose(out[:, 0, 0], [0, (top // 2) / top, 1], rtol=1e-6)


def test_float_images_are_refused():
    with pytest.raises(InputError, match="^float32 images are not supported"):
        check_image(np.zeros((2, 2, 3), np.float32))


@pytest.mark.parametrize("left, right, message", [
    ((20, 30), (20, 31), "^left is 30x20 but right is 31x20$"),
    ((7, 30), (7, 30), "^30x7 is below the model's minimum of 8x8$"),
    ((20, 5), (20, 5), "^5x20 is below the model's minimum of 8x8$"),
])
def test_check_pair_refuses_mismatched_or_tiny_pairs(left, right, message):
    with pytest.raises(InputError, match=message):
        check_pair(np.zeros(left, np.uint8), np.zeros(right, np.uint8))


def test_scaling_below_the_minimum_is_refused():
    with pytest.raises(InputError, match="^10x10 at scale 0.5: 5x5 is below the model's minimum of 8x8$"):
        prepare_pair(np.zeros((10, 10, 3), np.uint8), np.zeros((10, 10, 3), np.uint8), 3, scale=0.5)


def test_resize_rounds_the_size_and_keeps_a_single_channel_axis():
    assert resize(np.zeros((11, 21, 1), np.uint8), 0.5).shape == (6, 10, 1)


BIG_ENDIAN = np.arange(2 * 3 * 3, dtype=np.uint16).reshape(2, 3, 3) * 3000


@pytest.mark.parametrize("channels", [1, 3])
def test_big_endian_uint16_images_are_the_same_values_as_native_ones(channels):
    swapped = BIG_ENDIAN.astype(">u2")
    check_image(swapped)
    np.testing.assert_array_equal(to_network(swapped, channels), to_network(BIG_ENDIAN, channels))


def test_a_big_endian_pair_is_prepared_as_a_native_one():
    left = np.random.default_rng(0).integers(0, 65535, (9, 10, 3)).astype(np.uint16)
    expected = prepare_pair(left, left, 1, scale=1.5)
    for got, want in zip(prepare_pair(left.astype(">u2"), left.astype(">u2"), 1, scale=1.5), expected):
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("images, message", [
    (np.zeros((64, 128, 3), np.uint8), "lefts: one image of shape (64, 128, 3) where a sequence of images is "
                                       "expected; give a list of images or an N x H x W[, C] array (predict takes "
                                       "one pair)"),
    (np.zeros((64, 128), np.uint16), "lefts: one image of shape (64, 128) where a sequence of images is expected; "
                                     "give a list of images or an N x H x W[, C] array (predict takes one pair)"),
    (np.zeros((64, 128, 4), np.uint8), "lefts: one image of shape (64, 128, 4) where a sequence of images is "
                                       "expected; give a list of images or an N x H x W[, C] array (predict takes "
                                       "one pair)"),
])
def test_one_image_given_as_a_batch_is_named(images, message):
    with pytest.raises(InputError) as error:
        check_batch(images, "lefts")
    assert str(error.value) == message


@pytest.mark.parametrize("images, count", [
    ([np.zeros((8, 8, 3), np.uint8)] * 2, 2), (np.zeros((3, 8, 8, 3), np.uint8), 3), (np.zeros((5, 8, 8), np.uint8), 5),
    ((np.zeros((8, 8), np.uint8),), 1),
])
def test_a_batch_becomes_a_list_of_its_images(images, count):
    batch = check_batch(images, "lefts")
    assert isinstance(batch, list) and len(batch) == count


@pytest.mark.parametrize("images, kind", [(None, "NoneType"), (3, "int"), ("left.png", "str"), (b"x", "bytes"),
                                          (np.array(3), "ndarray")])
def test_what_is_no_sequence_of_images_is_named(images, kind):
    with pytest.raises(InputError) as error:
        check_batch(images, "lefts")
    assert str(error.value) == f"lefts must be a sequence of images or an N x H x W[, C] array, got {kind}"
