"""Options: each declared once, as a field of its command's options record (``InferOptions``, ...) that carries its
spec: flag, type, bounds, default and help. The click option is built from the spec (``dmn_runtime.cli.common``),
and so is the check (``checked``): a command line and the same values given to the API are checked by the one
``checked`` call of the command's plan, in the same words.

The options more than one command takes (the model, its variant, threads, scale, live input) are declared here,
once, for every command that takes them.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dmn_runtime.backends.choice import BACKENDS, MAX_STREAMS, PRECISIONS
from dmn_runtime.backends.providers import PROVIDER_CHOICES
from dmn_runtime.errors import InputError
from dmn_runtime.registry import BUNDLED, DEFAULT_MODEL, ResolvedModel, resolve
from dmn_runtime.validation.choices import check_choice
from dmn_runtime.validation.messages import check_text
from dmn_runtime.validation.numbers import (MAX_MAX_DISPARITY, MAX_SCALE, MAX_THREADS, MIN_MAX_DISPARITY,
                                            check_number)

DEFAULT_TIMEOUT = 5.0  # s a live stream may take to open or to give its next frame
MAX_TIMEOUT = 3600.0  # s: --timeout's bound
MAX_CAMERA = 9999  # the highest --camera index


class OptionError(InputError):
    """A value its option's spec refuses; ``flag`` names the option, ``choices`` are a choice's (a command line shows
    it as a usage error)."""

    def __init__(self, message: str, *, flag: str, value: object, choices: tuple[str, ...] = ()):
        super().__init__(message)
        self.flag, self.value, self.choices = flag, value, choices


@dataclass(frozen=True, kw_only=True)
class Option:
    """One option's spec. ``kind``: "text" and "flag" (taken as given), "name" (text holding more than white space:
    ``validation.messages.check_text``), "path" (-> Path), "model" (a bundled name or a model file -> the
    ``registry.ResolvedModel``, its file checked; its refusal is the model's, not a usage error), "choice" (one of
    ``choices``: ``validation.choices.check_choice``) or "number" (``validation.numbers.check_number`` within its
    bounds; an int with ``whole``; with ``auto`` the text 'auto' is None, the backend's choice). ``multiple``: given
    any number of times, a tuple of them. A default of one value is checked once, where it is declared
    (``typed``)."""
    flag: str                  # "--scale"; an argument's name in capitals ("LEFT")
    kind: str = "text"
    short: str | None = None   # "-o"
    default: Any = None
    help: str | None = None
    metavar: str | None = None
    show_default: bool = False
    multiple: bool = False
    choices: tuple[str, ...] = ()
    minimum: float | None = None
    maximum: float | None = None
    min_open: bool = False
    whole: bool = False
    auto: bool = False
    required: bool = False     # no default: the command line and the API must give it
    nargs: int = 1
    typed: Any = dataclasses.field(init=False, default=None, repr=False, compare=False)  # the default, checked

    def __post_init__(self) -> None:
        # The default of one value is checked here, once, where it is declared (``typed``); a run that leaves the
        # option at it trusts it (``checked``).
        if self.default is not None and not self.multiple and self.nargs == 1:
            object.__setattr__(self, "typed", self.check(self.default))

    def field(self) -> Any:
        """This option as a dataclass field of a command's options record (its default, the spec as metadata)."""
        if self.required:
            return dataclasses.field(metadata={"option": self})
        default = tuple(self.default or ()) if self.multiple else self.default
        return dataclasses.field(default=default, metadata={"option": self})

    def check(self, value: Any) -> Any:
        """One value as given (the API's, or a command line's text; not None) -> the typed value; OptionError naming
        the option where its spec refuses it."""
        if self.kind == "path":
            return Path(value)
        if self.kind == "model":  # a model resolved already (the API's, or a checked record's) is not resolved again
            model = value if isinstance(value, ResolvedModel) else resolve(value)
            model.check_file(self.flag)
            return model
        if self.kind not in ("number", "choice", "name"):
            return value
        try:
            if self.kind == "choice":
                return check_choice(value, self.flag, self.choices)
            if self.kind == "name":
                return check_text(value, self.flag)
            if isinstance(value, str):  # a command line's text: a number, 'auto', or what check_number names
                text = value.strip()
                if self.auto and text == "auto":
                    return None
                try:
                    value = float(text)
                except ValueError:
                    if self.auto:
                        raise InputError(f"{self.flag} must be auto or a whole number, got {value!r}") from None
            return check_number(value, self.flag, minimum=self.minimum, maximum=self.maximum, min_open=self.min_open,
                                whole=self.whole)
        except InputError as error:
            raise OptionError(str(error), flag=self.flag, value=value, choices=self.choices) from None


def flag(name: str, help: str) -> Option:
    """An on/off option (False unless given)."""
    return Option(flag=name, kind="flag", default=False, help=help)


def number(name: str, **spec: Any) -> Option:
    """A number option (``spec``: its bounds, whole, default, help, ...)."""
    return Option(flag=name, kind="number", **spec)


def path(name: str, help: str, **spec: Any) -> Option:
    """A path option (a Path; None where not given)."""
    return Option(flag=name, kind="path", help=help, **spec)


def choice(name: str, choices: tuple[str, ...], **spec: Any) -> Option:
    """An option that takes one of ``choices``."""
    return Option(flag=name, kind="choice", choices=choices, **spec)


def specs(record: type) -> list[tuple[str, Option]]:
    """A command's options record -> (field name, spec) of each of its options, in their order."""
    return [(field.name, field.metadata["option"]) for field in dataclasses.fields(record)
            if "option" in field.metadata]


def checked(options: Any) -> Any:
    """A command's options as given (its record, from click or the API) -> the same record with every value checked
    and typed by its spec (ints, floats, Paths, tuples); OptionError for the first that its spec refuses. None is
    not given; a ``multiple`` option is a tuple of checked values, one of ``nargs`` values a tuple of that many; a
    value left at its default (as the API gives it, or as its text: click gives defaults as text) is the default
    checked where it was declared (``typed``); text and flags are taken as given, a path as a Path, and any other
    value is checked by ``Option.check``."""
    typed = {}
    for field in dataclasses.fields(options):
        spec, value = field.metadata.get("option"), getattr(options, field.name)
        if spec is None or value is None:
            continue
        if spec.multiple:
            typed[field.name] = tuple(spec.check(item) for item in value)
        elif spec.nargs != 1:
            if isinstance(value, str) or not isinstance(value, (tuple, list)) or len(value) != spec.nargs:
                raise OptionError(f"{spec.flag} takes {spec.nargs} values ({spec.metavar}), got {value!r}",
                                  flag=spec.flag, value=value)
            typed[field.name] = tuple(spec.check(item) for item in value)
        elif spec.default is not None and (value is spec.default or isinstance(value, str)
                                           and value == str(spec.default)):
            typed[field.name] = spec.typed
        elif spec.kind == "path":
            typed[field.name] = Path(value)
        elif spec.kind not in ("text", "flag"):
            typed[field.name] = spec.check(value)
    return dataclasses.replace(options, **typed)


# The options more than one command takes.
MODEL = Option(flag="--model", kind="model", default=DEFAULT_MODEL, metavar="NAME|PATH", show_default=True,
               help=f"Bundled model ({', '.join(BUNDLED)}) or an .onnx file.")
PROVIDER = choice("--provider", PROVIDER_CHOICES, default="auto", show_default=True)
BACKEND = choice("--backend", BACKENDS, default="auto", show_default=True,
                 help="auto: the faster exact backend measured on this kind of CPU; onnxruntime; openvino (the "
                      "openvino extra).")
PRECISION = choice("--precision", PRECISIONS, default="auto", show_default=True,
                   help="auto: the fastest variant on this CPU within the accuracy budget of fp32 (the first line "
                        "says which); fp32: exact; bf16, int8 (a dmn-quantize model): OpenVINO on the CPU's "
                        "instructions (fp32 with a note where it has none).")


def streams(where: str) -> Option:
    """--streams (None: auto), with ``where`` it applies in the help's words."""
    return number("--streams", minimum=1, maximum=MAX_STREAMS, whole=True, auto=True, default="auto",
                  show_default=True, metavar="N|auto",
                  help=f"{where}: models run at once, threads shared out (auto: the backend's best number for this "
                       "CPU).")


THREADS = number("--threads", minimum=1, maximum=MAX_THREADS, whole=True, help="Intra-op threads.")
SCALE = number("--scale", minimum=0, maximum=MAX_SCALE, min_open=True, default=1.0, show_default=True,
               help="Run the network at this fraction of the input size; disparity stays in input pixels.")


def disparity_scale(name: str, help: str) -> Option:
    """A disparity scale in px (--max-disparity, --vis-max): the range of ``check_max_disparity``."""
    return number(name, minimum=MIN_MAX_DISPARITY, maximum=MAX_MAX_DISPARITY, help=help)


CAMERAS = number("--camera", minimum=0, maximum=MAX_CAMERA, whole=True, multiple=True, metavar="N",
                 help="Live input from camera N: once with --sbs (side by side), or twice (left, right).")
CAPTURES = Option(flag="--capture", multiple=True, metavar="URL",
                  help="Live input from an OpenCV capture: rtsp:// or http:// URL, video path or GStreamer pipeline; "
                       "once with --sbs, or twice (left, right).")
REALTIME = flag("--realtime", "Live input: run the newest frame, drop (and count) the ones that came meanwhile.")
TIMEOUT = number("--timeout", minimum=0, maximum=MAX_TIMEOUT, min_open=True,
                 help=f"Live input: seconds a stream may take to open or to give a frame. [default: "
                      f"{DEFAULT_TIMEOUT:g}]")
