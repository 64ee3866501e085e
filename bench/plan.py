"""dmn-bench's options -> a checked plan: options that contradict each other, the sizes (WxH) and every row's memory
are refused here, before a model is loaded or a buffer allocated."""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from dmn_export.training.config import PRECISIONS as TRAINING_PRECISIONS  # plain data: no torch at import
from dmn_runtime.backends.choice import Request, check_combination, check_stream_threads
from dmn_runtime.errors import InputError
from dmn_runtime.options import (BACKEND, CAMERAS, CAPTURES, PRECISION, PROVIDER, REALTIME, THREADS, TIMEOUT, Option,
                                 checked, choice, flag, number, path, streams)
from dmn_runtime.io.reports import report_output
from dmn_runtime.registry import BUNDLED, BUNDLED_INT8, DEFAULT_MODEL, model_inputs
from dmn_runtime.validation.choices import check_given_once, first_repeated
from dmn_runtime.validation.memory import check_memory
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.paths import Input, Output
from dmn_runtime.validation.sizes import parse_size

from dmn_bench.presets import PRESETS, claim_for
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
TRAIN_PRECISIONS = tuple(precision for precision in TRAINING_PRECISIONS if precision != "auto")

# The options dmn-bench shares with the benchmark's scripts (python -m dmn_bench.<script>): one bound each.
RESOLUTIONS = Option(flag="--res", multiple=True, metavar="WxH", help="Resolution, repeatable (e.g. 1024x436).")
WARMUP = number("--warmup", minimum=0, maximum=MAX_WARMUP, whole=True, default=3, show_default=True)
DEFAULT_SECONDS = 5.0  # dmn-bench's timing budget where neither --seconds nor --iters is given
ITERS = number("--iters", minimum=1, maximum=MAX_ITERS, whole=True, help="Timed calls (instead of --seconds).")


def seconds_option(help: str, default: float | None = 5.0) -> Option:
    """--seconds: a timing's budget, above 0 and at most MAX_SECONDS (None: not given, where --iters may be)."""
    return number("--seconds", minimum=0, maximum=MAX_SECONDS, min_open=True, default=default,
                  show_default=default is not None, help=help)


@dataclass(frozen=True, kw_only=True)
class BenchOptions:
    """dmn-bench's command line, as given, each option declared once (``dmn_runtime.options``): the click command is
    built from this record and ``plan_bench`` checks it (``options.checked``), as given there or to the API."""
    resolutions: tuple[str, ...] = RESOLUTIONS.field()
    preset: str | None = choice("--preset", PRESET_CHOICES, help="The paper's resolutions with their models.").field()
    model: str | None = Option(flag="--model", metavar="NAME|PATH", help="Model for every resolution.").field()
    provider: str = PROVIDER.field()
    backend: str = BACKEND.field()
    precision: str = PRECISION.field()
    streams: int | str | None = streams("Each dmn row").field()
    batches: tuple[int, ...] = number("--batch", minimum=1, maximum=MAX_BATCH, whole=True, multiple=True,
                                      help="Batch size, repeatable. [1]").field()
    threads: int | None = replace(THREADS, help="Intra-op threads. [ORT default]").field()
    warmup: int = WARMUP.field()
    iters: int | None = ITERS.field()
    seconds: float | None = seconds_option(f"Time each row (or the live input) for this long (not with --iters). "
                                           f"[default: {DEFAULT_SECONDS:g}]", default=None).field()
    compare: tuple[str, ...] = choice(
        "--compare", COMPARE, multiple=True,
        help="Extra rows: naive (legacy export of the plain port), torch (eager), sgbm (OpenCV), variants (every "
             "explicit --backend/--precision that runs here, beside the default's row).").field()
    files: bool = flag("--files", "Also time dmn-infer's pipeline on PNG pairs in a temporary folder (read, run, KITTI "
                                  "PNGs written): the dmn-files rows, pairs/s end to end.").field()
    json_path: Path | None = path("--json", "Write the report as JSON.").field()
    csv_path: Path | None = path("--csv", "Write the rows as CSV.").field()
    no_peak: bool = flag("--no-peak", "Skip the numpy SGEMM measurement of the CPU's practical peak.").field()
    profile_dir: Path | None = path(
        "--profile", "Also profile each resolution per layer on both backends (ONNX Runtime fp32; OpenVINO in the "
                     "default's precision): print the tables (time, multiply-adds, GFLOP/s, share of the frame) and "
                     "write them and ONNX Runtime's trace here.").field()
    train: bool = flag("--train", "Time training steps instead: samples/s at each --res as the crop WxH (needs the "
                                  "export extra).").field()
    train_precisions: tuple[str, ...] = choice(
        "--train-precision", TRAIN_PRECISIONS, multiple=True,
        help="With --train, repeatable. [fp32, and bf16 where the device has it]").field()
    cameras: tuple[int, ...] = CAMERAS.field()
    captures: tuple[str, ...] = CAPTURES.field()
    realtime: bool = REALTIME.field()
    timeout: float | None = TIMEOUT.field()
    sbs: bool = flag("--sbs", "The one live stream is side-by-side (left half, right half).").field()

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
    """The options, as given -> every value checked and typed by its spec (``options.checked``, once), and the
    variant asked for runs on the provider; InputError (OptionError for a value its option refuses) otherwise."""
    options = checked(options)
    if not options.train:  # --train's provider is torch's (check_conflicts)
        check_combination(Request(options.backend, options.precision, options.provider))
    check_stream_threads(options.streams, options.threads)
    return options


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
    if options.iters is not None and options.seconds is not None:
        raise InputError(f"--iters {options.iters} and --seconds {options.seconds:g}: give one (--iters times that "
                         "many calls, --seconds as many as fit in that time)")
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


def _check_once(runs: list[Run], options: BenchOptions, batches: tuple[int, ...]) -> None:
    """InputError for a run or a batch size given twice (two rows of one thing, a profile written over), named by
    the options that gave it: --res twice (as written, 64x32 and 64X32 alike), or --res and --preset. The runs of
    --res are the last of ``runs`` (``plan_runs``)."""
    check_given_once([run.resolution for run in runs[len(runs) - len(options.resolutions):]], "--res")
    repeated = first_repeated((run.resolution, run.model) for run in runs)
    if repeated is not None:
        raise InputError(f"{repeated[0]} with {one_line(repeated[1])} is in the plan twice (--res and --preset "
                         f"{options.preset})")
    check_given_once(batches, "--batch")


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
    outputs = [report_output(option, path) for option, path in (("--json", options.json_path),
                                                                 ("--csv", options.csv_path))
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
    _check_once(runs, options, batches)
    job = "training" if mode == "train" else "inference"
    for run in runs:
        for batch in batches:
            check_memory(job, run.width, run.height, batch=batch * (options.streams or 1), available=available,
                         hint=MEMORY_HINT)
    budget = Budget(warmup=min(options.warmup, 2) if mode == "train" else options.warmup, iterations=options.iters,
                    seconds=DEFAULT_SECONDS if options.seconds is None else options.seconds)
    paths = _paths(options, runs if mode == "rows" else [])
    return BenchPlan(mode, tuple(runs), tuple(batches), budget, options, *paths)
