"""Atomic file output: a reader never sees a half-written file, a failure leaves none behind, and a group that
fails keeps every file that was there before it, byte for byte.

``atomic_files`` is the one way files are written: each file of a group is written under a temporary name beside
its target, and only once every one is written are they renamed over their targets, all or none. Before the
first rename each file about to be replaced but the last gets a second name (a hard link; a copy where the file
system has none), so that when a later rename fails the targets already replaced get their old files back (the
last rename's target is untouched where it fails); the second names go once the group is done.
``write_bytes`` is the one way bytes reach a file (an OSError, a full disk included, is one line naming the file
and the system's reason); ``atomic_output`` gives a library that writes by name a temporary path.

A temporary is created as ``open`` creates a file (mode 0666 less the process's umask, which the kernel applies),
so the written file has the permissions the user's umask gives, and no thread ever changes the umask.
"""
from __future__ import annotations

import contextlib
import errno
import functools
import os
import re
import secrets
import shutil
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from dmn_runtime.errors import OutputError
from dmn_runtime.validation.paths import cannot_write

# Makes a temporary as ``open`` makes a file (mode 0666 less the umask) and refuses a name that is taken.
_OPEN_NEW = functools.partial(os.open, flags=os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0),
                              mode=0o666)
_KEPT = ".kept"  # the ending of an old file's second name while its group commits


def _second_name(path: Path, name: Path) -> None:
    """Give the file at ``path`` the second name ``name``: a hard link (of a symbolic link itself, not of what it
    points to), or a copy where the file system makes no hard links."""
    try:
        os.link(path, name, follow_symlinks=False)
    except FileExistsError:
        raise
    except OSError:
        os.close(_OPEN_NEW(name))
        shutil.copy2(path, name)


def _keep(path: Path, temporary: Path) -> Path | None:
    """The second name (the name of ``temporary``, the file staged for ``path``, and .kept) given to the file at
    ``path`` before a rename replaces it; None where nothing is there, or a folder, which no rename of a file
    replaces (that rename fails). A name that is taken is a FileExistsError: the group then fails whole."""
    try:
        if stat.S_ISDIR(os.lstat(path).st_mode):
            return None
    except FileNotFoundError:
        return None
    name = temporary.with_name(f"{temporary.name}{_KEPT}")
    _second_name(path, name)
    return name


@dataclass
class AtomicFiles:
    """Files staged under temporary names beside their targets; ``commit`` renames them all into place or, when
    one rename fails, gives the targets already replaced their old files back; ``discard`` removes every
    temporary still there."""
    _staged: list[tuple[Path, Path]] = field(default_factory=list, init=False)  # (temporary, target)

    def stage(self, path: Path) -> Path:
        """A new, empty temporary file beside ``path`` (``write_bytes`` of nothing) for a library that writes by
        name to write instead of it -> its path."""
        write_bytes(path, files=self)
        return self._staged[-1][0]

    def commit(self) -> None:
        """Rename every staged file over its target, in the order staged: all of them, or none, and every file
        that was there before is then as it was (a signal in between too). The last rename needs no second name
        of its target's old file: when it fails, that file was not replaced."""
        kept: list[Path | None] = []  # the second name of each target's old file but the last, in the order staged
        target = None
        try:
            for temporary, target in self._staged[:-1]:
                kept.append(_keep(target, temporary))
            for temporary, target in self._staged:
                os.replace(temporary, target)
        except BaseException as error:
            if self._staged and os.path.lexists(self._staged[-1][0]):  # the last is not renamed: none may be
                self._put_back(kept)
            self.discard()
            if isinstance(error, OSError):
                raise cannot_write(target, error) from None
            raise
        finally:
            for name in kept:
                if name is not None:
                    name.unlink(missing_ok=True)
        self._staged.clear()

    def _put_back(self, kept: list[Path | None]) -> None:
        """Undo each rename that was done (its temporary is gone), last first: the old file back under its name, or
        the target removed where it had none. An old file that cannot be put back keeps its second name
        (``kept`` forgets it)."""
        for index in reversed(range(len(kept))):
            temporary, target = self._staged[index]
            if os.path.lexists(temporary):
                continue
            try:
                if kept[index] is None:
                    target.unlink(missing_ok=True)
                else:
                    os.replace(kept[index], target)
            except OSError:
                kept[index] = None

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
    except BaseException:
        group.discard()
        raise
    group.commit()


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
            raise cannot_write(Path(path), error) from None


def write_bytes(path: Path, *parts, files: AtomicFiles | None = None) -> None:
    """C-contiguous buffers (bytes, a numpy array's memory), in order -> the file ``path``, written atomically: a
    new temporary file beside it (.<stem>.<8 hex digits><suffix>, hidden) staged in ``files`` (renamed with the
    group's other files), or alone. Written by ``os.write``, so a full disk is one OutputError naming ``path`` and
    'No space left on device', whatever made the bytes (numpy, OpenCV's encoder, torch.save)."""
    path = Path(path)
    if files is None:
        with atomic_files() as group:
            write_bytes(path, *parts, files=group)
        return
    try:
        for _ in range(100):
            temporary = path.parent / f".{path.stem}.{secrets.token_hex(4)}{path.suffix}"
            try:
                descriptor = _OPEN_NEW(temporary)
                break
            except FileExistsError:
                continue
        else:
            raise FileExistsError(errno.EEXIST, "no free temporary name beside it")
        files._staged.append((temporary, path))
        try:
            for part in parts:
                view = memoryview(part).cast("B")
                while view:  # os.write may take less than it is given
                    view = view[os.write(descriptor, view):]
        finally:
            os.close(descriptor)
    except OSError as error:
        raise cannot_write(path, error) from None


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


def stale_temporaries(path: Path) -> list[Path]:
    """The temporaries ``write_bytes`` made for ``path`` (.<stem>.<8 hex digits><suffix> beside it) that are still
    there: a process killed (SIGKILL, a power cut) while writing it leaves one. Only its owner may remove them, when
    it holds the target so that no live writer is making one (``dmn-train`` under the lock of its state folder)."""
    path = Path(path)
    name = re.compile(rf"\.{re.escape(path.stem)}\.[0-9a-f]{{8}}{re.escape(path.suffix)}")
    try:
        entries = list(os.scandir(path.parent))
    except FileNotFoundError:
        return []
    return sorted(path.parent / entry.name for entry in entries
                  if name.fullmatch(entry.name) and entry.is_file(follow_symlinks=False))
