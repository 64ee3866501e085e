"""What the export side's commands (dmn-export, dmn-convert, dmn-quantize, dmn-train, dmn-adapt) share beside the
option specs of ``dmn_runtime.options``: a choice among whole numbers (an option spec), what existing files allow a
resumable run, and the type of a run's report."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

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
