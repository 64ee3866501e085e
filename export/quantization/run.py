"""dmn-quantize's run of a checked plan (``plan.plan_quantize``): the source model and the calibration data
read, every output checked against them (``validation.paths``: never onto the source), then quantized."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dmn_runtime.inputs.sources import side_inputs
from dmn_runtime.validation.paths import Input, check_paths

from dmn_export.options import Report
from dmn_export.quantization.plan import QuantizePlan
from dmn_export.quantization.quantize import (CalibrationSet, QuantizationError, QuantizeReport, check_options,
                                              conv_nodes, default_fp32_nodes, held_out_scenes,
                                              node_sensitivity, pairs_calibration, quantize_model,
                                              quantize_selected, read_fp32_model, scene_disparity,
                                              synthetic_calibration)


@dataclass(frozen=True)
class Quantized:
    """A written int8 model: its file, the source's name, the quantizer's report and what it calibrated on."""
    output: Path
    name: str
    report: QuantizeReport
    calibration: CalibrationSet


def _calibration_pairs(plan: QuantizePlan):
    """The user's pairs (a list file, or two folders/patterns) -> (pairs, origin); None for procedural scenes."""
    from dmn_runtime.inputs.pairs import image_pairs, list_pairs
    from dmn_runtime.registry import sample_file

    options = plan.options
    if not plan.user_pairs:
        return None
    listed = options.calibration_list
    pairs, problems = (list_pairs(listed) if listed is not None
                       else image_pairs(options.calibration_left, options.calibration_right))
    if problems:
        raise QuantizationError(f"{len(problems)} calibration pair(s) cannot be used, first: {problems[0]}")
    if not pairs:
        raise QuantizationError(f"{listed or options.calibration_left}: no calibration pairs")
    # The bundled sample is one of the accuracy budget's evaluation pairs: calibrating on it would hide errors.
    samples = sample_file("left.png").parent.resolve()
    for pair in pairs:
        if any(path.resolve().parent == samples for path in pair.paths):
            raise QuantizationError(f"{pair.label}: the bundled sample is an evaluation pair, not calibration data")
    return pairs, str(listed or f"{options.calibration_left}, {options.calibration_right}")


def _fp32_nodes(plan: QuantizePlan, proto) -> tuple[str, ...]:
    """The Conv nodes kept fp32: every one but --int8-node's, --fp32-node's, or the default list."""
    options = plan.options
    if options.int8_nodes:
        check_options(proto, options.method, tuple(name for name in options.int8_nodes if name not in conv_nodes(proto)))
        return tuple(name for name in conv_nodes(proto) if name not in options.int8_nodes)
    fp32_nodes = options.fp32_nodes or default_fp32_nodes(proto)
    check_options(proto, options.method, fp32_nodes)
    return fp32_nodes


def _inputs(source: Path, plan: QuantizePlan, user_pairs) -> list[Input]:
    """What the run reads: the source model, the calibration list or folders, and each calibration image."""
    options = plan.options
    inputs = [Input("MODEL", source)]
    if options.calibration_list is not None:
        inputs.append(Input("--calibration-list", Path(options.calibration_list)))
    for option, value in (("--calibration-left", options.calibration_left),
                          ("--calibration-right", options.calibration_right)):
        if value is not None:  # a folder or pattern of images, read as dmn-infer reads one
            inputs += side_inputs(option, str(value))
    pairs = user_pairs[0] if user_pairs else []
    return inputs + [Input("calibration", path) for pair in pairs for path in pair.files]


def run_quantize(plan: QuantizePlan, *, report: Report) -> Quantized:
    """Quantize the plan's model to its output, ``report`` taking the --sensitivity lines and the selection; the
    model is first held to the runtime's check at load (``dmn_runtime.load_model``), before any calibration."""
    from dmn_runtime.model import load_model
    from dmn_runtime.registry import resolve_model

    options = plan.options
    source = resolve_model(options.model)
    proto, metadata = read_fp32_model(source)
    # the runtime's check at load (exact fp32, the quantizer's reference): never an int8 model of one it refuses
    model = load_model(source, provider="cpu", backend="onnxruntime", precision="fp32")
    width, height = plan.width, plan.height
    model.check_shape(1, width, height, hint=f"calibrate a static model at its size: --calibration-size "
                                             f"{metadata.static_size}")
    fp32_nodes = _fp32_nodes(plan, proto)
    user_pairs = _calibration_pairs(plan)
    check_paths(_inputs(source, plan, user_pairs), [plan.output])
    scene_max = options.calibration_max_disparity or scene_disparity(metadata.max_disparity, width)
    if user_pairs is None:
        calibration = synthetic_calibration(metadata.in_channels, plan.count, width, height, scene_max,
                                            seed=options.seed)
    else:
        calibration = pairs_calibration(*user_pairs, metadata.in_channels, width, height)
    held_out = (held_out_scenes(metadata.in_channels, width, height, scene_max, seed=options.seed)
                if options.sensitivity or options.select else None)
    if options.sensitivity:
        for node, mean, off in node_sensitivity(source, calibration, held_out, method=options.method):
            report(f"{node}: mean {mean:.3f} px, {off * 100:.2f} % > 1 px (only this node int8)")
    if options.select:
        chosen, result = quantize_selected(source, options.output, calibration, held_out, method=options.method,
                                           fp32_nodes=fp32_nodes)
        report(f"selected int8: {', '.join(chosen)}")
    else:
        result = quantize_model(source, options.output, calibration, method=options.method, fp32_nodes=fp32_nodes)
    return Quantized(options.output, metadata.name, result, calibration)
