"""Typed errors of the export side; the CLIs turn each into one line and a non-zero exit."""

from dmn_runtime.errors import DmnError


class ExportError(DmnError):
    """Base of every error dmn_export reports to the user."""


class CheckpointError(ExportError):
    """A weights file that is not a usable DenseMapNet checkpoint."""


class VerificationError(ExportError):
    """An exported model that disagrees with PyTorch or fails the ONNX checker."""


class TrainingError(ExportError):
    """Training options, data or state that cannot be used."""
