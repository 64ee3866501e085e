"""dmn-adapt's pairs: read as the plan names them (a bad one reported and skipped, a video's frames spread over
it), each with its sha256 for the lineage, and the teacher's disparity of each (StereoSGBM in two passes)."""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dmn_runtime.errors import InputError
from dmn_runtime.inputs.pairs import StereoPair, sampled_video_pairs
from dmn_runtime.io.digest import sha256_of
from dmn_runtime.preprocess import check_pair
from dmn_runtime.sgbm import sgbm_disparity, sgbm_matcher, sgbm_range, sgbm_views
from dmn_runtime.validation.memory import check_memory

from dmn_export.adapt.plan import AdaptPlan
from dmn_export.errors import TrainingError
from dmn_export.options import Report


@dataclass(frozen=True)
class Images:
    """A pair read for adaptation: uint8/uint16 H x W[, C] RGB views, the sha256 of each."""
    label: str
    left: np.ndarray
    right: np.ndarray
    sha256: tuple[str, str]


def spread(count: int, wanted: int) -> list[int]:
    """Up to ``wanted`` indices of 0 .. count - 1, spread evenly (all of them where there are fewer)."""
    return sorted({int(index) for index in np.linspace(0, count - 1, min(count, wanted)).round()}) if count else []


def _listed(plan: AdaptPlan) -> list[StereoPair]:
    options = plan.options
    if plan.source == "videos":
        right = None if options.sbs else Path(options.right)
        return sampled_video_pairs(Path(options.left), right, options.max_pairs)
    return [plan.pairs[index] for index in spread(len(plan.pairs), options.max_pairs)]


def _digest(pair: StereoPair, views: tuple[np.ndarray, np.ndarray]) -> tuple[str, str]:
    if pair.paths is not None:
        return sha256_of(pair.paths[0]), sha256_of(pair.paths[1])
    return tuple(hashlib.sha256(np.ascontiguousarray(view).tobytes()).hexdigest() for view in views)


def read_pairs(plan: AdaptPlan, report: Report) -> list[Images]:
    """The pairs to adapt on, read; a pair that cannot be read, whose sides differ in size, or that is below the
    minimum is reported and skipped; TrainingError where none is left."""
    for problem in plan.problems:
        report(f"skipped: {problem}")
    read, skipped = [], []
    for pair in _listed(plan):
        try:
            left, right = pair.load()
            check_pair(left, right)
        except InputError as error:
            skipped.append(f"{pair.label}: {error}")
            report(f"skipped: {pair.label}: {error}")
            continue
        read.append(Images(pair.label, left, right, _digest(pair, (left, right))))
    if not read:
        raise TrainingError("no pair to adapt on" + (f" ({skipped[0]})" if skipped else ""))
    largest = max(read, key=lambda images: images.left.shape[0] * images.left.shape[1]).left.shape
    check_memory("inference", largest[1], largest[0], hint="adapt on smaller images")
    return read


TEACHER_MARGIN = 1.25  # the teacher's second pass searches its first pass's 99.5th percentile times this (+16 px)


def sgbm_teacher(left: np.ndarray, right: np.ndarray, max_disparity: float) -> np.ndarray:
    """uint8/uint16 H x W[, C] RGB pair, each side with its own channels (``sgbm_views``) -> StereoSGBM's
    left-right-checked disparity (float32 H x W px, NaN where it has none), in two passes: over [0, max_disparity],
    then over the range that pass found (rounded up to 16, with a margin), because SGBM leaves the first ``range``
    columns of every row empty."""
    *views, channels = sgbm_views(left, right)
    first_range = sgbm_range(max_disparity, left.shape[1])
    first = sgbm_disparity(sgbm_matcher(channels, first_range), *views)
    known = first[np.isfinite(first)]
    if not known.size:
        return first
    second_range = sgbm_range(float(np.percentile(known, 99.5)) * TEACHER_MARGIN + 16, left.shape[1])
    return first if second_range >= first_range else sgbm_disparity(sgbm_matcher(channels, second_range), *views)


def teacher_maps(images: list[Images], teacher: str, max_disparity: float) -> list[np.ndarray]:
    """The teacher's disparity of each pair (``sgbm_teacher``), or all-NaN maps with --teacher none."""
    return [sgbm_teacher(pair.left, pair.right, max_disparity) if teacher == "sgbm"
            else np.full(pair.left.shape[:2], np.nan, np.float32) for pair in images]
