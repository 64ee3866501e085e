"""The exported files in other runtimes, as a user without this package would run them (docs/PORTABILITY.md).

``python -m dmn_bench.portability DYNAMIC.onnx STATIC.onnx --seconds 5`` runs the bundled sample pair, resized to
the static file's size, through each runtime this environment has (plain ONNX Runtime, OpenVINO, OpenCV's DNN
module) on both files, and prints one table row each: whether it runs, its largest difference from dmn-infer (the
runtime's ONNX Runtime session on the dynamic file) and its calls per second, beside dmn-infer's in the same run.
"""
from __future__ import annotations

import importlib.util
import time
from pathlib import Path
from typing import Callable

import click
import cv2
import numpy as np

from dmn_runtime.cli.common import COMMAND_SETTINGS, FiniteFloat, reports_errors
from dmn_runtime.contract import ModelMetadata
from dmn_runtime.errors import InputError
from dmn_runtime.io.images import read_image
from dmn_runtime.model import load_model
from dmn_runtime.preprocess import prepare_pair
from dmn_runtime.registry import sample_file
from dmn_runtime.validation.messages import one_line

Runner = Callable[[np.ndarray, np.ndarray], np.ndarray]  # float32 [1, C, H, W] pair -> disparity [.., H, W] in px


def onnxruntime_runner(path: Path) -> tuple[str, Runner]:
    import onnxruntime

    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return f"ONNX Runtime {onnxruntime.__version__}", lambda left, right: session.run(
        None, {"left": left, "right": right})[0]


def openvino_runner(path: Path) -> tuple[str, Runner]:
    import openvino

    compiled = openvino.Core().compile_model(str(path), "CPU")
    return f"OpenVINO {openvino.__version__.split('-')[0]}", lambda left, right: compiled(
        {"left": left, "right": right})[0]


def opencv_runner(path: Path) -> tuple[str, Runner]:
    net = cv2.dnn.readNetFromONNX(str(path))

    def run(left: np.ndarray, right: np.ndarray) -> np.ndarray:
        net.setInput(left, "left")
        net.setInput(right, "right")
        return net.forward()
    return f"OpenCV {cv2.__version__} DNN", run


RUNTIMES = {"onnxruntime": onnxruntime_runner, "openvino": openvino_runner, "cv2": opencv_runner}


def calls_per_second(call: Callable[[], object], seconds: float) -> float:
    """Calls of ``call`` per second over ``seconds`` (at least 3 calls), after one warm-up call."""
    call()
    calls, start = 0, time.perf_counter()
    while calls < 3 or time.perf_counter() - start < seconds:
        call()
        calls += 1
    return calls / (time.perf_counter() - start)


def row(runtime: str, kind: str, path: Path, inputs: tuple[np.ndarray, np.ndarray], expected: np.ndarray,
        max_disparity: float, seconds: float) -> str:
    """One table row: the runtime on the file, or the first line of why it does not run it."""
    try:
        name, run = RUNTIMES[runtime](path)
        error = float(np.abs(np.asarray(run(*inputs)).reshape(expected.shape) - expected).max())
        hz = calls_per_second(lambda: run(*inputs), seconds)
    except (cv2.error, RuntimeError, ValueError) as failure:  # each runtime's own refusal of a graph
        message = next((line for line in str(failure).splitlines() if "error" in line.lower()), str(failure))
        return f"| {runtime} | {kind} | fails: {one_line(message.strip())[:160]} | | |"
    return f"| {name} | {kind} | runs | {error:.2g} px ({error / max_disparity:.2g}) | {hz:.2f} |"


@click.command(**COMMAND_SETTINGS)
@click.argument("dynamic", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.argument("static", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--seconds", type=FiniteFloat(0, 600, min_open=True), default=5.0, show_default=True,
              help="Time each runtime on each file for this long.")
@reports_errors
def main(dynamic: Path, static: Path, seconds: float) -> None:
    """The sample pair at STATIC's size through every runtime here, on DYNAMIC and STATIC (one model's exports)."""
    model = load_model(dynamic, provider="cpu")
    shape = load_model(static, provider="cpu").metadata.static_shape
    if shape is None or shape[0] != 1:
        raise InputError(f"{static}: not a static export of batch 1 (dmn-export --static WxH)")
    images = [cv2.resize(read_image(sample_file(name)), (shape[2], shape[1]), interpolation=cv2.INTER_AREA)
              for name in ("left.png", "right.png")]
    expected = model.predict(*images)
    inputs = tuple(array[None] for array in prepare_pair(*images, model.metadata.in_channels))
    metadata: ModelMetadata = model.metadata
    click.echo(f"{metadata.name}, the sample pair resized to {shape[2]}x{shape[1]}; dmn-infer (ONNX Runtime "
               f"session of the runtime, dynamic file): {calls_per_second(lambda: model.run_arrays(*inputs), seconds):.2f} Hz")
    click.echo("| runtime | file | result | max difference from dmn-infer (of the max disparity) | Hz |")
    click.echo("| --- | --- | --- | --- | --- |")
    for runtime in (name for name in RUNTIMES if importlib.util.find_spec(name) is not None):
        for kind, path in (("dynamic", dynamic), ("static", static)):
            click.echo(row(runtime, kind, path, inputs, expected, metadata.max_disparity, seconds))


if __name__ == "__main__":
    main()
