"""Paths: one plan of a run's inputs and outputs, checked before any work, so that nothing a command is given can
be lost: no output is an input, or lies where the run reads its inputs (inside an input folder read whole, a file
in a folder whose own files are read: ``Input.whole``), so that no output is read back as an input; no two outputs are one path or lie one inside the other; an
output folder holds no input; every output has its kind's suffix and a folder that takes new files.

Paths are compared as files, not as text: each is named by its file's (st_dev, st_ino), or, where it is not there
yet, by its deepest existing folder's and the names below it (``check_paths``), so every name of one file is one:
symbolic links, '..', a hard link, a bind mount, another case on a case-insensitive file system.

A path's name must be UTF-8 text (``check_name``): OpenCV, ONNX Runtime and torch take file names as UTF-8, and an
undecodable one (``$'\xff.png'``) crashed OpenCV; such a name is refused where it enters, in one line.
"""
from __future__ import annotations

import os
import stat
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

from dmn_runtime.errors import InputError, OutputError
from dmn_runtime.validation.messages import one_line, os_reason


@dataclass(frozen=True)
class Input:
    """A path the run reads: a file, or a folder whose files it reads. ``option`` names it in messages. A folder
    ``whole`` is read with everything below it (a dataset's root); one not ``whole`` only by its own files (a
    folder of images, the folder of a pattern 'L/*.png' or of a numbered capture 'C/%02d.png'): an output folder
    inside it is never read back, a file written into it could be."""
    option: str
    path: Path
    whole: bool = True


@dataclass(frozen=True)
class Output:
    """A path the run writes: a file (with one of ``suffixes``, when given) or, with ``folder``, a folder of files."""
    option: str
    path: Path
    folder: bool = False
    suffixes: tuple[str, ...] = ()


_NOT_REGULAR = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
                (stat.S_ISCHR, "a device"), (stat.S_ISBLK, "a device"))


def check_name(path: Path | str, error: type[InputError | OutputError] = InputError, option: str = "") -> None:
    """``error`` naming ``path`` (and the ``option`` that gave it) unless its name is UTF-8 text: a file name of
    bytes that do not decode (Python holds them as surrogate escapes) cannot be given to the libraries that open
    files by name."""
    try:
        os.fspath(path).encode("utf-8")
    except UnicodeEncodeError:
        raise error(f"{one_line(path)}{f' ({option})' if option else ''}: the name is not valid UTF-8 (OpenCV and "
                    "ONNX Runtime take names as UTF-8); rename it") from None


def check_readable_file(path: Path | str, what: str = "file", *, devices: bool = False, option: str = "") -> None:
    """InputError unless ``path`` is a regular file this process may read (with ``devices``, or a character device,
    such as a camera), checked before it is opened (opening a FIFO would wait for a writer): names a missing
    ``what``, a folder, FIFO, socket or device, a file it may not read, a name that is not UTF-8 (``check_name``,
    with the ``option`` that gave it)."""
    name = one_line(path)
    check_name(path, option=option)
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
    output, lacks its suffix, exists as a FIFO, socket or device, or cannot be written; InputError or OutputError
    for a name that is not UTF-8 (``check_name``). Paths are compared as files: by the location of each (its real
    path's) and of each folder above it, ``(st_dev, st_ino)`` of one that exists, of one not there yet its deepest
    existing folder's followed by the names below it."""
    inputs = [entry for entry in inputs if entry.path is not None]
    known: dict[Path, tuple] = {}  # the location of each folder met so far (stated once)
    chains: dict[int, tuple[tuple, ...]] = {}  # an entry's location, then each folder's above it
    for entry in (*inputs, *outputs):
        check_name(entry.path, OutputError if isinstance(entry, Output) else InputError, entry.option)
        whole, chain, above = Path(os.path.realpath(os.fspath(entry.path))), [], None
        for prefix in reversed([whole, *whole.parents]):
            if prefix not in known:
                try:
                    status = os.stat(prefix)
                    known[prefix] = (status.st_dev, status.st_ino)
                except OSError:  # not there (or out of reach): named from the folder above
                    known[prefix] = (*above, prefix.name)
            above = known[prefix]
            chain.append(above)
        chains[id(entry)] = tuple(reversed(chain))
    for output in outputs:
        check_suffix(output)
        where = chains[id(output)]
        for entry in inputs:
            source = chains[id(entry)]
            if where[0] == source[0]:
                raise OutputError(f"{_name(output)}: is the input {_name(entry)}; it would be overwritten")
            if source[0] in where[1:] and (entry.whole or (where[1] == source[0] and not output.folder)):
                raise OutputError(f"{_name(output)}: lies inside the input folder {_name(entry)}")
            if output.folder and where[0] in source[1:]:
                raise OutputError(f"{_name(output)}: the output folder holds the input {_name(entry)}")
    for index, output in enumerate(outputs):  # no two outputs one path, nor one inside the other's folder
        for other in outputs[index + 1:]:
            if chains[id(output)][0] == chains[id(other)][0]:
                raise OutputError(f"{one_line(output.path)}: given to both {output.option} and {other.option}")
            for outer, inner in ((output, other), (other, output)):
                if chains[id(outer)][0] in chains[id(inner)][1:]:
                    raise OutputError(f"{_name(inner)}: lies inside the {outer.option} output folder "
                                      f"{one_line(outer.path)}")
    for output in outputs:
        check_writable(output)


def cannot_write(path: Path, error: OSError) -> OutputError:
    """The one line for a file that cannot be written: its name and the system's reason."""
    return OutputError(f"{path}: cannot write ({os_reason(error)})")


def check_writable(output: Output) -> None:
    """OutputError unless ``output`` can be written: never over a FIFO, socket or device (writing renames a
    temporary over its path, which would replace the node, /dev/null, with a regular file); a file where its
    folder takes a new file; a folder that is there, or can be created, and takes new files."""
    path = Path(output.path)
    try:
        mode = os.stat(path).st_mode
    except OSError:
        mode = None  # missing (to be created) or out of reach: the checks below name it
    # _NOT_REGULAR[1:]: all but the folder (a folder in a file's place, or a file in a folder's, is named below)
    kind = None if mode is None else next((kind for test, kind in _NOT_REGULAR[1:] if test(mode)), None)
    if kind is not None:
        raise OutputError(f"{_name(output)}: is {kind}, not {'a folder' if output.folder else 'a regular file'}; "
                          "it is not replaced")
    if not output.folder:
        if path.is_dir():
            raise OutputError(f"{path}: is a folder, expected a file name")
        try:
            with tempfile.TemporaryFile(dir=path.parent, prefix=f".{path.stem}."):
                pass
        except OSError as error:
            raise cannot_write(path, error) from None
        return
    if path.exists() and not path.is_dir():
        raise OutputError(f"{path}: exists and is not a folder")
    existing = path
    while not existing.exists():
        existing = existing.parent
    try:
        with tempfile.TemporaryFile(dir=existing, prefix=".dmn."):
            pass
    except OSError as error:
        raise OutputError(f"{path}: cannot create files there ({error.strerror or error})") from None
