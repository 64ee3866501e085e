import numpy as np
import pytest

from dmn_runtime.errors import InputError
from dmn_runtime.sgbm import density, fill_holes, sgbm_disparity, sgbm_matcher, sgbm_range, sgbm_views

NAN = np.nan


@pytest.mark.parametrize("row, filled", [
    ([NAN, 5.0, NAN, NAN, 2.0, NAN], [5.0, 5.0, 2.0, 2.0, 2.0, 2.0]),  # the smaller neighbour; ends copy theirs
    ([1.0, NAN, 7.0], [1.0, 1.0, 7.0]),
    ([9.0, NAN, 3.0, 4.0], [9.0, 3.0, 3.0, 4.0]),
    ([1.0, 2.0, 3.0], [1.0, 2.0, 3.0]),  # nothing to fill
    ([NAN, NAN], [NAN, NAN]),  # no valid disparity on the row
    ([np.inf, 6.0], [6.0, 6.0]),  # inf is a hole too
])
def test_holes_take_the_smaller_nearest_disparity_on_their_row(row, filled):
    result = fill_holes(np.array([row], np.float32))
    assert result.dtype == np.float32
    np.testing.assert_array_equal(result, np.array([filled], np.float32))


def test_rows_are_filled_independently_and_the_input_is_kept():
    disparity = np.array([[NAN, 4.0], [3.0, NAN], [NAN, NAN]], np.float32)
    np.testing.assert_array_equal(fill_holes(disparity), np.array([[4.0, 4.0], [3.0, 3.0], [NAN, NAN]]))
    assert np.isnan(disparity[0, 0])


@pytest.mark.parametrize("disparity, expected", [
    (np.array([[1.0, NAN], [np.inf, 2.0]], np.float32), 0.5), (np.ones((2, 2), np.float32), 1.0),
    (np.full((1, 4), NAN, np.float32), 0.0), (np.zeros((0, 3), np.float32), 0.0)])
def test_density_is_the_share_of_finite_disparities(disparity, expected):
    assert density(disparity) == expected


@pytest.mark.parametrize("function", [fill_holes, density])
@pytest.mark.parametrize("disparity, message", [
    (np.zeros(3), "disparity must have 2 dimensions, got shape (3,)"),
    ([[1.0]], "disparity must be a numpy array, got list")])
def test_bad_disparities_are_refused(function, disparity, message):
    with pytest.raises(InputError) as raised:
        function(disparity)
    assert str(raised.value) == message


def test_sgbm_leaves_holes_that_filling_removes(sample_pair):
    left, right = sample_pair
    disparity = sgbm_disparity(sgbm_matcher(3, sgbm_range(64, left.shape[1])), left, right)
    assert 0.0 < density(disparity) < 1.0
    assert density(fill_holes(disparity)) == 1.0


UINT8 = np.zeros((8, 40, 3), np.uint8)


@pytest.mark.parametrize("num_disparities, left, right, message", [
    (16, np.zeros((8, 16, 3), np.uint8), None, "StereoSGBM's range of 16 px needs images wider than 16 px; this pair "
                                               "is 16x8"),
    (32, UINT8[:, :32], None, "StereoSGBM's range of 32 px needs images wider than 32 px; this pair is 32x8"),
    (16, UINT8.astype(np.uint16), None, "StereoSGBM takes uint8 H x W[, 1|3|4] images; left is uint16 of shape "
                                        "(8, 40, 3)"),
    (16, UINT8[:, :, :2], None, "StereoSGBM takes uint8 H x W[, 1|3|4] images; left is uint8 of shape (8, 40, 2)"),
    (16, UINT8, UINT8[:, :39], "StereoSGBM: left has shape (8, 40, 3) but right has shape (8, 39, 3)"),
    (16, [[0]], None, "StereoSGBM's left image must be a numpy array, got list"),
    (16, np.ma.masked_array(UINT8), None, "StereoSGBM's left image is a masked array: its masked samples would be "
                                          "used as the values stored under the mask; give array.filled(value)"),
])
def test_a_pair_stereosgbm_cannot_take_is_one_input_error(num_disparities, left, right, message):
    with pytest.raises(InputError) as raised:
        sgbm_disparity(sgbm_matcher(3, num_disparities), left, left if right is None else right)
    assert str(raised.value) == message


@pytest.mark.parametrize("width", [17, 33])
def test_the_narrowest_pairs_its_range_allows_are_matched(width):
    image = np.random.default_rng(0).integers(0, 255, (16, width, 3), dtype=np.uint8)
    assert sgbm_disparity(sgbm_matcher(3, sgbm_range(128, width)), image, image).shape == (16, width)


GRAY = np.arange(12, dtype=np.uint8).reshape(3, 4)
RGB = np.stack([GRAY, GRAY + 1, GRAY + 2], axis=2)


@pytest.mark.parametrize("left, right, expected", [
    (GRAY, RGB, (np.repeat(GRAY[:, :, None], 3, axis=2), RGB, 3)),  # gray beside colour: both RGB
    (np.dstack([RGB, np.full((3, 4), 255, np.uint8)]), RGB, (RGB, RGB, 3)),  # RGBA: alpha dropped
    (GRAY[:, :, None], GRAY, (GRAY, GRAY, 1)),  # H x W x 1 beside H x W: both H x W
    (GRAY.astype(np.uint16) << 8, GRAY, (GRAY, GRAY, 1)),  # uint16: its high byte
])
def test_sgbm_views_give_one_form_to_a_pair_of_mixed_channels(left, right, expected):
    views = sgbm_views(left, right)
    assert views[2] == expected[2]
    for view, wanted in zip(views[:2], expected[:2]):
        assert view.dtype == np.uint8 and view.flags.c_contiguous
        np.testing.assert_array_equal(view, wanted)
