"""``dmn-export``, ``dmn-convert`` and ``dmn-quantize``: thin commands over dmn_export, each built from its options
record (each option declared once) -> its plan (every value checked once, every output against the inputs, before
any work) -> the library; errors are one line and exit 1."""
from __future__ import annotations

import click

from dmn_runtime.cli.common import COMMAND_SETTINGS, options_of, reports_errors
from dmn_runtime.extras import require_modules
from dmn_runtime.validation.messages import one_line

from dmn_export.plan import ConvertOptions, ExportOptions
from dmn_export.quantization.plan import QuantizeOptions


@click.command(**COMMAND_SETTINGS)
@options_of(ExportOptions)
@reports_errors
def export_command(**options) -> None:
    """Export WEIGHTS (.pt or original Keras .h5) to OUTPUT (.onnx), verified against PyTorch."""
    from dmn_export.plan import plan_export

    plan = plan_export(ExportOptions(**options))
    require_modules("dmn-export", "export", "torch", "onnx", "onnxscript", "h5py")
    from dmn_export.checkpoint import load_weights
    from dmn_export.onnx_export import export_onnx

    options, static = plan.options, plan.static
    model, metadata = load_weights(options.weights, max_disparity=options.max_disparity,
                                   trained_on=options.trained_on)
    report = export_onnx(model, metadata, options.output, fast=not options.plain, static=static)
    shape = "" if static is None else f"static {static[2]}x{static[1]}{'' if static[0] == 1 else f' x {static[0]}'}, "
    click.echo(one_line(f"{options.output}: {metadata.name}, {shape}{metadata.in_channels} channel(s), max "
                        f"disparity {metadata.max_disparity:g} px; matches PyTorch on {report.sizes} "
                        f"size{'' if report.sizes == 1 else 's'} (max error {report.max_error_px:.2g} px)"))


@click.command(**COMMAND_SETTINGS)
@options_of(ConvertOptions)
@reports_errors
def convert_command(**options) -> None:
    """Convert an original Keras WEIGHTS .h5 to the project's OUTPUT .pt checkpoint."""
    from dmn_export.plan import plan_convert

    options = plan_convert(ConvertOptions(**options))
    require_modules("dmn-convert", "export", "torch", "h5py")
    from dmn_export.checkpoint import metadata_for_keras, save_checkpoint
    from dmn_export.keras_import import load_keras_checkpoint

    model = load_keras_checkpoint(options.weights)
    metadata = metadata_for_keras(options.weights, model.in_channels, name=options.name,
                                  max_disparity=options.max_disparity, trained_on=options.trained_on)
    save_checkpoint(model, metadata, options.output)
    click.echo(one_line(f"{options.output}: {metadata.name} ({metadata.trained_on}), "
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
