"""dmn-quantize's options, as plain data, and the pure function that checks them into a plan: the rules
between options, the calibration size (the one WxH syntax) and the output's suffix, before any model is read."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from dmn_runtime.validation.numbers import MAX_SEED, check_max_disparity, check_number
from dmn_runtime.validation.paths import Output, check_suffix
from dmn_runtime.validation.sizes import parse_size

from dmn_export.quantization.quantize import (CALIBRATION_COUNT, CALIBRATION_HEIGHT, CALIBRATION_WIDTH,
                                              MAX_CALIBRATION_PAIRS, QuantizationError)


@dataclass(frozen=True)
class QuantizeOptions:
    """dmn-quantize's options as given (None = not given); ``calibration_count`` None = the default."""
    model: str
    output: Path
    method: str = "minmax"
    fp32_nodes: tuple[str, ...] = ()
    int8_nodes: tuple[str, ...] = ()
    select: bool = False
    calibration_count: int | None = None
    calibration_size: str = f"{CALIBRATION_WIDTH}x{CALIBRATION_HEIGHT}"
    calibration_max_disparity: float | None = None
    seed: int = 0
    calibration_list: Path | None = None
    calibration_left: str | None = None
    calibration_right: str | None = None
    sensitivity: bool = False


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
    output = Output("ONNX", options.output, suffixes=(".onnx",))
    check_suffix(output)
    for broken, message in RULES:
        if broken(options):
            raise QuantizationError(message)
    width, height = parse_size(options.calibration_size, "--calibration-size")
    count = CALIBRATION_COUNT if options.calibration_count is None else options.calibration_count
    check_number(count, "--calibration-count", minimum=1, maximum=MAX_CALIBRATION_PAIRS, whole=True)
    check_number(options.seed, "--seed", minimum=0, maximum=MAX_SEED, whole=True)
    if options.calibration_max_disparity is not None:
        check_max_disparity(options.calibration_max_disparity, "--calibration-max-disparity")
    return QuantizePlan(options, width, height, count, output)
