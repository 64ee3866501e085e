"""Training and adaptation of DenseMapNet: the loop behind ``dmn-train``.

One step draws one batch (``train_data.DataMix``), computes the loss of its kind (supervised: the paper's
binary cross-entropy or smooth L1; self-supervised: photometric + smoothness + left-right consistency
[+ distillation]) and takes an optimiser step. The learning rate is a function of the step, the batch of a
step a function of (seed, step), and the state (weights, optimiser, torch RNG, step, log) is checkpointed
atomically, so a resumed run continues exactly where the interrupted one stopped.
"""
from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, TextIO

import numpy as np
import torch

from dmn_runtime.running.signals import exit_status, signals_stop
from dmn_runtime.contract import ModelMetadata
from dmn_runtime import cpu as cpus
from dmn_runtime.errors import InputError
from dmn_runtime.io.atomic import write_bytes
from dmn_runtime.validation.messages import one_line

from dmn_export.checkpoint import (FORMAT_VERSION, INPUT_NORMALIZATION, check_finite_state, load_state_dict,
                                   read_torch_file, write_torch_file)
from dmn_export.errors import TrainingError
from dmn_export.training.losses import SUPERVISED_LOSSES, distillation_loss, right_view, self_supervised_losses
from dmn_export.model import DenseMapNet
from dmn_export.training.config import TrainConfig, lr_at
from dmn_export.training.data import Batch, DataMix, sample_files

STATE_FORMAT = "densemapnet-training-state"
SCRATCH_LICENSE = "MIT (trained from scratch by dmn-train)"
STATE_VERSION = 2  # 2: the log's window of losses since its last row travels in the state
READABLE_VERSIONS = (1, 2)  # a version-1 state (no window) resumes with the window empty, as it did before
LOSS_PARTS = ("supervised", "photometric", "smoothness", "lr_consistency", "distillation")
LOG_COLUMNS = ("step", "elapsed_s", "source", "loss", *LOSS_PARTS, "lr", "samples_per_s",
               "val_name", "val_epe", "val_d1", "val_bad2")
# Settings a resumed run may change without changing what it computes.
RESUMABLE_CHANGES = ("steps", "checkpoint_every", "val_every", "log_every", "threads")
# Validation scenes are drawn from default_rng([seed, VALIDATION_STREAM, index]), training batches from
# default_rng([seed, step]): no step reaches 2**31, so the two never share a stream.
VALIDATION_STREAM = 2 ** 31


def make_optimizer(config: TrainConfig, model: torch.nn.Module) -> torch.optim.Optimizer:
    parameters = model.parameters()
    if config.optimizer == "rmsprop":
        # Keras 2's RMSprop: rho 0.9, epsilon 1e-7 (torch's defaults are 0.99 and 1e-8).
        return torch.optim.RMSprop(parameters, lr=config.lr, alpha=0.9, eps=1e-7, weight_decay=config.weight_decay)
    if config.optimizer == "adam":
        return torch.optim.Adam(parameters, lr=config.lr, weight_decay=config.weight_decay)
    return torch.optim.AdamW(parameters, lr=config.lr, weight_decay=config.weight_decay)


def cpu_has_bf16() -> bool:
    """Whether this CPU has bf16 instructions (AVX512-BF16, AMX), as dmn_runtime.cpu reads its flags (unknown: no)."""
    return "bf16" in cpus.this_cpu().native


def resolve_device(device: str, flag: str = "--device") -> str:
    """A torch device's text (auto: cuda where this torch sees a GPU, else cpu) -> the device; TrainingError naming
    ``flag`` for a text torch does not read as a device, a device other than cpu and cuda, or a CUDA GPU this torch
    does not see."""
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    try:
        kind, index = torch.device(device).type, torch.device(device).index
    except (RuntimeError, TypeError):
        raise TrainingError(f"{flag} {one_line(device)}: not a torch device (cpu, cuda or cuda:N)") from None
    if kind not in ("cpu", "cuda"):
        raise TrainingError(f"{flag} {one_line(device)}: runs on cpu or cuda, not {kind}")
    if kind == "cuda" and not torch.cuda.is_available():
        raise TrainingError(f"{flag} {one_line(device)}: this torch build sees no CUDA GPU")
    if kind == "cuda" and (index or 0) >= torch.cuda.device_count():
        raise TrainingError(f"{flag} {one_line(device)}: this torch sees {torch.cuda.device_count()} CUDA GPU(s)")
    return device


def has_bf16(device: str) -> bool:
    """Whether ``device`` (cpu, cuda) has bf16: AVX512-BF16/AMX on the CPU, a bf16 GPU."""
    return cpu_has_bf16() if device == "cpu" else torch.cuda.is_bf16_supported()


def resolve_precision(precision: str, device: str, flag: str = "--precision") -> str:
    """auto: bf16 where the hardware has it (AVX512-BF16/AMX CPUs, bf16 GPUs), else fp32; TrainingError naming
    ``flag`` for bf16 where it has not."""
    bf16 = has_bf16(device)
    if precision == "auto":
        return "bf16" if bf16 else "fp32"
    if precision == "bf16" and not bf16:
        raise TrainingError(f"{flag} bf16: this {device} has no bf16 support (AVX512-BF16 or AMX); use fp32")
    if precision == "fp16" and device != "cuda":
        raise TrainingError(f"{flag} fp16 is for CUDA; on a CPU use bf16 or fp32")
    return precision


def autocast(config: TrainConfig):
    if config.precision == "fp32":
        return contextlib.nullcontext()
    dtype = torch.bfloat16 if config.precision == "bf16" else torch.float16
    return torch.autocast(config.device, dtype=dtype)


def batch_loss(model: DenseMapNet, batch: Batch, config: TrainConfig) -> tuple[torch.Tensor, dict[str, float]]:
    """One batch (float32 [N, C, H, W] views in [0, 1], disparity [N, 1, H, W] px or None) -> (the loss to
    minimise, a float32 scalar tensor >= 0, and its parts as floats)."""
    device = config.device
    memory = torch.channels_last if device == "cpu" else torch.contiguous_format
    left = torch.from_numpy(batch.left).to(device).contiguous(memory_format=memory)
    right = torch.from_numpy(batch.right).to(device).contiguous(memory_format=memory)
    with autocast(config):
        if batch.kind == "supervised":
            logits = model.logits(left, right).float()
            truth = torch.from_numpy(batch.disparity).to(device)
            loss = SUPERVISED_LOSSES[config.loss](logits, truth, torch.isfinite(truth), config.max_disparity)
            return loss, {"supervised": float(loss.detach())}

        def disparity_of(first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
            return torch.sigmoid(model.logits(first, second).float()) * config.max_disparity

        left_disparity = disparity_of(left, right)
        right_disparity = right_view(disparity_of, left, right)
    parts = self_supervised_losses(left.float(), right.float(), left_disparity, right_disparity, config.max_disparity)
    loss = (parts["photometric"] + config.smoothness_weight * parts["smoothness"]
            + config.lr_consistency_weight * parts["lr_consistency"])
    if batch.teacher is not None:
        parts["distillation"] = distillation_loss(left_disparity, torch.from_numpy(batch.teacher).to(device),
                                                  config.max_disparity)
        loss = loss + config.distill_weight * parts["distillation"]
    return loss, {name: float(value.detach()) for name, value in parts.items()}


@dataclass
class Validation:
    """A named set of pairs with truth and how to score the model on it -> {epe, d1, bad2}."""
    name: str
    score: Callable[[DenseMapNet], dict[str, float]]
    files: tuple[Path, ...] = ()  # the files it reads


def predict_px(model: DenseMapNet, config: TrainConfig, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """float32 C x H x W pair in [0, 1] -> float32 H x W disparity in px (model in eval mode, no gradients)."""
    with torch.no_grad(), autocast(config):
        pair = [torch.from_numpy(view[None]).to(config.device) for view in (left, right)]
        return (model(*pair).float() * config.max_disparity)[0, 0].cpu().numpy()


def synthetic_validation(config: TrainConfig, count: int) -> Validation:
    """``count`` fixed procedural scenes at the crop size, seeded apart from every training batch."""
    from dmn_eval.metrics import image_errors, pooled
    from dmn_runtime.preprocess import to_network

    from dmn_export.training.synthetic_stereo import render_sample

    samples = [render_sample(np.random.default_rng([config.seed, VALIDATION_STREAM, index]), config.crop_height,
                             config.crop_width, config.max_disparity, config.in_channels) for index in range(count)]

    def score(model: DenseMapNet) -> dict[str, float]:
        errors = []
        for sample in samples:
            prediction = predict_px(model, config, to_network(sample.left, config.in_channels),
                                    to_network(sample.right, config.in_channels))
            errors.append(image_errors(prediction, sample.disparity, np.ones(sample.disparity.shape, bool)))
        return pooled(errors).metrics()
    return Validation(f"synthetic-{count}", score)


def dataset_validation(config: TrainConfig, format_name: str, root: Path, max_images: int | None) -> Validation:
    """A benchmark in its on-disk layout, scored with dmn-eval's code at full image size; TrainingError naming the
    file, before the first step, for ground truth that cannot be scored (dmn-eval's ``load_truth``: none valid, NaN),
    and at a validation for a sample that fails there (an EPE of NaN would be logged otherwise)."""
    from dmn_eval.datasets import load_truth, read_dataset
    from dmn_eval.evaluate import evaluate
    from dmn_runtime.preprocess import prepare_pair

    samples, _ = read_dataset(format_name, root)
    if not samples:
        raise TrainingError(f"--val-root {one_line(root)}: no usable {format_name} samples")
    samples = samples[:max_images] if max_images else samples
    for sample in samples:
        try:
            load_truth(sample)
        except InputError as error:
            raise TrainingError(f"--val-root {one_line(root)}: {error}") from None

    def score(model: DenseMapNet) -> dict[str, float]:
        def predict(left, right, sample):
            return predict_px(model, config, *prepare_pair(left, right, config.in_channels))
        result = evaluate("model", format_name, samples, predict)
        if result.failures:
            raise TrainingError(f"--val-root {one_line(root)}: {len(result.failures)} of {len(samples)} samples "
                                f"cannot be scored, first: {result.failures[0]}")
        return result.row()
    return Validation(f"{format_name}:{root.name}", score, tuple(sample_files(samples)))


class Progress:
    """A one-line progress bar on a terminal; a line every ``log_every`` steps elsewhere (a log file)."""

    def __init__(self, total: int, stream: TextIO = sys.stderr):
        self.total, self.stream = total, stream
        self.live = stream.isatty()

    def update(self, step: int, loss: float, samples_per_s: float, seconds_left: float) -> None:
        eta = time.strftime("%H:%M:%S", time.gmtime(max(0.0, seconds_left)))
        text = (f"step {step}/{self.total} ({100 * step / self.total:.0f}%)  loss {loss:.4f}  "
                f"{samples_per_s:.1f} samples/s  ETA {eta}")
        self.stream.write(f"\r{text}\x1b[K" if self.live else text + "\n")
        self.stream.flush()

    def note(self, text: str) -> None:
        self.stream.write(("\n" if self.live else "") + text + "\n")
        self.stream.flush()


class TrainingInterrupted(TrainingError):
    """A run a stop signal ended (``signal``: its name, 'SIGTERM'), its state saved at ``step``; the command exits
    with ``exit_status`` (128 + the signal's number, as every command a signal ends)."""
    def __init__(self, step: int, state: Path, signal: str):
        super().__init__(f"interrupted at step {step}; state saved in {state}: run the same command with --resume")
        self.step, self.state, self.signal = step, state, signal
        self.exit_status = exit_status(signal)


@dataclass
class TrainResult:
    steps: int
    seconds: float
    samples_per_s: float


def _read_log(path: Path, up_to_step: int) -> list[dict[str, str]]:
    """The rows of the run's CSV log up to ``up_to_step``; TrainingError where a row has no whole step."""
    if not path.is_file():
        return []
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    for line, row in enumerate(rows, start=2):
        step = row.get("step")
        if not (isinstance(step, str) and step.strip().isdigit()):
            raise TrainingError(f"{path}: line {line} has no step number (got {step!r}); the log is "
                                "not one dmn-train wrote: move it away or give --log")
    return [row for row in rows if int(row["step"]) <= up_to_step]


def save_state(path: Path, config: TrainConfig, step: int, elapsed: float, model: DenseMapNet,
               optimizer: torch.optim.Optimizer, scaler: torch.amp.GradScaler | None, *,
               window: dict[str, list[float]]) -> None:
    """The run's state after ``step`` steps, with the log's ``window`` (each loss part's values since the last
    logged row, so that a resumed run's next row averages the same steps as an uninterrupted run's), written
    atomically; never a state whose weights are not finite."""
    weights = model.state_dict()
    check_finite_state(weights, str(path))
    payload = {"format": STATE_FORMAT, "version": STATE_VERSION, "config": asdict(config), "step": step,
               "elapsed_s": elapsed, "model": weights, "optimizer": optimizer.state_dict(),
               "scaler": scaler.state_dict() if scaler else None, "torch_rng": torch.get_rng_state(),
               "window": window}
    write_torch_file(path, payload)


def load_state(path: Path, config: TrainConfig) -> dict[str, Any]:
    """A state written by ``save_state`` for a run with the same settings (see RESUMABLE_CHANGES)."""
    if not path.is_file():
        raise TrainingError(f"--resume: no saved state at {path}")
    state = read_torch_file(path, TrainingError, "not a readable training state")
    if not isinstance(state, dict) or state.get("format") != STATE_FORMAT or \
            state.get("version") not in READABLE_VERSIONS:
        raise TrainingError(f"{path}: not a dmn-train state (version {' or '.join(map(str, READABLE_VERSIONS))})")
    saved = state["config"]  # torch.load keeps the tuples torch.save was given
    differs = [key for key, value in asdict(config).items()
               if key not in RESUMABLE_CHANGES and saved.get(key) != value]
    if differs:
        raise TrainingError(f"--resume: {path} was made with other settings ({', '.join(sorted(differs))}); "
                            "use the original options or another --state-dir")
    if state["step"] > config.steps:
        raise TrainingError(f"--resume: the saved run already has {state['step']} steps, more than --steps "
                            f"{config.steps}")
    return state


def place_model(model: DenseMapNet, device: str) -> None:
    """``model`` onto ``device``, channels-last on the CPU (where its convolutions run faster so)."""
    model.to(device)
    if device == "cpu":
        model.to(memory_format=torch.channels_last)


def make_scaler(config: TrainConfig) -> torch.amp.GradScaler | None:
    """The gradient scaler fp16 needs, on the run's device; None for the other precisions."""
    return torch.amp.GradScaler(config.device) if config.precision == "fp16" else None


def optimizer_step(loss: torch.Tensor, optimizer: torch.optim.Optimizer, scaler: torch.amp.GradScaler | None) -> None:
    """One update from ``loss``: gradients cleared, back-propagated (scaled for fp16), applied."""
    optimizer.zero_grad(set_to_none=True)
    if scaler is None:
        loss.backward()
        optimizer.step()
        return
    scaler.scale(loss).backward()
    scaler.step(optimizer)
    scaler.update()


def weights_finite(model: torch.nn.Module) -> bool:
    """Whether every parameter and floating-point buffer (batch-norm statistics) of ``model`` is finite (one
    device sync)."""
    tensors = [tensor for tensor in (*model.parameters(), *model.buffers()) if tensor.is_floating_point()]
    return bool(torch.stack([torch.isfinite(tensor).all() for tensor in tensors]).all())


class _Run:
    """A run in progress: its model, optimiser and scaler, where it saves, and the log it keeps."""

    def __init__(self, model: DenseMapNet, config: TrainConfig, state_path: Path, log_path: Path, *, resume: bool,
                 progress: Progress, on_row: Callable[[dict[str, Any]], None]):
        if config.threads:
            torch.set_num_threads(config.threads)
        place_model(model, config.device)
        self.model, self.config, self.state_path, self.log_path = model, config, state_path, log_path
        self.progress, self.on_row = progress, on_row
        self.optimizer, self.scaler = make_optimizer(config, model), make_scaler(config)
        self.first_step, elapsed, self.saved_step = 0, 0.0, None
        torch.manual_seed(config.seed)
        self._new_window()
        if resume:
            elapsed = self._restore(load_state(state_path, config))
        self.rows = _read_log(log_path, self.first_step) if resume else []
        self.run_start = time.perf_counter() - elapsed
        model.train()

    def _restore(self, state: dict[str, Any]) -> float:
        """The saved state into the model, optimiser, scaler, torch's RNG and the log's window -> the seconds the run
        had taken."""
        load_state_dict(self.model, state["model"], str(self.state_path))
        self.optimizer.load_state_dict(state["optimizer"])
        if self.scaler is not None:
            self.scaler.load_state_dict(state["scaler"])
        torch.set_rng_state(state["torch_rng"])
        if "window" in state:  # version 2; rates restart here
            self.window = {name: list(values) for name, values in state["window"].items()}
        self.first_step = self.saved_step = int(state["step"])
        return float(state["elapsed_s"])

    def _new_window(self) -> None:
        self.window: dict[str, list[float]] = {}
        self.window_start, self.window_samples = time.perf_counter(), 0

    def elapsed(self) -> str:
        return f"{time.perf_counter() - self.run_start:.1f}"

    def checkpoint(self, step: int) -> None:
        save_state(self.state_path, self.config, step, time.perf_counter() - self.run_start, self.model,
                   self.optimizer, self.scaler, window=self.window)
        text = io.StringIO(newline="")
        writer = csv.DictWriter(text, LOG_COLUMNS)
        writer.writeheader()
        writer.writerows(self.rows)
        write_bytes(self.log_path, text.getvalue().encode())
        self.saved_step = step

    def update(self, step: int, batch: Batch) -> tuple[float, dict[str, float]]:
        """Step ``step`` + 1 on ``batch`` -> (its loss, the loss's parts); TrainingError where the loss, or the
        weights the update leaves, are not finite (then no model and no state of them is written)."""
        for group in self.optimizer.param_groups:
            group["lr"] = lr_at(self.config, step)
        loss, parts = batch_loss(self.model, batch, self.config)
        loss_value = float(loss.detach())  # one device sync a step, for the check and the log
        if not math.isfinite(loss_value):
            self.checkpoint(step)
            raise TrainingError(f"step {step + 1}: the loss is {loss_value} (the state before it is saved in "
                                f"{self.state_path}); lower --lr or check the data")
        optimizer_step(loss, self.optimizer, self.scaler)
        if not weights_finite(self.model):
            saved = ("no state was saved" if self.saved_step is None
                     else f"the state of step {self.saved_step} is in {self.state_path}")
            raise TrainingError(f"step {step + 1}: the weights are NaN or inf after it, so neither they nor a "
                                f"model is written ({saved}); lower --lr or check the data")
        return loss_value, parts

    def record(self, step: int, loss_value: float, parts: dict[str, float], source: str) -> None:
        """Add a step's losses to the window; every ``log_every`` steps (and at the end) log and show them."""
        self.window.setdefault("loss", []).append(loss_value)
        for name, value in parts.items():
            self.window.setdefault(name, []).append(value)
        self.window_samples += self.config.batch_size
        if step % self.config.log_every and step != self.config.steps:
            return
        seconds = time.perf_counter() - self.window_start
        rate = self.window_samples / seconds if seconds > 0 else float("nan")
        row = {"step": step, "elapsed_s": self.elapsed(), "source": source,
               "lr": f"{lr_at(self.config, step - 1):.3g}", "samples_per_s": f"{rate:.2f}",
               **{name: f"{np.mean(values):.5f}" for name, values in self.window.items()}}
        self.rows.append(row)
        self.on_row(row)
        self.progress.update(step, float(np.mean(self.window["loss"])), rate,
                             (self.config.steps - step) * self.config.batch_size / rate if rate > 0 else 0.0)
        self._new_window()

    def validate(self, step: int, validations: tuple[Validation, ...]) -> None:
        """Score the model on each validation set, log and show the scores."""
        self.model.eval()
        for validation in validations:
            metrics = validation.score(self.model)
            self.rows.append({"step": step, "elapsed_s": self.elapsed(), "val_name": validation.name,
                              "val_epe": f"{metrics['epe']:.4f}", "val_d1": f"{metrics['d1']:.3f}",
                              "val_bad2": f"{metrics['bad2']:.3f}"})
            self.on_row(self.rows[-1])
            self.progress.note(f"step {step}: {validation.name} EPE {metrics['epe']:.3f} px, "
                               f"D1 {metrics['d1']:.2f} %, bad-2 {metrics['bad2']:.2f} %")
        self.model.train()
        self.window_start = time.perf_counter()

    def finish(self, step: int) -> TrainResult:
        seconds = time.perf_counter() - self.run_start
        self.model.eval()
        self.model.to("cpu", memory_format=torch.contiguous_format)
        # Over the whole run, earlier runs of a resumed one included.
        return TrainResult(step, seconds, step * self.config.batch_size / max(seconds, 1e-9))


def train(model: DenseMapNet, config: TrainConfig, data: DataMix, *, state_path: Path, log_path: Path,
          resume: bool = False, validations: tuple[Validation, ...] = (), progress: Progress | None = None,
          on_row: Callable[[dict[str, Any]], None] = lambda row: None) -> TrainResult:
    """Train ``model`` in place for ``config.steps`` steps; checkpoint to ``state_path``, log to ``log_path``."""
    run = _Run(model, config, state_path, log_path, resume=resume, progress=progress or Progress(config.steps),
               on_row=on_row)
    step = run.first_step
    requested: list[str] = []  # the first SIGINT, SIGTERM or SIGHUP: the run ends after this step, state saved
    with signals_stop(requested.append):
        for batch in data.batches(run.first_step, config.steps):
            loss_value, parts = run.update(step, batch)
            step += 1
            run.record(step, loss_value, parts, batch.source)
            if validations and config.val_every and (step % config.val_every == 0 or step == config.steps):
                run.validate(step, validations)
            if step % config.checkpoint_every == 0 or step == config.steps:
                run.checkpoint(step)
            if requested and step < config.steps:
                if step % config.checkpoint_every:  # else saved just above
                    run.checkpoint(step)
                raise TrainingInterrupted(step, state_path, requested[0])
    return run.finish(step)


def trained_metadata(config: TrainConfig, data: DataMix, name: str, init_metadata: ModelMetadata | None,
                     steps: int) -> ModelMetadata:
    """The ``.pt`` metadata of a trained model: provenance from the data, the init and the configuration."""
    trained_on = data.describe()
    if init_metadata is not None:
        trained_on += f"; initialised from {init_metadata.name} ({init_metadata.trained_on})"
    configuration = config.as_json()
    # Built through the one schema (dmn_runtime.contract), which checks every field's type and range.
    return ModelMetadata(
        format_version=FORMAT_VERSION, name=name, in_channels=config.in_channels,
        max_disparity=float(config.max_disparity),
        max_disparity_source="dmn-train: the training targets were disparity / this value",
        max_disparity_certain=True, trained_on=trained_on,
        native_resolution=f"{config.crop_width}x{config.crop_height} (training crops)",
        input_normalization=INPUT_NORMALIZATION, color_order="RGB" if config.in_channels == 3 else "gray",
        source_file="dmn-train",
        # The weights' source is the run: its configuration's digest identifies it.
        source_sha256=hashlib.sha256(configuration.encode()).hexdigest(),
        # Weights derived from an init keep its licence; the published ones are MIT (Atienza).
        license=init_metadata.license if init_metadata else SCRATCH_LICENSE,
        training_config=configuration, training_steps=int(steps), init_sha256=config.init_sha256)

