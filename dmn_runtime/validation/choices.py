"""Choices: an option that takes one of a few names (click's ``Choice``), or a flag (True or False), held to the
same rule through the API; and the one rule for an option given many values: none of them twice."""
from __future__ import annotations

from typing import Hashable, Iterable, TypeVar

from dmn_runtime.errors import InputError
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.numbers import numpy_scalar

T = TypeVar("T", bound=Hashable)


def check_choice(value: object, what: str, choices: tuple[str, ...]) -> str:
    """``value`` -> it, where it is one of ``choices``; InputError naming ``what`` and the choices otherwise."""
    if value not in choices:
        raise InputError(f"{what} {one_line(str(value))}: one of {', '.join(choices)}")
    return value


def check_flag(value: object, what: str) -> bool:
    """``value`` -> bool, where it is True or False (numpy's bool_ too); InputError naming ``what`` otherwise: a
    truthy text ("no") or number would be taken as the flag asked for."""
    if not (isinstance(value, bool) or numpy_scalar(value, "bool_")):
        raise InputError(f"{what} must be True or False, got {one_line(repr(value))}")
    return bool(value)


def first_repeated(values: Iterable[T]) -> T | None:
    """The first of ``values`` that an earlier one equals, or None where each is there once."""
    seen: set = set()
    for value in values:
        if value in seen:
            return value
        seen.add(value)
    return None


def check_given_once(values: Iterable[object], what: str) -> None:
    """InputError '``what`` VALUE is given twice' for the first value of a many-valued option given twice."""
    repeated = first_repeated(values)
    if repeated is not None:
        raise InputError(f"{what} {one_line(str(repeated))} is given twice")
