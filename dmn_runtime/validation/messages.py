"""Messages: every line a command prints about a file or a model is one line, whatever the name or the metadata
holds (newlines, escape sequences and other control characters are shown escaped, never sent to the terminal; a
file name's byte that is no UTF-8, which Python holds as a surrogate escape, is shown as \\xff)."""
from __future__ import annotations

import contextlib
import re
from typing import Iterator

from dmn_runtime.errors import InputError

_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029\ud800-\udfff]")
# A terminal's escape sequence (a colour: CSI ... m; a title: OSC ... BEL) that a library puts in its messages.
_ESCAPE = re.compile(r"\x1b(?:\[[0-?]*[ -/]*[@-~]|\][^\x07\x1b]*(?:\x07|\x1b\\)|[@-Z\\-_])")
_SENTENCE_END = re.compile(r"(?<=[.!?])\s+")
# A line that only says where a library raised (OpenVINO's 'Exception from src/.../core.cpp:117:', Ray's task
# 'ray::Runner.run() (pid=7, ip=10.0.0.1)', a traceback's header and frames), and the place that leads a line of
# OpenCV's ('OpenCV(4.12) /src/resize.cpp:4208: error: ').
_WHERE_LINE = re.compile(r"^(Exception from \S+:\d+:|ray::\S+ \(pid=\d+.*\)|Traceback \(most recent call last\):"
                         r"|File \".*)$")
_WHERE_PREFIX = re.compile(r"^.*?\S+:\d+: error: ")
# The most characters of one text a message quotes whole (a path is at most 4096 bytes, most far less).
MAX_QUOTED = 4096


def one_line(text: object) -> str:
    """Any text -> the same with each control character escaped (a newline as \\n, ESC as \\x1b) and each lone
    surrogate too (the undecodable byte 0xff of a file name as \\xff); a text of more than ``MAX_QUOTED``
    characters (a list line or a file name of megabytes) shown by its start and its end, with the count of those
    left out between them: the one bound of what a message quotes."""
    text = str(text)
    if len(text) <= MAX_QUOTED:
        return _CONTROL.sub(_escape, text)
    head, tail = text[:MAX_QUOTED * 3 // 4], text[-(MAX_QUOTED // 4):]
    left_out = len(text) - len(head) - len(tail)
    return f"{_CONTROL.sub(_escape, head)}...({left_out} characters left out)...{_CONTROL.sub(_escape, tail)}"


def _escape(match: re.Match) -> str:
    code = ord(match.group(0))
    if 0xdc80 <= code <= 0xdcff:  # os.fsdecode's escape of a byte that is no UTF-8
        return f"\\x{code - 0xdc00:02x}"
    return match.group(0).encode("unicode_escape").decode("ascii")


def library_reason(error: BaseException, limit: int = 300) -> str:
    """A library's exception -> its reason as one line of ours, never cut mid-way: the whole sentences of its first
    line that says more than where it was raised (``_WHERE_LINE``, ``_WHERE_PREFIX``) that fit in ``limit``
    characters (a list it introduces, 'Next steps:', left out; a first sentence past ``limit`` ends in '...' at a
    word), terminal escape sequences removed, then its explicit cause's reason in brackets; its type's name where
    it has no text."""
    lines = [line.strip() for line in _ESCAPE.sub("", str(error)).split("\n")]
    text = _WHERE_PREFIX.sub("", next((line for line in lines if line and not _WHERE_LINE.match(line)), ""))
    sentences = [s for s in _SENTENCE_END.split(text.strip()) if s and not s.endswith(":")]
    reason = sentences[0] if sentences else type(error).__name__
    if len(reason) > limit:
        reason = reason[:limit].rsplit(" ", 1)[0] + " ..."
    for sentence in sentences[1:]:
        if len(reason) + 1 + len(sentence) > limit:
            break
        reason += " " + sentence
    if error.__cause__ is not None and len(reason) < limit:
        reason += f" ({library_reason(error.__cause__, max(limit - len(reason), 40))})"
    return one_line(reason)


def os_reason(error: OSError) -> str:
    """An OSError -> the reason it gives, on one line: its strerror, else its text, else its type's name (an OSError
    raised without arguments has neither)."""
    return one_line(error.strerror or str(error) or type(error).__name__)


def check_text(value: object, what: str) -> str:
    """A text value -> itself; InputError naming ``what`` unless it is a string holding more than white space."""
    if not isinstance(value, str) or not value.strip():
        raise InputError(f"{what} must be a non-empty text, got {value!r}")
    return value


_AUDIENCE = {"commands": False}  # process-wide, so that a command's threads (its pipeline's) speak as it does


@contextlib.contextmanager
def to_commands() -> Iterator[None]:
    """Within: ``option`` names options as a command's flags ('--scale 0.38'), for a command line's user (every
    command's ``reports_errors``); outside, as the Python API's arguments ('scale=0.38')."""
    before = _AUDIENCE["commands"]
    _AUDIENCE["commands"] = True
    try:
        yield
    finally:
        _AUDIENCE["commands"] = before


def speaks_to_commands() -> bool:
    """Whether ``option`` names options as a command's flags now (within ``to_commands``)."""
    return _AUDIENCE["commands"]


def option(name: str, *value: object) -> str:
    """An option (its API argument's name, 'max_disparity') and, where given, a value of it, in a message's advice:
    '--max-disparity 192' to a command line's user (``to_commands``; None is its 'auto'), 'max_disparity=192' to
    the API's caller (a text value quoted as Python writes it: precision='int8'); a float is written with :g."""
    if not value:
        return "--" + name.replace("_", "-") if _AUDIENCE["commands"] else name
    given = value[0]
    if _AUDIENCE["commands"]:
        shown = "auto" if given is None else f"{given:g}" if isinstance(given, float) else str(given)
        return f"--{name.replace('_', '-')} {shown}"
    return f"{name}={given:g}" if isinstance(given, float) else f"{name}={given!r}"
