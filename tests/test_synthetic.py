import cv2
import numpy as np
import pytest

from dmn_runtime.io.formats import read_pfm
from dmn_runtime.io.images import read_image
from .street import render_street_pair
from .synthetic import render_stereo_pair

from .helpers import SAMPLES


def test_right_view_is_the_left_view_shifted_by_the_disparity_where_visible():
    left, right, disparity = render_stereo_pair(160, 96, seed=3)
    rows, cols = np.nonzero(disparity == np.round(disparity))  # whole-pixel shifts compare exactly
    target = cols - disparity[rows, cols].astype(int)
    inside = target >= 0
    rows, cols, target = rows[inside], cols[inside], target[inside]
    same = np.all(left[rows, cols] == right[rows, target], axis=1)
    assert same.mean() > 0.7  # the rest is occluded in the right view


@pytest.fixture(scope="module")
def street():
    return render_street_pair()


def test_the_bundled_sample_is_the_rendered_street(street):
    left, right, disparity = street
    np.testing.assert_array_equal(read_pfm(SAMPLES / "disparity.pfm"), disparity)
    for name, image in (("left.png", left), ("right.png", right)):
        bundled = read_image(SAMPLES / name).astype(np.int16)
        assert bundled.shape == (200, 1224, 3) and np.abs(bundled - image).max() <= 1  # one level: rounding
    assert 6 < disparity.min() and disparity.max() < 65


@pytest.mark.parametrize("offset", [-1.0, -0.5, -0.25, 0.25, 0.5, 1.0])
def test_the_street_shows_each_left_pixel_at_x_minus_its_disparity_in_the_right_view(street, offset):
    # The truth's convention, to the quarter pixel: the right view sampled at x - d matches the left view
    # better than at x - d - offset for any offset.
    left, right, disparity = street
    rows, cols = np.mgrid[0:disparity.shape[0], 0:disparity.shape[1]].astype(np.float32)

    def mismatch(shift: float) -> float:
        warped = cv2.remap(right.astype(np.float32), cols - disparity - shift, rows, cv2.INTER_LINEAR)
        return float(np.abs(warped - left)[cols - disparity - abs(offset) >= 1].mean())

    assert mismatch(0.0) < mismatch(offset)
