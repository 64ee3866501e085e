import numpy as np

from dmn_runtime.io.formats import read_pfm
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


def test_the_bundled_sample_is_the_rendered_scene():
    left, right, disparity = render_stereo_pair()
    np.testing.assert_array_equal(read_pfm(SAMPLES / "disparity.pfm"), disparity)
    assert left.shape == (360, 640, 3) and 5 <= disparity.min() and disparity.max() <= 60
