"""Run a disparity estimator over a dataset's samples and score it (and, given its confidence, how well that
ranks its pixels: the sparsification curve)."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np

from dmn_runtime.errors import DmnError, InputError

from dmn_eval.datasets import Sample, kitti_crop_box, load_sample
from dmn_eval.metrics import ImageErrors, end_point_errors, image_averaged, image_errors, pooled, scored_pixels
from dmn_eval.sparsification import auc, optimal_sparsification, sparsification

# (left, right, sample) -> float32 H x W disparity, px (NaN = hole); with confidence, (that disparity, float32
# H x W confidence in [0, 1]).
Predictor = Callable[[np.ndarray, np.ndarray, Sample], "np.ndarray | tuple[np.ndarray, np.ndarray]"]


@dataclass
class Evaluation:
    model: str
    dataset: str
    per_image: list[tuple[str, ImageErrors]] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    predict_seconds: float = 0.0
    confident: bool = False  # the estimator gives a confidence: the row has its sparsification
    errors: list[np.ndarray] = field(default_factory=list)  # float32 N: the scored pixels' errors, px, per image
    confidences: list[np.ndarray] = field(default_factory=list)  # float32 N: their confidence, per image

    def row(self) -> dict:
        """The JSON row: pixel-weighted metrics and density at the top, the sparsification of the scored pixels
        pooled for an estimator with confidence, image-averaged and per image below."""
        errors = [errors for _, errors in self.per_image]
        total = pooled(errors)
        return {"model": self.model, "dataset": self.dataset, "images": len(errors), **total.metrics(),
                "density": total.density(),
                "hz": len(errors) / self.predict_seconds if self.predict_seconds else None,
                **(self.sparsification() if self.confident else {}),
                "aggregation": "pixel-weighted", "image_averaged": image_averaged(errors),
                "per_image": [{"name": name, "pixels": e.pixels, **e.metrics(), "density": e.density()}
                              for name, e in self.per_image],
                "failures": self.failures}

    def sparsification(self) -> dict:
        """{"sparsification": [[density, EPE px], ...], "auc", "sparsification_optimal", "auc_optimal"} of every
        scored pixel pooled (densities: ``sparsification.DENSITIES``); None each without a scored image."""
        if not self.confidences:
            return dict.fromkeys(("sparsification", "auc", "sparsification_optimal", "auc_optimal"))
        errors, confidences = np.concatenate(self.errors), np.concatenate(self.confidences)
        curve, optimal = sparsification(errors, confidences), optimal_sparsification(errors)
        return {"sparsification": [list(point) for point in curve], "auc": auc(curve),
                "sparsification_optimal": [list(point) for point in optimal], "auc_optimal": auc(optimal)}


@dataclass(frozen=True)
class Scoring:
    """evaluate's keywords: which pixels are scored, and whether the predictor gives a confidence."""
    nonoccluded: bool
    kitti_crop: bool
    skip_holes: bool
    confidence: bool


def _inputs(sample: Sample, scoring: Scoring) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A sample's (left, right, truth px, bool scored mask), cropped and checked (``load_sample``: sizes)."""
    left, right, truth = load_sample(sample)
    mask = truth.valid
    if scoring.nonoccluded:
        if truth.nonoccluded is None:
            raise InputError("this layout has no non-occluded mask")
        mask = mask & truth.nonoccluded
    disparity = truth.disparity
    if scoring.kitti_crop:
        box = kitti_crop_box(*disparity.shape)
        left, right, disparity, mask = left[box], right[box], disparity[box], mask[box]
    if not mask.any():
        raise InputError(f"{sample.truth}: no pixel with valid ground truth"
                         f"{' in the crop' if scoring.kitti_crop else ''}"
                         f"{' (non-occluded)' if scoring.nonoccluded else ''}")
    return np.ascontiguousarray(left), np.ascontiguousarray(right), disparity, mask


def _score(result: Evaluation, sample: Sample, predict: Predictor, scoring: Scoring) -> None:
    """One sample predicted and scored into ``result``."""
    left, right, truth, mask = _inputs(sample, scoring)
    start = time.perf_counter()
    prediction = predict(left, right, sample)
    result.predict_seconds += time.perf_counter() - start
    prediction, confidence = prediction if scoring.confidence else (prediction, None)
    if prediction.shape != truth.shape:
        raise InputError(f"prediction {prediction.shape} and ground truth {truth.shape} differ in size")
    if confidence is not None and confidence.shape != truth.shape:
        raise InputError(f"confidence {confidence.shape} and ground truth {truth.shape} differ in size")
    errors = image_errors(prediction, truth, mask, skip_holes=scoring.skip_holes)
    if confidence is not None:
        scored = scored_pixels(prediction, truth, mask, skip_holes=scoring.skip_holes)
        result.errors.append(end_point_errors(prediction, truth, scored).astype(np.float32))
        result.confidences.append(confidence[scored].astype(np.float32))
    result.per_image.append((sample.name, errors))


def evaluate(name: str, dataset: str, samples: Iterable[Sample], predict: Predictor, *, nonoccluded: bool = False,
             kitti_crop: bool = False, skip_holes: bool = False, confidence: bool = False,
             progress: Callable[[Iterable], Iterable] = lambda items: items) -> Evaluation:
    """Score ``predict(left, right, sample)`` (-> float32 H x W px, NaN = hole; with ``confidence``, that and its
    float32 H x W confidence in [0, 1]) on every sample; a broken sample is recorded. Holes count as errors, or
    with ``skip_holes`` are not scored (the density says how many pixels are)."""
    scoring = Scoring(nonoccluded, kitti_crop, skip_holes, confidence)
    result = Evaluation(name, dataset, confident=confidence)
    for sample in progress(samples):
        try:
            _score(result, sample, predict, scoring)
        except DmnError as error:
            result.failures.append(f"{sample.name}: {error}")
    return result
