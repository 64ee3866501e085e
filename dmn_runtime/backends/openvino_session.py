"""OpenVINO sessions for reduced precision (bf16, int8) on the CPU, behind the backends' Session protocol.

The only module of dmn_runtime that imports openvino, and only when a reduced precision is asked for
(the openvino extra). OpenVINO reads the same .onnx file; each frame shape gets its own compiled,
static-shape model (faster than one dynamic-shape model on this graph), kept while the shape is unchanged.
The model's metadata says which part of its graph keeps the accuracy budget in bf16 (``bf16_stages``, written
by the bundle where it was measured): the graph is cut into those stages, each compiled in its own precision
and run in order within one call.
"""
from __future__ import annotations

import contextlib
import ctypes
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from dmn_runtime.contract import INPUT_NAMES, OUTPUT_NAME, ModelMetadata, Stage
from dmn_runtime.errors import InputError, ModelError
from dmn_runtime.backends.providers import check_budget
from dmn_runtime.backends.session import Port, SessionChoice, check_model
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.numbers import check_threads
from dmn_runtime.validation.paths import check_readable_file

# OpenVINO's inference precision for each reduced precision of dmn_runtime.backends.providers.PRECISIONS. An int8
# model's quantized convolutions run in int8 whatever the hint; f32 keeps the rest of its graph exact.
_HINTS = {"bf16": "bf16", "int8": "f32"}


@dataclass(frozen=True)
class Instructions:
    """What a reduced precision needs of the CPU: any of these /proc/cpuinfo flags, or, where there is no
    /proc/cpuinfo, this entry of OpenVINO's OPTIMIZATION_CAPABILITIES."""
    flags: tuple[str, ...]
    capability: str
    what: str  # for the message


NEEDS = {"bf16": Instructions(("avx512_bf16", "amx_bf16"), "BF16", "bf16 instructions"),  # AVX512-BF16, AMX tiles
         "int8": Instructions(("avx512_vnni", "avx_vnni", "amx_int8"), "INT8",  # VNNI on AVX512 or AVX2, AMX
                              "int8 dot-product instructions")}


def _openvino(precision: str):
    try:
        import openvino
    except ImportError:
        raise InputError(f"--precision {precision} needs OpenVINO: "
                         "pip install 'densemapnet-runtime[openvino]'") from None
    return openvino


def cpu_flags() -> set[str] | None:
    """The CPU's feature flags from /proc/cpuinfo; None where there is no such file (not Linux)."""
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        return None
    return set()


def has_native(precision: str, flags: set[str] | None, capabilities: list[str]) -> bool:
    """Whether this CPU runs ``precision`` natively: its flags where known, else OpenVINO's capabilities."""
    needs = NEEDS[precision]
    if flags is not None:
        return any(flag in flags for flag in needs.flags)
    return needs.capability in capabilities


class _SignalStack(ctypes.Structure):
    """Linux's stack_t, what sigaltstack reads and writes."""
    _fields_ = [("ss_sp", ctypes.c_void_p), ("ss_flags", ctypes.c_int), ("ss_size", ctypes.c_size_t)]


@contextlib.contextmanager
def _signal_stack_kept() -> Iterator[None]:
    """Within: OpenVINO's CPU plugin, which gives the calling thread a signal stack of its own (sigaltstack) when
    it loads; at the end the thread's own is given back. The plugin frees its stack with itself, and two plugins
    (two Cores) freed out of order left the thread's stack pointing at freed memory: Python's signal handlers run
    on it (SA_ONSTACK), so the next Ctrl-C or SIGTERM was a segmentation fault, not a clean stop. Linux only."""
    if not sys.platform.startswith("linux"):
        yield
        return
    libc = ctypes.CDLL(None, use_errno=True)
    own = _SignalStack()
    libc.sigaltstack(None, ctypes.byref(own))
    try:
        yield
    finally:
        libc.sigaltstack(ctypes.byref(own), None)


def missing_instructions(precision: str) -> str:
    """'' where this CPU has the instructions ``precision`` needs, else which it lacks (a message's start);
    InputError without the openvino extra, which runs the precision."""
    openvino = _openvino(precision)
    known = cpu_flags()
    with _signal_stack_kept():  # the query loads the CPU plugin
        capabilities = [] if known is not None else openvino.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES")
    if has_native(precision, known, capabilities):
        return ""
    needs = NEEDS[precision]
    return f"--precision {precision}: this CPU has no {needs.what} ({' or '.join(needs.flags)})"


def _is_identity_pool(op) -> bool:
    """A 1x1, stride-1, unpadded MaxPool whose indices nobody reads: a copy of its input."""
    if op.get_type_name() != "MaxPool":
        return False
    attributes = op.get_attributes()
    return (all(list(attributes[key]) == [1, 1] for key in ("kernel", "strides"))
            and all(not any(attributes[key]) for key in ("pads_begin", "pads_end"))
            and list(attributes.get("dilations", [1, 1])) == [1, 1]
            and all(not output.get_target_inputs() for output in op.outputs()[1:]))


def _bypass_identity_pools(model) -> None:
    """Connect each identity MaxPool's readers to its input. The shipped graph has one to steer ONNX Runtime's
    layout (docs/PERFORMANCE.md, step 4); in OpenVINO it is a full-resolution copy, 27 % of a 1024x436 frame."""
    for op in model.get_ordered_ops():
        if _is_identity_pool(op):
            op.output(0).replace(op.input_value(0))


# OpenVINO's element types by numpy's names (bfloat16 has none in numpy)
_DTYPES = {"f32": "float32", "f16": "float16", "f64": "float64", "bf16": "bfloat16", "i64": "int64", "i32": "int32",
           "i8": "int8", "u8": "uint8", "boolean": "bool"}


def _ports(ports) -> list[Port]:
    """OpenVINO's inputs or outputs of a model -> Ports (a dynamic dimension is "?")."""
    def dims(shape) -> tuple[int | str, ...] | None:
        if shape.rank.is_dynamic:
            return None
        return tuple(dim.get_length() if dim.is_static else "?" for dim in shape)
    kinds = [port.get_element_type().get_type_name() for port in ports]
    return [Port(port.get_any_name(), _DTYPES.get(kind, kind), dims(port.get_partial_shape()))
            for port, kind in zip(ports, kinds)]


class OpenVinoSession:
    """float32 (left, right) [N, C, H, W] in [0, 1] -> float32 disparity [N, 1, H, W] in px, in ``precision``
    (the part of the graph the accuracy budget allows for this model; providers.check_budget refuses the rest)."""

    def __init__(self, path: Path, *, precision: str, threads: int | None = None,
                 max_disparity: float | None = None):
        path = Path(path)
        check_readable_file(path, "model file")
        threads = check_threads(threads)
        openvino = _openvino(precision)
        self.path = path
        self.precision = precision
        self._core = openvino.Core()  # load_model runs it only where the CPU has the instructions
        self._model = self._read()
        self.metadata = self._read_metadata()
        self._stages = check_budget(precision, self.metadata, max_disparity or self.metadata.max_disparity)
        ports = {"inputs": _ports(self._model.inputs), "outputs": _ports(self._model.outputs)}
        _bypass_identity_pools(self._model)
        self._config = {"PERFORMANCE_HINT": "LATENCY"}
        if threads:
            self._config["INFERENCE_NUM_THREADS"] = threads
        self.choice = SessionChoice("cpu")
        self._shape: tuple[int, ...] | None = None
        self._requests: list = []
        check_model(path, self.metadata, **ports, run=self.run)

    def _read(self):
        try:
            return self._core.read_model(str(self.path))
        except RuntimeError as error:
            raise ModelError(f"{one_line(self.path)}: cannot be read by OpenVINO "
                             f"({one_line(str(error).splitlines()[0][:200])})") from None

    def _read_metadata(self) -> ModelMetadata:
        """The model's metadata (OpenVINO's ONNX reader keeps metadata_props in its rt_info, under "framework");
        ModelError unless the file's precision is the one asked for."""
        info = self._model.get_rt_info()
        properties = ({key: value.astype(str) for key, value in info["framework"].items()}
                      if "framework" in info else {})
        metadata = ModelMetadata.from_properties(properties, str(self.path))
        stored = metadata.precision or "fp32"
        if self.precision == "int8" and stored != "int8":
            raise ModelError(f"{one_line(self.path)}: an {stored} model; --precision int8 needs one quantized by "
                             "dmn-quantize")
        if self.precision != "int8" and stored == "int8":
            raise ModelError(f"{one_line(self.path)}: an int8 model (quantized by dmn-quantize); pass --precision int8")
        return metadata

    @property
    def provider(self) -> str:
        return self.choice.provider

    def _check_stages(self) -> None:
        names = {name for op in self._model.get_ordered_ops() for port in op.outputs() for name in port.get_names()}
        missing = sorted({name for stage in self._stages for name in stage.inputs + stage.outputs} - names)
        if missing:
            raise ModelError(f"{one_line(self.path)}: the graph lacks the tensors {', '.join(missing)} that "
                             f"--precision {self.precision} cuts it at (a re-exported graph?); use fp32")

    def _stage_model(self, model, stage: Stage):
        """The sub-model of ``model`` (reshaped) from ``stage.inputs`` to ``stage.outputs``."""
        openvino = _openvino(self.precision)
        ports = {name: port for op in model.get_ordered_ops() if op.get_type_name() != "Result"
                 for port in op.outputs() for name in port.get_names()}
        parameters = []
        for name in stage.inputs:
            port = ports[name]
            if port.get_node().get_type_name() == "Parameter":
                parameters.append(port.get_node())
                continue
            parameter = openvino.opset13.parameter(port.get_partial_shape(), port.get_element_type())
            parameter.output(0).set_names({name})
            for target in list(port.get_target_inputs()):
                target.replace_source_output(parameter.output(0))
            parameters.append(parameter)
        # The graph's own Result where there is one: the CPU plugin refuses a second Result on the same tensor.
        results = [next((target.get_node() for target in ports[name].get_target_inputs()
                         if target.get_node().get_type_name() == "Result"), None)
                   or openvino.opset13.result(ports[name]) for name in stage.outputs]
        return openvino.Model(results, parameters)

    def _compile(self, shape: tuple[int, ...]) -> None:
        self._check_stages()
        requests = []
        for stage in self._stages:
            model = self._model.clone()
            model.reshape({name: list(shape) for name in INPUT_NAMES})
            config = {**self._config, "INFERENCE_PRECISION_HINT": _HINTS[self.precision] if stage.reduced else "f32"}
            with _signal_stack_kept():  # the first compilation of a Core loads its CPU plugin
                compiled = self._core.compile_model(self._stage_model(model, stage), "CPU", config)
            requests.append(compiled.create_infer_request())
        self._requests, self._shape = requests, shape

    def run(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """float32 [N, C, H, W] pair -> float32 [N, 1, H, W]; a graph that fails is a ModelError."""
        tensors = {"left": np.ascontiguousarray(left, np.float32), "right": np.ascontiguousarray(right, np.float32)}
        try:
            if left.shape != self._shape:
                self._compile(left.shape)
            for stage, request in zip(self._stages, self._requests):
                outputs = request.infer({name: tensors[name] for name in stage.inputs})
                tensors.update(zip(stage.outputs, outputs.values()))
        except RuntimeError as error:
            raise ModelError(f"{one_line(self.path)}: OpenVINO failed at {left.shape[3]}x{left.shape[2]} "
                             f"({one_line(str(error).splitlines()[0][:200])})") from None
        # The requests' output buffers are reused by the next frame: hand out a copy.
        return np.array(tensors[OUTPUT_NAME], np.float32)

    def end_profiling(self) -> str:
        raise InputError("--profile writes ONNX Runtime's trace: it goes with --precision fp32")
