"""dmn-export's and dmn-convert's options, each declared once (``ExportOptions``, ``ConvertOptions``: their click
commands are built from them), and the pure functions that check them into a plan before any work: every value by
its spec, the static shape, the weights' kind and every output against the inputs. No torch here."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dmn_runtime.contract import MAX_STATIC_BATCH
from dmn_runtime.errors import InputError
from dmn_runtime.options import Option, checked, disparity_scale, flag, number, path
from dmn_runtime.validation.memory import check_memory
from dmn_runtime.validation.paths import Input, Output, check_paths, check_readable_file
from dmn_runtime.validation.sizes import parse_size

from dmn_export.errors import CheckpointError

MEMORY_HINT = "the export runs the network at its static size; choose a smaller --static or --batch"
KERAS_SUFFIXES = (".h5", ".hdf5")

# The options dmn-export and dmn-convert share.
WEIGHTS = path("WEIGHTS", "", required=True)
MAX_DISPARITY = disparity_scale("--max-disparity", "Disparity in px that the network's output 1.0 means; required "
                                                   "for unpublished .h5 files.")
TRAINED_ON = Option(flag="--trained-on", kind="name", help="Training set, for unpublished .h5 files.")


def is_keras_file(path: Path) -> bool:
    """Whether ``path`` names an original Keras weights file (by its suffix, in any case)."""
    return Path(path).suffix.lower() in KERAS_SUFFIXES


@dataclass(frozen=True, kw_only=True)
class ExportOptions:
    """dmn-export's command line, as given (None = not given); ``plan_export`` checks it (``options.checked``)."""
    weights: Path = WEIGHTS.field()
    output: Path = path("OUTPUT", "", required=True).field()
    max_disparity: float | None = MAX_DISPARITY.field()
    trained_on: str | None = TRAINED_ON.field()
    plain: bool = flag("--plain", "Export the layer-for-layer graph instead of the fast rewrite.").field()
    static_size: str | None = Option(
        flag="--static", metavar="WxH",
        help="Fix the input size (and the batch): no shape arithmetic left in the graph, for runtimes that need "
             "static shapes (OpenCV 4 DNN, TensorRT engines); the runtime refuses other sizes.").field()
    batch: int | None = number("--batch", minimum=1, maximum=MAX_STATIC_BATCH, whole=True,
                               help="With --static: the batch the graph is fixed at. [default: 1]").field()


@dataclass(frozen=True, kw_only=True)
class ExportPlan:
    """Checked options and the (N, H, W) a static export fixes (None: symbolic N, H, W)."""
    options: ExportOptions
    static: tuple[int, int, int] | None


@dataclass(frozen=True, kw_only=True)
class ConvertOptions:
    """dmn-convert's command line, as given (None = not given); ``plan_convert`` checks it (``options.checked``)."""
    weights: Path = WEIGHTS.field()
    output: Path = path("OUTPUT", "", required=True).field()
    name: str | None = Option(flag="--name", kind="name", help="Model name stored in the metadata.").field()
    max_disparity: float | None = MAX_DISPARITY.field()
    trained_on: str | None = TRAINED_ON.field()


def plan_static(size: str | None, batch: int | None = None) -> tuple[int, int, int] | None:
    """--static WxH and a checked --batch N -> the (N, H, W) a static export fixes (batch 1 unless given), or None
    for symbolic N, H, W; InputError for a bad size, a --batch without --static, or a size that does not fit in
    memory."""
    if size is None:
        if batch is not None:
            raise InputError("--batch fixes a static model's batch: it goes with --static WxH")
        return None
    width, height = parse_size(size, "--static")
    batch = 1 if batch is None else batch
    check_memory("inference", width, height, batch=batch, hint=MEMORY_HINT)
    return batch, height, width


def _check_weights(weights: Path) -> None:
    """InputError for WEIGHTS that are there but no readable file (a folder is named as one, not as the place of
    the outputs); a missing file is the loader's to name, after the export extra is found."""
    if weights.exists() or weights.is_symlink():
        check_readable_file(weights)


def plan_export(options: ExportOptions) -> ExportPlan:
    """dmn-export's options -> the plan; OptionError, InputError or OutputError naming the first broken rule (the
    weights themselves are read by the run)."""
    options = checked(options)
    static = plan_static(options.static_size, options.batch)
    _check_weights(options.weights)
    check_paths([Input("WEIGHTS", options.weights)], [Output("ONNX", options.output, suffixes=(".onnx",))])
    return ExportPlan(options=options, static=static)


def plan_convert(options: ConvertOptions) -> ConvertOptions:
    """dmn-convert's options -> the same, checked and typed; OptionError, CheckpointError (WEIGHTS is no Keras
    .h5) or InputError/OutputError naming the first broken rule."""
    options = checked(options)
    if not is_keras_file(options.weights):
        raise CheckpointError(f"{options.weights}: expected a Keras .h5 file")
    _check_weights(options.weights)
    check_paths([Input("WEIGHTS", options.weights)], [Output("checkpoint", options.output, suffixes=(".pt",))])
    return options
