"""dmn-eval's options -> a checked plan: every conflict between options is refused here, before any file is read."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dmn_runtime.backends.choice import Request, check_combination
from dmn_runtime.errors import InputError
from dmn_runtime.extras import require_modules
from dmn_runtime.options import BACKEND, PRECISION, PROVIDER, Option, checked, choice, flag, number, path
from dmn_runtime.io.reports import report_output
from dmn_runtime.registry import DEFAULT_MODEL, model_inputs
from dmn_runtime.validation.choices import check_given_once
from dmn_runtime.validation.numbers import MAX_SCALE, MAX_THREADS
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


@dataclass(frozen=True, kw_only=True)
class EvalOptions:
    """dmn-eval's command line, as given, each option declared once (``dmn_runtime.options``): the click command is
    built from this record and ``plan_eval`` checks it (``options.checked``), as given there or to the API."""
    format_name: str = choice("--format", FORMATS, required=True, help="The dataset's layout.").field()
    root: Path = path("--root", "The dataset's folder (for --format list: the list file).", required=True).field()
    models: tuple[str, ...] = Option(flag="--model", multiple=True, metavar="NAME|PATH",
                                     help=f"Bundled model or .onnx, repeatable. [default: {DEFAULT_MODEL}]").field()
    baselines: tuple[str, ...] = choice(
        "--baseline", BASELINES, multiple=True,
        help="Add OpenCV StereoSGBM as a row, repeatable: sgbm (holes count as errors), sgbm-filled (holes filled "
             "along their row), sgbm-valid (only the pixels SGBM matched are scored).").field()
    max_images: int | None = number("--max-images", minimum=1, maximum=MAX_IMAGES, whole=True).field()
    noc: bool = flag("--noc", f"Score non-occluded pixels only ({', '.join(NONOCCLUDED_FORMATS)}).").field()
    render_pass: str | None = choice("--pass", RENDER_PASSES,
                                     help="SceneFlow and Sintel rendering pass. [default: clean]").field()
    kitti_crop: bool = flag("--kitti-crop", "Evaluate the paper's 1224x200 crop (bottom rows, centred).").field()
    scale: float = number("--scale", minimum=0, maximum=MAX_SCALE, min_open=True, default=1.0, show_default=True,
                          help="Run the network at this fraction of the image size (disparity stays in full-size "
                               "px).").field()
    provider: str = PROVIDER.field()
    backend: str = BACKEND.field()
    precision: str = PRECISION.field()
    threads: int | None = number("--threads", minimum=1, maximum=MAX_THREADS, whole=True).field()
    json_path: Path | None = path("--json", "Write the report as JSON.").field()
    confidence: bool = flag("--confidence", "Each model's left-right confidence (a batch of 2 per pair): its "
                                            "sparsification curve, AUC and the optimal AUC per row.").field()
    plot_path: Path | None = path("--plot", f"Draw the sparsification curves with --confidence "
                                            f"({', '.join(PLOT_SUFFIXES)}; the plot extra).").field()
    adapt_minutes: float | None = number(
        "--adapt-minutes", minimum=0, maximum=MAX_ADAPT_MINUTES, min_open=True, metavar="M",
        help="The online protocol: also adapt each model on each scene's two images alone (dmn-adapt, M minutes; "
             "never the truth) and score the adapted model, a row per model (the export extra).").field()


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


def _check_options(options: EvalOptions) -> None:
    """The rules between options, each value checked; InputError for the first they break."""
    check_combination(Request(options.backend, options.precision, options.provider))
    if options.noc and options.format_name not in NONOCCLUDED_FORMATS:
        raise InputError(f"--noc: the {options.format_name} layout has no non-occluded masks "
                         f"(those that do: {', '.join(NONOCCLUDED_FORMATS)})")
    if options.render_pass is not None and options.format_name not in PASS_FORMATS:
        raise InputError(f"--pass: the {options.format_name} layout has one rendering pass (--pass goes with "
                         f"{', '.join(PASS_FORMATS)})")
    check_given_once(options.models, "--model")
    check_given_once(options.baselines, "--baseline")
    if options.plot_path is not None:
        if not options.confidence:
            raise InputError("--plot draws the sparsification curves of --confidence: give --confidence")
        require_modules("--plot", "plot", "matplotlib")
    if options.adapt_minutes is not None:
        from dmn_eval.adaptation import check_adapt_available

        check_adapt_available()


def plan_eval(options: EvalOptions) -> EvalPlan:
    """-> the plan; InputError for options that contradict each other, an unknown choice or a number out of its
    option's range (nothing is read here)."""
    options = checked(options)
    _check_options(options)
    models = options.models or (DEFAULT_MODEL,)
    inputs = (Input("--root", options.root),
              *(entry for model in models for entry in model_inputs("--model", model, precision=options.precision)))
    outputs = (*(() if options.json_path is None else (report_output("--json", options.json_path),)),
               *(() if options.plot_path is None else (Output("--plot", options.plot_path,
                                                              suffixes=PLOT_SUFFIXES),)))
    return EvalPlan(format_name=options.format_name, root=options.root, models=models, baselines=options.baselines,
                    max_images=options.max_images, noc=options.noc, render_pass=options.render_pass or "clean",
                    kitti_crop=options.kitti_crop, scale=options.scale, provider=options.provider,
                    threads=options.threads,
                    json_path=options.json_path, inputs=inputs, outputs=outputs, confidence=options.confidence,
                    plot_path=options.plot_path, request=Request(options.backend, options.precision, options.provider),
                    adapt_minutes=options.adapt_minutes)
