"""The exported files in other runtimes, as a user without this package would run them (docs/PORTABILITY.md).

``python -m dmn_bench.portability DYNAMIC.onnx STATIC.onnx --seconds 5`` runs the bundled sample pair, resized to
the static file's size, through each runtime this environment has (plain ONNX Runtime, OpenVINO, OpenCV's DNN
module) on both files, and prints one table row each: whether it runs, its largest difference from dmn-infer (the
runtime's ONNX Runtime session on the dynamic file) and its calls per second, beside dmn-infer's in the same run.
"""
from __future__ import annotations

import importlib.util
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import click
import cv2
import numpy as np

from dmn_runtime.cli.common import COMMAND_SETTINGS, options_of, reports_errors
from dmn_runtime.contract import ModelMetadata
from dmn_runtime.errors import InputError
from dmn_runtime.io.images import read_image
from dmn_runtime.model import load_model
from dmn_runtime.options import checked, path
from dmn_runtime.preprocess import prepare_pair
from dmn_runtime.registry import sample_file
from dmn_runtime.validation.messages import library_reason

from dmn_bench.graph_compare import check_one_model
from dmn_bench.plan import seconds_option

Runner = Callable[[np.ndarray, np.ndarray], np.ndarray]  # float32 [1, C, H, W] pair -> disparity [.., H, W] px


def onnxruntime_runner(path: Path) -> Runner:
    import onnxruntime

    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return lambda left, right: session.run(None, {"left": left, "right": right})[0]


def openvino_runner(path: Path) -> Runner:
    import openvino

    from dmn_runtime.backends.openvino_session import compile_on_cpu

    compiled = compile_on_cpu(openvino.Core(), str(path))
    return lambda left, right: compiled({"left": left, "right": right})[0]


def opencv_runner(path: Path) -> Runner:
    net = cv2.dnn.readNetFromONNX(str(path))

    def run(left: np.ndarray, right: np.ndarray) -> np.ndarray:
        net.setInput(left, "left")
        net.setInput(right, "right")
        return net.forward()
    return run


# module -> (the runtime's name, its runner of a file)
RUNTIMES = {"onnxruntime": ("ONNX Runtime", onnxruntime_runner), "openvino": ("OpenVINO", openvino_runner),
            "cv2": ("OpenCV DNN", opencv_runner)}


def runtime_name(module: str) -> str:
    version = str(importlib.import_module(module).__version__).split("-")[0]
    return f"{RUNTIMES[module][0]} {version}"


ROUNDS = 5  # the runners are timed in alternating rounds, so that a busy machine slows them alike


def failure_line(failure: Exception) -> str:
    """A runtime's refusal of a graph -> one line: ``library_reason``'s (OpenCV's own reason, after its place)."""
    return library_reason(failure, 200)


def runners(paths: dict[str, Path], inputs: tuple[np.ndarray, np.ndarray], expected: np.ndarray):
    """Each runtime here on each file -> (runtime, file kind, its runner or None, max |d - expected| px, or why
    it does not run the file)."""
    found = []
    for module in (name for name in RUNTIMES if importlib.util.find_spec(name) is not None):
        for kind, path in paths.items():
            try:
                run = RUNTIMES[module][1](path)
                error = float(np.abs(np.asarray(run(*inputs)).reshape(expected.shape) - expected).max())
                found.append((runtime_name(module), kind, run, error))
            except (cv2.error, RuntimeError, ValueError) as failure:  # each runtime's own refusal of a graph
                found.append((runtime_name(module), kind, None, failure_line(failure)))
    return found


def rates(calls: list[Callable[[], object]], seconds: float) -> list[float]:
    """Calls per second of each of ``calls`` (after a warm-up call each), timed in ROUNDS alternating rounds of
    ``seconds`` / ROUNDS each, at least one call a round."""
    counts, spent = [0] * len(calls), [0.0] * len(calls)
    for call in calls:
        call()
    for _ in range(ROUNDS):
        for index, call in enumerate(calls):
            start, done = time.perf_counter(), 0
            while done == 0 or time.perf_counter() - start < seconds / ROUNDS:
                call()
                done += 1
            counts[index] += done
            spent[index] += time.perf_counter() - start
    return [count / elapsed for count, elapsed in zip(counts, spent)]


@dataclass(frozen=True, kw_only=True)
class PortabilityOptions:
    """The command line, each option declared once (``dmn_runtime.options``): the click command is built from this
    record and ``main`` checks it once (``options.checked``)."""
    dynamic: Path = path("DYNAMIC", "", required=True).field()
    static: Path = path("STATIC", "", required=True).field()
    seconds: float = seconds_option("Time each runtime on each file for this long.").field()


@click.command(**COMMAND_SETTINGS)
@options_of(PortabilityOptions)
@reports_errors
def main(**given) -> None:
    """The sample pair at STATIC's size through every runtime here, on DYNAMIC and STATIC (one model's exports)."""
    options = checked(PortabilityOptions(**given))
    dynamic, static, seconds = options.dynamic, options.static, options.seconds
    model = load_model(dynamic, provider="cpu", backend="onnxruntime", precision="fp32")  # ONNX Runtime, exact
    static_metadata = load_model(static, provider="cpu", backend="onnxruntime", precision="fp32").metadata
    check_one_model((dynamic, model.metadata), (static, static_metadata), ("DYNAMIC", "STATIC"))
    shape = static_metadata.static_shape
    if shape is None or shape[0] != 1:
        raise InputError(f"{static}: not a static export of batch 1 (dmn-export --static WxH)")
    images = [cv2.resize(read_image(sample_file(name)), (shape[2], shape[1]), interpolation=cv2.INTER_AREA)
              for name in ("left.png", "right.png")]
    expected = model.predict(*images)
    inputs = tuple(array[None] for array in prepare_pair(*images, model.metadata.in_channels))
    metadata: ModelMetadata = model.metadata
    found = runners({"dynamic": dynamic, "static": static}, inputs, expected)
    running = [(name, kind, run, error) for name, kind, run, error in found if run is not None]
    hz = rates([lambda: model.run_arrays(*inputs)] + [lambda run=run: run(*inputs) for _, _, run, _ in running],
               seconds)
    click.echo(f"{metadata.name}, the sample pair resized to {shape[2]}x{shape[1]}; dmn-infer (the runtime's ONNX "
               f"Runtime session, dynamic file) {hz[0]:.2f} Hz in the same rounds")
    click.echo("| runtime | file | result | max difference from dmn-infer (of the max disparity) | Hz |")
    click.echo("| --- | --- | --- | --- | --- |")
    for (name, kind, _, error), rate in zip(running, hz[1:]):
        click.echo(f"| {name} | {kind} | runs | {error:.2g} px ({error / metadata.max_disparity:.2g}) | {rate:.2f} |")
    for name, kind, _, reason in (entry for entry in found if entry[2] is None):
        click.echo(f"| {name} | {kind} | fails: {reason} | | |")


if __name__ == "__main__":
    main()
