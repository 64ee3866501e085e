"""dmn-quantize's options, as plain data, and the pure function that checks them into a plan: the rules
between options, the calibration size (the one WxH syntax) and the output's suffix, before any model is read."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from dmn_runtime.options import Option, checked, choice, disparity_scale, flag, number, path
from dmn_runtime.validation.numbers import MAX_SEED
from dmn_runtime.validation.paths import Output, check_suffix
from dmn_runtime.validation.sizes import parse_size

from dmn_export.quantization.quantize import (CALIBRATION_COUNT, CALIBRATION_HEIGHT, CALIBRATION_WIDTH,
                                              MAX_CALIBRATION_PAIRS, METHODS, QuantizationError)


@dataclass(frozen=True, kw_only=True)
class QuantizeOptions:
    """dmn-quantize's command line, as given (None = not given), each option declared once (``dmn_runtime.options``):
    the click command is built from this record and ``plan_quantize`` checks it (``options.checked``)."""
    model: str = Option(flag="MODEL", required=True).field()
    output: Path = path("OUTPUT", "", required=True).field()
    method: str = choice("--method", METHODS, default="minmax", show_default=True, help="Calibration method.").field()
    fp32_nodes: tuple[str, ...] = Option(
        flag="--fp32-node", multiple=True, metavar="NODE",
        help="Conv node kept fp32, repeatable; replaces the default list (see docs/PERFORMANCE.md).").field()
    int8_nodes: tuple[str, ...] = Option(
        flag="--int8-node", multiple=True, metavar="NODE",
        help="Quantize only these Conv nodes, repeatable (instead of --fp32-node).").field()
    select: bool = flag("--select", "Choose the int8 nodes: the costliest first, each kept where held-out procedural "
                                    "scenes stay within half the accuracy budget.").field()
    calibration_count: int | None = number(
        "--calibration-count", minimum=1, maximum=MAX_CALIBRATION_PAIRS, whole=True,
        help=f"Procedural scenes to calibrate on. [default: {CALIBRATION_COUNT}]").field()
    calibration_size: str = Option(flag="--calibration-size", default=f"{CALIBRATION_WIDTH}x{CALIBRATION_HEIGHT}",
                                   show_default=True, metavar="WxH",
                                   help="Calibration input size (user pairs are resized to it).").field()
    calibration_max_disparity: float | None = disparity_scale(
        "--calibration-max-disparity",
        "Largest disparity of the procedural scenes in px. [min(model max, width / 4)]").field()
    seed: int = number("--seed", minimum=0, maximum=MAX_SEED, whole=True, default=0, show_default=True,
                       help="Seed of the procedural scenes.").field()
    calibration_list: Path | None = path("--calibration-list", "Calibrate on your own unlabelled pairs instead: a "
                                                               "file of 'left right' lines.").field()
    calibration_left: str | None = Option(flag="--calibration-left", metavar="DIR|GLOB",
                                          help="... or left images, paired by name.").field()
    calibration_right: str | None = Option(flag="--calibration-right", metavar="DIR|GLOB",
                                           help="... with these right images.").field()
    sensitivity: bool = flag("--sensitivity", "First print each Conv node's error when it alone is quantized "
                                              "(held-out procedural scenes).").field()


@dataclass(frozen=True)
class QuantizePlan:
    options: QuantizeOptions
    width: int   # calibration size, px
    height: int
    count: int   # procedural scenes (unused with the user's pairs)
    output: Output

    @property
    def user_pairs(self) -> bool:
        return self.options.calibration_list is not None or self.options.calibration_left is not None


# (broken, message): the rules between options, in the order they are checked.
RULES: tuple[tuple[Callable[[QuantizeOptions], bool], str], ...] = (
    (lambda o: bool(o.int8_nodes) and bool(o.fp32_nodes or o.select),
     "--int8-node names the nodes to quantize: not with --fp32-node or --select"),
    (lambda o: o.calibration_list is not None and bool(o.calibration_left or o.calibration_right),
     "--calibration-list or --calibration-left/--calibration-right, not both"),
    (lambda o: (o.calibration_left is None) != (o.calibration_right is None),
     "--calibration-left and --calibration-right go together"),
    (lambda o: o.calibration_count is not None and (o.calibration_list is not None or o.calibration_left is not None),
     "--calibration-count sets the procedural scenes: your pairs are all used"),
)


def plan_quantize(options: QuantizeOptions) -> QuantizePlan:
    """Options -> the plan; QuantizationError (InputError for a number, the size or the suffix) naming the first
    broken rule. Pure: reads no file (the model and the calibration files are checked by the run)."""
    options = checked(options)
    output = Output("ONNX", options.output, suffixes=(".onnx",))
    check_suffix(output)
    for broken, message in RULES:
        if broken(options):
            raise QuantizationError(message)
    width, height = parse_size(options.calibration_size, "--calibration-size")
    count = CALIBRATION_COUNT if options.calibration_count is None else options.calibration_count
    return QuantizePlan(options, width, height, count, output)
