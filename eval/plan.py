"""dmn-eval's options -> a checked plan: every conflict between options is refused here, before any file is read."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dmn_runtime.backends.choice import Request, check_request
from dmn_runtime.errors import InputError
from dmn_runtime.extras import require_modules
from dmn_runtime.registry import DEFAULT_MODEL, model_inputs
from dmn_runtime.validation.choices import check_choice, check_given_once
from dmn_runtime.validation.numbers import check_optional, check_scale, check_threads
from dmn_runtime.validation.paths import Input, Output

from dmn_eval.datasets import FORMATS, NONOCCLUDED_FORMATS

RENDER_PASSES = ("clean", "final")
PASS_FORMATS = ("sceneflow", "sintel")  # the layouts rendered in more than one pass
# StereoSGBM rows: holes scored as errors, holes filled along their row (sgbm.fill_holes), or only SGBM's valid
# pixels scored; each row says its density.
BASELINES = ("sgbm", "sgbm-filled", "sgbm-valid")
PLOT_SUFFIXES = (".png",)
MAX_IMAGES = 10 ** 9  # --max-images
MAX_ADAPT_MINUTES = 24 * 60.0  # --adapt-minutes: a day per scene, as dmn-adapt's --minutes


@dataclass(frozen=True)
class EvalOptions:
    """What the command line gave (click's parameter names)."""
    format_name: str
    root: Path
    models: tuple[str, ...] = ()
    baselines: tuple[str, ...] = ()
    max_images: int | None = None
    noc: bool = False
    render_pass: str | None = None
    kitti_crop: bool = False
    scale: float = 1.0
    provider: str = "auto"
    backend: str = "auto"
    precision: str = "auto"
    threads: int | None = None
    json_path: Path | None = None
    confidence: bool = False
    plot_path: Path | None = None
    adapt_minutes: float | None = None


@dataclass(frozen=True, kw_only=True)
class EvalPlan:
    """A run dmn-eval can make: its models (bundled names or paths) and baselines, what it reads and what it
    writes; with ``confidence`` each model row has its sparsification curve (drawn into ``plot_path``)."""
    format_name: str
    root: Path
    models: tuple[str, ...]
    baselines: tuple[str, ...]
    max_images: int | None
    noc: bool
    render_pass: str
    kitti_crop: bool
    scale: float
    provider: str
    threads: int | None
    json_path: Path | None
    inputs: tuple[Input, ...]
    outputs: tuple[Output, ...]
    confidence: bool = False
    plot_path: Path | None = None
    request: Request = Request()  # the models' --backend, --precision and --provider
    adapt_minutes: float | None = None  # the online protocol: each model adapted on each scene's two images first


def _numbers(options: EvalOptions) -> tuple[int | None, float, int | None]:
    """(max_images, scale, threads) held to the bounds their click options have (the API gets no click)."""
    return (check_optional(options.max_images, "--max-images", minimum=1, maximum=MAX_IMAGES, whole=True),
            check_scale(options.scale), check_threads(options.threads))


def _check_options(options: EvalOptions) -> None:
    """The rules between options; InputError for the first they break."""
    check_choice(options.format_name, "--format", FORMATS)
    check_request(Request(options.backend, options.precision, options.provider))
    if options.render_pass is not None:
        check_choice(options.render_pass, "--pass", RENDER_PASSES)
    if options.noc and options.format_name not in NONOCCLUDED_FORMATS:
        raise InputError(f"--noc: the {options.format_name} layout has no non-occluded masks "
                         f"(those that do: {', '.join(NONOCCLUDED_FORMATS)})")
    if options.render_pass is not None and options.format_name not in PASS_FORMATS:
        raise InputError(f"--pass: the {options.format_name} layout has one rendering pass (--pass goes with "
                         f"{', '.join(PASS_FORMATS)})")
    check_given_once(options.models, "--model")
    check_given_once(options.baselines, "--baseline")
    for name in options.baselines:
        check_choice(name, "--baseline", BASELINES)
    if options.plot_path is not None:
        if not options.confidence:
            raise InputError("--plot draws the sparsification curves of --confidence: give --confidence")
        require_modules("--plot", "plot", "matplotlib")
    if options.adapt_minutes is not None:
        from dmn_eval.adaptation import check_adapt_available

        check_optional(options.adapt_minutes, "--adapt-minutes", minimum=0, min_open=True, maximum=MAX_ADAPT_MINUTES)
        check_adapt_available()


def plan_eval(options: EvalOptions) -> EvalPlan:
    """-> the plan; InputError for options that contradict each other, an unknown choice or a number out of its
    option's range (nothing is read here)."""
    _check_options(options)
    max_images, scale, threads = _numbers(options)
    models = options.models or (DEFAULT_MODEL,)
    inputs = (Input("--root", options.root),
              *(entry for model in models for entry in model_inputs("--model", model, precision=options.precision)))
    outputs = (*(() if options.json_path is None else (Output("--json", options.json_path),)),
               *(() if options.plot_path is None else (Output("--plot", options.plot_path,
                                                              suffixes=PLOT_SUFFIXES),)))
    return EvalPlan(format_name=options.format_name, root=options.root, models=models, baselines=options.baselines,
                    max_images=max_images, noc=options.noc, render_pass=options.render_pass or "clean",
                    kitti_crop=options.kitti_crop, scale=scale, provider=options.provider, threads=threads,
                    json_path=options.json_path, inputs=inputs, outputs=outputs, confidence=options.confidence,
                    plot_path=options.plot_path, request=Request(options.backend, options.precision, options.provider),
                    adapt_minutes=None if options.adapt_minutes is None else float(options.adapt_minutes))
