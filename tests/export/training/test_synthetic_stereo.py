import numpy as np
import pytest

from dmn_export.training.synthetic_stereo import (TEXTURE_KINDS, Plane, make_texture, occlusion_mask, render_planes,
                                                  render_sample)

from dmn_runtime.errors import InputError

from ..helpers import integer_scene, warp_right_to_left


@pytest.mark.parametrize("seed", range(4))
def test_the_right_view_warped_by_the_true_disparity_is_the_left_view(seed):
    # At whole-pixel disparities the warp samples no texture between pixels, so it must be exact.
    sample = render_planes(integer_scene(seed), 64, 128)
    warped = warp_right_to_left(sample.right, sample.disparity)
    keep = ~sample.occluded
    assert keep.mean() > 0.5
    np.testing.assert_array_equal(warped[keep], sample.left[keep].astype(np.float32))


def test_a_square_in_front_occludes_exactly_the_strip_beside_it():
    # Background at 4 px, a 20x20 square at 12 px with its left edge at column 40: the right view sees the
    # square 12 px further left and the background 4 px, so left columns 32..39 are hidden there.
    height, width = 60, 100
    flat = np.full((height, width + 20, 3), 0.5, np.float32)
    square = np.zeros((20, 20), np.uint8) + 1
    planes = [Plane(0.0, 0.0, 4.0, 0, 0, None, flat),
              Plane(0.0, 0.0, 12.0, 20, 40, square, np.full((20, 20, 3), 0.9, np.float32))]
    sample = render_planes(planes, height, width)
    assert np.all(sample.disparity[20:40, 40:60] == 12) and np.all(sample.disparity[:20] == 4)
    expected = np.zeros((height, width), bool)
    expected[:, :4] = True            # x - 4 leaves the right image
    expected[20:40, 32:40] = True     # behind the square in the right view
    np.testing.assert_array_equal(sample.occluded, expected)


def test_slanted_planes_have_the_disparity_of_their_equation():
    height, width = 40, 80
    planes = [Plane(0.1, 0.05, 2.0, 0, 0, None, make_texture(np.random.default_rng(0), height, width + 20))]
    sample = render_planes(planes, height, width)
    rows, cols = np.mgrid[0:height, 0:width]
    np.testing.assert_allclose(sample.disparity, 0.1 * cols + 0.05 * rows + 2.0, atol=1e-4)


def test_occlusion_mask_of_a_constant_disparity_is_the_left_border():
    disparity = np.full((3, 10), 3.0, np.float32)
    index = np.zeros((3, 10), np.int16)
    expected = np.zeros((3, 10), bool)
    expected[:, :3] = True
    np.testing.assert_array_equal(occlusion_mask(disparity, index, index), expected)


@pytest.mark.parametrize("channels", [1, 3])
def test_samples_are_seeded_and_within_the_range(channels):
    first = render_sample(np.random.default_rng(7), 64, 96, 40.0, channels)
    second = render_sample(np.random.default_rng(7), 64, 96, 40.0, channels)
    for a, b in zip((first.left, first.right, first.disparity, first.occluded),
                    (second.left, second.right, second.disparity, second.occluded)):
        np.testing.assert_array_equal(a, b)
    assert first.left.shape == (64, 96, channels) and first.left.dtype == np.uint8
    assert first.disparity.dtype == np.float32 and 0 <= first.disparity.min() and first.disparity.max() <= 40


@pytest.mark.parametrize("kind", TEXTURE_KINDS)
def test_every_texture_kind_is_a_float_image_in_range(kind):
    texture = make_texture(np.random.default_rng(1), 30, 50, kind)
    assert texture.shape == (30, 50, 3) and texture.dtype == np.float32
    assert 0 <= texture.min() and texture.max() <= 1


@pytest.mark.parametrize("channels, max_disparity, message", [
    (2, 10.0, "channels must be 1 or 3, got 2"),
    (3, float("nan"), "max disparity must be a finite number, got nan"),
    (3, 0.0, "max disparity must be >= 0.00390625 and <= 1e+06, got 0"),
])
def test_bad_arguments_are_refused(channels, max_disparity, message):
    with pytest.raises((ValueError, InputError)) as error:
        render_sample(np.random.default_rng(0), 32, 32, max_disparity, channels)
    assert str(error.value) == message
