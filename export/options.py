"""The option types the export side's commands (dmn-export, dmn-convert, dmn-quantize, dmn-train) share: every
number through the one finite-number type (a max disparity: ``dmn_runtime.cli.common.MAX_DISPARITY``), and
text that holds more than white space. A bad value is a usage error (exit 2) naming the option."""
from __future__ import annotations

from typing import Any, Callable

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
