"""A per-pixel confidence for DenseMapNet's disparity, from the left-right consistency of two predictions.

The network computes left-referenced disparity only. The right view's disparity comes from the same network on the
mirrored, swapped pair: mirrored left-right, the right view becomes a left view whose matches lie at smaller x, so
``d_R = flip(predict(flip(right), flip(left)))``. Both predictions run as one batch of 2.

A left pixel ``x`` with disparity ``d_L(x)`` matches the right pixel ``x - d_L(x)``; where both predictions agree,
the right view's disparity there is the same. The consistency error ``e(x) = |d_L(x) - d_R(x - d_L(x))|`` (``d_R``
sampled with linear interpolation) becomes a confidence ``exp(-e / CONSISTENCY_PX)`` in [0, 1]; a pixel whose match
falls outside the right image has no check and gets confidence 0.
"""
from __future__ import annotations

from typing import Protocol, Sequence

import numpy as np

from dmn_runtime.preprocess import check_image
from dmn_runtime.validation.arrays import check_map, check_same_shape, check_unit_map
from dmn_runtime.validation.numbers import check_number

# s of exp(-e / s), px: the consistency error at which the confidence falls to 1/e. Chosen as the s whose confidence
# best predicts that a pixel's disparity is within 1 px of the truth (least mean squared error, the Brier score,
# averaged over images) for driving, kitti2015 and synthetic on the bundled sample and four procedural scenes
# (dmn_export.training.synthetic_stereo.render_sample, 384x256, max disparity 64, seed 0): of 0.25, 0.5, 0.75, 1,
# 1.5, 2, 3 and 4 px, 0.75 scored best (0.1315; 0.5 px 0.1316, 1 px 0.1344). The ranking of pixels, and so the
# sparsification curve, does not depend on it.
CONSISTENCY_PX = 0.75


class Predictor(Protocol):
    """What these functions need of a model: DisparityModel.predict_batch (and, of a ``confident`` one,
    prepare_batch and run_prepared)."""

    def predict_batch(self, lefts: Sequence[np.ndarray], rights: Sequence[np.ndarray],
                      scale: float = 1.0) -> np.ndarray: ...


def mirrored_batch(left: np.ndarray, right: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """uint8/uint16 H x W[, C] RGB pair -> the batch of 2 that gives both views' disparity: lefts [left,
    flip(right)] and rights [right, flip(left)] (flip: mirrored left-right)."""
    check_image(left)
    check_image(right)
    return [left, np.ascontiguousarray(right[:, ::-1])], [right, np.ascontiguousarray(left[:, ::-1])]


def split_views(both: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """float32 [2, H, W] disparity of a ``mirrored_batch``, px -> (float32 H x W left-view, float32 H x W right-view
    disparity, px): the second mirrored back."""
    return both[0], np.ascontiguousarray(both[1][:, ::-1])


def predict_left_right(model: Predictor, left: np.ndarray, right: np.ndarray, *,
                       scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """uint8/uint16 H x W[, C] RGB pair -> (float32 H x W left-view, float32 H x W right-view disparity), px.

    One ``predict_batch`` call on two pairs: (left, right) and the mirrored swapped pair (flip(right), flip(left)),
    whose disparity mirrored back is the right view's.
    """
    return split_views(model.predict_batch(*mirrored_batch(left, right), scale=scale))


def consistency_error(left_disparity: np.ndarray, right_disparity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """float32 H x W left-view and right-view disparity, px -> (float32 H x W ``|d_L(x) - d_R(x - d_L(x))|`` >= 0,
    px, 0 where the match is outside; bool H x W, True where the match ``x - d_L(x)`` lies in [0, W - 1])."""
    left_map = check_map(left_disparity, "left disparity")
    right_map = check_map(right_disparity, "right disparity")
    check_same_shape(left_map, "left disparity", right_map, "right disparity")
    height, width = left_map.shape
    match = np.arange(width, dtype=np.float64)[None, :] - left_map.astype(np.float64)
    inside = (match >= 0) & (match <= width - 1)
    match = np.clip(match, 0, width - 1)
    low = np.floor(match).astype(np.intp)
    high = np.minimum(low + 1, width - 1)
    weight = match - low
    rows = np.arange(height)[:, None]
    sampled = right_map[rows, low] * (1 - weight) + right_map[rows, high] * weight
    error = np.where(inside, np.abs(left_map - sampled), 0.0).astype(np.float32)
    return error, inside


def lr_confidence(left_disparity: np.ndarray, right_disparity: np.ndarray, *,
                  tolerance: float = CONSISTENCY_PX) -> np.ndarray:
    """float32 H x W left-view and right-view disparity, px -> float32 H x W confidence in [0, 1]:
    ``exp(-e / tolerance)`` of the consistency error ``e`` (``consistency_error``), 0 where the match is outside."""
    tolerance = check_number(tolerance, "tolerance", minimum=0, min_open=True)
    error, inside = consistency_error(left_disparity, right_disparity)
    return np.where(inside, np.exp(-error.astype(np.float64) / tolerance), 0.0).astype(np.float32)


def predict_with_confidence(model: Predictor, left: np.ndarray, right: np.ndarray, *,
                            scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """uint8/uint16 H x W[, C] RGB pair -> (float32 H x W disparity, px; float32 H x W confidence in [0, 1]).

    A model that gives its own confidence (``confident``: a dmn-adapt model) gives both in one run. For any other
    the disparity is exactly ``model.predict(left, right, scale=scale)`` and the confidence, from the left-right
    check, costs the second pair of one batch (``predict_left_right``).
    """
    if getattr(model, "confident", False):
        disparity, confidence = model.run_prepared(model.prepare_batch([left], [right], scale=scale), confidence=True)
        return disparity[0], confidence[0]
    left_disparity, right_disparity = predict_left_right(model, left, right, scale=scale)
    return left_disparity, lr_confidence(left_disparity, right_disparity)


def mask_below(disparity: np.ndarray, confidence: np.ndarray, min_confidence: float) -> np.ndarray:
    """float32 H x W disparity, px, and float32 H x W confidence in [0, 1] -> float32 H x W disparity, a new array,
    ``inf`` (invalid, as Middlebury marks it) where the confidence is below ``min_confidence`` (a number in
    [0, 1])."""
    threshold = check_number(min_confidence, "min confidence", minimum=0, maximum=1)
    values = check_map(disparity, "disparity")
    certainty = check_unit_map(confidence, "confidence")
    check_same_shape(values, "disparity", certainty, "confidence")
    return np.where(certainty < threshold, np.float32(np.inf), values).astype(np.float32)
