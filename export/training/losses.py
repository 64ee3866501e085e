"""Training losses: supervised (the paper's binary cross-entropy, smooth L1 in px) and self-supervised
(photometric SSIM + L1 through a disparity warp, edge-aware smoothness, left-right consistency,
distillation towards StereoSGBM).

Images are float32 [N, C, H, W] in [0, 1]; disparities float32 [N, 1, H, W] in px of the view they belong
to (a left-view disparity d says that left pixel x shows the right pixel x - d).
"""
from __future__ import annotations

from typing import Callable

import torch
from torch.nn import functional as F

SSIM_WEIGHT = 0.85  # photometric error = 0.85 (1 - SSIM) / 2 + 0.15 |a - b|, as in monodepth and MADNet
SSIM_C1 = 0.01 ** 2
SSIM_C2 = 0.03 ** 2


def masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """values float [...] and a bool mask of the same shape -> float scalar: their mean where ``mask``, 0 where it
    is empty."""
    mask = mask.to(values.dtype)
    return (values * mask).sum() / mask.sum().clamp(min=1.0)


def bce_loss(logits: torch.Tensor, disparity: torch.Tensor, valid: torch.Tensor, max_disparity: float) -> torch.Tensor:
    """logits, disparity (px, NaN allowed), bool valid: float32 [N, 1, H, W] -> float32 scalar >= 0: the paper's
    binary cross-entropy of sigmoid(logits) against disparity / max_disparity (clamped to [0, 1]), on valid pixels."""
    target = (torch.nan_to_num(disparity, nan=0.0) / max_disparity).clamp(0.0, 1.0)
    return masked_mean(F.binary_cross_entropy_with_logits(logits, target, reduction="none"), valid)


def smooth_l1_px_loss(logits: torch.Tensor, disparity: torch.Tensor, valid: torch.Tensor,
                      max_disparity: float) -> torch.Tensor:
    """logits, disparity (px, NaN allowed), bool valid: float32 [N, 1, H, W] -> float32 scalar >= 0 px: smooth L1
    (Huber, beta 1 px) between sigmoid(logits) x max_disparity and the true disparity, on valid pixels."""
    prediction = torch.sigmoid(logits) * max_disparity
    error = F.smooth_l1_loss(prediction, torch.nan_to_num(disparity, nan=0.0), reduction="none", beta=1.0)
    return masked_mean(error, valid)


SUPERVISED_LOSSES = {"bce": bce_loss, "smooth-l1": smooth_l1_px_loss}  # by train_config.SUPERVISED_LOSS_NAMES


def warp_from_right(right: torch.Tensor, disparity: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """right [N, C, H, W], left-view disparity [N, 1, H, W] px -> (right sampled at x - d, bool in-view mask).

    Bilinear sampling; pixels whose x - d falls outside the right image are marked out of view.
    """
    batch, _, height, width = right.shape
    columns = torch.arange(width, dtype=disparity.dtype, device=disparity.device).view(1, 1, 1, width)
    rows = torch.arange(height, dtype=disparity.dtype, device=disparity.device).view(1, 1, height, 1)
    source = columns - disparity
    grid_x = 2.0 * source / max(width - 1, 1) - 1.0
    grid_y = (2.0 * rows / max(height - 1, 1) - 1.0).expand_as(grid_x)
    grid = torch.cat([grid_x, grid_y], 1).permute(0, 2, 3, 1)
    warped = F.grid_sample(right, grid.to(right.dtype), mode="bilinear", padding_mode="border", align_corners=True)
    in_view = (source >= 0) & (source <= width - 1)
    return warped, in_view


def ssim_error(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """[N, C, H, W] pair -> (1 - SSIM) / 2 per pixel, [N, C, H, W] in [0, 1], over 3x3 windows (reflect-padded)."""
    a, b = F.pad(a, (1, 1, 1, 1), mode="reflect"), F.pad(b, (1, 1, 1, 1), mode="reflect")
    mean_a, mean_b = F.avg_pool2d(a, 3, 1), F.avg_pool2d(b, 3, 1)
    var_a = F.avg_pool2d(a * a, 3, 1) - mean_a ** 2
    var_b = F.avg_pool2d(b * b, 3, 1) - mean_b ** 2
    covariance = F.avg_pool2d(a * b, 3, 1) - mean_a * mean_b
    numerator = (2 * mean_a * mean_b + SSIM_C1) * (2 * covariance + SSIM_C2)
    denominator = (mean_a ** 2 + mean_b ** 2 + SSIM_C1) * (var_a + var_b + SSIM_C2)
    return ((1 - numerator / denominator) / 2).clamp(0, 1)


def photometric_error(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """[N, C, H, W] pair in [0, 1] -> 0.85 (1 - SSIM) / 2 + 0.15 |a - b|, averaged over channels: [N, 1, H, W]."""
    error = SSIM_WEIGHT * ssim_error(a, b) + (1 - SSIM_WEIGHT) * (a - b).abs()
    return error.mean(1, keepdim=True)


def edge_aware_smoothness(disparity: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """disparity float32 [N, 1, H, W] px, image [N, C, H, W] in [0, 1] -> float32 scalar >= 0: disparity
    gradients over the mean disparity, weighted by exp(-|image gradient|) (monodepth2)."""
    disparity = disparity / disparity.mean((2, 3), keepdim=True).clamp(min=1e-3)
    grad_x = (disparity[:, :, :, 1:] - disparity[:, :, :, :-1]).abs()
    grad_y = (disparity[:, :, 1:] - disparity[:, :, :-1]).abs()
    weight_x = torch.exp(-(image[:, :, :, 1:] - image[:, :, :, :-1]).abs().mean(1, keepdim=True))
    weight_y = torch.exp(-(image[:, :, 1:] - image[:, :, :-1]).abs().mean(1, keepdim=True))
    return (grad_x * weight_x).mean() + (grad_y * weight_y).mean()


def right_view(prediction_of: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], left: torch.Tensor,
               right: torch.Tensor) -> torch.Tensor:
    """(left, right) float32 [N, C, H, W] in [0, 1] -> the right view's disparity, float32 [N, 1, H, W] px, by
    running ``prediction_of`` on the mirrored, swapped pair.

    Mirrored, the right image becomes a left image whose matches lie at x - d in the mirrored left image.
    """
    return prediction_of(right.flip(3), left.flip(3)).flip(3)


def consistent_pixels(left_disparity: torch.Tensor, right_disparity: torch.Tensor,
                      tolerance_px: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """(d_L, d_R) float32 [N, 1, H, W] px -> (|d_L - d_R(x - d_L)| float32 [N, 1, H, W] px >= 0, bool [N, 1, H, W]
    mask of the consistent, in-view left pixels): the left-right check.

    A left pixel fails it where it is occluded in the right view (its match shows something nearer) or
    where either prediction is wrong; the failing pixels are left out of the photometric loss.
    """
    projected, in_view = warp_from_right(right_disparity, left_disparity)
    difference = (left_disparity - projected).abs()
    return difference, in_view & (difference.detach() <= tolerance_px)


def self_supervised_losses(left: torch.Tensor, right: torch.Tensor, left_disparity: torch.Tensor,
                           right_disparity: torch.Tensor, max_disparity: float) -> dict[str, torch.Tensor]:
    """views float32 [N, C, H, W] in [0, 1], disparities float32 [N, 1, H, W] px -> {"photometric", "smoothness",
    "lr_consistency"}, each a float32 scalar >= 0: both views' photometric loss on left-right-consistent pixels,
    smoothness and left-right consistency.
    """
    losses = {"photometric": 0.0, "smoothness": 0.0, "lr_consistency": 0.0}
    views = ((left, right, left_disparity, right_disparity), (right.flip(3), left.flip(3), right_disparity.flip(3),
                                                               left_disparity.flip(3)))
    for target, other, disparity, other_disparity in views:
        warped, _ = warp_from_right(other, disparity)
        difference, keep = consistent_pixels(disparity, other_disparity)
        losses["photometric"] = losses["photometric"] + masked_mean(photometric_error(target, warped), keep) / 2
        losses["smoothness"] = losses["smoothness"] + edge_aware_smoothness(disparity, target) / 2
        losses["lr_consistency"] = losses["lr_consistency"] + difference.mean() / max_disparity / 2
    return losses


def distillation_loss(disparity: torch.Tensor, teacher: torch.Tensor, max_disparity: float) -> torch.Tensor:
    """disparity, teacher (NaN where it has none) float32 [N, 1, H, W] px -> float32 scalar >= 0: smooth L1
    towards the teacher in units of max_disparity."""
    valid = torch.isfinite(teacher)
    error = F.smooth_l1_loss(disparity / max_disparity, torch.nan_to_num(teacher, nan=0.0) / max_disparity,
                             reduction="none", beta=0.01)
    return masked_mean(error, valid)
