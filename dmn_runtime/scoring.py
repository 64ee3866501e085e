"""The no-truth score: one number per stereo pair, from its two images alone, that tracks a disparity map's error.

Lower is better. It has two parts, each in [0, 1]:

* ``teacher``: where a teacher (StereoSGBM's left-right-checked disparity, ``dmn_runtime.sgbm``) has a value,
  the disagreement ``min(|d - t|, TEACHER_CAP_PX) / TEACHER_CAP_PX`` averaged over those pixels. SGBM is right on
  most pixels it keeps (it drops the ones it is unsure of), so this is close to a capped end-point error there.
* ``photometric``: the right image warped to the left by the disparity, compared with the left image by the
  photometric error of self-supervised stereo, 0.85 (1 - SSIM) / 2 + 0.15 |a - b| over 3x3 windows, on gray
  images in [0, 1], averaged over the pixels whose match lies inside the right image. It also sees the pixels the
  teacher left out (occlusions raise it for every map alike).

``score = teacher + photometric`` (the photometric part alone where there is no teacher). The same function
scores every bundled model for ``dmn-adapt --init auto``, the model before and after adaptation, and a model
during it; ``dmn-eval --score`` prints it beside the true error, with their rank correlation.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from dmn_runtime.preprocess import check_image, to_network
from dmn_runtime.validation.arrays import check_map, check_same_shape

TEACHER_CAP_PX = 8.0  # a teacher disagreement beyond this counts as this much: an SGBM outlier weighs little
SSIM_WEIGHT = 0.85
SSIM_C1, SSIM_C2 = 0.01 ** 2, 0.03 ** 2


@dataclass(frozen=True)
class Score:
    """The no-truth score of one disparity map and its parts (each in [0, 1]; teacher None without one)."""
    photometric: float
    teacher: float | None

    @property
    def total(self) -> float:
        return self.photometric + (self.teacher or 0.0)


def gray_unit(image: np.ndarray) -> np.ndarray:
    """uint8/uint16 H x W[, C] RGB image -> float32 H x W gray (BT.601) in [0, 1]."""
    check_image(image)
    return to_network(image, 1)[0]


def warp_right(right: np.ndarray, disparity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """float32 H x W right image, float32 H x W left-view disparity px -> (right sampled at x - d, linear,
    float32 H x W; bool H x W: x - d inside the image)."""
    height, width = disparity.shape
    columns = np.arange(width, dtype=np.float32)[None, :] - disparity
    rows = np.broadcast_to(np.arange(height, dtype=np.float32)[:, None], disparity.shape)
    warped = cv2.remap(right, columns, np.ascontiguousarray(rows), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return warped, (columns >= 0) & (columns <= width - 1)


def photometric_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """float32 H x W pair in [0, 1] -> float32 H x W in [0, 1]: 0.85 (1 - SSIM) / 2 + 0.15 |a - b|, 3x3 windows."""
    def mean(x: np.ndarray) -> np.ndarray:
        return cv2.blur(x, (3, 3), borderType=cv2.BORDER_REFLECT)

    mean_a, mean_b = mean(a), mean(b)
    var_a, var_b = mean(a * a) - mean_a ** 2, mean(b * b) - mean_b ** 2
    covariance = mean(a * b) - mean_a * mean_b
    ssim = ((2 * mean_a * mean_b + SSIM_C1) * (2 * covariance + SSIM_C2)
            / ((mean_a ** 2 + mean_b ** 2 + SSIM_C1) * (var_a + var_b + SSIM_C2)))
    return SSIM_WEIGHT * np.clip((1 - ssim) / 2, 0, 1) + (1 - SSIM_WEIGHT) * np.abs(a - b)


def teacher_disagreement(disparity: np.ndarray, teacher: np.ndarray) -> float | None:
    """float32 H x W disparity and teacher px (NaN where it has none) -> mean capped disagreement in [0, 1] over
    the teacher's pixels; None where it has none."""
    known = np.isfinite(teacher)
    if not known.any():
        return None
    difference = np.minimum(np.abs(disparity[known] - teacher[known]), TEACHER_CAP_PX)
    return float(difference.mean() / TEACHER_CAP_PX)


def score_map(left_gray: np.ndarray, right_gray: np.ndarray, disparity: np.ndarray,
              teacher: np.ndarray | None = None) -> Score:
    """float32 H x W gray pair in [0, 1], float32 H x W disparity px (and teacher px, NaN = none) -> Score.

    For many maps of one pair (every model, every step) convert the images once with ``gray_unit``.
    """
    disparity = check_map(disparity, "disparity")
    check_same_shape(left_gray, "left", disparity, "disparity")
    check_same_shape(right_gray, "right", disparity, "disparity")
    warped, in_view = warp_right(right_gray, disparity)
    error = photometric_error(left_gray, warped)
    photometric = float(error[in_view].mean()) if in_view.any() else 1.0
    if teacher is None:
        return Score(photometric, None)
    teacher = check_map(teacher, "teacher", finite=False)
    check_same_shape(teacher, "teacher", disparity, "disparity")
    return Score(photometric, teacher_disagreement(disparity, teacher))


def score_pair(left: np.ndarray, right: np.ndarray, disparity: np.ndarray,
               teacher: np.ndarray | None = None) -> Score:
    """uint8/uint16 H x W[, C] RGB pair, float32 H x W disparity px (and teacher px, NaN = none) -> Score."""
    return score_map(gray_unit(left), gray_unit(right), disparity, teacher)
