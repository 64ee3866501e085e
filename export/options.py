"""What the export side's commands (dmn-export, dmn-convert, dmn-quantize, dmn-train, dmn-adapt) share beside the
option specs of ``dmn_runtime.options``: a choice among whole numbers (an option spec), what existing files allow a
resumable run and the hold of its state folder, and the type of a run's report."""
from __future__ import annotations

import contextlib
import fcntl
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from dmn_runtime.options import Option

Report = Callable[[str], None]  # takes each line a command's run tells the user


@dataclass(frozen=True, kw_only=True)
class WholeChoice(Option):
    """A choice among whole numbers (``--in-channels`` 1 or 3; ``choices`` as their texts): the command line's text
    or the API's int -> the int, held to ``validation.choices.check_choice`` as every choice."""

    def check(self, value: Any) -> int | None:
        if value is None:
            return None
        return int(super().check(str(value)))


def check_run_files(outputs: Sequence[tuple[str, Path | None, bool]], state: Path, *, overwrite: bool,
                    resume: bool) -> None:
    """What existing files allow a run that can be resumed (dmn-train, dmn-adapt), before any work: each output
    (option, path or None, whether a resumed run replaces it) only with --overwrite (or --resume where it may), the
    state only with --resume or --overwrite, and --resume only with a state; TrainingError naming the first."""
    from dmn_export.errors import TrainingError

    for option, path, resumed in outputs:
        if path is not None and Path(path).is_file() and not (overwrite or (resume and resumed)):
            raise TrainingError(f"{option} {path}: exists (give --overwrite to replace it)")
    if state.exists() and not (resume or overwrite):
        raise TrainingError(f"{state}: a run's state is already there (give --resume to continue it, or "
                            "--overwrite to start again)")
    if resume and not state.is_file():
        raise TrainingError(f"--resume: no saved state at {state}")


@contextlib.contextmanager
def hold_state(state: Path) -> Iterator[None]:
    """Within: the folder of a resumable run's ``state`` file (it must exist) held by this run alone, an exclusive
    ``flock`` the system releases when the process ends, however (SIGKILL too); TrainingError where another live run
    holds it. Once held, the temporaries of ``state`` that a killed run left (``atomic.stale_temporaries``) are
    removed: no live run is writing one."""
    from dmn_runtime.io.atomic import stale_temporaries
    from dmn_runtime.validation.messages import one_line

    from dmn_export.errors import TrainingError

    descriptor = os.open(state.parent, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise TrainingError(f"{one_line(state.parent)}: another run is using this state folder now (wait for it, "
                                "or give another --state-dir)") from None
        for temporary in stale_temporaries(state):
            temporary.unlink(missing_ok=True)
        yield
    finally:
        os.close(descriptor)
