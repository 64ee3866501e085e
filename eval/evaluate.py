"""Run a disparity estimator over a dataset's samples and score it."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np

from dmn_runtime.errors import DmnError, InputError
from dmn_runtime.io.images import read_image

from dmn_eval.datasets import Sample, kitti_crop_box, load_truth
from dmn_eval.metrics import ImageErrors, image_averaged, image_errors, pooled

Predictor = Callable[[np.ndarray, np.ndarray, Sample], np.ndarray]


@dataclass
class Evaluation:
    model: str
    dataset: str
    per_image: list[tuple[str, ImageErrors]] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    predict_seconds: float = 0.0

    def row(self) -> dict:
        """The JSON row: pixel-weighted metrics at the top, image-averaged and per image below."""
        errors = [errors for _, errors in self.per_image]
        return {"model": self.model, "dataset": self.dataset, "images": len(errors), **pooled(errors).metrics(),
                "hz": len(errors) / self.predict_seconds if self.predict_seconds else None,
                "aggregation": "pixel-weighted", "image_averaged": image_averaged(errors),
                "per_image": [{"name": name, "pixels": e.pixels, **e.metrics()} for name, e in self.per_image],
                "failures": self.failures}


def evaluate(name: str, dataset: str, samples: Iterable[Sample], predict: Predictor, *, nonoccluded: bool = False,
             kitti_crop: bool = False, progress: Callable[[Iterable], Iterable] = lambda items: items) -> Evaluation:
    """Score ``predict(left, right, sample) -> float32 H x W px`` on every sample; a broken sample is recorded."""
    result = Evaluation(name, dataset)
    for sample in progress(samples):
        try:
            left, right, truth = read_image(sample.left), read_image(sample.right), load_truth(sample)
            mask = truth.valid
            if nonoccluded:
                if truth.nonoccluded is None:
                    raise InputError("this layout has no non-occluded mask")
                mask = mask & truth.nonoccluded
            disparity = truth.disparity
            if left.shape[:2] != disparity.shape:
                raise InputError(f"{sample.truth}: ground truth is {disparity.shape[1]}x{disparity.shape[0]} but "
                                 f"{sample.left} is {left.shape[1]}x{left.shape[0]}")
            if kitti_crop:
                box = kitti_crop_box(*disparity.shape)
                left, right, disparity, mask = left[box], right[box], disparity[box], mask[box]
            start = time.perf_counter()
            prediction = predict(np.ascontiguousarray(left), np.ascontiguousarray(right), sample)
            result.predict_seconds += time.perf_counter() - start
            if prediction.shape != disparity.shape:
                raise InputError(f"prediction {prediction.shape} and ground truth {disparity.shape} differ in size")
            if not mask.any():
                raise InputError(f"{sample.truth}: no pixel with valid ground truth"
                                 f"{' in the crop' if kitti_crop else ''}{' (non-occluded)' if nonoccluded else ''}")
            result.per_image.append((sample.name, image_errors(prediction, disparity, mask)))
        except DmnError as error:
            result.failures.append(f"{sample.name}: {error}")
    return result
