"""``dmn-export``, ``dmn-convert`` and ``dmn-quantize``: thin commands over dmn_export; every output is checked
against the inputs before any work (``dmn_runtime.validation.paths``); errors are one line and exit 1."""
from __future__ import annotations

from pathlib import Path

import click

from dmn_runtime.extras import require_modules
from dmn_runtime.cli.common import COMMAND_SETTINGS, MAX_DISPARITY, options_of, reports_errors, whole_number
from dmn_runtime.contract import MAX_STATIC_BATCH
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.paths import Input, Output, check_paths

from dmn_export.options import TEXT
from dmn_export.quantization.plan import QuantizeOptions

max_disparity_option = click.option(
    "--max-disparity", type=MAX_DISPARITY, default=None,
    help="Disparity in px that the network's output 1.0 means; required for unpublished .h5 files.")
trained_on_option = click.option("--trained-on", type=TEXT, default=None,
                                 help="Training set, for unpublished .h5 files.")


@click.command(**COMMAND_SETTINGS)
@click.argument("weights", type=click.Path(path_type=Path))
@click.argument("output", type=click.Path(dir_okay=False, path_type=Path))
@max_disparity_option
@trained_on_option
@click.option("--plain", is_flag=True, help="Export the layer-for-layer graph instead of the fast rewrite.")
@click.option("--static", "static_size", metavar="WxH", default=None,
              help="Fix the input size (and the batch): no shape arithmetic left in the graph, for runtimes that "
                   "need static shapes (OpenCV 4 DNN, TensorRT engines); the runtime refuses other sizes.")
@click.option("--batch", type=whole_number(1, MAX_STATIC_BATCH), default=None,
              help="With --static: the batch the graph is fixed at. [default: 1]")
@reports_errors
def export_command(weights: Path, output: Path, max_disparity: float | None, trained_on: str | None,
                   plain: bool, static_size: str | None, batch: int | None) -> None:
    """Export WEIGHTS (.pt or original Keras .h5) to OUTPUT (.onnx), verified against PyTorch."""
    from dmn_export.plan import plan_static

    static = plan_static(static_size, batch)
    require_modules("dmn-export", "export", "torch", "onnx", "onnxscript", "h5py")
    from dmn_export.checkpoint import load_weights
    from dmn_export.onnx_export import export_onnx

    check_paths([Input("WEIGHTS", weights)], [Output("ONNX", output, suffixes=(".onnx",))])
    model, metadata = load_weights(weights, max_disparity=max_disparity, trained_on=trained_on)
    report = export_onnx(model, metadata, output, fast=not plain, static=static)
    shape = "" if static is None else f"static {static[2]}x{static[1]}{'' if static[0] == 1 else f' x {static[0]}'}, "
    click.echo(one_line(f"{output}: {metadata.name}, {shape}{metadata.in_channels} channel(s), max disparity "
                        f"{metadata.max_disparity:g} px; matches PyTorch on {report.sizes} "
                        f"size{'' if report.sizes == 1 else 's'} (max error {report.max_error_px:.2g} px)"))


@click.command(**COMMAND_SETTINGS)
@click.argument("weights", type=click.Path(path_type=Path))
@click.argument("output", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--name", type=TEXT, default=None, help="Model name stored in the metadata.")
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
    if not weights.exists():
        raise CheckpointError(f"{weights}: no such file")
    check_paths([Input("WEIGHTS", weights)], [Output("checkpoint", output, suffixes=(".pt",))])
    model = load_keras_checkpoint(weights)
    metadata = metadata_for_keras(weights, model.in_channels, name=name, max_disparity=max_disparity,
                                  trained_on=trained_on)
    save_checkpoint(model, metadata, output)
    click.echo(one_line(f"{output}: {metadata.name} ({metadata.trained_on}), "
                        f"sha256 {metadata.source_sha256[:12]}"))


@click.command(**COMMAND_SETTINGS)
@options_of(QuantizeOptions)
@reports_errors
def quantize_command(**options) -> None:
    """Quantize MODEL (a bundled name or an fp32 .onnx) to int8 OUTPUT (.onnx) for --precision int8."""
    from dmn_export.quantization.plan import plan_quantize

    plan = plan_quantize(QuantizeOptions(**options))
    require_modules("dmn-quantize", "export", "onnx")
    from dmn_export.quantization.run import run_quantize

    done = run_quantize(plan, report=lambda line: click.echo(one_line(line)))
    report, provenance = done.report, done.calibration.provenance
    click.echo(one_line(f"{done.output}: {done.name} int8, {len(report.quantized_nodes)} Conv nodes quantized, "
                        f"{len(report.fp32_nodes)} kept fp32; calibrated on {provenance['source']} "
                        f"({provenance['count']} at {plan.width}x{plan.height}, {plan.options.method}); "
                        f"mean |d - d_fp32| {report.mean_error_px:.3f} px on them"))
