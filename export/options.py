"""The option types the export side's commands (dmn-export, dmn-convert, dmn-quantize, dmn-train) share: every
number through the one finite-number type (a max disparity: ``dmn_runtime.cli.common.MAX_DISPARITY``), and
text that holds more than white space. A bad value is a usage error (exit 2) naming the option."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Sequence

import click

from dmn_runtime.errors import InputError
from dmn_runtime.validation.messages import check_text

Report = Callable[[str], None]  # takes each line a command's run tells the user


class Text(click.ParamType):
    """A text option that holds more than white space (``validation.messages.check_text``)."""
    name = "text"

    def convert(self, value: Any, param, ctx) -> str:
        try:
            return check_text(value, "the value")
        except InputError as error:
            self.fail(str(error), param, ctx)


TEXT = Text()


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
