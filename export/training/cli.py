"""``dmn-train``: train DenseMapNet from scratch or adapt a model, on procedural scenes, a benchmark's
ground truth and/or unlabelled pairs; every option is checked before the first step."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import click

from dmn_eval.datasets import FORMATS
from dmn_runtime.cli.common import POSITIVE, FiniteFloat, reports_errors, require_modules

from dmn_export.training.config import DEVICES, OPTIMIZERS, PRECISIONS, SCHEDULES, SUPERVISED_LOSS_NAMES

CROP_HELP = "Training crop as HxW (rows x columns), e.g. 256x512."
# Peak training memory per crop pixel and batch item on a CPU: ~1.4 KB measured (192x384, batch 4, bf16);
# self-supervised steps run the network twice.
TRAIN_BYTES_PER_PIXEL = 1500
NON_NEGATIVE = FiniteFloat(0)


def parse_crop(text: str) -> tuple[int, int]:
    """'HxW' -> (H, W), each at least 32."""
    from dmn_export.errors import TrainingError

    parts = text.lower().split("x")
    if len(parts) != 2 or not all(part.isdigit() for part in parts):
        raise TrainingError(f"--crop {text!r}: expected HxW, e.g. 256x512")
    height, width = int(parts[0]), int(parts[1])
    if height < 32 or width < 32:
        raise TrainingError(f"--crop {text}: each side must be at least 32 px")
    return height, width


def check_output(path: Path, option: str, suffix: str, overwrite: bool) -> None:
    """An output path that can be written, without silently replacing an existing file."""
    from dmn_runtime.io.atomic import check_writable_file

    from dmn_export.errors import TrainingError

    if path.suffix.lower() != suffix:
        raise TrainingError(f"{option} {path}: expected a {suffix} file")
    if path.is_file() and not overwrite:
        raise TrainingError(f"{option} {path}: exists (give --overwrite to replace it)")
    check_writable_file(path)


def check_training_memory(height: int, width: int, batch_size: int, twice: bool) -> None:
    """Refuse a crop x batch whose training step would not fit in the memory available now."""
    from dmn_runtime.validation.memory import available_memory

    from dmn_export.errors import TrainingError

    needed = TRAIN_BYTES_PER_PIXEL * height * width * batch_size * (2 if twice else 1)
    available = available_memory()
    if available is not None and needed > available:
        raise TrainingError(f"--crop {height}x{width} with --batch {batch_size} needs about {needed / 2 ** 30:.1f} GiB "
                            f"to train, {available / 2 ** 30:.1f} GiB is available: use a smaller --crop or --batch")


def resolve_init(text: str) -> Path:
    """A bundled model name (export/models/NAME.pt) or a path to a .pt or Keras .h5 file."""
    from dmn_export.bundle import PT_DIR
    from dmn_export.errors import TrainingError

    path = Path(text)
    if path.is_file():
        return path
    bundled = PT_DIR / f"{text}.pt"
    if bundled.is_file() and path.parent == Path("."):
        return bundled
    names = ", ".join(sorted(item.stem for item in PT_DIR.glob("*.pt")))
    raise TrainingError(f"--init {text}: no such file, and not a bundled model ({names})")


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True, help="The trained model (.pt).")
@click.option("--synthetic", is_flag=True, help="Train on procedural scenes with exact disparity, made on the fly.")
@click.option("--synthetic-weight", type=NON_NEGATIVE, default=1.0, show_default=True,
              help="Share of batches (relative).")
@click.option("--format", "format_name", type=click.Choice(FORMATS), default=None,
              help="A dataset in its on-disk layout (the readers of dmn-eval).")
@click.option("--root", type=click.Path(path_type=Path), default=None, help="The dataset's folder (or list file).")
@click.option("--pass", "render_pass", type=click.Choice(["clean", "final"]), default="clean", show_default=True,
              help="SceneFlow and Sintel rendering pass.")
@click.option("--data-weight", type=NON_NEGATIVE, default=1.0, show_default=True,
              help="Share of batches from --format.")
@click.option("--self-supervised", is_flag=True,
              help="Use --format's pairs without their ground truth (a list may have 'left right' lines).")
@click.option("--pairs", nargs=2, default=None, metavar="LEFT RIGHT",
              help="Unlabelled pairs for self-supervised training: two folders, two glob patterns or two videos.")
@click.option("--pairs-weight", type=NON_NEGATIVE, default=1.0, show_default=True,
              help="Share of batches from --pairs.")
@click.option("--distill", type=click.Choice(["sgbm"]), default=None,
              help="Self-supervised: also pull towards StereoSGBM's left-right-checked disparity.")
@click.option("--loss", type=click.Choice(SUPERVISED_LOSS_NAMES), default="bce", show_default=True,
              help="Supervised loss: the paper's binary cross-entropy on d / max, or smooth L1 in px.")
@click.option("--init", default=None, metavar="NAME|PATH", help="Start from a bundled model, a .pt or a Keras .h5.")
@click.option("--max-disparity", type=POSITIVE, default=None, help="px that the output 1.0 means. [the init's]")
@click.option("--in-channels", type=click.IntRange(1, 3), default=None, help="1 (gray) or 3 (RGB). [the init's, or 3]")
@click.option("--crop", default="256x512", show_default=True, help=CROP_HELP)
@click.option("--batch", "batch_size", type=click.IntRange(min=1), default=4, show_default=True)
@click.option("--steps", type=click.IntRange(min=1), default=None, help="Optimiser steps.")
@click.option("--epochs", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Passes over the dataset (instead of --steps; not with --synthetic alone).")
@click.option("--optimizer", type=click.Choice(OPTIMIZERS), default="rmsprop", show_default=True)
@click.option("--lr", type=POSITIVE, default=1e-3, show_default=True)
@click.option("--lr-decay", type=NON_NEGATIVE, default=1e-6, show_default=True,
              help="With --schedule keras: lr / (1 + decay x step), the paper's recipe.")
@click.option("--schedule", type=click.Choice(SCHEDULES), default="keras", show_default=True)
@click.option("--weight-decay", type=NON_NEGATIVE, default=0.0, show_default=True)
@click.option("--smoothness-weight", type=NON_NEGATIVE, default=1e-3, show_default=True)
@click.option("--lr-consistency-weight", type=NON_NEGATIVE, default=1.0, show_default=True)
@click.option("--distill-weight", type=NON_NEGATIVE, default=1.0, show_default=True)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True)
@click.option("--device", type=click.Choice(DEVICES), default="auto", show_default=True)
@click.option("--precision", type=click.Choice(PRECISIONS), default="auto", show_default=True,
              help="auto: bf16 autocast where the CPU (AVX512-BF16/AMX) or GPU has it, else fp32.")
@click.option("--threads", type=click.IntRange(min=1, max=512), default=None, help="torch intra-op threads.")
@click.option("--checkpoint-every", type=click.IntRange(min=1), default=500, show_default=True)
@click.option("--state-dir", type=click.Path(path_type=Path), default=None,
              help="Where the resumable state lives. [OUTPUT without .pt, + .train/]")
@click.option("--resume", is_flag=True, help="Continue the run whose state is in --state-dir.")
@click.option("--val-format", type=click.Choice(FORMATS), default=None)
@click.option("--val-root", type=click.Path(path_type=Path), default=None)
@click.option("--val-max-images", type=click.IntRange(min=1), default=20, show_default=True)
@click.option("--val-synthetic", type=click.IntRange(min=1), default=None,
              help="Also validate on this many fixed procedural scenes (seeded apart from training).")
@click.option("--val-every", type=click.IntRange(min=1), default=500, show_default=True)
@click.option("--log", "log_path", type=click.Path(path_type=Path), default=None,
              help="CSV log. [OUTPUT without .pt, + .log.csv]")
@click.option("--log-every", type=click.IntRange(min=1), default=50, show_default=True)
@click.option("--tensorboard", type=click.Path(path_type=Path), default=None, help="Also log to TensorBoard here.")
@click.option("--name", default=None, help="Model name in the metadata. [OUTPUT's stem]")
@click.option("--overwrite", is_flag=True, help="Replace an existing OUTPUT, log and state.")
@reports_errors
def train_command(output, synthetic, synthetic_weight, format_name, root, render_pass, data_weight, self_supervised,
                  pairs, pairs_weight, distill, loss, init, max_disparity, in_channels, crop, batch_size, steps,
                  epochs, optimizer, lr, lr_decay, schedule, weight_decay, smoothness_weight, lr_consistency_weight,
                  distill_weight, seed, device, precision, threads, checkpoint_every, state_dir, resume, val_format,
                  val_root, val_max_images, val_synthetic, val_every, log_path, log_every, tensorboard, name,
                  overwrite) -> None:
    """Train or adapt DenseMapNet and write OUTPUT (.pt, with its metadata), ready for dmn-export.

    \b
    dmn-train --synthetic --max-disparity 128 --steps 20000 -o mine.pt              # from scratch
    dmn-train --format kitti2015 --root data_scene_flow/ --init kitti2015 --epochs 50 -o k.pt
    dmn-train --self-supervised --format list --root pairs.txt --init synthetic --steps 300 -o mine.pt
    dmn-train --pairs left/ right/ --distill sgbm --init synthetic --steps 300 -o mine.pt

    Ctrl-C (or SIGTERM) saves the state; the same command with --resume continues it exactly.
    """
    from dmn_export.errors import TrainingError

    require_modules("dmn-train", "export", "torch")
    # Options first (click has checked each number): nothing is read, built or written before they all hold.
    crop_height, crop_width = parse_crop(crop)
    if in_channels == 2:
        raise TrainingError("--in-channels must be 1 or 3")
    if (format_name is None) != (root is None):
        raise TrainingError("--format and --root go together")
    if (val_format is None) != (val_root is None):
        raise TrainingError("--val-format and --val-root go together")
    if self_supervised and format_name is None:
        raise TrainingError("--self-supervised uses the pairs of --format/--root; give them (or use --pairs)")
    if distill and not (self_supervised or pairs):
        raise TrainingError("--distill is for self-supervised data (--self-supervised or --pairs)")
    if not (synthetic or format_name or pairs):
        raise TrainingError("no training data: give --synthetic, --format/--root or --pairs")
    if (steps is None) == (epochs is None):
        raise TrainingError("give exactly one of --steps and --epochs")
    check_training_memory(crop_height, crop_width, batch_size, twice=bool(self_supervised or pairs))
    check_output(output, "-o", ".pt", overwrite)
    stem = output.with_suffix("")
    log_path = log_path or stem.with_name(stem.name + ".log.csv")
    state_dir = state_dir or stem.with_name(stem.name + ".train")
    state_path = state_dir / "state.pt"
    check_output(log_path, "--log", ".csv", overwrite or resume)
    if state_path.exists() and not (resume or overwrite):
        raise TrainingError(f"{state_path}: a run's state is already there (give --resume to continue it, "
                            "or --overwrite to start again)")
    if resume and not state_path.is_file():
        raise TrainingError(f"--resume: no saved state at {state_path}")
    if state_dir.exists() and not state_dir.is_dir():
        raise TrainingError(f"--state-dir {state_dir}: is a file")
    if tensorboard is not None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise TrainingError("--tensorboard needs the tensorboard package (pip install tensorboard)") from None

    from dmn_runtime.io.atomic import create_folder, remove_if_empty

    from dmn_export.checkpoint import load_weights, sha256_of
    from dmn_export.model import DenseMapNet
    from dmn_export.training.loop import (Progress, TrainingInterrupted, dataset_validation, resolve_device, resolve_precision,
                        synthetic_validation, train, trained_metadata)
    from dmn_export.training.config import TrainConfig
    from dmn_export.training.data import DataMix, PairSource, SyntheticSource, dataset_source, unlabelled_source

    device = resolve_device(device)
    precision = resolve_precision(precision, device)
    init_metadata, init_path = None, None
    if init is not None:
        init_path = resolve_init(init)
        model, init_metadata = load_weights(init_path)
        if in_channels is not None and in_channels != init_metadata["in_channels"]:
            raise TrainingError(f"--in-channels {in_channels}, but --init {init} has "
                                f"{init_metadata['in_channels']} input channel(s)")
        in_channels = init_metadata["in_channels"]
        max_disparity = max_disparity or float(init_metadata["max_disparity"])
    else:
        if max_disparity is None:
            raise TrainingError("--max-disparity is needed when training from scratch (no --init)")
        in_channels = in_channels or 3
        model = DenseMapNet(in_channels)

    # StereoSGBM, the distillation teacher, searches the model's whole range.
    distill_range = float(max_disparity) if distill else None
    sources, weights = [], []
    if synthetic:
        sources.append(SyntheticSource(crop_height, crop_width, max_disparity, in_channels))
        weights.append(synthetic_weight)
    if format_name == "list" and self_supervised:
        from dmn_runtime.inputs.pairs import list_pairs

        listed, problems = list_pairs(root)
        _warn_dropped(str(root), problems)
        if not listed:
            raise TrainingError(f"{root}: no usable pairs")
        sources.append(unlabelled_source(listed, str(root), crop_height, crop_width, in_channels, distill_range))
        weights.append(data_weight)
    elif format_name:
        source = dataset_source(format_name, root, crop_height, crop_width, in_channels,
                                supervised=not self_supervised, distill_range=distill_range, render_pass=render_pass)
        _warn_dropped(str(root), source.problems)
        sources.append(source)
        weights.append(data_weight)
    if pairs:
        sources.append(unlabelled_source(_unlabelled_pairs(*pairs), " ".join(pairs), crop_height, crop_width,
                                         in_channels, distill_range))
        weights.append(pairs_weight)
    for source in sources:
        if isinstance(source, PairSource):
            source.report = lambda message: click.echo(f"\nwarning: {message}", err=True)
            first_channels = source.check_first()
            if in_channels == 3 and first_channels == 1:
                raise TrainingError(f"{source.name}: the images are single-channel, but the model takes RGB "
                                    "(--in-channels 1, or an RGB init)")
    if epochs is not None:
        sized = sum(len(source.items) for source in sources if isinstance(source, PairSource))
        if not sized:
            raise TrainingError("--epochs needs a dataset (procedural scenes have no epoch); use --steps")
        steps = max(1, math.ceil(epochs * sized / batch_size))
    data = DataMix(sources, weights, batch_size, seed)
    config = TrainConfig(
        max_disparity=float(max_disparity), in_channels=in_channels, crop_height=crop_height, crop_width=crop_width,
        steps=steps, batch_size=batch_size, seed=seed, optimizer=optimizer, lr=lr, lr_decay=lr_decay,
        schedule=schedule, weight_decay=weight_decay, loss=loss, smoothness_weight=smoothness_weight,
        lr_consistency_weight=lr_consistency_weight, distill_weight=distill_weight, precision=precision,
        device=device, sources=tuple(source.describe() for source in sources), source_weights=tuple(weights),
        init=str(init or ""), init_sha256=sha256_of(init_path) if init_path else "",
        checkpoint_every=checkpoint_every, val_every=val_every, log_every=log_every, threads=threads or 0)
    validations = []
    if val_synthetic:
        validations.append(synthetic_validation(config, val_synthetic))
    if val_format:
        validations.append(dataset_validation(config, val_format, val_root, val_max_images))
    created = create_folder(state_dir)
    writer = SummaryWriter(str(tensorboard)) if tensorboard is not None else None

    def on_row(row: dict) -> None:
        if writer is not None:
            prefix = f"{row['val_name']}/" if row.get("val_name") else ""
            for key, value in row.items():
                if key not in ("step", "source", "val_name") and value:
                    writer.add_scalar(prefix + key, float(value), int(row["step"]))
    click.echo(f"dmn-train: {steps} steps of {batch_size} x {crop_height}x{crop_width}, {device} {precision}, "
               f"max disparity {max_disparity:g} px, {in_channels} channel(s), "
               f"{'init ' + str(init) if init else 'from scratch'}; data: {data.describe()}", err=True)
    try:
        result = train(model, config, data, state_path, log_path, resume=resume, validations=tuple(validations),
                       progress=Progress(steps), on_row=on_row)
    except TrainingInterrupted as interrupted:
        click.echo(f"\n{interrupted}", err=True)
        sys.exit(130)
    finally:
        if writer is not None:
            writer.close()  # the last events reach the file
        # A run that failed before its first checkpoint leaves no empty state folder behind.
        remove_if_empty(created)
    from dmn_export.checkpoint import save_checkpoint

    metadata = trained_metadata(config, data, name or output.stem, init_metadata, result.steps)
    save_checkpoint(model, metadata, output)
    click.echo(f"{output}: {result.steps} steps in {result.seconds:.0f} s ({result.samples_per_s:.2f} samples/s); "
               f"log {log_path}; dmn-export {output} {output.with_suffix('.onnx')} makes its ONNX", err=True)


def _unlabelled_pairs(left: str, right: str):
    from dmn_runtime.errors import InputError
    from dmn_runtime.inputs.pairs import image_pairs, is_video, video_pairs

    from dmn_export.errors import TrainingError

    try:
        if is_video(left) and is_video(right):
            return list(video_pairs(Path(left), Path(right)))
        found, unmatched = image_pairs(left, right)
    except InputError as error:
        raise TrainingError(f"--pairs: {error}") from None
    if not found:
        raise TrainingError(f"--pairs {left} {right}: no pairs with matching file names")
    if unmatched:
        click.echo(f"warning: --pairs: {len(unmatched)} file(s) on one side only, left out "
                   f"(first: {unmatched[0]})", err=True)
    return found


def _warn_dropped(origin: str, problems: list[str]) -> None:
    """Say what a reader left out: every problem up to five, then the count."""
    for problem in problems[:5]:
        click.echo(f"warning: left out: {problem}", err=True)
    if len(problems) > 5:
        click.echo(f"warning: {origin}: {len(problems) - 5} more left out", err=True)
