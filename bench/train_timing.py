"""Training speed: optimiser steps of dmn-train's loop on procedural batches, as dmn-bench rows.

``dmn-bench --train --res 512x256 --train-precision fp32 --train-precision bf16`` times whole training
steps (forward, loss, backward, RMSprop update) at a crop size; ``hz`` is training samples per second.
The batches are made before timing, so the figure is the network's, not the data generator's.
"""
from __future__ import annotations

import itertools

from dmn_bench.harness import Budget, make_row, time_calls

DEFAULT_PRECISIONS = ("fp32", "bf16")  # --train-precision's default


def train_precisions(given: tuple[str, ...], provider: str) -> tuple[str, tuple[str, ...], list[str]]:
    """--provider and --train-precision -> (the torch device, the precisions to time, notes): the precisions as
    given, each one the device runs (TrainingError naming --train-precision otherwise), or the default, fp32 and
    bf16, less bf16 where the device lacks it (a note says so): the defaults run on every machine."""
    from dmn_export.training.loop import has_bf16, resolve_device, resolve_precision

    device = resolve_device(provider, "--provider")
    if given:
        return device, tuple(resolve_precision(precision, device, "--train-precision") for precision in given), []
    if has_bf16(device):
        return device, DEFAULT_PRECISIONS, []
    return device, ("fp32",), [f"note: --train-precision's default bf16 left out: this {device} has no bf16 support "
                               "(AVX512-BF16 or AMX)"]


def train_rows(crops: list[tuple[int, int]], *, batch: int, precisions: tuple[str, ...], device: str,
               threads: int | None, budget: Budget, max_disparity: float = 128.0) -> list[dict]:
    """Rows (variant train-<precision>, resolution WxH of the crop, hz = samples/s) per crop x precision, on the
    torch ``device`` at the ``precisions`` that ``train_precisions`` resolved."""
    import torch

    from dmn_export.model import DenseMapNet
    from dmn_export.training.loop import batch_loss, make_optimizer, make_scaler, optimizer_step, place_model
    from dmn_export.training.config import TrainConfig
    from dmn_export.training.data import DataMix, SyntheticSource

    if threads:
        torch.set_num_threads(threads)
    rows = []
    for height, width in crops:
        data = DataMix([SyntheticSource(height, width, max_disparity, 3)], [1.0], batch, seed=0)
        batches = [data.batch(step) for step in range(2)]
        for precision in precisions:
            config = TrainConfig(max_disparity=max_disparity, in_channels=3, crop_height=height, crop_width=width,
                                 steps=1, batch_size=batch, precision=precision,
                                 device=device)
            torch.manual_seed(0)
            model = DenseMapNet(3).train()
            place_model(model, device)
            optimizer, scaler = make_optimizer(config, model), make_scaler(config)
            synchronize = torch.cuda.synchronize if device == "cuda" else (lambda: None)
            step = itertools.count()

            def call():
                loss, _ = batch_loss(model, batches[next(step) % 2], config)
                optimizer_step(loss, optimizer, scaler)
                synchronize()
            seconds = time_calls(call, budget)
            row = make_row(f"{width}x{height}", seconds, batch=batch, provider=f"torch-{device}",
                           threads=torch.get_num_threads(), variant=f"train-{precision}", model="DenseMapNet")
            row.extra.update({"samples_per_s": row.hz, "crop": f"{height}x{width}", "channels_last": device == "cpu"})
            rows.append(row.as_dict())
    return rows
