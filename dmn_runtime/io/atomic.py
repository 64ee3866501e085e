"""Atomic file output: a reader never sees a half-written file, and a failure leaves none behind."""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterator

from dmn_runtime.errors import OutputError


@contextlib.contextmanager
def atomic_output(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same suffix); rename it over ``path`` only on success."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    try:
        descriptor, temporary = tempfile.mkstemp(dir=directory, prefix=f".{path.stem}.", suffix=path.suffix)
    except OSError as error:
        raise OutputError(f"{path}: cannot write ({error.strerror})") from None
    os.close(descriptor)
    try:
        yield Path(temporary)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)  # mkstemp creates 0600; give the file normal permissions
        os.replace(temporary, path)
    except OSError as error:
        raise OutputError(f"{path}: cannot write ({error.strerror or error})") from None
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)


def check_writable_file(path: Path) -> None:
    """Raise OutputError unless a file can be created at ``path`` (its folder exists and takes a new file)."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a folder, expected a file name")
    directory = path.parent if str(path.parent) else Path(".")
    try:
        with tempfile.TemporaryFile(dir=directory, prefix=f".{path.stem}."):
            pass
    except OSError as error:
        raise OutputError(f"{path}: cannot write ({error.strerror or error})") from None


def check_writable_folder(path: Path) -> None:
    """Raise OutputError unless ``path`` is a folder, or can be created as one, that takes new files."""
    path = Path(path)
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


def create_folder(path: Path) -> list[Path]:
    """mkdir -p ``path`` -> the folders that were created, outermost first (for ``remove_if_empty``)."""
    path = Path(path)
    missing = [folder for folder in (path, *path.parents) if not folder.exists()][::-1]
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OutputError(f"{path}: cannot create output folder ({error.strerror})") from None
    return missing


def remove_if_empty(created: list[Path]) -> None:
    """Remove the folders ``create_folder`` made that are still empty, innermost first."""
    for folder in reversed(created):
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()
