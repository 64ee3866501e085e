"""dmn-eval's options -> a checked plan: every conflict between options is refused here, before any file is read."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dmn_runtime.errors import InputError
from dmn_runtime.registry import BUNDLED, DEFAULT_MODEL
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.paths import Input, Output

from dmn_eval.datasets import NONOCCLUDED_FORMATS

RENDER_PASSES = ("clean", "final")
PASS_FORMATS = ("sceneflow", "sintel")  # the layouts rendered in more than one pass


@dataclass(frozen=True)
class EvalOptions:
    """What the command line gave (click's parameter names)."""
    format_name: str
    root: Path
    models: tuple[str, ...] = ()
    baseline: str | None = None
    max_images: int | None = None
    noc: bool = False
    render_pass: str | None = None
    kitti_crop: bool = False
    scale: float = 1.0
    provider: str = "auto"
    threads: int | None = None
    json_path: Path | None = None


@dataclass(frozen=True)
class EvalPlan:
    """A run dmn-eval can make: its models (bundled names or paths), what it reads and what it writes."""
    format_name: str
    root: Path
    models: tuple[str, ...]
    baseline: str | None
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


def plan_eval(options: EvalOptions) -> EvalPlan:
    """-> the plan; InputError for options that contradict each other (nothing is read here)."""
    if options.noc and options.format_name not in NONOCCLUDED_FORMATS:
        raise InputError(f"--noc: the {options.format_name} layout has no non-occluded masks "
                         f"(those that do: {', '.join(NONOCCLUDED_FORMATS)})")
    if options.render_pass is not None and options.format_name not in PASS_FORMATS:
        raise InputError(f"--pass: the {options.format_name} layout has one rendering pass (--pass goes with "
                         f"{', '.join(PASS_FORMATS)})")
    models = options.models or (DEFAULT_MODEL,)
    repeated = next((model for index, model in enumerate(models) if model in models[:index]), None)
    if repeated is not None:
        raise InputError(f"--model {one_line(repeated)} is given twice")
    inputs = (Input("--root", options.root),
              *(Input("--model", Path(model)) for model in models if model not in BUNDLED))
    outputs = () if options.json_path is None else (Output("--json", options.json_path),)
    return EvalPlan(options.format_name, options.root, models, options.baseline, options.max_images, options.noc,
                    options.render_pass or "clean", options.kitti_crop, options.scale, options.provider,
                    options.threads, options.json_path, inputs, outputs)
