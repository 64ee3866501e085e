"""The one reader of text inputs (list files, calibration files): UTF-8, a byte-order mark skipped."""
from __future__ import annotations

from pathlib import Path

from dmn_runtime.errors import InputError
from dmn_runtime.validation.messages import one_line, os_reason
from dmn_runtime.validation.paths import check_readable_file


def read_text(path: Path | str, what: str) -> str:
    """A text input -> its text, a leading UTF-8 byte-order mark skipped.

    InputError naming the ``what`` (e.g. "list file") for a path that is no readable regular file (see
    ``check_readable_file``), for bytes that are not UTF-8 and for NUL bytes.
    """
    name = one_line(path)
    check_readable_file(path, what)
    try:
        text = Path(path).read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{name}: not a readable text {what} (not UTF-8)") from None
    except OSError as error:
        raise InputError(f"{name}: cannot be read ({os_reason(error).lower()})") from None
    if "\0" in text:
        raise InputError(f"{name}: not a readable text {what} (NUL bytes)")
    return text
