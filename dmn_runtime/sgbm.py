"""OpenCV's StereoSGBM, the classical matcher every comparison runs beside DenseMapNet (dmn-bench, dmn-eval) and
the teacher of distillation (dmn-train --distill sgbm)."""
from __future__ import annotations

import cv2
import numpy as np

# StereoSGBM as benchmarked: OpenCV's documented smoothness terms P1 = 8*cn*b^2, P2 = 32*cn*b^2 for a
# block size b and cn channels, the fast 3-way mode, 128 disparities (a multiple of 16, as it requires;
# fewer on images under 256 px wide, where OpenCV needs the range to stay below the width).
SGBM_BLOCK = 5
SGBM_DISPARITIES = 128


def sgbm_range(wanted: float, width: int) -> int:
    """StereoSGBM's disparity range: ``wanted`` rounded up to a multiple of 16, kept below half the width."""
    rounded = -(-int(np.ceil(wanted)) // 16) * 16
    return max(16, min(rounded, (width // 2) // 16 * 16))


def sgbm_matcher(channels: int, num_disparities: int = SGBM_DISPARITIES) -> cv2.StereoSGBM:
    """OpenCV's semi-global matcher in the configuration above."""
    return cv2.StereoSGBM_create(
        minDisparity=0, numDisparities=num_disparities, blockSize=SGBM_BLOCK,
        P1=8 * channels * SGBM_BLOCK ** 2, P2=32 * channels * SGBM_BLOCK ** 2, disp12MaxDiff=1,
        uniquenessRatio=10, speckleWindowSize=100, speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)


def sgbm_disparity(matcher: cv2.StereoSGBM, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """uint8 H x W[, 3] RGB pair -> float32 H x W disparity in px; holes (no match) are NaN."""
    fixed = matcher.compute(left, right)  # int16, 4 fractional bits, minDisparity - 1 where invalid
    disparity = fixed.astype(np.float32) / 16.0
    disparity[fixed < matcher.getMinDisparity() * 16] = np.nan
    return disparity
