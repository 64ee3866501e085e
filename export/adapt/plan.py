"""dmn-adapt's options, as plain data, and the pure function that checks them into a plan: the input they name,
every number, the init and teacher choices, and every output against every input, before anything is read or
written. No torch here."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dmn_runtime.errors import InputError
from dmn_runtime.inputs.pairs import StereoPair
from dmn_runtime.inputs.sources import recorded
from dmn_runtime.registry import BUNDLED, model_inputs
from dmn_runtime.options import Option, checked, choice, flag, number, path
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.numbers import MAX_SEED, MAX_THREADS
from dmn_runtime.validation.paths import Input, Output, check_paths, check_readable_file, check_suffix

from dmn_export.errors import TrainingError

MAX_MINUTES = 24 * 60.0  # a day
DEFAULT_MINUTES = 5.0
MAX_PAIRS = 10_000  # --max-pairs
DEFAULT_MAX_PAIRS = 32  # pairs drawn from a video (spread over it) or from many files
TEACHERS = ("sgbm", "none")
INIT_AUTO = "auto"


@dataclass(frozen=True, kw_only=True)
class AdaptOptions:
    """dmn-adapt's command line, as given (None = not given), each option declared once (``dmn_runtime.options``):
    the click command is built from this record and ``plan_adapt`` checks it (``options.checked``)."""
    left: str | None = Option(flag="LEFT").field()
    right: str | None = Option(flag="RIGHT").field()
    output: Path = path("--output", "The adapted model (.onnx).", short="-o", required=True).field()
    list_file: Path | None = path("--list", "A file of 'left right' lines (paths relative to it) instead of LEFT "
                                            "RIGHT.").field()
    sbs: bool = flag("--sbs", "LEFT is a side-by-side video (left half, right half).").field()
    minutes: float = number("--minutes", minimum=0, maximum=MAX_MINUTES, min_open=True, default=DEFAULT_MINUTES,
                            show_default=True, help="Wall-clock budget of the whole run on this machine, writing "
                                                    "included.").field()
    init: str = Option(flag="--init", default=INIT_AUTO, show_default=True, metavar="auto|NAME|PATH",
                       help=f"The start: auto (the bundled model that scores best on the pairs), {', '.join(BUNDLED)}, "
                            "or an .onnx file.").field()
    teacher: str = choice("--teacher", TEACHERS, default="sgbm", show_default=True,
                          help="sgbm: StereoSGBM's left-right-checked disparity guides the head where it has "
                               "one.").field()
    vis: Path | None = path("--vis", "A picture (.png): per pair, the left image, the start, the adapted model, the "
                                     "teacher and the confidence.").field()
    max_pairs: int = number("--max-pairs", minimum=1, maximum=MAX_PAIRS, whole=True, default=DEFAULT_MAX_PAIRS,
                            show_default=True, help="Pairs to adapt on, spread over a video or over many "
                                                    "files.").field()
    resume: bool = flag("--resume", "Continue the run whose state is beside -o (OUTPUT without .onnx + "
                                    ".adapt/).").field()
    force: bool = flag("--force", "Write the model even where it does not beat its start.").field()
    overwrite: bool = flag("--overwrite", "Replace an existing OUTPUT, --vis and state.").field()
    threads: int | None = number("--threads", minimum=1, maximum=MAX_THREADS, whole=True,
                                 help="torch and ONNX Runtime threads.").field()
    seed: int = number("--seed", minimum=0, maximum=MAX_SEED, whole=True, default=0, show_default=True).field()
    name: str | None = Option(flag="--name", kind="name", help="Model name in the metadata. [OUTPUT's stem]").field()


@dataclass(frozen=True, kw_only=True)
class AdaptPlan:
    """Checked options: the source (``inputs.sources.RECORDED``), the pairs listed before any work (videos are
    sampled when the run reads them), the lines of those that cannot run, and the state folder."""
    options: AdaptOptions
    source: str
    pairs: tuple[StereoPair, ...]
    problems: tuple[str, ...]
    state_dir: Path

    @property
    def state_path(self) -> Path:
        return self.state_dir / "state.pt"

    @property
    def seconds(self) -> float:
        return self.options.minutes * 60.0


def _check_options(options: AdaptOptions) -> None:
    """The rules between options (each value checked by its spec)."""
    if options.resume and options.overwrite:
        raise TrainingError("--resume continues the saved run; --overwrite starts again: give one of them")


def _init_inputs(init: str) -> tuple[Input, ...]:
    """--init's files: a bundled model's, or the .onnx it names (auto: every bundled model's); InputError for a
    static model (``dmn-export --static``), whose graph the adapted model's export cannot take."""
    if init == INIT_AUTO:
        return tuple(entry for name in BUNDLED for entry in model_inputs("--init", name))
    if init in BUNDLED:
        return model_inputs("--init", init)
    if Path(init).suffix.lower() != ".onnx":
        raise InputError(f"--init {init}: not auto, a bundled model ({', '.join(BUNDLED)}) or an .onnx file")
    check_readable_file(init, "model file")
    from dmn_runtime.backends.onnxruntime_session import read_metadata

    static = read_metadata(Path(init)).static_shape
    if static is not None:  # its graph's shapes are fixed: the adapted head is exported at any size
        batch, height, width = static
        raise InputError(f"--init {one_line(init)}: a static model (dmn-export --static {width}x{height}"
                         f"{'' if batch == 1 else f' --batch {batch}'}) cannot be adapted; give a model exported "
                         "without --static")
    return model_inputs("--init", init)


def plan_adapt(options: AdaptOptions) -> AdaptPlan:
    """Options -> the plan; InputError, OutputError or TrainingError naming the first broken rule. Reads no image
    and writes nothing (the folders and patterns are listed)."""
    options = checked(options)
    _check_options(options)
    output = Output("-o", options.output, suffixes=(".onnx",))
    check_suffix(output)
    named = recorded(options.left, options.right, options.list_file, options.sbs)
    source, pairs, problems = named.source, named.pairs, named.problems
    if source in ("images", "list") and not pairs:
        raise InputError(f"{options.list_file or options.left}: no pairs to adapt on"
                         + (f" ({problems[0]})" if problems else ""))
    stem = output.path.with_suffix("")
    state_dir = stem.with_name(stem.name + ".adapt")
    outputs = [output, Output("state", state_dir, folder=True)]
    if options.vis is not None:
        outputs.append(Output("--vis", options.vis, suffixes=(".png",)))
    check_paths([*named.inputs, *_init_inputs(options.init)], outputs)
    return AdaptPlan(options=options, source=source, pairs=tuple(pairs), problems=tuple(problems), state_dir=state_dir)
