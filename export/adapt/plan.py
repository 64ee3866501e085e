"""dmn-adapt's options, as plain data, and the pure function that checks them into a plan: the input they name,
every number, the init and teacher choices, and every output against every input, before anything is read or
written. No torch here."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dmn_runtime.errors import InputError
from dmn_runtime.inputs.pairs import StereoPair
from dmn_runtime.inputs.sources import listed_pairs, recorded_source, source_inputs
from dmn_runtime.registry import BUNDLED, model_inputs
from dmn_runtime.validation.choices import check_choice
from dmn_runtime.validation.numbers import MAX_SEED, check_number, check_threads
from dmn_runtime.validation.paths import Input, Output, check_paths, check_readable_file, check_suffix

from dmn_export.errors import TrainingError

MAX_MINUTES = 24 * 60.0  # a day
DEFAULT_MINUTES = 5.0
MAX_PAIRS = 10_000  # --max-pairs
DEFAULT_MAX_PAIRS = 32  # pairs drawn from a video (spread over it) or from many files
TEACHERS = ("sgbm", "none")
INIT_AUTO = "auto"


@dataclass(frozen=True)
class AdaptOptions:
    """dmn-adapt's command line, as given (None = not given)."""
    output: Path
    left: str | None = None
    right: str | None = None
    list_file: Path | None = None
    sbs: bool = False
    minutes: float = DEFAULT_MINUTES
    init: str = INIT_AUTO
    teacher: str = "sgbm"
    vis: Path | None = None
    max_pairs: int = DEFAULT_MAX_PAIRS
    resume: bool = False
    force: bool = False
    overwrite: bool = False
    threads: int | None = None
    seed: int = 0
    name: str | None = None


@dataclass(frozen=True)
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
        return float(self.options.minutes) * 60.0


def _numbers(options: AdaptOptions) -> None:
    check_number(options.minutes, "--minutes", minimum=0, min_open=True, maximum=MAX_MINUTES)
    check_number(options.max_pairs, "--max-pairs", minimum=1, maximum=MAX_PAIRS, whole=True)
    check_number(options.seed, "--seed", minimum=0, maximum=MAX_SEED, whole=True)
    check_threads(options.threads)
    check_choice(options.teacher, "--teacher", TEACHERS)
    if options.resume and options.overwrite:
        raise TrainingError("--resume continues the saved run; --overwrite starts again: give one of them")


def _init_inputs(init: str) -> tuple[Input, ...]:
    """--init's files: a bundled model's, or the .onnx it names (auto: every bundled model's)."""
    if init == INIT_AUTO:
        return tuple(entry for name in BUNDLED for entry in model_inputs("--init", name))
    if init in BUNDLED:
        return model_inputs("--init", init)
    if Path(init).suffix.lower() != ".onnx":
        raise InputError(f"--init {init}: not auto, a bundled model ({', '.join(BUNDLED)}) or an .onnx file")
    check_readable_file(init, "model file")
    return model_inputs("--init", init)


def plan_adapt(options: AdaptOptions) -> AdaptPlan:
    """Options -> the plan; InputError, OutputError or TrainingError naming the first broken rule. Reads no image
    and writes nothing (the folders and patterns are listed)."""
    _numbers(options)
    output = Output("-o", Path(options.output), suffixes=(".onnx",))
    check_suffix(output)
    source = recorded_source(options.left, options.right, options.list_file, options.sbs)
    pairs, problems = listed_pairs(source, options.left, options.right, options.list_file)
    if source in ("images", "list") and not pairs:
        raise InputError(f"{options.list_file or options.left}: no pairs to adapt on"
                         + (f" ({problems[0]})" if problems else ""))
    stem = output.path.with_suffix("")
    state_dir = stem.with_name(stem.name + ".adapt")
    outputs = [output, Output("state", state_dir, folder=True)]
    if options.vis is not None:
        outputs.append(Output("--vis", Path(options.vis), suffixes=(".png",)))
    inputs = [*source_inputs(source, options.left, options.right, options.list_file, pairs),
              *_init_inputs(options.init)]
    check_paths(inputs, outputs)
    return AdaptPlan(options, source, tuple(pairs), tuple(problems), state_dir)
