"""``dmn-train``: train DenseMapNet from scratch or adapt a model, on procedural scenes, a benchmark's
ground truth and/or unlabelled pairs; every option is checked (``plan.plan_training``) before the first step."""
from __future__ import annotations

import sys
from pathlib import Path

import click

from dmn_eval.datasets import FORMATS
from dmn_runtime.cli.common import (COMMAND_SETTINGS, FiniteFloat, MAX_DISPARITY, POSITIVE, reports_errors,
                                   whole_number)
from dmn_runtime.extras import require_modules
from dmn_runtime.validation.messages import one_line

from dmn_export.options import TEXT
from dmn_export.training.config import DEVICES, OPTIMIZERS, PRECISIONS, SCHEDULES, SUPERVISED_LOSS_NAMES
from dmn_export.training.plan import COUNTS, MAX_FACTOR, MAX_LR, MAX_STEPS, MIN_LR, TrainOptions

FACTOR = FiniteFloat(0, MAX_FACTOR)  # loss weights, decays, batch shares: what float32 holds
LEARNING_RATE = FiniteFloat(MIN_LR, MAX_LR)
CROP_HELP = "Training crop as WxH (width x height, as everywhere), e.g. 512x256."


@click.command(**COMMAND_SETTINGS)
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True, help="The trained model (.pt).")
@click.option("--synthetic", is_flag=True, help="Train on procedural scenes with exact disparity, made on the fly.")
@click.option("--synthetic-weight", type=FACTOR, default=1.0, show_default=True,
              help="Share of batches (relative).")
@click.option("--format", "format_name", type=click.Choice(FORMATS), default=None,
              help="A dataset in its on-disk layout (the readers of dmn-eval).")
@click.option("--root", type=click.Path(path_type=Path), default=None, help="The dataset's folder (or list file).")
@click.option("--pass", "render_pass", type=click.Choice(["clean", "final"]), default="clean", show_default=True,
              help="SceneFlow and Sintel rendering pass.")
@click.option("--data-weight", type=FACTOR, default=1.0, show_default=True,
              help="Share of batches from --format.")
@click.option("--self-supervised", is_flag=True,
              help="Use --format's pairs without their ground truth (a list may have 'left right' lines).")
@click.option("--pairs", nargs=2, default=None, metavar="LEFT RIGHT",
              help="Unlabelled pairs for self-supervised training: two folders, two glob patterns or two videos.")
@click.option("--pairs-weight", type=FACTOR, default=1.0, show_default=True,
              help="Share of batches from --pairs.")
@click.option("--distill", type=click.Choice(["sgbm"]), default=None,
              help="Self-supervised: also pull towards StereoSGBM's left-right-checked disparity.")
@click.option("--loss", type=click.Choice(SUPERVISED_LOSS_NAMES), default="bce", show_default=True,
              help="Supervised loss: the paper's binary cross-entropy on d / max, or smooth L1 in px.")
@click.option("--init", default=None, metavar="NAME|PATH", help="Start from a bundled model, a .pt or a Keras .h5.")
@click.option("--max-disparity", type=MAX_DISPARITY, default=None, help="px that the output 1.0 means. [the init's]")
@click.option("--in-channels", type=click.Choice([1, 3]), default=None,
              help="1 (gray) or 3 (RGB). [the init's, or 3]")
@click.option("--crop", default="512x256", show_default=True, metavar="WxH", help=CROP_HELP)
@click.option("--batch", "batch_size", type=whole_number(*COUNTS["batch_size"]), default=4, show_default=True)
@click.option("--steps", type=whole_number(1, MAX_STEPS), default=None, help="Optimiser steps.")
@click.option("--epochs", type=POSITIVE, default=None,
              help="Passes over the dataset (instead of --steps; not with --synthetic alone).")
@click.option("--optimizer", type=click.Choice(OPTIMIZERS), default="rmsprop", show_default=True)
@click.option("--lr", type=LEARNING_RATE, default=1e-3, show_default=True)
@click.option("--lr-decay", type=FACTOR, default=1e-6, show_default=True,
              help="With --schedule keras: lr / (1 + decay x step), the paper's recipe.")
@click.option("--schedule", type=click.Choice(SCHEDULES), default="keras", show_default=True)
@click.option("--weight-decay", type=FACTOR, default=0.0, show_default=True)
@click.option("--smoothness-weight", type=FACTOR, default=1e-3, show_default=True)
@click.option("--lr-consistency-weight", type=FACTOR, default=1.0, show_default=True)
@click.option("--distill-weight", type=FACTOR, default=1.0, show_default=True)
@click.option("--seed", type=whole_number(*COUNTS["seed"]), default=0, show_default=True)
@click.option("--device", type=click.Choice(DEVICES), default="auto", show_default=True)
@click.option("--precision", type=click.Choice(PRECISIONS), default="auto", show_default=True,
              help="auto: bf16 autocast where the CPU (AVX512-BF16/AMX) or GPU has it, else fp32.")
@click.option("--threads", type=whole_number(*COUNTS["threads"]), default=None, help="torch intra-op threads.")
@click.option("--checkpoint-every", type=whole_number(*COUNTS["checkpoint_every"]), default=500, show_default=True)
@click.option("--state-dir", type=click.Path(path_type=Path), default=None,
              help="Where the resumable state lives. [OUTPUT without .pt, + .train/]")
@click.option("--resume", is_flag=True, help="Continue the run whose state is in --state-dir.")
@click.option("--val-format", type=click.Choice(FORMATS), default=None)
@click.option("--val-root", type=click.Path(path_type=Path), default=None)
@click.option("--val-max-images", type=whole_number(*COUNTS["val_max_images"]), default=20, show_default=True)
@click.option("--val-synthetic", type=whole_number(*COUNTS["val_synthetic"]), default=None,
              help="Also validate on this many fixed procedural scenes (seeded apart from training).")
@click.option("--val-every", type=whole_number(*COUNTS["val_every"]), default=500, show_default=True)
@click.option("--log", "log_path", type=click.Path(path_type=Path), default=None,
              help="CSV log. [OUTPUT without .pt, + .log.csv]")
@click.option("--log-every", type=whole_number(*COUNTS["log_every"]), default=50, show_default=True)
@click.option("--tensorboard", type=click.Path(path_type=Path), default=None, help="Also log to TensorBoard here.")
@click.option("--name", type=TEXT, default=None, help="Model name in the metadata. [OUTPUT's stem]")
@click.option("--overwrite", is_flag=True, help="Replace an existing OUTPUT, log and state.")
@reports_errors
def train_command(**options) -> None:
    """Train or adapt DenseMapNet and write OUTPUT (.pt, with its metadata), ready for dmn-export.

    \b
    dmn-train --synthetic --max-disparity 128 --steps 20000 -o mine.pt              # from scratch
    dmn-train --format kitti2015 --root data_scene_flow/ --init kitti2015 --epochs 50 -o k.pt
    dmn-train --self-supervised --format list --root pairs.txt --init synthetic --steps 300 -o mine.pt
    dmn-train --pairs left/ right/ --distill sgbm --init synthetic --steps 300 -o mine.pt

    Ctrl-C (or SIGTERM, SIGHUP) saves the state; the same command with --resume continues it exactly.
    """
    from dmn_export.training.plan import plan_training

    plan = plan_training(TrainOptions(**options))
    require_modules("dmn-train", "export", "torch")
    from dmn_export.training.loop import TrainingInterrupted
    from dmn_export.training.run import run_training

    try:
        trained = run_training(plan, report=lambda line: click.echo(one_line(line), err=True))
    except TrainingInterrupted as interrupted:
        click.echo("\n" + one_line(interrupted), err=True)
        sys.exit(130)
    click.echo(one_line(f"{trained.output}: {trained.steps} steps in {trained.seconds:.0f} s "
                        f"({trained.samples_per_s:.2f} samples/s); log {trained.log_path}; dmn-export "
                        f"{trained.output} {trained.output.with_suffix('.onnx')} makes its ONNX"), err=True)
