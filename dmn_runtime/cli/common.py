"""What every command (dmn-infer, dmn-bench, dmn-eval, dmn-export, dmn-convert) shares: typed errors as one
line and exit code 1, SIGTERM and SIGHUP that still clean up, the lines a run says (``say``: one line each, control
characters escaped) and a progress bar only on a terminal (signals: ``dmn_runtime.running.signals``), and the click
options built from each option's one spec (``dmn_runtime.options``)."""
from __future__ import annotations

import functools
import sys
import warnings
from pathlib import Path
from typing import Callable, Iterable, Iterator, TypeVar

import click
from click.exceptions import NoArgsIsHelpError

from dmn_runtime.options import Option, OptionError, specs
from dmn_runtime.running.signals import exit_on_signals, raise_stop
from dmn_runtime.validation.messages import library_reason, one_line, to_commands

T = TypeVar("T")


def say(line: object) -> None:
    """One line on stderr, as every command reports (notes, failures, summaries, errors): control characters in
    it (a newline or an ESC in a file name) are shown escaped, so it stays one line."""
    click.echo(one_line(line), err=True)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    say(f"warning: {message}")


def _memory_advice() -> str:
    """What to try after running out of memory, by the options of the running command: images and --scale where it
    has them (dmn-infer, dmn-eval, dmn-bench), nothing where it has not (dmn-convert's advice was 'smaller
    images')."""
    context = click.get_current_context(silent=True)
    if context is None or "scale" not in {param.name for param in context.command.params}:
        return ""
    return "; try smaller images, a smaller --scale or fewer at once"


def reports_errors(command: Callable) -> Callable:
    """Decorate a click command: DmnError -> 'error: <message>' on stderr and exit 1 (also an OSError, naming its
    file where it has one, a MemoryError, or a native library's ImportError or RuntimeError for want of memory:
    'error: out of memory ...' (``memory.memory_shortage``), and a warning that a filter made an error);
    a usage error one line and exit 2 (``OneLineUsageError``); Ctrl-C exit 130, as SIGTERM's 143; warnings as one
    line."""
    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        from dmn_runtime.errors import DmnError, InputError
        from dmn_runtime.validation.memory import ADDRESS_SPACE_REFUSAL, limit_note, memory_shortage
        from dmn_runtime.validation.messages import os_reason

        warnings.showwarning = _show_warning
        exit_on_signals()
        try:
            if ADDRESS_SPACE_REFUSAL is not None:  # before the command imports its native libraries
                raise InputError(ADDRESS_SPACE_REFUSAL)
            with to_commands():  # advice names the command's flags ('try --scale 0.38'), not the API's arguments
                try:
                    result = command(*args, **kwargs)
                except Exception as error:  # a stop signal a library wrapped in an error of its own (onnxruntime's
                    raise_stop(error)  # pybind11 import: ImportError; torch.onnx.export's TorchExportError): 128 + N
                    raise
        except OptionError as error:  # a value its option's spec refuses: a usage error, as click's own
            raise usage_error(error) from None
        except click.UsageError as error:  # one a command raised itself (click.BadParameter)
            raise OneLineUsageError.of(error) from None
        except KeyboardInterrupt:  # Ctrl-C: a stop like SIGTERM's and SIGHUP's (128 + N), not click's 'Aborted!'
            sys.exit(130)
        except DmnError as error:
            say(f"error: {error}")
            sys.exit(1)
        except OSError as error:  # a file the library opened without a typed error of its own
            say(f"error: {f'{error.filename}: ' if error.filename else ''}{os_reason(error)}")
            sys.exit(1)
        except MemoryError as error:
            say(f"error: {memory_shortage(error)}{_memory_advice()}")
            sys.exit(1)
        except Warning as warning:  # a library's warning that a filter (PYTHONWARNINGS=error) made an error
            say(f"error: {warning} ({type(warning).__name__}, an error by the warnings filter)")
            sys.exit(1)
        except RuntimeError as error:  # a native library's allocation refused (torch's, oneDNN's) for want of memory
            shortage, note = memory_shortage(error), limit_note()
            if shortage is None and not note:
                raise
            say(f"error: {shortage or f'{library_reason(error, 200)} ({note}: too low?)'}{_memory_advice()}")
            sys.exit(1)
        except ImportError as error:  # a stop signal wrapped in one (onnxruntime's import) was raised above
            if memory_shortage(error) is None:
                raise
            say(f"error: {memory_shortage(error)}")  # a native library's file not mapped for want of memory
            sys.exit(1)
        if isinstance(result, int):
            sys.exit(result)
        return result
    return wrapper


def click_param(name: str, spec: Option) -> Callable[[Callable], Callable]:
    """The click argument or option of the field ``name`` of a command's options record, from its spec. Its text is
    left to the command's plan to check (``options.checked``, once)."""
    # A path is only text to click: click.Path's readable=True would refuse an existing output the user may not read
    # (a rename replaces it) as a usage error; whether a path may be read or written is the plan's to say.
    kind = click.Path(path_type=Path, readable=False) if spec.kind == "path" else click.STRING
    if spec.flag.isupper():
        return click.argument(name, type=kind, required=spec.required)  # shown as NAME in capitals, its flag
    settings = dict(help=spec.help, show_default=spec.show_default, multiple=spec.multiple, required=spec.required,
                    nargs=spec.nargs)
    if not spec.required:  # click 8.2+ takes a given default, even None, as a value: a required option never missed
        settings["default"] = spec.default
    if spec.kind == "flag":
        return click.option(spec.flag, name, is_flag=True, **settings)
    metavar = spec.metavar or {"choice": f"[{'|'.join(spec.choices)}]",
                               "number": "INTEGER" if spec.whole else "NUMBER"}.get(spec.kind)
    return click.option(*filter(None, (spec.short, spec.flag)), name, type=kind, metavar=metavar, **settings)


def options_of(record: type) -> Callable[[Callable], Callable]:
    """Decorate a click command with every option of its options record (``dmn_runtime.options.specs``), in order,
    each left to the command's plan to check."""
    def decorate(command: Callable) -> Callable:
        for name, spec in reversed(specs(record)):
            command = click_param(name, spec)(command)
        return command
    return decorate


def usage_error(error: OptionError) -> click.UsageError:
    """An option's value the plan refused -> the usage error click gives for it (exit 2), as one line: 'error:
    Invalid value for '--scale': ...', a choice in click's own words."""
    ctx = click.get_current_context()
    param = next(param for param in ctx.command.params if error.flag in param.opts)
    if error.choices:
        try:
            click.Choice(error.choices).convert(error.value, param, ctx)
        except click.BadParameter as bad:
            return OneLineUsageError.of(bad)
    return OneLineUsageError.of(click.BadParameter(f"{error}.", ctx=ctx, param=param))


def progress(items: Iterable[T], label: str, length: int | None = None) -> Iterator[T]:
    """``items``, with a progress bar on stderr when it is a terminal (nothing at all otherwise)."""
    if not sys.stderr.isatty():
        yield from items
        return
    with click.progressbar(items, length=length, label=label, file=sys.stderr) as bar:
        yield from bar


class OneLineUsageError(click.UsageError):
    """A usage error (exit 2) shown as ONE line, 'error: <click's message>', as every other error: click's own
    show is four (Usage, Try, a blank line, Error). A missing argument or option also gives the usage line."""

    @classmethod
    def of(cls, error: click.UsageError) -> click.UsageError:
        """``error`` as one line (the same message and context); click's help for no arguments stays help."""
        if isinstance(error, (cls, NoArgsIsHelpError)):
            return error
        usage = f" ({error.ctx.get_usage()})" if isinstance(error, click.MissingParameter) and error.ctx else ""
        return cls(f"{error.format_message()}{usage}", error.ctx)

    def show(self, file=None) -> None:
        say(f"error: {self.format_message()}")


class OneLineUsageCommand(click.Command):
    """A click command whose usage errors (a bad or missing value, an unknown option) are one line and exit 2."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        try:
            return super().parse_args(ctx, args)
        except click.UsageError as error:
            raise OneLineUsageError.of(error) from None


class OneValueCommand(click.Command):
    """A click command whose single-value options may be given once: click would keep the last of two
    (``-o a.pfm -o b.pfm`` writes b.pfm alone, ``--model x --model y`` runs y), silently dropping the first; and
    whose options and arguments take no empty value (``-o ""`` is the path ".", which then was blamed for its
    suffix, and ``--model ""`` the current folder, an input every output then lay inside). Its usage errors are
    one line and exit 2, as ``OneLineUsageCommand``'s."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        try:
            given, _, order = self.make_parser(ctx).parse_args(args=list(args))
            for param in order:
                values = given.get(param.name)
                if "" in (values if isinstance(values, list) else [values]):
                    name = "/".join(param.opts) if isinstance(param, click.Option) else param.human_readable_name
                    hint = "; give a path" if isinstance(param.type, click.Path) else ""
                    raise click.UsageError(f"{name} is empty ('' given){hint}", ctx)
            seen: set[str] = set()
            for param in order:
                if isinstance(param, click.Option) and not (param.multiple or param.count or param.is_flag):
                    if param.name in seen:
                        raise click.UsageError(f"{'/'.join(param.opts)} is given twice; give it once", ctx)
                    seen.add(param.name)
            return super().parse_args(ctx, args)
        except click.UsageError as error:
            raise OneLineUsageError.of(error) from None


COMMAND_SETTINGS = {"cls": OneValueCommand, "context_settings": {"help_option_names": ["-h", "--help"]}}
