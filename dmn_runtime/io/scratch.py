"""Scratch folders: every folder a command makes in TMPDIR for its own work (dmn-bench's files, a profile, a
quantization's graphs) is named ``dmn-<what>-p<pid>-<random>`` and holds ``.owner``, locked (flock) for as long
as its process lives. A process that died where no clean-up runs (a native abort, SIGKILL, a power cut of the
process) leaves its folder behind; the next ``Scratch`` made sweeps each such folder of this user whose process
is gone: its pid names no process and its lock is free (the kernel frees a dead process's locks, also across pid
namespaces that share the folder). A live process's folder, another user's, or anything not named so is never
touched.
"""
from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path

try:
    import fcntl
except ImportError:  # Windows: no flock; a folder is then swept by its pid alone
    fcntl = None

_NAME = re.compile(r"\Admn-[A-Za-z0-9-]+?-p(\d+)-[A-Za-z0-9_]+\Z")
OWNER = ".owner"


def _process_gone(pid: int) -> bool:
    """Whether no process has the id ``pid`` (one of another user's is there: the kill is refused)."""
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def _lock_free(folder: Path) -> bool:
    """Whether ``folder``'s owner lock can be taken now (its process is gone); a folder without one is not ours."""
    try:
        handle = os.open(folder / OWNER, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        return False
    try:
        if fcntl is not None:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except OSError:  # held: its process lives
        return False
    finally:
        os.close(handle)  # also releases the lock just taken


def sweep_stale(root: Path | None = None) -> list[Path]:
    """Remove every scratch folder in ``root`` (TMPDIR) of this user whose process is gone -> the folders removed."""
    root = Path(tempfile.gettempdir()) if root is None else Path(root)
    removed = []
    try:
        entries = list(os.scandir(root))
    except OSError:
        return removed
    for entry in entries:
        match = _NAME.match(entry.name)
        try:
            ours = entry.is_dir(follow_symlinks=False) and entry.stat(follow_symlinks=False).st_uid == os.getuid()
        except OSError:  # gone meanwhile
            continue
        if match and ours and _process_gone(int(match.group(1))) and _lock_free(Path(entry.path)):
            shutil.rmtree(entry.path, ignore_errors=True)  # another sweeper may remove it at the same time
            removed.append(Path(entry.path))
    return removed


class Scratch:
    """A scratch folder of this process (``path``), made after the stale ones are swept; removed with everything in
    it by ``remove`` or on leaving a ``with`` block."""

    def __init__(self, what: str):
        sweep_stale()
        self.path = Path(tempfile.mkdtemp(prefix=f"dmn-{what}-p{os.getpid()}-"))
        self._owner = os.open(self.path / OWNER, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        if fcntl is not None:
            fcntl.flock(self._owner, fcntl.LOCK_EX)

    def remove(self) -> None:
        if self._owner is not None:
            shutil.rmtree(self.path, ignore_errors=True)
            os.close(self._owner)
            self._owner = None

    def __enter__(self) -> Path:
        return self.path

    def __exit__(self, *exc_info) -> None:
        self.remove()
