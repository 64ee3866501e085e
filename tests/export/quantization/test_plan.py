from pathlib import Path

import pytest

from dmn_export.quantization.plan import QuantizeOptions, plan_quantize
from dmn_export.quantization.quantize import QuantizationError
from dmn_runtime.errors import InputError, OutputError
from dmn_runtime.validation.paths import Output


def options(**changes) -> QuantizeOptions:
    return QuantizeOptions(**{"model": "synthetic", "output": Path("q.onnx"), **changes})


@pytest.mark.parametrize("changes, message", [
    ({"output": Path("q.txt")}, "q.txt: ONNX output must end in .onnx"),
    ({"int8_nodes": ("a",), "fp32_nodes": ("b",)},
     "--int8-node names the nodes to quantize: not with --fp32-node or --select"),
    ({"int8_nodes": ("a",), "select": True},
     "--int8-node names the nodes to quantize: not with --fp32-node or --select"),
    ({"calibration_list": Path("p.txt"), "calibration_left": "l/"},
     "--calibration-list or --calibration-left/--calibration-right, not both"),
    ({"calibration_list": Path("p.txt"), "calibration_right": "r/"},
     "--calibration-list or --calibration-left/--calibration-right, not both"),
    ({"calibration_left": "l/"}, "--calibration-left and --calibration-right go together"),
    ({"calibration_right": "r/"}, "--calibration-left and --calibration-right go together"),
    ({"calibration_list": Path("p.txt"), "calibration_count": 3},
     "--calibration-count sets the procedural scenes: your pairs are all used"),
    ({"calibration_size": "448"}, "--calibration-size must be WIDTHxHEIGHT (e.g. 1024x436), got '448'"),
    ({"calibration_size": "256x448x3"}, "--calibration-size must be WIDTHxHEIGHT (e.g. 1024x436), got '256x448x3'"),
    ({"calibration_size": "448x4"}, "--calibration-size 448x4 is below the model's minimum of 8x8"),
    ({"calibration_count": 0}, "--calibration-count must be >= 1 and <= 10000, got 0"),
    ({"calibration_count": 10_001}, "--calibration-count must be >= 1 and <= 10000, got 10001"),
    ({"calibration_max_disparity": float("inf")}, "--calibration-max-disparity must be a finite number, got inf"),
    ({"calibration_max_disparity": 1e7},
     "--calibration-max-disparity must be >= 0.00390625 and <= 1e+06, got 1e+07"),
    ({"seed": -1}, "--seed must be >= 0 and <= 4294967295, got -1"),
    ({"seed": 2 ** 32}, "--seed must be >= 0 and <= 4294967295, got 4294967296"),
])
def test_each_broken_rule_is_refused_with_its_message(changes, message):
    with pytest.raises((QuantizationError, InputError, OutputError)) as error:
        plan_quantize(options(**changes))
    assert str(error.value) == message


@pytest.mark.parametrize("changes, size, count, user_pairs", [
    ({}, (448, 256), 32, False),
    ({"calibration_size": "48X32", "calibration_count": 2}, (48, 32), 2, False),
    ({"calibration_list": Path("p.txt")}, (448, 256), 32, True),
    ({"calibration_left": "l/*.png", "calibration_right": "r/"}, (448, 256), 32, True),
])
def test_the_plan_holds_the_size_the_count_and_the_output(changes, size, count, user_pairs):
    plan = plan_quantize(options(**changes))
    assert ((plan.width, plan.height), plan.count, plan.user_pairs) == (size, count, user_pairs)
    assert plan.output == Output("ONNX", Path("q.onnx"), suffixes=(".onnx",))
