"""Choices: an option that takes one of a few names (click's ``Choice``), held to the same rule through the API."""
from __future__ import annotations

from dmn_runtime.errors import InputError
from dmn_runtime.validation.messages import one_line


def check_choice(value: object, what: str, choices: tuple[str, ...]) -> str:
    """``value`` -> it, where it is one of ``choices``; InputError naming ``what`` and the choices otherwise."""
    if value not in choices:
        raise InputError(f"{what} {one_line(str(value))}: one of {', '.join(choices)}")
    return value
