"""``dmn-export`` and ``dmn-convert``: thin commands over dmn_export; errors are one line and exit 1."""
from __future__ import annotations

from pathlib import Path

import click

from dmn_runtime.cli.common import POSITIVE, reports_errors, require_modules

from dmn_export.quantization.quantize import CALIBRATION_COUNT, CALIBRATION_HEIGHT, CALIBRATION_WIDTH, METHODS

max_disparity_option = click.option(
    "--max-disparity", type=POSITIVE, default=None,
    help="Disparity in px that the network's output 1.0 means; required for unpublished .h5 files.")
trained_on_option = click.option("--trained-on", default=None, help="Training set, for unpublished .h5 files.")


def _check_output(path: Path, suffix: str, what: str) -> None:
    """Before any work: ``path`` ends in ``suffix`` and its folder takes a new file."""
    from dmn_runtime.errors import OutputError
    from dmn_runtime.io.atomic import check_writable_file

    if path.suffix.lower() != suffix:
        raise OutputError(f"{path}: {what} output must end in {suffix}")
    check_writable_file(path)


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("weights", type=click.Path(path_type=Path))
@click.argument("output", type=click.Path(dir_okay=False, path_type=Path))
@max_disparity_option
@trained_on_option
@click.option("--plain", is_flag=True, help="Export the layer-for-layer graph instead of the fast rewrite.")
@reports_errors
def export_command(weights: Path, output: Path, max_disparity: float | None, trained_on: str | None,
                   plain: bool) -> None:
    """Export WEIGHTS (.pt or original Keras .h5) to OUTPUT (.onnx), verified against PyTorch."""
    require_modules("dmn-export", "export", "torch", "onnx", "onnxscript", "h5py")
    from dmn_export.checkpoint import load_weights
    from dmn_export.onnx_export import export_onnx

    _check_output(output, ".onnx", "ONNX")
    model, metadata = load_weights(weights, max_disparity=max_disparity, trained_on=trained_on)
    report = export_onnx(model, metadata, output, fast=not plain)
    click.echo(f"{output}: {metadata['name']}, {metadata['in_channels']} channel(s), max disparity "
               f"{metadata['max_disparity']:g} px; matches PyTorch on {report.sizes} sizes "
               f"(max error {report.max_error_px:.2g} px)")


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("weights", type=click.Path(path_type=Path))
@click.argument("output", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--name", default=None, help="Model name stored in the metadata.")
@max_disparity_option
@trained_on_option
@reports_errors
def convert_command(weights: Path, output: Path, name: str | None, max_disparity: float | None,
                    trained_on: str | None) -> None:
    """Convert an original Keras WEIGHTS .h5 to the project's OUTPUT .pt checkpoint."""
    require_modules("dmn-convert", "export", "torch", "h5py")
    from dmn_export.checkpoint import is_keras_file, metadata_for_keras, save_checkpoint
    from dmn_export.errors import CheckpointError
    from dmn_export.keras_import import load_keras_checkpoint

    if not is_keras_file(weights):
        raise CheckpointError(f"{weights}: expected a Keras .h5 file")
    if not weights.is_file():
        raise CheckpointError(f"{weights}: no such file")
    _check_output(output, ".pt", "checkpoint")
    model = load_keras_checkpoint(weights)
    metadata = metadata_for_keras(weights, model.in_channels, name=name, max_disparity=max_disparity,
                                  trained_on=trained_on)
    save_checkpoint(model, metadata, output)
    click.echo(f"{output}: {metadata['name']} ({metadata['trained_on']}), sha256 {metadata['source_sha256'][:12]}")


def _parse_size(text: str) -> tuple[int, int]:
    """'WxH' -> (width, height)."""
    from dmn_export.quantization.quantize import QuantizationError

    parts = text.lower().split("x")
    if len(parts) != 2 or not all(part.isdigit() for part in parts):
        raise QuantizationError(f"--calibration-size {text!r}: expected WxH, e.g. 448x256")
    return int(parts[0]), int(parts[1])


def _calibration_pairs(list_file: Path | None, left: str | None, right: str | None):
    """The user's pairs (a list file, or two folders/patterns) -> (pairs, origin); None for synthetic scenes."""
    from dmn_runtime.registry import BUNDLED
    from dmn_runtime.registry import bundled_file
    from dmn_runtime.inputs.pairs import image_pairs, list_pairs

    from dmn_export.quantization.quantize import QuantizationError

    if list_file is not None and (left or right):
        raise QuantizationError("--calibration-list or --calibration-left/--calibration-right, not both")
    if (left is None) != (right is None):
        raise QuantizationError("--calibration-left and --calibration-right go together")
    if list_file is None and left is None:
        return None
    pairs, problems = list_pairs(list_file) if list_file is not None else image_pairs(left, right)
    if problems:
        raise QuantizationError(f"{len(problems)} calibration pair(s) cannot be used, first: {problems[0]}")
    if not pairs:
        raise QuantizationError(f"{list_file or left}: no calibration pairs")
    # The bundled sample is one of the accuracy budget's evaluation pairs: calibrating on it would hide errors.
    samples = bundled_file(BUNDLED[0]).parent.parent / "samples"
    for pair in pairs:
        if any(path.resolve().parent == samples.resolve() for path in pair.paths):
            raise QuantizationError(f"{pair.label}: the bundled sample is an evaluation pair, not calibration data")
    return pairs, str(list_file or f"{left}, {right}")


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("model", metavar="MODEL")
@click.argument("output", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--method", default="minmax", show_default=True, type=click.Choice(METHODS),
              help="Calibration method.")
@click.option("--fp32-node", "fp32_nodes", multiple=True, metavar="NODE",
              help="Conv node kept fp32, repeatable; replaces the default list (see docs/PERFORMANCE.md).")
@click.option("--int8-node", "int8_nodes", multiple=True, metavar="NODE",
              help="Quantize only these Conv nodes, repeatable (instead of --fp32-node).")
@click.option("--select", is_flag=True,
              help="Choose the int8 nodes: the costliest first, each kept where held-out procedural scenes stay "
                   "within half the accuracy budget.")
@click.option("--calibration-count", type=click.IntRange(1, 10_000), default=CALIBRATION_COUNT, show_default=True,
              help="Procedural scenes to calibrate on.")
@click.option("--calibration-size", default=f"{CALIBRATION_WIDTH}x{CALIBRATION_HEIGHT}", show_default=True,
              metavar="WxH",
              help="Calibration input size (user pairs are resized to it).")
@click.option("--calibration-max-disparity", type=POSITIVE, default=None,
              help="Largest disparity of the procedural scenes in px. [min(model max, width / 4)]")
@click.option("--seed", type=click.IntRange(0, 2 ** 32 - 1), default=0, show_default=True,
              help="Seed of the procedural scenes.")
@click.option("--calibration-list", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Calibrate on your own unlabelled pairs instead: a file of 'left right' lines.")
@click.option("--calibration-left", default=None, metavar="DIR|GLOB", help="... or left images, paired by name.")
@click.option("--calibration-right", default=None, metavar="DIR|GLOB", help="... with these right images.")
@click.option("--sensitivity", is_flag=True,
              help="First print each Conv node's error when it alone is quantized (held-out procedural scenes).")
@reports_errors
def quantize_command(model: str, output: Path, method: str, fp32_nodes: tuple[str, ...], int8_nodes: tuple[str, ...],
                     select: bool, calibration_count: int,
                     calibration_size: str, calibration_max_disparity: float | None, seed: int,
                     calibration_list: Path | None, calibration_left: str | None, calibration_right: str | None,
                     sensitivity: bool) -> None:
    """Quantize MODEL (a bundled name or an fp32 .onnx) to int8 OUTPUT (.onnx) for --precision int8."""
    require_modules("dmn-quantize", "export", "onnx")
    from dmn_runtime.model import resolve_model

    from dmn_export.quantization.quantize import (DEFAULT_FP32_NODES, QuantizationError, check_options, conv_nodes, held_out_scenes,
                           node_sensitivity, pairs_calibration, quantize_model, quantize_selected, read_fp32_model,
                           scene_disparity, synthetic_calibration)

    _check_output(output, ".onnx", "ONNX")
    if int8_nodes and (fp32_nodes or select):
        raise QuantizationError("--int8-node names the nodes to quantize: not with --fp32-node or --select")
    width, height = _parse_size(calibration_size)
    source = resolve_model(model)
    proto, metadata = read_fp32_model(source)
    if int8_nodes:
        check_options(proto, method, tuple(name for name in int8_nodes if name not in conv_nodes(proto)))
        fp32_nodes = tuple(name for name in conv_nodes(proto) if name not in int8_nodes)
    fp32_nodes = fp32_nodes or DEFAULT_FP32_NODES
    check_options(proto, method, fp32_nodes)
    user_pairs = _calibration_pairs(calibration_list, calibration_left, calibration_right)
    count_source = click.get_current_context().get_parameter_source("calibration_count")
    if user_pairs is not None and count_source is not click.core.ParameterSource.DEFAULT:
        raise QuantizationError("--calibration-count sets the procedural scenes: your pairs are all used")
    scene_max = calibration_max_disparity or scene_disparity(metadata.max_disparity, width)
    if user_pairs is None:
        calibration = synthetic_calibration(metadata.in_channels, calibration_count, width, height, scene_max, seed)
    else:
        calibration = pairs_calibration(*user_pairs, metadata.in_channels, width, height)
    held_out = (held_out_scenes(metadata.in_channels, width, height, scene_max, seed) if sensitivity or select
                else None)
    if sensitivity:
        for node, mean, off in node_sensitivity(source, calibration, held_out, method):
            click.echo(f"{node}: mean {mean:.3f} px, {off * 100:.2f} % > 1 px (only this node int8)")
    if select:
        chosen, report = quantize_selected(source, output, calibration, held_out, method, fp32_nodes)
        click.echo(f"selected int8: {', '.join(chosen)}")
    else:
        report = quantize_model(source, output, calibration, method, fp32_nodes)
    click.echo(f"{output}: {metadata.name} int8, {len(report.quantized_nodes)} Conv nodes quantized, "
               f"{len(report.fp32_nodes)} kept fp32; calibrated on {calibration.provenance['source']} "
               f"({calibration.provenance['count']} at {calibration_size}, {method}); mean |d - d_fp32| "
               f"{report.mean_error_px:.3f} px on them")
