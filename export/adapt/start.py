"""The no-truth score of dmn-adapt's candidates: each bundled model (or --init) on the scored pairs, the choice of
the start, and the score of a head on its pairs (``dmn_runtime.scoring`` in each case)."""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from dmn_runtime.model import DisparityModel, load_model
from dmn_runtime.registry import BUNDLED
from dmn_runtime.scoring import score_pair

from dmn_export.adapt.pairs import Images
from dmn_export.adapt.plan import INIT_AUTO, AdaptPlan
from dmn_export.errors import TrainingError
from dmn_export.options import Report

SCORE_PAIRS = 4  # pairs, spread over the input, that the no-truth score is taken on


def base_score(model: DisparityModel, images: list[Images], teachers: list[np.ndarray],
               indices: list[int]) -> tuple[float, list[np.ndarray]]:
    """A model's mean no-truth score on the pairs ``indices`` -> (the score, its disparity of each of them)."""
    maps = [model.predict(images[index].left, images[index].right) for index in indices]
    scores = [score_pair(images[index].left, images[index].right, disparity, teachers[index]).total
              for index, disparity in zip(indices, maps)]
    return float(np.mean(scores)), maps


def choose_init(plan: AdaptPlan, images: list[Images], teachers: list[np.ndarray], indices: list[int],
                report: Report) -> tuple[str, DisparityModel, float]:
    """--init -> (its name as given, the loaded model, its no-truth score); auto: the bundled model that scores
    best, each one's score reported."""
    options = plan.options
    load: Callable[[str], DisparityModel] = lambda name: load_model(  # noqa: E731
        name, provider="cpu", threads=options.threads)
    if options.init != INIT_AUTO:
        model = load(options.init)
        if model.metadata.adaptation is not None:
            raise TrainingError(f"--init {options.init}: already adapted by dmn-adapt; adapt from its start "
                                "(its metadata's adaptation names it) on all the pairs, or --resume its run")
        return options.init, model, base_score(model, images, teachers, indices)[0]
    best = ("", None, math.inf)
    for name in BUNDLED:
        model = load(name)
        score = base_score(model, images, teachers, indices)[0]
        report(f"init {name}: no-truth score {score:.4f}")
        if score < best[2]:
            best = (name, model, score)
    report(f"init: {best[0]} scores best ({best[2]:.4f})")
    return best


def head_scorer(pairs: list, teachers: list[np.ndarray], indices: list[int]) -> Callable:
    """-> score(head): the head's mean no-truth score on the pairs ``indices`` (eval mode, no gradients)."""
    import torch

    from dmn_runtime.scoring import score_map

    def score(head) -> float:
        was_training = head.training
        head.eval()
        totals = []
        with torch.no_grad():
            for index in indices:
                pair = pairs[index]
                disparity = head(pair.left, pair.right, pair.base)[0][0, 0].numpy()
                totals.append(score_map(pair.left[0, 0].numpy(), pair.right[0, 0].numpy(), disparity,
                                        teachers[index]).total)
        head.train(was_training)
        return float(np.mean(totals))
    return score
