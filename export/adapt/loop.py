"""The head's training within a time budget: the loss of a step, the cosine learning rate over the budget's
seconds, the best head so far by the no-truth score, and a state that ``--resume`` continues.

A step takes full-width strips of one pair (``data.draw_strips``); the base DenseMapNet is frozen and its output
cached, so only the head runs forward and backward. The loss: smooth L1 towards the teacher where it has a value
(the final and the coarse disparity), the photometric error of the right view warped by the disparity where it has
none, edge-aware smoothness, and the confidence as a prediction that a pixel lies within ``confidence_px`` of the
teacher.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from torch.nn import functional as F

from dmn_export.adapt.data import AdaptPair, Strips, draw_strips
from dmn_export.adapt.head import HeadConfig, RefineHead
from dmn_export.checkpoint import check_finite_state, read_torch_file, write_torch_file
from dmn_export.errors import TrainingError
from dmn_export.training.losses import edge_aware_smoothness, masked_mean, photometric_error, warp_from_right

STATE_FORMAT = "densemapnet-adaptation-state"
STATE_VERSION = 1
CHECKPOINT_SECONDS = 30.0  # of training between two saved states
EVALUATIONS = (0.25, 0.5, 0.75)  # shares of the budget at which the head is scored for the best so far (and at the end)


@dataclass(frozen=True)
class AdaptSettings:
    """What a step computes; stored in the state and, as JSON, in the adapted model."""
    lr: float = 1e-3
    rows: int = 128
    strips: int = 2
    coarse_weight: float = 0.5
    photometric_weight: float = 10.0
    smoothness_weight: float = 0.5
    confidence_weight: float = 0.1
    confidence_px: float = 1.0
    seed: int = 0


def step_loss(head: RefineHead, strips: Strips, settings: AdaptSettings) -> tuple[torch.Tensor, dict[str, float]]:
    """Strips -> (float32 scalar loss >= 0 to minimise, its parts as floats)."""
    disparity, coarse, logit = head(strips.left, strips.right, strips.base)
    known = torch.isfinite(strips.teacher)
    teacher = torch.nan_to_num(strips.teacher)
    parts = {"teacher": masked_mean(F.smooth_l1_loss(disparity, teacher, reduction="none"), known)
             + settings.coarse_weight * masked_mean(F.smooth_l1_loss(coarse, teacher, reduction="none"), known)}
    warped, in_view = warp_from_right(strips.right, disparity)
    parts["photometric"] = masked_mean(photometric_error(strips.left, warped), in_view & ~known)
    parts["smoothness"] = edge_aware_smoothness(disparity, strips.left)
    right = ((disparity.detach() - teacher).abs() <= settings.confidence_px).to(logit.dtype)
    parts["confidence"] = masked_mean(F.binary_cross_entropy_with_logits(logit, right, reduction="none"), known)
    loss = (parts["teacher"] + settings.photometric_weight * parts["photometric"]
            + settings.smoothness_weight * parts["smoothness"] + settings.confidence_weight * parts["confidence"])
    return loss, {name: float(value.detach()) for name, value in parts.items()}


def lr_at(settings: AdaptSettings, progress: float) -> float:
    """The learning rate at ``progress`` (share of the training budget spent, 0..1): cosine from lr to 0."""
    return 0.5 * settings.lr * (1 + math.cos(math.pi * min(max(progress, 0.0), 1.0)))


@dataclass
class Progress:
    """Where a run stands: steps, training seconds spent, and the best head so far with its score."""
    step: int = 0
    seconds: float = 0.0
    best_score: float = math.inf
    best_head: dict[str, torch.Tensor] | None = None
    evaluated: int = 0  # how many of EVALUATIONS are behind


@dataclass(frozen=True)
class Loop:
    """A run's fixed parts: the head, its pairs, settings and budget, and what to call out to."""
    head: RefineHead
    pairs: list[AdaptPair]
    settings: AdaptSettings
    budget_s: float                      # training seconds
    score: Callable[[RefineHead], float]  # the no-truth score of the head on the run's pairs (lower is better)
    save: Callable[[Progress, torch.optim.Optimizer], None]
    on_step: Callable[[Progress, dict[str, float]], None]


def keep_if_better(progress: Progress, head: RefineHead, score: float) -> None:
    """Make ``head`` (copied) the best so far where ``score`` beats the best."""
    if score < progress.best_score:
        progress.best_score = score
        progress.best_head = {key: value.detach().clone() for key, value in head.state_dict().items()}


def _keep_best(loop: Loop, progress: Progress) -> None:
    keep_if_better(progress, loop.head, loop.score(loop.head))


def train(loop: Loop, optimizer: torch.optim.Optimizer, progress: Progress, stopped: Callable[[], bool]) -> Progress:
    """Steps until the budget is spent or ``stopped()``; the head ends holding the best weights by score."""
    rng = np.random.default_rng([loop.settings.seed, progress.step])
    last_save = progress.seconds
    loop.head.train()
    while progress.seconds < loop.budget_s and not stopped():
        started = time.perf_counter()
        for group in optimizer.param_groups:
            group["lr"] = lr_at(loop.settings, progress.seconds / loop.budget_s)
        loss, parts = step_loss(loop.head, draw_strips(loop.pairs, rng, loop.settings.strips, loop.settings.rows),
                                loop.settings)
        if not torch.isfinite(loss):
            raise TrainingError(f"step {progress.step + 1}: the loss is not finite (lower the learning rate)")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        progress.step += 1
        progress.seconds += time.perf_counter() - started
        loop.on_step(progress, parts)
        while progress.evaluated < len(EVALUATIONS) and progress.seconds >= EVALUATIONS[progress.evaluated] * loop.budget_s:
            progress.evaluated += 1
            _keep_best(loop, progress)
        if progress.seconds - last_save >= CHECKPOINT_SECONDS:
            loop.save(progress, optimizer)
            last_save = progress.seconds
    _keep_best(loop, progress)
    loop.head.load_state_dict(progress.best_head)
    loop.save(progress, optimizer)
    return progress


def save_state(path: Path, identity: dict[str, Any], config: HeadConfig, head: RefineHead,
               optimizer: torch.optim.Optimizer, progress: Progress, budget_s: float) -> None:
    """The run's state (its identity, the head and optimiser, the progress and the training budget), written
    atomically."""
    weights = head.state_dict()
    check_finite_state(weights, str(path))
    payload = {"format": STATE_FORMAT, "version": STATE_VERSION, "identity": identity, "head_config": asdict(config),
               "head": weights, "optimizer": optimizer.state_dict(), "progress": asdict(progress),
               "budget_s": float(budget_s)}
    write_torch_file(path, payload)


def load_state(path: Path, identity: dict[str, Any]) -> dict[str, Any]:
    """A state ``save_state`` wrote for the run of the same ``identity``; TrainingError naming what differs."""
    if not path.is_file():
        raise TrainingError(f"--resume: no saved state at {path}")
    state = read_torch_file(path, TrainingError, "not a readable adaptation state")
    if not isinstance(state, dict) or state.get("format") != STATE_FORMAT or state.get("version") != STATE_VERSION:
        raise TrainingError(f"{path}: not a dmn-adapt state (version {STATE_VERSION})")
    saved = state.get("identity", {})
    differs = sorted(key for key in {*identity, *saved} if saved.get(key) != identity.get(key))
    if differs:
        raise TrainingError(f"--resume: {path} is the state of another run (its {', '.join(differs)} differ); "
                            "give the same inputs and options, or another -o")
    return state
