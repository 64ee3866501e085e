"""Messages: every line a command prints about a file or a model is one line, whatever the name or the metadata
holds (newlines, escape sequences and other control characters are shown escaped, never sent to the terminal)."""
from __future__ import annotations

import re

from dmn_runtime.errors import InputError

_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]")


def one_line(text: object) -> str:
    """Any text -> the same with each control character escaped (a newline as \\n, ESC as \\x1b)."""
    def escape(match: re.Match) -> str:
        return match.group(0).encode("unicode_escape").decode("ascii")
    return _CONTROL.sub(escape, str(text))


def os_reason(error: OSError) -> str:
    """An OSError -> the reason it gives, on one line: its strerror, else its text, else its type's name (an OSError
    raised without arguments has neither)."""
    return one_line(error.strerror or str(error) or type(error).__name__)


def check_text(value: object, what: str) -> str:
    """A text value -> itself; InputError naming ``what`` unless it is a string holding more than white space."""
    if not isinstance(value, str) or not value.strip():
        raise InputError(f"{what} must be a non-empty text, got {value!r}")
    return value
