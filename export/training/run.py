"""dmn-train's run of a checked plan (``plan.plan_training``): its files checked, the model and the data built,
the loop run, the trained ``.pt`` written."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dmn_runtime.contract import ModelMetadata
from dmn_runtime.registry import CARDS
from dmn_runtime.validation.memory import check_memory
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.paths import Input, check_paths, check_readable_file

from dmn_export.errors import TrainingError
from dmn_export.options import Report, check_run_files, hold_state
from dmn_export.training.plan import TrainPlan, check_scene_disparity


@dataclass(frozen=True)
class Trained:
    """A finished run: the model's file, its log, and the loop's figures."""
    output: Path
    log_path: Path
    steps: int
    seconds: float
    samples_per_s: float


def resolve_init(text: str) -> Path:
    """A path to a .pt or Keras .h5 file, or a bundled model's name (its registry card's ``.pt``) where no file of
    that name is there; an existing path must be a regular file it may read (``check_readable_file``: a FIFO or a
    folder is named as such, never opened)."""
    from dmn_export.checkpoint import bundled_checkpoint

    path = Path(text)
    with_pt = sorted(name for name, card in CARDS.items() if "pt" in card.sha256)
    if text in with_pt and not path.is_file():
        return bundled_checkpoint(text)
    if not os.path.lexists(path):
        raise TrainingError(f"--init {one_line(text)}: no such file, and not a bundled model ({', '.join(with_pt)})")
    check_readable_file(path, option="--init")
    return path


def check_files(plan: TrainPlan) -> None:
    """Before any work: the outputs against the options' inputs, their suffixes and folders, what an existing
    file or state allows, the memory a step and the validation scenes need, and TensorBoard where asked for."""
    options = plan.options
    check_paths(plan.inputs, plan.outputs)
    check_run_files([("-o", options.output, False), ("--log", plan.log_path, True)], plan.state_path,
                    overwrite=options.overwrite, resume=options.resume)
    # A self-supervised step runs the network twice (each view, for the left-right check).
    check_memory("training", plan.crop_width, plan.crop_height, batch=options.batch_size * plan.passes,
                 hint="use a smaller --crop or --batch")
    if options.val_synthetic:  # the validation scenes are rendered once and kept for the run
        check_memory("held scenes", plan.crop_width, plan.crop_height, batch=options.val_synthetic,
                     hint="use a smaller --val-synthetic or --crop")
    if options.tensorboard is not None:
        try:
            import torch.utils.tensorboard  # noqa: F401
        except ImportError:
            raise TrainingError("--tensorboard needs the tensorboard package (pip install tensorboard)") from None


def _model(plan: TrainPlan) -> tuple[Any, ModelMetadata | None, Path | None, int, float]:
    """The model to train -> (model, the init's metadata, its file, input channels, max disparity); from scratch,
    its initial weights are drawn from --seed (a run is reproducible from its options)."""
    import torch

    from dmn_export.checkpoint import load_weights
    from dmn_export.model import DenseMapNet

    options = plan.options
    if options.init is None:
        torch.manual_seed(options.seed)
        return DenseMapNet(options.in_channels or 3), None, None, options.in_channels or 3, options.max_disparity
    init_path = resolve_init(options.init)
    model, metadata = load_weights(init_path)
    if options.in_channels is not None and options.in_channels != metadata.in_channels:
        raise TrainingError(f"--in-channels {options.in_channels}, but --init {options.init} has "
                            f"{metadata.in_channels} input channel(s)")
    return model, metadata, init_path, metadata.in_channels, options.max_disparity or metadata.max_disparity


def _sources(plan: TrainPlan, channels: int, max_disparity: float, report: Report) -> tuple[list, list[float]]:
    """The training data of the plan -> (sources, their weights), each dataset's first pair read."""
    from dmn_export.training.data import SyntheticSource, dataset_source, unlabelled_source

    options, crop = plan.options, (plan.crop_height, plan.crop_width)
    # StereoSGBM, the distillation teacher, searches the model's whole range.
    distill_range = float(max_disparity) if options.distill else None
    sources, weights = [], []
    if options.synthetic:
        check_scene_disparity(max_disparity, plan.crop_width)
        sources.append(SyntheticSource(*crop, max_disparity, channels))
        weights.append(options.synthetic_weight)
    if options.format_name == "list" and options.self_supervised:
        sources.append(unlabelled_source(_listed_pairs(options.root, report), str(options.root), *crop, channels,
                                         distill_range=distill_range))
        weights.append(options.data_weight)
    elif options.format_name:
        source = dataset_source(options.format_name, options.root, *crop, channels,
                                supervised=not options.self_supervised, distill_range=distill_range,
                                render_pass=options.render_pass)
        _warn_dropped(str(options.root), source.problems, report)
        sources.append(source)
        weights.append(options.data_weight)
    if options.pairs:
        sources.append(unlabelled_source(_unlabelled_pairs(*options.pairs, report), " ".join(options.pairs), *crop,
                                         channels, distill_range=distill_range))
        weights.append(options.pairs_weight)
    return sources, weights


def _check_first_pairs(sources: list, channels: int, report: Report) -> None:
    """Read each dataset's first pair now, so that a wrong crop or channel count fails before any training."""
    from dmn_export.training.data import PairSource

    for source in sources:
        if isinstance(source, PairSource):
            source.report = lambda message: report(f"warning: {message}")
            if channels == 3 and source.check_first() == 1:
                raise TrainingError(f"{source.name}: the images are single-channel, but the model takes RGB "
                                    "(--in-channels 1, or an RGB init)")


def _steps(plan: TrainPlan, sources: list) -> int:
    """--steps, or --epochs passes over the datasets' pairs in batches."""
    from dmn_export.training.data import PairSource
    from dmn_export.training.plan import MAX_STEPS

    options = plan.options
    if options.steps is not None:
        return options.steps
    sized = sum(len(source.items) for source in sources if isinstance(source, PairSource))
    steps = options.epochs * sized / options.batch_size
    if steps > MAX_STEPS:
        raise TrainingError(f"--epochs {options.epochs:g} over {sized} pairs in batches of {options.batch_size} is "
                            f"{steps:.3g} steps, more than the {MAX_STEPS} a run can take")
    return max(1, math.ceil(steps))


def _config(plan: TrainPlan, sources: list, weights: list[float], steps: int, channels: int, max_disparity: float,
            init_path: Path | None):
    """What the run computes (stored in its state and in the model) -> TrainConfig; the device and precision
    resolved (refused where this machine lacks them)."""
    from dmn_runtime.io.digest import sha256_of
    from dmn_export.training.config import TrainConfig
    from dmn_export.training.loop import resolve_device, resolve_precision

    options = plan.options
    device = resolve_device(options.device)
    return TrainConfig(
        max_disparity=float(max_disparity), in_channels=channels, crop_height=plan.crop_height,
        crop_width=plan.crop_width, steps=steps, batch_size=options.batch_size, seed=options.seed,
        optimizer=options.optimizer, lr=options.lr, lr_decay=options.lr_decay, schedule=options.schedule,
        weight_decay=options.weight_decay, loss=options.loss, smoothness_weight=options.smoothness_weight,
        lr_consistency_weight=options.lr_consistency_weight, distill_weight=options.distill_weight,
        precision=resolve_precision(options.precision, device), device=device,
        sources=tuple(source.describe() for source in sources), source_weights=tuple(weights),
        init=str(options.init or ""), init_sha256=sha256_of(init_path) if init_path else "",
        checkpoint_every=options.checkpoint_every, val_every=options.val_every, log_every=options.log_every,
        threads=options.threads or 0)


def _validations(plan: TrainPlan, config) -> tuple:
    """The validation sets asked for: fixed procedural scenes and/or a benchmark (read now)."""
    from dmn_export.training.loop import dataset_validation, synthetic_validation

    options, validations = plan.options, []
    if options.val_synthetic:
        validations.append(synthetic_validation(config, options.val_synthetic))
    if options.val_format:
        validations.append(dataset_validation(config, options.val_format, options.val_root, options.val_max_images))
    return tuple(validations)


def _source_files(sources: list, validations: tuple) -> tuple[Input, ...]:
    """Every file the data and the validation sets read, as inputs no output may be."""
    return tuple(Input(option, path) for option, holders in (("data", sources), ("--val-root", validations))
                 for holder in holders for path in holder.files)


def _tensorboard_rows(folder: Path | None):
    """-> (on_row, close): each log row's numbers to TensorBoard in ``folder``; nothing without one."""
    if folder is None:
        return (lambda row: None), (lambda: None)
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(folder))

    def on_row(row: dict) -> None:
        prefix = f"{row['val_name']}/" if row.get("val_name") else ""
        for key, value in row.items():
            if key not in ("step", "source", "val_name") and value:
                writer.add_scalar(prefix + key, float(value), int(row["step"]))
    return on_row, writer.close


def run_training(plan: TrainPlan, *, report: Report) -> Trained:
    """Check the plan's files, build the model and the data, train, and write the model (``.pt``); ``report``
    takes the lines to show. TrainingInterrupted where a signal stopped the run (its state saved)."""
    from dmn_runtime.io.atomic import create_folder, remove_if_empty

    from dmn_export.checkpoint import save_checkpoint
    from dmn_export.training.data import DataMix
    from dmn_export.training.loop import Progress, train, trained_metadata

    options = plan.options
    check_files(plan)
    # Then the files the init and the datasets name, once read: no output may be one of them either.
    model, init_metadata, init_path, channels, max_disparity = _model(plan)
    sources, weights = _sources(plan, channels, max_disparity, report)
    steps = _steps(plan, sources)
    config = _config(plan, sources, weights, steps, channels, max_disparity, init_path)
    validations = _validations(plan, config)
    read = (*(() if init_path is None else (Input("--init", init_path),)), *_source_files(sources, validations))
    check_paths((*plan.inputs, *read), plan.outputs)
    _check_first_pairs(sources, channels, report)
    data = DataMix(sources, weights, options.batch_size, options.seed)
    report(f"dmn-train: {steps} steps of {options.batch_size} x {plan.crop_width}x{plan.crop_height}, "
           f"{config.device} {config.precision}, max disparity {max_disparity:g} px, {channels} channel(s), "
           f"{'init ' + str(options.init) if options.init else 'from scratch'}; data: {data.describe()}")
    created = create_folder(plan.state_dir)
    on_row, close = _tensorboard_rows(options.tensorboard)
    try:
        with hold_state(plan.state_path):  # one live run per state; a killed run's temporaries go
            result = train(model, config, data, state_path=plan.state_path, log_path=plan.log_path,
                           resume=options.resume, validations=validations, progress=Progress(steps), on_row=on_row)
    finally:
        close()  # the last events reach the file
        remove_if_empty(created)  # a run that failed before its first checkpoint leaves no empty folder
    metadata = trained_metadata(config, data, options.name or options.output.stem, init_metadata, result.steps)
    save_checkpoint(model, metadata, options.output)
    return Trained(options.output, plan.log_path, result.steps, result.seconds, result.samples_per_s)


def _listed_pairs(root: Path, report: Report) -> list:
    """A 'left right' list's pairs; what it left out reported."""
    from dmn_runtime.inputs.pairs import list_pairs

    listed, problems = list_pairs(root)
    _warn_dropped(str(root), problems, report)
    if not listed:
        raise TrainingError(f"{root}: no usable pairs")
    return listed


def _unlabelled_pairs(left: str, right: str, report: Report) -> list:
    """--pairs LEFT RIGHT: two videos, or two folders or glob patterns paired by file name."""
    from dmn_runtime.errors import InputError
    from dmn_runtime.inputs.pairs import argument_kind, image_pairs, video_pairs

    try:
        if argument_kind(left) == argument_kind(right) == "video":
            return list(video_pairs(Path(left), Path(right)))
        found, unmatched = image_pairs(left, right)
    except InputError as error:
        raise TrainingError(f"--pairs: {error}") from None
    if not found:
        raise TrainingError(f"--pairs {left} {right}: no pairs with matching file names")
    if unmatched:
        report(f"warning: --pairs: {len(unmatched)} file(s) on one side only, left out (first: {unmatched[0]})")
    return found


def _warn_dropped(origin: str, problems: list[str], report: Report) -> None:
    """Say what a reader left out: every problem up to five, then the count."""
    for problem in problems[:5]:
        report(f"warning: left out: {problem}")
    if len(problems) > 5:
        report(f"warning: {origin}: {len(problems) - 5} more left out")
