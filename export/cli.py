"""``dmn-export`` and ``dmn-convert``: thin commands over dmn_export; errors are one line and exit 1."""
from __future__ import annotations

from pathlib import Path

import click

from dmn_runtime.commands import POSITIVE, reports_errors, require_modules

max_disparity_option = click.option(
    "--max-disparity", type=POSITIVE, default=None,
    help="Disparity in px that the network's output 1.0 means; required for unpublished .h5 files.")
trained_on_option = click.option("--trained-on", default=None, help="Training set, for unpublished .h5 files.")


def _check_output(path: Path, suffix: str, what: str) -> None:
    """Before any work: ``path`` ends in ``suffix`` and its folder takes a new file."""
    from dmn_runtime.errors import OutputError
    from dmn_runtime.fileio import check_writable_file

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
    from .checkpoint import load_weights
    from .onnx_export import export_onnx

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
    from .checkpoint import is_keras_file, metadata_for_keras, save_checkpoint
    from .errors import CheckpointError
    from .keras_import import load_keras_checkpoint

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
