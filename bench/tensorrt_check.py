"""TensorRT itself (not through ONNX Runtime) on a static export, for a machine with TensorRT and an NVIDIA GPU.

``python -m dmn_bench.tensorrt_check STATIC.onnx --precision fp16`` builds an engine of a ``dmn-export --static``
file with TensorRT's Python API, runs it on random pairs in [0, 1] (buffers from torch on CUDA) against ONNX
Runtime on the CPU, and times it; one line of results. ``bench/gpu_check.sh`` runs it.
"""
from __future__ import annotations

import importlib.util
import time
from dataclasses import dataclass
from pathlib import Path

import click
import numpy as np

from dmn_runtime.cli.common import COMMAND_SETTINGS, options_of, reports_errors
from dmn_runtime.contract import OUTPUT_NAME, ModelMetadata
from dmn_runtime.errors import InputError, ModelError
from dmn_runtime.options import checked, choice, path
from dmn_runtime.validation.paths import check_readable_file

from dmn_bench.plan import seconds_option

ENGINE_PRECISIONS = ("fp32", "fp16")


def build_engine(path: Path, precision: str) -> bytes:
    """A static ONNX file -> a serialized TensorRT engine (``precision`` fp32 or fp16); ModelError with the
    parser's first errors where TensorRT refuses the graph."""
    import tensorrt as trt

    logger = trt.Logger(trt.Logger.WARNING)
    builder = trt.Builder(logger)
    explicit = getattr(trt.NetworkDefinitionCreationFlag, "EXPLICIT_BATCH", None)  # the only mode from TensorRT 10
    network = builder.create_network(0 if explicit is None else 1 << int(explicit))
    parser = trt.OnnxParser(network, logger)
    if not parser.parse_from_file(str(path)):
        errors = "; ".join(str(parser.get_error(index)) for index in range(min(parser.num_errors, 3)))
        raise ModelError(f"{path}: TensorRT {trt.__version__}'s ONNX parser refuses it: {errors}")
    config = builder.create_builder_config()
    if precision == "fp16":
        config.set_flag(trt.BuilderFlag.FP16)
    engine = builder.build_serialized_network(network, config)
    if engine is None:
        raise ModelError(f"{path}: TensorRT {trt.__version__} built no engine (its log above says why)")
    return bytes(engine)


def run_engine(engine: bytes, inputs: dict[str, np.ndarray], seconds: float) -> tuple[np.ndarray, float]:
    """A serialized engine and its float32 inputs by name -> (its float32 output, calls per second over
    ``seconds``), on the current CUDA device with torch's buffers."""
    import tensorrt as trt
    import torch

    runtime = trt.Runtime(trt.Logger(trt.Logger.WARNING))
    cuda_engine = runtime.deserialize_cuda_engine(engine)
    context = cuda_engine.create_execution_context()
    buffers = {name: torch.from_numpy(array).cuda() for name, array in inputs.items()}
    output = torch.empty(tuple(cuda_engine.get_tensor_shape(OUTPUT_NAME)), dtype=torch.float32, device="cuda")
    for name, tensor in {**buffers, OUTPUT_NAME: output}.items():
        context.set_tensor_address(name, tensor.data_ptr())
    stream = torch.cuda.Stream()
    torch.cuda.synchronize()  # the copies above ran on the default stream
    calls, start = 0, time.perf_counter()
    while calls < 3 or time.perf_counter() - start < seconds:
        context.execute_async_v3(stream.cuda_stream)
        stream.synchronize()
        calls += 1
    return output.cpu().numpy(), calls / (time.perf_counter() - start)


@dataclass(frozen=True, kw_only=True)
class TensorrtOptions:
    """The command line, each option declared once (``dmn_runtime.options``): the click command is built from this
    record and ``main`` checks it once (``options.checked``)."""
    model: Path = path("MODEL", "", required=True).field()
    precision: str = choice("--precision", ENGINE_PRECISIONS, default="fp32", show_default=True).field()
    seconds: float = seconds_option("Time the engine for this long.").field()


@click.command(**COMMAND_SETTINGS)
@options_of(TensorrtOptions)
@reports_errors
def main(**given) -> None:
    """Build, check against ONNX Runtime and time a TensorRT engine of a static MODEL (dmn-export --static)."""
    options = checked(TensorrtOptions(**given))
    model, precision, seconds = options.model, options.precision, options.seconds
    check_readable_file(model, "model file")
    missing = [module for module in ("tensorrt", "torch") if importlib.util.find_spec(module) is None]
    if missing:
        raise InputError(f"no {' or '.join(missing)} module here: this check needs TensorRT's Python API and torch "
                         "(its CUDA buffers)")
    import onnxruntime
    import tensorrt as trt

    session = onnxruntime.InferenceSession(str(model), providers=["CPUExecutionProvider"])
    metadata = ModelMetadata.from_properties(session.get_modelmeta().custom_metadata_map, str(model))
    if metadata.static_shape is None:
        raise ModelError(f"{model}: symbolic shapes; TensorRT is checked on a dmn-export --static file")
    batch, height, width = metadata.static_shape
    generator = np.random.default_rng(0)
    inputs = {name: generator.random((batch, metadata.in_channels, height, width), np.float32)
              for name in ("left", "right")}
    (expected,) = session.run([OUTPUT_NAME], inputs)
    got, hz = run_engine(build_engine(model, precision), inputs, seconds)
    error = float(np.abs(got - expected).max()) / metadata.max_disparity
    click.echo(f"TensorRT {trt.__version__} {precision}: {metadata.name} static {width}x{height} x {batch}: "
               f"max |d - onnxruntime cpu| {error:.2g} of the max disparity, {hz:.1f} Hz")


if __name__ == "__main__":
    main()
