"""Typed errors of the runtime; the CLIs print each as one line and exit non-zero."""

# The exit codes every command shares: 0 done, 1 an error (one line), 2 a usage error (click's), 130 and 128 + n a
# signal; and NOT_BETTER_EXIT: a result deliberately not written because it did not beat what it started from
# (dmn-adapt's never-ships-worse rule), which dmn-eval --adapt-minutes tells from an error.
NOT_BETTER_EXIT = 3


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
