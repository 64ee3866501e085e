"""``dmn-train``: train DenseMapNet from scratch or adapt a model, on procedural scenes, a benchmark's
ground truth and/or unlabelled pairs. The command is click (built from ``TrainOptions``, each option declared
once) -> ``plan.plan_training`` (every value checked once, before the first step) -> ``run.run_training``."""
from __future__ import annotations

import sys

import click

from dmn_runtime.cli.common import COMMAND_SETTINGS, options_of, reports_errors
from dmn_runtime.extras import require_modules
from dmn_runtime.validation.messages import one_line

from dmn_export.training.plan import TrainOptions


@click.command(**COMMAND_SETTINGS)
@options_of(TrainOptions)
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
        sys.exit(interrupted.exit_status)
    click.echo(one_line(f"{trained.output}: {trained.steps} steps in {trained.seconds:.0f} s "
                        f"({trained.samples_per_s:.2f} samples/s); log {trained.log_path}; dmn-export "
                        f"{trained.output} {trained.output.with_suffix('.onnx')} makes its ONNX"), err=True)
