import numpy as np
import pytest

from dmn_runtime.errors import InputError
from dmn_runtime.scoring import TEACHER_CAP_PX, Score, gray_unit, photometric_error, score_map, score_pair, warp_right

from ..synthetic import render_stereo_pair


@pytest.fixture(scope="module")
def scene():
    return render_stereo_pair(256, 160, seed=2)


def test_the_warp_samples_the_right_image_at_x_minus_d():
    ramp = np.tile(np.arange(8, dtype=np.float32), (3, 1))
    warped, in_view = warp_right(ramp, np.full((3, 8), 2.0, np.float32))
    assert warped[0].tolist() == [0, 0, 0, 1, 2, 3, 4, 5] and in_view[0].tolist() == [False] * 2 + [True] * 6


def test_identical_images_have_no_photometric_error():
    image = np.random.default_rng(0).random((20, 30), dtype=np.float32)
    assert np.abs(photometric_error(image, image)).max() < 1e-5


@pytest.mark.parametrize("teacher", [False, True])
def test_the_score_ranks_maps_by_their_error(scene, teacher):
    """The true disparity, then ever noisier and more biased maps of it: the score rises with the error."""
    left, right, truth = scene
    rng = np.random.default_rng(1)
    known = np.where(rng.random(truth.shape) < 0.7, truth, np.nan).astype(np.float32) if teacher else None
    scores = [score_pair(left, right, np.clip(truth + level * rng.standard_normal(truth.shape) + level, 0, None)
                         .astype(np.float32), known).total for level in (0, 0.5, 1, 2, 4, 8)]
    assert scores == sorted(scores) and len(set(scores)) == len(scores)


def test_the_teacher_part_is_a_capped_disagreement(scene):
    left, right, truth = scene
    teacher = np.full(truth.shape, np.nan, np.float32)
    teacher[:, :100] = truth[:, :100]
    far = score_pair(left, right, truth + 100, teacher)
    assert far.teacher == pytest.approx(1.0) and score_pair(left, right, truth, teacher).teacher == 0
    assert score_pair(left, right, truth + TEACHER_CAP_PX / 2, teacher).teacher == pytest.approx(0.5)
    assert score_pair(left, right, truth, np.full(truth.shape, np.nan, np.float32)).teacher is None


def test_the_total_adds_the_parts():
    assert Score(0.25, 0.5).total == 0.75 and Score(0.25, None).total == 0.25


@pytest.mark.parametrize(("disparity", "message"), [
    (np.zeros((3, 4), np.float32), r"left has shape \(5, 6\) but disparity has shape \(3, 4\)"),
    (np.full((5, 6), np.nan, np.float32), "disparity holds NaN or inf at 30 of 30 elements"),
])
def test_a_map_that_does_not_fit_is_refused(disparity, message):
    gray = gray_unit(np.zeros((5, 6, 3), np.uint8))
    with pytest.raises(InputError, match=message):
        score_map(gray, gray, disparity)
