"""Atomic file output: a reader never sees a half-written file, and a failure leaves none behind.

``atomic_files`` is the one way files are written: each file of a group is written under a temporary name beside
its target, and the group's files are renamed into place together at the end, all or none. ``atomic_output`` is
the group of one file, or one file staged in a group the caller holds.
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterator

from dmn_runtime.errors import OutputError


def _folder(path: Path) -> Path:
    return path.parent if str(path.parent) else Path(".")


def _cannot_write(path: Path, error: OSError) -> OutputError:
    return OutputError(f"{path}: cannot write ({error.strerror or error})")


class AtomicFiles:
    """Files staged under temporary names beside their targets; ``commit`` renames them all into place (and, when
    one rename fails, removes the ones already renamed), ``discard`` removes every temporary still there."""

    def __init__(self) -> None:
        self._staged: list[tuple[Path, Path]] = []  # (temporary, target)

    def stage(self, path: Path) -> Path:
        """A new temporary path beside ``path`` (same suffix) to write instead of it -> that path."""
        path = Path(path)
        try:
            descriptor, temporary = tempfile.mkstemp(dir=_folder(path), prefix=f".{path.stem}.", suffix=path.suffix)
        except OSError as error:
            raise _cannot_write(path, error) from None
        os.close(descriptor)
        self._staged.append((Path(temporary), path))
        return Path(temporary)

    def commit(self) -> None:
        """Rename every staged file over its target, in the order staged: all of them, or none."""
        umask = os.umask(0)
        os.umask(umask)
        renamed: list[Path] = []
        try:
            for temporary, path in self._staged:
                try:
                    os.chmod(temporary, 0o666 & ~umask)  # mkstemp creates 0600; give the file normal permissions
                    os.replace(temporary, path)
                except OSError as error:
                    for done in renamed:
                        done.unlink(missing_ok=True)
                    raise _cannot_write(path, error) from None
                renamed.append(path)
        finally:
            self.discard()

    def discard(self) -> None:
        """Remove every staged temporary that is still there; nothing stays staged."""
        for temporary, _ in self._staged:
            temporary.unlink(missing_ok=True)
        self._staged.clear()


@contextlib.contextmanager
def atomic_files() -> Iterator[AtomicFiles]:
    """A group of files to write: what is staged in the block is renamed into place at its end, all or none; an
    error in the block leaves none of them."""
    group = AtomicFiles()
    try:
        yield group
        group.commit()
    finally:
        group.discard()


@contextlib.contextmanager
def atomic_output(path: Path, files: AtomicFiles | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same suffix) to write: renamed over ``path`` on success, or with
    the group ``files`` when given. An OSError in the block becomes an OutputError naming ``path``."""
    with contextlib.ExitStack() as stack:
        group = stack.enter_context(atomic_files()) if files is None else files
        temporary = group.stage(path)
        try:
            yield temporary
        except OSError as error:
            raise _cannot_write(Path(path), error) from None


def check_writable_file(path: Path) -> None:
    """Raise OutputError unless a file can be created at ``path`` (its folder exists and takes a new file)."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a folder, expected a file name")
    try:
        with tempfile.TemporaryFile(dir=_folder(path), prefix=f".{path.stem}."):
            pass
    except OSError as error:
        raise _cannot_write(path, error) from None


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
