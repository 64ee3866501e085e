"""List files: the one reader of 'left right [truth]' lines, for dmn-infer's --list, dmn-eval's and dmn-train's
--format list and dmn-quantize's calibration list.

The rules, for every command alike: the file is UTF-8 text (a byte-order mark is skipped; ``io.text.read_text``
reads it, as it reads calibration files); a line is fields separated by whitespace; '#' starts a comment at the
start of a line or after whitespace (inside a file name it is part of the name); blank and comment lines are
skipped; paths are relative to the list file's folder; a third field is a ground-truth file of a known suffix
(``TRUTH_SUFFIXES``); a pair is listed once (a left image on two lines is refused); a line with the wrong fields,
or naming a missing file or one that is no regular file (a folder, FIFO or device), is a problem named
``file:line``, and the other lines are still read.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

from dmn_runtime.errors import InputError
from dmn_runtime.io.text import read_text
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.paths import check_readable_file, real

_COMMENT = re.compile(r"(?:^|\s)#.*")
TRUTH_SUFFIXES = (".pfm", ".png", ".npy")  # a ground-truth file a list line may name third


@dataclass(frozen=True)
class ListedPair:
    """One line of a list file: its left and right images and, where the line gives it, its ground truth."""
    where: str  # "pairs.txt:3", how messages name the line
    left: Path
    right: Path
    truth: Path | None = None


def _expected(truth_suffixes: tuple[str, ...] | None) -> str:
    if truth_suffixes is None:
        return f"'left right [truth({'|'.join(TRUTH_SUFFIXES)})]'"
    return f"'left right truth({'|'.join(truth_suffixes)})'"


def _fields(line: str, truth_suffixes: tuple[str, ...] | None) -> list[str] | None:
    """A line's fields, [] for a blank or comment line; None where they are not a pair (with its truth if asked)."""
    fields = _COMMENT.sub("", line).split()
    if not fields:
        return fields
    if truth_suffixes is None:
        return fields if len(fields) == 2 or len(fields) == 3 and _is_truth(fields[2], TRUTH_SUFFIXES) else None
    return fields if len(fields) == 3 and _is_truth(fields[2], truth_suffixes) else None


def _is_truth(field: str, suffixes: tuple[str, ...]) -> bool:
    return Path(field).suffix.lower() in suffixes


def _unreadable(files: list[Path]) -> str | None:
    """Why a line's files cannot be read: 'missing ...' for those that do not exist, else the first that is no
    readable regular file; None where all can be read."""
    missing = [one_line(file) for file in files if not os.path.exists(file)]  # False for a name too long, no OSError
    if missing:
        return f"missing {', '.join(missing)}"
    for file in files:
        try:
            check_readable_file(file)
        except InputError as error:
            return str(error)
    return None


def read_list(path: Path | str, *, truth_suffixes: tuple[str, ...] | None = None) -> tuple[list[ListedPair], list[str]]:
    """A list file -> (its pairs, problems: 'file:line: ...' for each line skipped).

    Without ``truth_suffixes`` a line is 'left right' or 'left right truth', the truth a file of
    ``TRUTH_SUFFIXES`` kept in ``truth`` (not checked to exist); with them it is 'left right truth', the truth file
    ending in one of those suffixes and checked to be a readable regular file. InputError for a file that is no text list, that names no pair, or that lists a left image twice.
    """
    path = Path(path)
    pairs, problems, first_line = [], [], {}
    for number, line in enumerate(read_text(path, "list file").split("\n"), 1):
        where = f"{one_line(path)}:{number}"
        fields = _fields(line.rstrip("\r"), truth_suffixes)
        if fields is None:
            problems.append(f"{where}: expected {_expected(truth_suffixes)}, got '{one_line(line.strip())}'")
            continue
        if not fields:
            continue
        files = [path.parent / field for field in fields]
        left = real(files[0])
        if left in first_line:
            raise InputError(f"{where}: the left image {one_line(files[0])} is already on line {first_line[left]} "
                             "(a pair is listed once)")
        first_line[left] = number
        needed = files if truth_suffixes is not None else files[:2]
        problem = _unreadable(needed)
        if problem is not None:
            problems.append(f"{where}: {problem}")
        else:
            pairs.append(ListedPair(where, files[0], files[1], files[2] if len(files) == 3 else None))
    if not pairs and not problems:
        raise InputError(f"{one_line(path)}: the list names no pairs")
    return pairs, problems
