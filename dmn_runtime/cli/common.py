"""What every command (dmn-infer, dmn-bench, dmn-eval, dmn-export, dmn-convert) shares: typed errors as one
line and exit code 1, SIGTERM and SIGHUP that still clean up, number options held to
``validation.numbers.check_number``, the lines a run says (``say``: one line each, control characters escaped)
and a progress bar only on a terminal, and the live-input options (signals: ``dmn_runtime.running.signals``)."""
from __future__ import annotations

import functools
import sys
import warnings
from typing import Any, Callable, Iterable, Iterator, TypeVar

import click

from dmn_runtime.inputs.live import DEFAULT_TIMEOUT, MAX_CAMERA, MAX_TIMEOUT
from dmn_runtime.running.signals import exit_on_signals
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.numbers import MAX_MAX_DISPARITY, MIN_MAX_DISPARITY

T = TypeVar("T")
# The exit codes every command shares: 0 done, 1 an error (one line), 2 a usage error (click's), 130 and 128 + n a
# signal; and NOT_BETTER_EXIT: a result deliberately not written because it did not beat what it started from
# (dmn-adapt's never-ships-worse rule), which dmn-eval --adapt-minutes tells from an error.
NOT_BETTER_EXIT = 3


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
    file where it has one, a MemoryError: 'error: out of memory ...', and a warning that a filter made an error);
    warnings as one line."""
    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        from dmn_runtime.errors import DmnError
        from dmn_runtime.validation.messages import os_reason

        warnings.showwarning = _show_warning
        exit_on_signals()
        try:
            result = command(*args, **kwargs)
        except DmnError as error:
            say(f"error: {error}")
            sys.exit(1)
        except OSError as error:  # a file the library opened without a typed error of its own
            say(f"error: {f'{error.filename}: ' if error.filename else ''}{os_reason(error)}")
            sys.exit(1)
        except MemoryError as error:
            say(f"error: out of memory{f' ({error})' if str(error) else ''}{_memory_advice()}")
            sys.exit(1)
        except Warning as warning:  # a library's warning that a filter (PYTHONWARNINGS=error) made an error
            say(f"error: {warning} ({type(warning).__name__}, an error by the warnings filter)")
            sys.exit(1)
        except ImportError as error:
            # A stop signal while a C extension initialises (onnxruntime's pybind11 module) comes wrapped in
            # ImportError('initialization failed'): it stops the command as it would anywhere else, with 128 + N.
            stop = error.__cause__ or error.__context__
            if isinstance(stop, (SystemExit, KeyboardInterrupt)):
                raise stop from None
            raise
        if isinstance(result, int):
            sys.exit(result)
        return result
    return wrapper


class FiniteFloat(click.ParamType):
    """A number option held to ``validation.numbers.check_number``: finite, in (or at) its bounds, whole with
    ``whole``; the option's value is what the API would get (a float, an int with ``whole``)."""

    def __init__(self, minimum: float | None = None, maximum: float | None = None, min_open: bool = False, *,
                 whole: bool = False):
        self.minimum, self.maximum, self.min_open, self.whole = minimum, maximum, min_open, whole
        self.name = "integer" if whole else "number"

    def convert(self, value: Any, param, ctx) -> float | int:
        from dmn_runtime.errors import InputError
        from dmn_runtime.validation.numbers import check_number

        if isinstance(value, str):
            try:
                value = float(value.strip())
            except ValueError:
                pass  # check_number names what it got
        what = param.opts[0] if param is not None and param.opts else "value"
        try:
            return check_number(value, what, minimum=self.minimum, maximum=self.maximum, min_open=self.min_open,
                                whole=self.whole)
        except InputError as error:
            self.fail(f"{error}.", param, ctx)


POSITIVE = FiniteFloat(0, min_open=True)
# Every --max-disparity (and dmn-infer's --vis-max, a disparity scale too): the range of
# validation.numbers.check_max_disparity.
MAX_DISPARITY = FiniteFloat(MIN_MAX_DISPARITY, MAX_MAX_DISPARITY)


def whole_number(minimum: int, maximum: int) -> FiniteFloat:
    """A whole-number option from ``minimum`` to ``maximum``, held to ``check_number`` as the others."""
    return FiniteFloat(minimum, maximum, whole=True)


class Streams(FiniteFloat):
    """--streams: 'auto' (None: the backend's best for this CPU) or a whole number of streams, held to
    ``backends.choice.check_streams``'s bounds."""

    def __init__(self):
        from dmn_runtime.backends.choice import MAX_STREAMS

        super().__init__(1, MAX_STREAMS, whole=True)
        self.name = "N|auto"

    def convert(self, value: Any, param, ctx) -> int | None:
        if value is None or (isinstance(value, str) and value.strip() == "auto"):
            return None
        if isinstance(value, str):
            try:
                float(value.strip())
            except ValueError:
                self.fail(f"--streams must be auto or a whole number, got {value!r}.", param, ctx)
        return super().convert(value, param, ctx)


def variant_options(*, streams: str) -> Callable[[Callable], Callable]:
    """Decorate a click command with --backend and --precision (backends.choice), and with ``streams`` (the help's
    words for where they apply; '' for none) --streams."""
    from dmn_runtime.backends.choice import BACKENDS, PRECISIONS

    options = [
        click.option("--backend", type=click.Choice(BACKENDS), default="auto", show_default=True,
                     help="auto: the faster exact backend measured on this kind of CPU; onnxruntime; openvino (the "
                          "openvino extra)."),
        click.option("--precision", type=click.Choice(PRECISIONS), default="auto", show_default=True,
                     help="auto: the fastest variant on this CPU within the accuracy budget of fp32 (the first line "
                          "says which); fp32: exact; bf16, int8 (a dmn-quantize model): OpenVINO on the CPU's "
                          "instructions (fp32 with a note where it has none)."),
    ]
    if streams:
        options.append(click.option("--streams", type=Streams(), default="auto", show_default=True,
                                    help=f"{streams}: models run at once, threads shared out (auto: the backend's "
                                         "best number for this CPU)."))

    def decorate(command: Callable) -> Callable:
        for option in reversed(options):
            command = option(command)
        return command
    return decorate


def require_modules(purpose: str, extra: str, *modules: str) -> None:
    """Before any work: raise InputError naming the extra to install when an optional module is missing."""
    import importlib

    from dmn_runtime.errors import InputError

    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError:
            raise InputError(f"{purpose} needs {name}, from the {extra} extra (pip install '.[{extra}]')") from None


def progress(items: Iterable[T], label: str, length: int | None = None) -> Iterator[T]:
    """``items``, with a progress bar on stderr when it is a terminal (nothing at all otherwise)."""
    if not sys.stderr.isatty():
        yield from items
        return
    with click.progressbar(items, length=length, label=label, file=sys.stderr) as bar:
        yield from bar


def live_options(command: Callable) -> Callable:
    """Decorate a click command with the live input dmn-infer and dmn-bench share: --camera, --capture,
    --realtime and --timeout (each side's order: left first)."""
    options = [
        click.option("--camera", "cameras", type=whole_number(0, MAX_CAMERA), multiple=True, metavar="N",
                     help="Live input from camera N: once with --sbs (side by side), or twice (left, right)."),
        click.option("--capture", "captures", multiple=True, metavar="URL",
                     help="Live input from an OpenCV capture: rtsp:// or http:// URL, video path or GStreamer "
                          "pipeline; once with --sbs, or twice (left, right)."),
        click.option("--realtime", is_flag=True,
                     help="Live input: run the newest frame, drop (and count) the ones that came meanwhile."),
        click.option("--timeout", type=FiniteFloat(0, MAX_TIMEOUT, min_open=True), default=None,
                     help=f"Live input: seconds a stream may take to open or to give a frame. [default: "
                          f"{DEFAULT_TIMEOUT:g}]"),
    ]
    for option in reversed(options):
        command = option(command)
    return command


class OneValueCommand(click.Command):
    """A click command whose single-value options may be given once: click would keep the last of two
    (``-o a.pfm -o b.pfm`` writes b.pfm alone, ``--model x --model y`` runs y), silently dropping the first; and
    whose options and arguments take no empty value (``-o ""`` is the path ".", which then was blamed for its
    suffix, and ``--model ""`` the current folder, an input every output then lay inside)."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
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


COMMAND_SETTINGS = {"cls": OneValueCommand, "context_settings": {"help_option_names": ["-h", "--help"]}}
