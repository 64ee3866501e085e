"""Paths: one plan of a run's inputs and outputs, checked before any work, so that nothing a command is given can
be lost: no output is, or lies inside, an input; no two outputs are one path or lie one inside the other; an
output folder holds no input; every output has its kind's suffix and a folder that takes new files.

Paths are compared as real paths (symbolic links followed, '..' resolved), so two spellings of one file are one.
"""
from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

from dmn_runtime.errors import InputError, OutputError
from dmn_runtime.io.atomic import check_writable_file, check_writable_folder
from dmn_runtime.validation.messages import one_line, os_reason


@dataclass(frozen=True)
class Input:
    """A path the run reads: a file, or a folder whose files it reads. ``option`` names it in messages."""
    option: str
    path: Path


@dataclass(frozen=True)
class Output:
    """A path the run writes: a file (with one of ``suffixes``, when given) or, with ``folder``, a folder of files."""
    option: str
    path: Path
    folder: bool = False
    suffixes: tuple[str, ...] = ()


_NOT_REGULAR = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
                (stat.S_ISCHR, "a device"), (stat.S_ISBLK, "a device"))


def check_readable_file(path: Path | str, what: str = "file", *, devices: bool = False) -> None:
    """InputError unless ``path`` is a regular file this process may read (with ``devices``, or a character device,
    such as a camera), checked before it is opened (opening a FIFO would wait for a writer): names a missing
    ``what``, a folder, FIFO, socket or device, a file it may not read."""
    name = one_line(path)
    try:
        mode = os.stat(path).st_mode
    except (FileNotFoundError, NotADirectoryError):
        raise InputError(f"{name}: no such {what}") from None
    except OSError as error:
        raise InputError(f"{name}: cannot be read ({os_reason(error).lower()})") from None
    kind = None if devices and stat.S_ISCHR(mode) else next((kind for test, kind in _NOT_REGULAR if test(mode)), None)
    if kind is not None:
        raise InputError(f"{name}: is {kind}, not a regular file")
    if not os.access(path, os.R_OK):
        raise InputError(f"{name}: cannot be read (permission denied)")


def real(path: Path | str) -> Path:
    """The path with links followed and '..' resolved (it need not exist)."""
    return Path(os.path.realpath(os.fspath(path)))


def _inside(path: Path, folder: Path) -> bool:
    return path != folder and path.is_relative_to(folder)


def _name(entry: Input | Output) -> str:
    return f"{one_line(entry.path)} ({entry.option})"


def check_suffix(output: Output) -> None:
    """OutputError unless a file output ends in one of its suffixes (case-insensitive)."""
    if output.folder or not output.suffixes:
        return
    if Path(output.path).suffix.lower() not in output.suffixes:
        raise OutputError(f"{one_line(output.path)}: {output.option} output must end in {', '.join(output.suffixes)}")


def check_paths(inputs: Iterable[Input], outputs: Sequence[Output]) -> None:
    """Before any work: OutputError for the first output that would overwrite or clash with an input or another
    output, lacks its suffix, exists as a FIFO, socket or device, or cannot be written."""
    inputs = [entry for entry in inputs if entry.path is not None]
    reals = {id(entry): real(entry.path) for entry in (*inputs, *outputs)}
    for output in outputs:
        check_suffix(output)
        where = reals[id(output)]
        for entry in inputs:
            source = reals[id(entry)]
            if where == source:
                raise OutputError(f"{_name(output)}: is the input {_name(entry)}; it would be overwritten")
            if _inside(where, source):
                raise OutputError(f"{_name(output)}: lies inside the input folder {_name(entry)}")
            if output.folder and _inside(source, where):
                raise OutputError(f"{_name(output)}: the output folder holds the input {_name(entry)}")
    for index, output in enumerate(outputs):
        for other in outputs[index + 1:]:
            first, second = reals[id(output)], reals[id(other)]
            if first == second:
                raise OutputError(f"{one_line(output.path)}: given to both {output.option} and {other.option}")
            for outer, inner in ((output, other), (other, output)):
                if _inside(reals[id(inner)], reals[id(outer)]):
                    raise OutputError(f"{_name(inner)}: lies inside the {outer.option} output folder "
                                      f"{one_line(outer.path)}")
    for output in outputs:
        _check_replaceable(output)
        (check_writable_folder if output.folder else check_writable_file)(Path(output.path))


def _check_replaceable(output: Output) -> None:
    """OutputError where ``output`` exists as a FIFO, socket or device: writing a file renames a temporary over its
    path, which would replace the node (/dev/null) with a regular file. A folder in a file's place, or a file in a
    folder's, is left to the writable checks."""
    try:
        mode = os.stat(output.path).st_mode
    except OSError:
        return  # missing (to be created) or out of reach: the writable checks name it
    kind = next((kind for test, kind in _NOT_REGULAR if test is not stat.S_ISDIR and test(mode)), None)
    if kind is not None:
        expected = "a folder" if output.folder else "a regular file"
        raise OutputError(f"{_name(output)}: is {kind}, not {expected}; it is not replaced")
