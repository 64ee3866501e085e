"""dmn-bench's options -> a checked plan: options that contradict each other, the sizes (WxH) and every row's memory
are refused here, before a model is loaded or a buffer allocated."""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from dmn_runtime.backends.choice import Request, check_request, check_streams
from dmn_runtime.errors import InputError
from dmn_runtime.inputs.live import MAX_TIMEOUT
from dmn_runtime.registry import BUNDLED, BUNDLED_INT8, DEFAULT_MODEL, PRESETS, claim_for, model_inputs
from dmn_runtime.validation.choices import check_choice
from dmn_runtime.validation.memory import check_memory
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.numbers import check_number, check_optional, check_threads
from dmn_runtime.validation.paths import Input, Output
from dmn_runtime.validation.sizes import parse_size

from dmn_bench.harness import Budget

# Extra rows: the naive export, torch eager, StereoSGBM, and every explicit backend and precision that runs here
# (beside the default's row, which --backend and --precision set).
COMPARE = ("naive", "torch", "sgbm", "variants")
MEMORY_HINT = "use a smaller --res or --batch"
DEFAULT_CROP = "512x256"  # --train without --res
TRAIN_PROVIDERS = ("auto", "cpu", "cuda")
PRESET_CHOICES = (*PRESETS, "all")
MAX_BATCH = 256
MAX_WARMUP = 10_000
MAX_ITERS = 1_000_000
MAX_SECONDS = 3600.0


@dataclass(frozen=True)
class BenchOptions:
    """What the command line gave (click's parameter names)."""
    resolutions: tuple[str, ...] = ()
    preset: str | None = None
    model: str | None = None
    provider: str = "auto"
    backend: str = "auto"
    precision: str = "auto"
    streams: int | None = None  # None: auto, the backend's best number for this CPU
    batches: tuple[int, ...] = ()
    threads: int | None = None
    warmup: int = 3
    iters: int | None = None
    seconds: float = 5.0
    compare: tuple[str, ...] = ()
    files: bool = False
    json_path: Path | None = None
    csv_path: Path | None = None
    no_peak: bool = False
    profile_dir: Path | None = None
    train: bool = False
    train_precisions: tuple[str, ...] = ()
    cameras: tuple[int, ...] = ()
    captures: tuple[str, ...] = ()
    realtime: bool = False
    timeout: float | None = None
    sbs: bool = False

    @property
    def live(self) -> bool:
        return bool(self.cameras or self.captures)


@dataclass(frozen=True)
class Run:
    """One resolution to time, and the model (bundled name or path) that runs it."""
    resolution: str  # "WxH"
    width: int
    height: int
    model: str


@dataclass(frozen=True)
class BenchPlan:
    """A benchmark dmn-bench can make: ``mode`` "rows" (inference per run x batch), "train" (training steps per
    crop x batch, the runs' sizes being the crops) or "live" (one stream, end to end)."""
    mode: str
    runs: tuple[Run, ...]
    batches: tuple[int, ...]
    budget: Budget
    options: BenchOptions
    inputs: tuple[Input, ...]
    outputs: tuple[Output, ...]


def plan_runs(resolutions: tuple[str, ...], preset: str | None, model: str | None) -> list[Run]:
    """The runs: a preset's own model, else ``model``, else the paper's model for that size (the default model
    elsewhere); the sintel preset where neither sizes nor a preset is given."""
    runs = []
    if preset:
        chosen = PRESETS.values() if preset == "all" else [PRESETS[preset]]
        runs += [Run(p.resolution, *parse_size(p.resolution), model or p.model) for p in chosen]
    for resolution in resolutions:
        width, height = parse_size(resolution, "resolution")
        known = claim_for(f"{width}x{height}")
        runs.append(Run(f"{width}x{height}", width, height, model or (known.model if known else DEFAULT_MODEL)))
    sintel = PRESETS["sintel"]
    return runs or [Run(sintel.resolution, *parse_size(sintel.resolution), model or sintel.model)]


def _checked(options: BenchOptions) -> BenchOptions:
    """The options with every number held to the bounds its click option has (the API gets no click) and every
    choice known; InputError for the first that is not."""
    if options.preset is not None:
        check_choice(options.preset, "--preset", PRESET_CHOICES)
    for name in options.compare:
        check_choice(name, "--compare", COMPARE)
    if not options.train:  # --train's provider is torch's (check_conflicts)
        check_request(Request(options.backend, options.precision, options.provider))
    return replace(
        options, batches=tuple(check_number(batch, "--batch", minimum=1, maximum=MAX_BATCH, whole=True)
                               for batch in options.batches),
        threads=check_threads(options.threads), streams=check_streams(options.streams, check_threads(options.threads)),
        warmup=check_number(options.warmup, "--warmup", minimum=0, maximum=MAX_WARMUP, whole=True),
        iters=check_optional(options.iters, "--iters", minimum=1, maximum=MAX_ITERS, whole=True),
        seconds=check_number(options.seconds, "--seconds", minimum=0, maximum=MAX_SECONDS, min_open=True),
        timeout=check_optional(options.timeout, "--timeout", minimum=0, maximum=MAX_TIMEOUT, min_open=True))


def check_conflicts(options: BenchOptions) -> None:
    """InputError for options that do not go together."""
    if options.live and (options.resolutions or options.preset or options.compare or options.batches
                         or options.profile_dir or options.train or options.files):
        raise InputError("live input is timed alone: no --res, --preset, --compare, --batch, --profile, --train or "
                         "--files")
    if not options.live and (options.realtime or options.sbs or options.timeout is not None):
        raise InputError("--realtime, --sbs and --timeout go with live input (--camera, --capture)")
    if options.train and (options.compare or options.preset or options.profile_dir or options.model or options.files):
        raise InputError("--train times training steps alone: no --compare, --preset, --profile, --model or --files")
    if options.train_precisions and not options.train:
        raise InputError("--train-precision goes with --train (the inference rows' precision is --precision)")
    if options.files and set(options.batches) - {1}:
        raise InputError("--files runs dmn-infer's pipeline, one pair at a time: not with --batch above 1")
    if options.train and (options.backend, options.precision, options.streams) != ("auto", "auto", None):
        raise InputError("--backend, --precision and --streams choose the inference rows' variant: not with --train "
                         "(its precisions are --train-precision)")
    if options.live and options.streams not in (None, 1):
        raise InputError(f"--streams {options.streams}: live input is timed one pair at a time")
    if options.train and options.provider not in TRAIN_PROVIDERS:
        raise InputError(f"--train runs in torch: --provider {', '.join(TRAIN_PROVIDERS[:-1])} or "
                         f"{TRAIN_PROVIDERS[-1]}, not {options.provider}")


def _check_once(runs: list[Run], batches: tuple[int, ...]) -> None:
    """InputError for a run or a batch size given twice (two rows of one thing, a profile written over)."""
    seen = set()
    for run in runs:
        if (run.resolution, run.model) in seen:
            raise InputError(f"{run.resolution} with {one_line(run.model)} is in the plan twice (--res, --preset)")
        seen.add((run.resolution, run.model))
    repeated = next((batch for index, batch in enumerate(batches) if batch in batches[:index]), None)
    if repeated is not None:
        raise InputError(f"--batch {repeated} is given twice")


def _paths(options: BenchOptions, runs: list[Run]) -> tuple[tuple[Input, ...], tuple[Output, ...]]:
    """What the run reads (the runs' models, bundled or not: live input picks a bundled model by the stream's size
    where --model is not given; capture files) and writes (--json, --csv, the --profile folder)."""
    if options.live:
        models = [options.model] if options.model is not None else BUNDLED_INT8 if options.precision == "int8" \
            else BUNDLED
    else:
        models = dict.fromkeys(run.model for run in runs)
    inputs = [entry for model in models for entry in model_inputs("--model", model, precision=options.precision)]
    inputs += [Input("--capture", Path(capture)) for capture in options.captures if Path(capture).exists()]
    outputs = [Output(option, path) for option, path in (("--json", options.json_path), ("--csv", options.csv_path))
               if path is not None]
    if options.profile_dir is not None:
        outputs.append(Output("--profile", options.profile_dir, folder=True))
    return tuple(inputs), tuple(outputs)


def plan_bench(options: BenchOptions, *, available: int | None = None) -> BenchPlan:
    """-> the plan; InputError for contradicting options, a bad size, a run or batch given twice, or a row that
    does not fit in ``available`` bytes (default: what the machine has now), a number out of its option's range or
    an unknown choice. Nothing is loaded or written."""
    options = _checked(options)
    check_conflicts(options)
    mode = "live" if options.live else "train" if options.train else "rows"
    if mode == "train":
        runs = plan_runs(options.resolutions or (DEFAULT_CROP,), None, "DenseMapNet")
    else:
        runs = [] if mode == "live" else plan_runs(options.resolutions, options.preset, options.model)
    batches = options.batches or ((4,) if mode == "train" else (1,))
    _check_once(runs, batches)
    job = "training" if mode == "train" else "inference"
    for run in runs:
        for batch in batches:
            check_memory(job, run.width, run.height, batch=batch * (options.streams or 1), available=available,
                         hint=MEMORY_HINT)
    budget = Budget(warmup=min(options.warmup, 2) if mode == "train" else options.warmup, iterations=options.iters,
                    seconds=options.seconds)
    paths = _paths(options, runs if mode == "rows" else [])
    return BenchPlan(mode, tuple(runs), tuple(batches), budget, options, *paths)
