"""OpenCV's StereoSGBM, the classical matcher every comparison runs beside DenseMapNet (dmn-bench, dmn-eval) and
the teacher of distillation (dmn-train --distill sgbm)."""
from __future__ import annotations

import cv2
import numpy as np

from dmn_runtime.errors import InputError
from dmn_runtime.validation.arrays import check_map, check_ndarray

# StereoSGBM as benchmarked: OpenCV's documented smoothness terms P1 = 8*cn*b^2, P2 = 32*cn*b^2 for a
# block size b and cn channels, the fast 3-way mode, 128 disparities (a multiple of 16, as it requires;
# fewer on images under 256 px wide, where OpenCV needs the range to stay below the width).
SGBM_BLOCK = 5
SGBM_DISPARITIES = 128


def sgbm_range(wanted: float, width: int) -> int:
    """StereoSGBM's disparity range: ``wanted`` rounded up to a multiple of 16, kept below half the width, and at
    least 16, its smallest (images up to 16 px wide have no range: ``sgbm_disparity`` refuses them)."""
    rounded = -(-int(np.ceil(wanted)) // 16) * 16
    return max(16, min(rounded, (width // 2) // 16 * 16))


def sgbm_views(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """uint8/uint16 H x W[, 1|3|4] RGB pair, each side with its own channels (gray beside colour, RGBA beside RGB,
    as every command takes them) -> (left, right, channels): the pair as one StereoSGBM matches it, uint8 (a uint16
    side's high byte), H x W x 3 RGB where either side has colour (gray repeated, alpha dropped), else H x W."""
    colour = any(image.ndim == 3 and image.shape[2] >= 3 for image in (left, right))

    def view(image: np.ndarray) -> np.ndarray:
        image = image if image.dtype == np.uint8 else (image >> 8).astype(np.uint8)
        image = image.reshape(image.shape[:2]) if image.ndim == 3 and image.shape[2] == 1 else image
        if not colour:
            return image
        return np.ascontiguousarray(image[:, :, :3]) if image.ndim == 3 else np.repeat(image[:, :, None], 3, axis=2)
    return view(left), view(right), 3 if colour else 1


def sgbm_matcher(channels: int, num_disparities: int = SGBM_DISPARITIES) -> cv2.StereoSGBM:
    """OpenCV's semi-global matcher in the configuration above."""
    return cv2.StereoSGBM_create(
        minDisparity=0, numDisparities=num_disparities, blockSize=SGBM_BLOCK,
        P1=8 * channels * SGBM_BLOCK ** 2, P2=32 * channels * SGBM_BLOCK ** 2, disp12MaxDiff=1,
        uniquenessRatio=10, speckleWindowSize=100, speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)


def check_sgbm_pair(matcher: cv2.StereoSGBM, left: object, right: object) -> None:
    """InputError unless ``left`` and ``right`` are uint8 H x W[, 1|3|4] images of one shape, wider than the
    matcher's range (OpenCV's StereoSGBM fails on any other pair with an assertion or an allocation of 2^64
    bytes)."""
    for image, what in ((left, "left"), (right, "right")):
        check_ndarray(image, f"StereoSGBM's {what} image")
        if image.dtype != np.uint8 or not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] in (1, 3, 4))):
            raise InputError(f"StereoSGBM takes uint8 H x W[, 1|3|4] images; {what} is {image.dtype} of shape "
                             f"{image.shape}")
    if left.shape != right.shape:
        raise InputError(f"StereoSGBM: left has shape {left.shape} but right has shape {right.shape}")
    reach = matcher.getMinDisparity() + matcher.getNumDisparities()
    if left.shape[1] <= reach:
        raise InputError(f"StereoSGBM's range of {reach} px needs images wider than {reach} px; this pair is "
                         f"{left.shape[1]}x{left.shape[0]}")


def sgbm_disparity(matcher: cv2.StereoSGBM, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """uint8 H x W[, 3] RGB pair -> float32 H x W disparity in px; holes (no match) are NaN; InputError for a pair
    the matcher cannot take (``check_sgbm_pair``)."""
    check_sgbm_pair(matcher, left, right)
    fixed = matcher.compute(left, right)  # int16, 4 fractional bits, minDisparity - 1 where invalid
    disparity = fixed.astype(np.float32) / 16.0
    disparity[fixed < matcher.getMinDisparity() * 16] = np.nan
    return disparity


def fill_holes(disparity: np.ndarray) -> np.ndarray:
    """float32 H x W disparity, px, NaN (or inf) = hole -> float32 H x W, a new array, holes filled where their row
    has a value.

    Each hole takes the smaller of the nearest valid disparities to its left and to its right on its row (the
    farther surface: a hole beside a foreground edge is usually the occluded background); at a row's end, the one
    valid neighbour it has. A row without any valid disparity stays NaN.
    """
    values = check_map(disparity, "disparity", finite=False)
    valid = np.isfinite(values)
    columns = np.broadcast_to(np.arange(values.shape[1]), values.shape)
    # Per pixel: the column of the nearest valid disparity at or before it (-1: none), at or after it (W: none).
    before = np.maximum.accumulate(np.where(valid, columns, -1), axis=1)
    after = np.minimum.accumulate(np.where(valid, columns, values.shape[1])[:, ::-1], axis=1)[:, ::-1]
    padded = np.pad(values, ((0, 0), (1, 1)), constant_values=np.inf)  # column c of values is c + 1 here
    rows = np.arange(values.shape[0])[:, None]
    filled = np.fmin(padded[rows, before + 1], padded[rows, after + 1])  # inf: no neighbour on that side
    return np.where(np.isinf(filled) & ~valid, np.float32(np.nan), filled).astype(np.float32)


def density(disparity: np.ndarray) -> float:
    """float32 H x W disparity, NaN or inf = no value -> the fraction of pixels with a finite disparity, in [0, 1]
    (0 for an empty array)."""
    values = check_map(disparity, "disparity", finite=False)
    return float(np.count_nonzero(np.isfinite(values)) / values.size) if values.size else 0.0
