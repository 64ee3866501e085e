"""Stereo accuracy metrics over valid ground truth: EPE, KITTI's D1, bad-1/2/3, and the density of a prediction
with holes (StereoSGBM's)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BAD_THRESHOLDS = (1.0, 2.0, 3.0)
METRICS = ("epe", "d1", "bad1", "bad2", "bad3")


@dataclass(frozen=True)
class ImageErrors:
    """Sums over one image's scored pixels, so that images can be pooled pixel-weighted; ``candidates`` are the
    pixels with valid ground truth and ``predicted`` those of them with a prediction (the density's share)."""
    pixels: int
    abs_error_sum: float
    d1_count: int
    bad_counts: tuple[int, int, int]
    candidates: int
    predicted: int

    def density(self) -> float:
        """The share of the pixels with valid ground truth that have a prediction, in [0, 1]; NaN without any."""
        return self.predicted / self.candidates if self.candidates else float("nan")

    def metrics(self) -> dict[str, float]:
        """-> {epe (px), d1, bad1, bad2, bad3 (% of evaluated pixels)}; NaN where no pixel was evaluated."""
        if self.pixels == 0:
            return {name: float("nan") for name in METRICS}
        share = 100.0 / self.pixels
        return {"epe": self.abs_error_sum / self.pixels, "d1": self.d1_count * share,
                **{f"bad{int(t)}": count * share for t, count in zip(BAD_THRESHOLDS, self.bad_counts)}}


def scored_pixels(prediction: np.ndarray, truth: np.ndarray, valid: np.ndarray, *,
                  skip_holes: bool = False) -> np.ndarray:
    """float32 H x W prediction (px, NaN or inf = hole), truth (px) and bool H x W valid -> bool H x W, the pixels
    scored: ``valid``, without the holes where ``skip_holes``."""
    if prediction.shape != truth.shape or valid.shape != truth.shape:
        raise ValueError(f"prediction {prediction.shape}, truth {truth.shape} and mask {valid.shape} differ")
    return valid & np.isfinite(prediction) if skip_holes else valid


def end_point_errors(prediction: np.ndarray, truth: np.ndarray, scored: np.ndarray) -> np.ndarray:
    """float32 H x W prediction (px, NaN or inf = hole), truth (px) and bool H x W scored -> float64 N errors >= 0,
    px, of the scored pixels in row-major order; a hole's is the true disparity (as if predicted 0)."""
    pred, gt = prediction[scored].astype(np.float64), truth[scored].astype(np.float64)
    return np.abs(np.where(np.isfinite(pred), pred, 0.0) - gt)


def image_errors(prediction: np.ndarray, truth: np.ndarray, valid: np.ndarray, *,
                 skip_holes: bool = False) -> ImageErrors:
    """float32 H x W prediction (px, NaN or inf = hole), truth (px) and bool H x W valid -> ImageErrors.

    A hole (no prediction, as StereoSGBM leaves) counts as an error: its end-point error is the true
    disparity (as if predicted 0) and it is bad at every threshold and for D1; with ``skip_holes`` holes are
    not scored (the density says how many pixels are).
    """
    scored = scored_pixels(prediction, truth, valid, skip_holes=skip_holes)
    hole = ~np.isfinite(prediction[scored])
    error, gt = end_point_errors(prediction, truth, scored), truth[scored].astype(np.float64)
    # KITTI: an outlier is off by more than 3 px and by more than 5 % of the true disparity.
    d1 = hole | ((error > 3.0) & (error > 0.05 * np.abs(gt)))
    bad = tuple(int((hole | (error > threshold)).sum()) for threshold in BAD_THRESHOLDS)
    return ImageErrors(int(scored.sum()), float(error.sum()), int(d1.sum()), bad, int(valid.sum()),
                       int(np.count_nonzero(valid & np.isfinite(prediction))))


def pooled(images: list[ImageErrors]) -> ImageErrors:
    """All images' pixels together (the pixel-weighted aggregate)."""
    return ImageErrors(sum(i.pixels for i in images), sum(i.abs_error_sum for i in images),
                       sum(i.d1_count for i in images),
                       tuple(sum(i.bad_counts[k] for i in images) for k in range(len(BAD_THRESHOLDS))),
                       sum(i.candidates for i in images), sum(i.predicted for i in images))


def image_averaged(images: list[ImageErrors]) -> dict[str, float]:
    """The mean over images of each image's metrics (images without evaluated pixels left out)."""
    per_image = [i.metrics() for i in images if i.pixels]
    return {name: float(np.mean([m[name] for m in per_image])) if per_image else float("nan") for name in METRICS}
