"""The head's two scalars fitted before training: how sharply it trusts its matching (``gain``) and how strongly the
base disparity pulls (``prior_weight``, logits per px). How much a base can be trusted differs by scene and camera,
so each point of a small grid is scored on the run's pairs with the no-truth score, and the best one is kept.

While the head is untrained its fine stage passes the coarse disparity through, so a grid point costs only the
coarse stage's distribution, computed from one matching volume per pair.
"""
from __future__ import annotations

import itertools
import math

import numpy as np
import torch

from dmn_runtime.scoring import score_map

from dmn_export.adapt.data import AdaptPair
from dmn_export.adapt.head import RefineHead

GAINS = (30.0, 60.0, 120.0)
PRIOR_WEIGHTS = (0.05, 0.1, 0.2, 0.4, 0.8)


def fit_prior(head: RefineHead, pairs: list[AdaptPair], teachers: list[np.ndarray],
              indices: list[int]) -> tuple[float, float, float]:
    """Set an untrained ``head``'s gain and prior weight to the grid point whose output scores best on the pairs
    ``indices`` -> (gain, prior weight, that mean no-truth score)."""
    chosen = [pairs[index] for index in indices]
    scale = head.config.max_disparity
    best = (math.inf, GAINS[0], PRIOR_WEIGHTS[0])
    with torch.no_grad():
        matched = [head.matching(pair.left, pair.right) for pair in chosen]
        for gain, weight in itertools.product(GAINS, PRIOR_WEIGHTS):
            head.gain.fill_(gain)
            head.prior_weight.fill_(weight)
            totals = []
            for (volume, features), pair, index in zip(matched, chosen, indices):
                coarse, peak = head.distribution(volume, features, pair.base)
                disparity = head.upsampled(coarse, peak, *pair.size)[0].clamp(0.0, scale)[0, 0].numpy()
                totals.append(score_map(pair.left[0, 0].numpy(), pair.right[0, 0].numpy(), disparity,
                                        teachers[index]).total)
            best = min(best, (float(np.mean(totals)), gain, weight))
        head.gain.fill_(best[1])
        head.prior_weight.fill_(best[2])
    return best[1], best[2], best[0]
