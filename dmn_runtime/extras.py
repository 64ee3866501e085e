"""The optional extras (export, openvino, ray, plot): the one way to say that one is missing, and the one check
that it is there, before any work, without importing it."""
from __future__ import annotations

import importlib.util
import sys

from dmn_runtime.errors import InputError

PACKAGE = "densemapnet-runtime"


def install_hint(extra: str) -> str:
    """The command that installs ``extra``: "pip install 'densemapnet-runtime[openvino]'"."""
    return f"pip install '{PACKAGE}[{extra}]'"


def missing_extra(purpose: str, module: str, extra: str) -> InputError:
    """The error for ``purpose`` (an option, a command) that needs ``module``, from ``extra``, which is missing."""
    return InputError(f"{purpose} needs {module}, from the {extra} extra ({install_hint(extra)})")


def installed(module: str) -> bool:
    """Whether ``module`` is imported, or can be imported here (it is not imported; a module set to None in
    sys.modules is not there)."""
    if module in sys.modules:
        return sys.modules[module] is not None
    return importlib.util.find_spec(module) is not None


def require_modules(purpose: str, extra: str, *modules: str) -> None:
    """Before any work: ``missing_extra`` for the first of ``modules`` that is not installed."""
    for module in modules:
        if not installed(module):
            raise missing_extra(purpose, module, extra)
