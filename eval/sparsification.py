"""Sparsification: how well a confidence ranks pixels by their error.

Keep only the most confident share (the density) of the evaluated pixels and take their end-point error (EPE);
a useful confidence makes that EPE fall as the density falls. The optimal curve ranks the pixels by their true
error instead, so no confidence can do better at any density; the area under each curve (AUC, lower is better)
sums a curve up. Every function works on the valid pixels the caller picked (errors and confidences of equal
shape, any shape).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from dmn_runtime.errors import InputError
from dmn_runtime.validation.arrays import check_map, check_same_shape
from dmn_runtime.validation.numbers import check_number

DENSITIES = (1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1)


def _kept(density: float, pixels: int) -> int:
    """The number of pixels a density keeps: round(density x pixels), at least 1."""
    return max(1, int(np.floor(density * pixels + 0.5)))


def _curve(errors: np.ndarray, order: np.ndarray, densities: Sequence[float]) -> list[tuple[float, float]]:
    """float32 N errors >= 0, px, and int N pixel order (best first) -> [(density, EPE of the first pixels)]."""
    checked = [check_number(density, "density", minimum=0, maximum=1, min_open=True) for density in densities]
    if not checked:
        raise InputError("sparsification needs at least one density")
    if errors.size == 0:
        raise InputError("sparsification needs at least one pixel")
    sums = np.cumsum(errors[order].astype(np.float64))
    kept = [_kept(density, errors.size) for density in checked]
    return [(density, float(sums[count - 1] / count)) for density, count in zip(checked, kept)]


def _errors(errors: np.ndarray) -> np.ndarray:
    """Errors of any shape -> float32 of that shape; InputError unless finite and >= 0."""
    values = check_map(errors, "errors", ndim=None)
    if values.size and values.min() < 0:
        raise InputError(f"errors must be >= 0, got {values.min():g}")
    return values


def sparsification(errors: np.ndarray, confidence: np.ndarray,
                   densities: Sequence[float] = DENSITIES) -> list[tuple[float, float]]:
    """float32 errors >= 0, px, and float32 confidence of one shape (any) -> [(density, EPE of the most confident
    ``density`` share of the pixels, px)], one per density in (0, 1].

    A density keeps round(density x pixels) pixels, at least 1; among pixels of equal confidence the earlier
    (row-major) comes first, so the curve is reproducible.
    """
    values = _errors(errors)
    certainty = check_map(confidence, "confidence", ndim=None)
    check_same_shape(values, "errors", certainty, "confidence")
    return _curve(values.ravel(), np.argsort(-certainty.ravel(), kind="stable"), densities)


def optimal_sparsification(errors: np.ndarray,
                           densities: Sequence[float] = DENSITIES) -> list[tuple[float, float]]:
    """float32 errors >= 0, px (any shape) -> the optimal curve [(density, EPE of the ``density`` share of the
    pixels with the smallest errors, px)]: the lower bound of every ``sparsification`` curve."""
    values = _errors(errors).ravel()
    return _curve(values, np.argsort(values, kind="stable"), densities)


def auc(curve: Sequence[tuple[float, float]]) -> float:
    """[(density, EPE)] -> the area under the curve, px: the trapezoid rule over density from the smallest density
    to the largest (0.1 to 1 for DENSITIES); needs two densities or more, all different."""
    points = sorted(curve)
    densities = [density for density, _ in points]
    if len(points) < 2 or len(set(densities)) != len(densities):
        raise InputError(f"an area under a curve needs two or more different densities, got {densities}")
    return float(sum((high[0] - low[0]) * (low[1] + high[1]) / 2 for low, high in zip(points, points[1:])))
