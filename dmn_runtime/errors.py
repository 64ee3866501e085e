"""Typed errors of the runtime; the CLIs print each as one line and exit non-zero."""


class DmnError(Exception):
    """Base of every error dmn_runtime reports to the user."""


class InputError(DmnError):
    """An input image, video or calibration file that cannot be used."""


class ModelError(DmnError):
    """A model file that is missing, corrupt, or not a DenseMapNet export."""


class ProviderError(DmnError):
    """An execution provider that was asked for but does not run here."""


class OutputError(DmnError):
    """An output that cannot be written."""


class DmnWarning(DmnError, UserWarning):
    """Base of dmn_runtime's warnings (each command shows one as a 'warning:' line). Where a warnings filter makes
    warnings errors (``PYTHONWARNINGS=error``, ``python -W error``), it is raised, and is then a DmnError like any
    other: one line and a non-zero exit, or the failure of the one pair it is about."""
