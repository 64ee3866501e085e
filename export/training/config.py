"""What a dmn-train run computes, as plain data (no torch): the options' choices, ``TrainConfig`` and the
learning-rate schedule. The configuration is stored in the training state and, as JSON, in the model."""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass

OPTIMIZERS = ("rmsprop", "adam", "adamw")
SCHEDULES = ("keras", "cosine", "constant")
PRECISIONS = ("auto", "fp32", "bf16", "fp16")
SUPERVISED_LOSS_NAMES = ("bce", "smooth-l1")
DEVICES = ("auto", "cpu", "cuda")


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides what a run computes; stored in the checkpoint and in the model's metadata."""
    max_disparity: float
    in_channels: int
    crop_height: int
    crop_width: int
    steps: int
    batch_size: int = 4
    seed: int = 0
    optimizer: str = "rmsprop"
    lr: float = 1e-3
    lr_decay: float = 1e-6        # the paper's Keras decay: lr / (1 + decay * step)
    schedule: str = "keras"
    weight_decay: float = 0.0
    loss: str = "bce"
    smoothness_weight: float = 1e-3
    lr_consistency_weight: float = 1.0
    distill_weight: float = 1.0
    precision: str = "fp32"
    device: str = "cpu"
    sources: tuple[str, ...] = ()
    source_weights: tuple[float, ...] = ()
    init: str = ""
    init_sha256: str = ""
    checkpoint_every: int = 500
    val_every: int = 0
    log_every: int = 50
    threads: int = 0

    def as_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)


def lr_at(config: TrainConfig, step: int) -> float:
    """The learning rate of ``step`` (0-based)."""
    if config.schedule == "keras":
        return config.lr / (1.0 + config.lr_decay * step)
    if config.schedule == "cosine":
        return 0.5 * config.lr * (1.0 + math.cos(math.pi * min(step, config.steps) / config.steps))
    return config.lr
