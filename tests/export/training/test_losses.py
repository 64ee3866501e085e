import cv2
import numpy as np
import pytest
import torch

from dmn_export.training.losses import (bce_loss, consistent_pixels, distillation_loss, edge_aware_smoothness,
                               photometric_error, self_supervised_losses, smooth_l1_px_loss, ssim_error,
                               warp_from_right)
from dmn_export.training.synthetic_stereo import render_planes

from ..helpers import integer_scene, warp_right_to_left


def as_tensor(image: np.ndarray) -> torch.Tensor:
    """uint8 H x W x C -> float32 [1, C, H, W] in [0, 1]."""
    return torch.from_numpy(image.transpose(2, 0, 1)[None].astype(np.float32) / 255)


@pytest.fixture(scope="module")
def scene():
    sample = render_planes(integer_scene(3), 64, 128)
    return sample, as_tensor(sample.left), as_tensor(sample.right), torch.from_numpy(sample.disparity)[None, None]


def test_the_warp_matches_the_numpy_reference(scene):
    sample, _, right, disparity = scene
    warped, in_view = warp_from_right(right, disparity)
    reference = warp_right_to_left(sample.right, sample.disparity) / 255
    inside = in_view[0, 0].numpy()
    np.testing.assert_allclose(warped[0].permute(1, 2, 0).numpy()[inside], reference[inside], atol=1e-4)
    columns = np.arange(128)[None, :] - sample.disparity
    np.testing.assert_array_equal(inside, (columns >= 0) & (columns <= 127))


def test_the_photometric_loss_is_about_zero_at_the_true_disparity_and_grows_away_from_it(scene):
    sample, left, right, disparity = scene
    # SSIM's 3x3 windows must lie on pixels that the warp can match.
    visible = cv2.erode((~sample.occluded).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    keep = torch.from_numpy(visible)[None, None]

    def loss_at(offset: float) -> float:
        warped, in_view = warp_from_right(right, disparity + offset)
        error = photometric_error(left, warped)
        return float(error[keep & in_view].mean())
    losses = [loss_at(offset) for offset in (0.0, 0.25, 1.0, 2.0)]
    assert losses[0] < 1e-6
    assert losses == sorted(losses) and losses[1] > 0.01
    assert loss_at(-8.0) > 0.1 and loss_at(8.0) > 0.1


def test_ssim_error_is_zero_for_equal_images_and_positive_otherwise(scene):
    _, left, right, _ = scene
    assert float(ssim_error(left, left).max()) < 1e-5
    assert float(ssim_error(left, right).mean()) > 0.05


@pytest.mark.parametrize("offset, expected_lr", [(0.0, 0.0), (4.0, 4.0 / 32.0)])
def test_self_supervised_losses_at_and_off_the_truth(scene, offset, expected_lr):
    sample, left, right, disparity = scene
    # The right view's true disparity: d_R(x - d_L(x)) = d_L(x); for this check a constant pair will do.
    constant = torch.full_like(disparity, 6.0)
    parts = self_supervised_losses(left, right, constant, constant + offset, 32.0)
    assert float(parts["lr_consistency"]) == pytest.approx(expected_lr, abs=1e-3)
    assert float(parts["smoothness"]) == pytest.approx(0.0, abs=1e-6)


def test_the_left_right_check_keeps_consistent_pixels():
    left = torch.full((1, 1, 4, 12), 2.0)
    right = left.clone()
    right[..., 6:] = 5.0  # wrong on the right side: left pixels whose match lands there fail
    difference, keep = consistent_pixels(left, right)
    expected = torch.zeros(4, 12, dtype=torch.bool)
    expected[:, 2:8] = True  # x - 2 inside the image and < 6
    assert torch.equal(keep[0, 0], expected)
    assert float(difference[0, 0, 0, 9]) == pytest.approx(3.0)


def test_supervised_losses_are_masked_and_minimal_at_the_truth():
    truth = torch.tensor([[[[8.0, 16.0, float("nan")]]]])
    valid = torch.isfinite(truth)
    exact = torch.logit(torch.nan_to_num(truth, nan=16.0) / 32.0)
    assert float(smooth_l1_px_loss(exact, truth, valid, 32.0)) == pytest.approx(0.0, abs=1e-5)
    off = exact.clone()
    off[..., 2] = 5.0  # an invalid pixel changes nothing
    assert float(bce_loss(off, truth, valid, 32.0)) == pytest.approx(float(bce_loss(exact, truth, valid, 32.0)))
    assert float(bce_loss(exact + 1, truth, valid, 32.0)) > float(bce_loss(exact, truth, valid, 32.0))


def test_distillation_ignores_pixels_without_a_teacher():
    prediction = torch.tensor([[[[10.0, 10.0]]]])
    teacher = torch.tensor([[[[10.0, float("nan")]]]])
    assert float(distillation_loss(prediction, teacher, 64.0)) == 0.0


def test_edge_aware_smoothness_is_weaker_across_image_edges():
    disparity = torch.zeros(1, 1, 4, 8)
    disparity[..., 4:] = 10.0
    flat = torch.zeros(1, 1, 4, 8)
    edge = flat.clone()
    edge[..., 4:] = 1.0
    assert float(edge_aware_smoothness(disparity + 1, edge)) < float(edge_aware_smoothness(disparity + 1, flat))
