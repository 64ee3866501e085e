"""Rebuild the bundled models from the five published checkpoints.

    python -m dmn_export.bundle ../shared/weights

writes ``export/models/<name>.pt`` and ``dmn_runtime/models/<name>.onnx`` with the MIT notice beside them,
exports every other ``.pt`` there (the models this project trained, e.g. ``synthetic.pt``) to ONNX too, and
quantizes the models of the registry's cards with an int8 artifact to ``dmn_runtime/models/<name>.int8.onnx``, as
``dmn-quantize <name> dmn_runtime/models/<name>.int8.onnx --select`` does.
"""
from __future__ import annotations

import dataclasses
import shutil
import sys
from pathlib import Path

import click

from dmn_runtime.cli.common import OneLineUsageCommand, reports_errors
from dmn_runtime.contract import bf16_stages_json
from dmn_runtime.registry import BUNDLED_INT8, CARDS

from dmn_export.checkpoint import load_checkpoint, metadata_for_keras, save_checkpoint
from dmn_export.keras_import import load_keras_checkpoint
from dmn_export.onnx_export import VerificationReport, export_onnx
from dmn_export.quantization.quantize import (CALIBRATION_COUNT, CALIBRATION_HEIGHT, CALIBRATION_WIDTH, held_out_scenes,
                       quantize_selected, read_fp32_model, scene_disparity, synthetic_calibration)

PT_DIR = Path(__file__).resolve().parent / "models"
ONNX_DIR = Path(__file__).resolve().parent.parent / "dmn_runtime" / "models"


@click.command(cls=OneLineUsageCommand)
@click.argument("weights_dir", type=click.Path(exists=True, file_okay=False, path_type=Path))
@reports_errors
def main(weights_dir: Path) -> None:
    """Convert every published checkpoint in WEIGHTS_DIR to .pt, then export each .pt to .onnx."""
    PT_DIR.mkdir(exist_ok=True)
    ONNX_DIR.mkdir(exist_ok=True)
    published = [card for card in CARDS.values() if card.keras_file is not None]
    for card in published:
        source = weights_dir / card.keras_file
        model = load_keras_checkpoint(source)
        pt_path = PT_DIR / f"{card.name}.pt"
        save_checkpoint(model, metadata_for_keras(source, model.in_channels), pt_path)
        report = export_bundled(pt_path)
        click.echo(f"{card.name}: {pt_path.name}, {card.name}.onnx (max error {report.max_error_px:.2g} px)")
    published_names = {card.name for card in published}
    for pt_path in sorted(PT_DIR.glob("*.pt")):
        if pt_path.stem not in published_names:
            report = export_bundled(pt_path)
            click.echo(f"{pt_path.stem}: {pt_path.stem}.onnx from {pt_path.name} "
                       f"(max error {report.max_error_px:.2g} px)")
    for name in BUNDLED_INT8:
        chosen = write_int8(name)
        click.echo(f"{name}: {name}.int8.onnx, int8 {', '.join(chosen)}")
    for directory in (PT_DIR, ONNX_DIR):
        shutil.copyfile(weights_dir / "LICENSE", directory / "LICENSE")


def export_bundled(pt_path: Path) -> VerificationReport:
    """export/models/<name>.pt -> dmn_runtime/models/<name>.onnx, as a user would export it, plus the bf16 stages
    its registry card holds (where bf16 keeps the accuracy budget) in its metadata."""
    model, metadata = load_checkpoint(pt_path)
    stages = CARDS[pt_path.stem].bf16_stages if pt_path.stem in CARDS else None
    if stages is not None:
        metadata = dataclasses.replace(metadata, bf16_stages=bf16_stages_json(stages))
    return export_onnx(model, metadata, ONNX_DIR / f"{pt_path.stem}.onnx")  # which checks the stages' tensors


def write_int8(name: str) -> tuple[str, ...]:
    """models/<name>.onnx -> models/<name>.int8.onnx with dmn-quantize's defaults and --select -> the int8 nodes."""
    source = ONNX_DIR / f"{name}.onnx"
    _, metadata = read_fp32_model(source)
    scene_max = scene_disparity(metadata.max_disparity, CALIBRATION_WIDTH)
    calibration = synthetic_calibration(metadata.in_channels, CALIBRATION_COUNT, CALIBRATION_WIDTH,
                                        CALIBRATION_HEIGHT, scene_max)
    held_out = held_out_scenes(metadata.in_channels, CALIBRATION_WIDTH, CALIBRATION_HEIGHT, scene_max, seed=0)
    chosen, _ = quantize_selected(source, ONNX_DIR / f"{name}.int8.onnx", calibration, held_out)
    return chosen


if __name__ == "__main__":
    sys.exit(main())
