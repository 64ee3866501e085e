"""OpenVINO sessions on the CPU, exact (f32) or in a reduced precision (bf16, int8), behind the backends' Session
protocol.

The only module of dmn_runtime that imports openvino, and only when the backend choice (``backends.choice``)
picks OpenVINO (the openvino extra). OpenVINO reads the same .onnx file; each frame shape gets its own compiled,
static-shape model (faster than one dynamic-shape model on this graph), kept while the shape is unchanged.
The model's metadata says which part of its graph keeps the accuracy budget in bf16 (``bf16_stages``, written
by the bundle where it was measured): the graph is cut into those stages, each compiled in its own precision
and run in order within one call. Streams (``streams`` > 1) are OpenVINO's THROUGHPUT mode: one compiled model
per stage, an infer request per stream, each stream run by its own caller thread.
"""
from __future__ import annotations

import contextlib
import ctypes
import functools
import sys
import threading
from pathlib import Path
from typing import Iterator

import numpy as np

from dmn_runtime.contract import CONFIDENCE_NAME, INPUT_NAMES, OUTPUT_NAME, ModelMetadata, Stage
from dmn_runtime.errors import InputError, ModelError
from dmn_runtime.extras import missing_extra
from dmn_runtime.backends.budget import check_budget
from dmn_runtime.backends.choice import MAX_STREAMS
from dmn_runtime.backends.profile import Layer, Profile, aggregate, node_macs
from dmn_runtime.backends.session import Port, SessionChoice, check_model
from dmn_runtime.validation.memory import limit_note, memory_shortage
from dmn_runtime.validation.messages import library_reason, one_line, option

# OpenVINO's inference precision for each precision of dmn_runtime.backends.choice.PRECISIONS. An int8 model's
# quantized convolutions run in int8 whatever the hint; f32 keeps the rest of its graph exact. f32 is asked for
# explicitly: OpenVINO's CPU default on a bf16 CPU is bf16.
_HINTS = {"fp32": "f32", "bf16": "bf16", "int8": "f32"}


def _not_imported(what: str, error: ImportError) -> InputError:
    """Why ``import openvino`` failed for ``what`` (an option): the missing extra, or memory where it is installed
    but its library cannot be mapped."""
    shortage = memory_shortage(error)
    return missing_extra(what, "openvino", "openvino") if shortage is None else InputError(shortage)


def _reason(error: RuntimeError) -> str:
    """What an OpenVINO exception says, in one line: memory where it ran out (``memory.memory_shortage``), else
    ``library_reason``'s (the first lines only say where it was raised: 'Exception from src/...cpp:117:'), and the
    address-space limit where there is one."""
    return memory_shortage(error) or "; ".join(filter(None, (library_reason(error, 200), limit_note())))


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


def compile_on_cpu(core, model, config: dict | None = None):
    """``core.compile_model(model, "CPU", config)`` with the calling thread's signal stack kept (a Core's first
    compilation loads its CPU plugin), as a session compiles its stages: for the benchmarks' own models."""
    with _signal_stack_kept():
        return core.compile_model(model, "CPU", config or {})


@functools.cache
def capabilities() -> tuple[str, ...]:
    """OpenVINO's OPTIMIZATION_CAPABILITIES of the CPU ('FP32', 'BF16', 'INT8', ...): what the choice reads where
    the CPU's flags are unknown (no /proc/cpuinfo); InputError without the openvino extra."""
    try:
        import openvino
    except ImportError as error:
        raise _not_imported("reading the CPU's capabilities", error) from None
    with _signal_stack_kept():  # the query loads the CPU plugin
        return tuple(openvino.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES"))


def _bypass_identity_pools(model) -> None:
    """Connect the readers of each identity MaxPool (1x1, stride 1, unpadded, its indices read by nobody: a copy of
    its input) to its input. The shipped graph has one to steer ONNX Runtime's layout (docs/PERFORMANCE.md, step 4);
    in OpenVINO it is a full-resolution copy, 27 % of a 1024x436 frame."""
    for op in model.get_ordered_ops():
        if op.get_type_name() != "MaxPool":
            continue
        attributes = op.get_attributes()
        if (all(list(attributes[key]) == [1, 1] for key in ("kernel", "strides"))
                and all(not any(attributes[key]) for key in ("pads_begin", "pads_end"))
                and list(attributes.get("dilations", [1, 1])) == [1, 1]
                and all(not output.get_target_inputs() for output in op.outputs()[1:])):
            op.output(0).replace(op.input_value(0))


# OpenVINO's op types of the ONNX ops whose multiply-accumulates are counted (profile.COUNTED): the ONNX op, and
# whether OpenVINO's weight has a leading group axis ([G, O/G, ...] where ONNX has [O, ...])
_COUNTED = {"Convolution": ("Conv", False), "GroupConvolution": ("Conv", True),
            "ConvolutionBackpropData": ("ConvTranspose", False),
            "GroupConvolutionBackpropData": ("ConvTranspose", True), "MatMul": ("MatMul", False)}

# OpenVINO's element types by numpy's names (bfloat16 has none in numpy)
_DTYPES = {"f32": "float32", "f16": "float16", "f64": "float64", "bf16": "bfloat16", "i64": "int64", "i32": "int32",
           "i8": "int8", "u8": "uint8", "boolean": "bool"}


def _ports(ports) -> list[Port]:
    """OpenVINO's inputs or outputs of a model -> Ports (a dynamic dimension is "?"; a dynamic rank: None)."""
    kinds = [port.get_element_type().get_type_name() for port in ports]
    shapes = [port.get_partial_shape() for port in ports]
    return [Port(port.get_any_name(), _DTYPES.get(kind, kind), None if shape.rank.is_dynamic else
                 tuple(dim.get_length() if dim.is_static else "?" for dim in shape))
            for port, kind, shape in zip(ports, kinds, shapes)]


class OpenVinoSession:
    """float32 (left, right) [N, C, H, W] in [0, 1] -> float32 disparity [N, 1, H, W] in px, in ``precision``: fp32
    (exact: the whole graph in f32) or a reduced one (the part of the graph the accuracy budget allows for this
    model; budget.check_budget refuses the rest). ``streams`` infer requests (None: OpenVINO's optimal number in
    THROUGHPUT mode, read at the first compile), each run by one caller at a time (``run(..., stream=i)``);
    ``threads``: OpenVINO's inference threads in all; ``profile``: per-node counters (``end_profiling``);
    ``pinned``: a file whose bytes the registry pins (``registry.ResolvedModel.pinned``), whose graph and metadata
    were checked when it was bundled: no load-time probe of the graph (``session.check_model``), but with
    ``streams=None``, whose first compile fixes their number, and its metadata read, not checked again. ModelError
    for a file OpenVINO cannot read, or unless the file's precision is the one asked for."""

    # The address space OpenVINO maps of its own at a new input size beside the activations (its CPU plugin's
    # threads' stacks and heaps, the kernels compiled for the size): measured under `ulimit -v` on the 2-vCPU AMD
    # EPYC (AVX2), kitti2015 fp32, as the lowest limit at which a first prediction ran less the VmSize after loading
    # and the inference estimate: 124 MiB at 320x180, 296 MiB at 640x360, 166 MiB at 1280x720.
    ADDRESS_SPACE_RESERVE = ("OpenVINO", 320 * 2 ** 20)

    backend = "openvino"

    def __init__(self, path: Path, *, precision: str, threads: int | None = None, streams: int | None = 1,
                 max_disparity: float | None = None, profile: bool = False, note: str = "", pinned: bool = False):
        path = Path(path)  # a readable file: checked at the door (model.load_model)
        try:
            import openvino
        except ImportError as error:
            raise _not_imported(option("backend", "openvino") if precision == "fp32" else option("precision", precision),
                                error) from None
        self._openvino = openvino
        self.path, self.precision, self.streams, self.profiling = path, precision, streams, profile
        self._core = openvino.Core()
        try:
            self._model = self._core.read_model(str(path))
        except RuntimeError as error:
            raise ModelError(f"{one_line(path)}: cannot be read by OpenVINO: {_reason(error)}") from None
        # OpenVINO's ONNX reader keeps the file's metadata_props in its rt_info, under "framework"
        info = self._model.get_rt_info()
        properties = {key: value.astype(str) for key, value in info["framework"].items()} if "framework" in info else {}
        self.metadata = ModelMetadata.from_properties(properties, str(path), pinned=pinned)
        stored = self.metadata.precision or "fp32"
        if precision == "int8" and stored != "int8":
            raise ModelError(f"{one_line(path)}: an {stored} model; {option('precision', 'int8')} needs one quantized "
                             "by dmn-quantize")
        if precision != "int8" and stored == "int8":
            raise ModelError(f"{one_line(path)}: an int8 model (quantized by dmn-quantize); pass "
                             f"{option('precision', 'int8')}")
        outputs = tuple(port.get_any_name() for port in self._model.outputs)
        self.confident = CONFIDENCE_NAME in outputs
        # --streams auto (None) probes even a pinned file: the probe's first compile fixes their number to OpenVINO's
        probe = not pinned or streams is None
        ports = {"inputs": _ports(self._model.inputs), "outputs": _ports(self._model.outputs)} if probe else {}
        # fp32 (exact, no budget): the whole graph, uncut; a reduced precision: the stages the budget allows, each cut
        # out of the graph
        stages = () if precision == "fp32" else check_budget(precision, self.metadata,
                                                              max_disparity or self.metadata.max_disparity)
        self._cut = bool(stages)
        self._stages = stages or (Stage(False, INPUT_NAMES, outputs),)
        _bypass_identity_pools(self._model)
        if self._cut:
            self._check_stages()
        self._threads = threads
        self._config = self._configured(streams)
        self.choice = SessionChoice("cpu", note)
        self.provider = self.choice.provider
        self._lock = threading.Lock()  # the compiled models and the profile, shared by the streams
        self._compiled: tuple[tuple[int, ...], list] | None = None
        self._requests: dict[int, tuple[tuple[int, ...], list]] = {}
        self._profile: tuple[tuple[int, ...], list[list[Layer]]] | None = None  # a frame shape and its runs
        if probe:
            check_model(path, self.metadata, **ports, run=functools.partial(self._outputs, stream=0))

    def _configured(self, streams: int | None) -> dict:
        """OpenVINO's compile configuration for ``streams`` (None: THROUGHPUT with OpenVINO's number of streams)."""
        config = {"PERFORMANCE_HINT": "LATENCY" if streams == 1 else "THROUGHPUT"}
        if streams is not None and streams > 1:
            config["NUM_STREAMS"] = streams
        if self._threads:
            config["INFERENCE_NUM_THREADS"] = self._threads
        if self.profiling:
            config["PERF_COUNT"] = "YES"
        return config

    def _check_stages(self) -> None:
        """ModelError unless the graph has every tensor that its stages read or write."""
        names = {name for op in self._model.get_ordered_ops() for port in op.outputs() for name in port.get_names()}
        missing = sorted({name for stage in self._stages for name in stage.inputs + stage.outputs} - names)
        if missing:
            raise ModelError(f"{one_line(self.path)}: the graph lacks the tensors {', '.join(missing)} that "
                             f"{option('precision', self.precision)} cuts it at (a re-exported graph?); use fp32")

    def _stage_model(self, model, stage: Stage):
        """The sub-model of ``model`` (reshaped) from ``stage.inputs`` to ``stage.outputs``."""
        openvino = self._openvino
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

    def _requests_for(self, shape: tuple[int, ...], stream: int) -> list:
        """The infer requests (one per stage) of ``stream`` for frames of ``shape``. A new shape first has every
        stage (fp32: the whole graph) compiled for it; the first compile of --streams auto fixes the number of
        streams to OpenVINO's optimal number of infer requests."""
        with self._lock:
            held = self._requests.get(stream)
            if held is not None and held[0] == shape:
                return held[1]
            if self._compiled is None or self._compiled[0] != shape:
                compiled = []
                with _signal_stack_kept():  # the Core's first compilation loads its CPU plugin
                    for stage in self._stages:
                        model = self._model.clone()
                        model.reshape({name: list(shape) for name in INPUT_NAMES})
                        hint = _HINTS[self.precision] if stage.reduced else "f32"
                        compiled.append(self._core.compile_model(
                            self._stage_model(model, stage) if self._cut else model, "CPU",
                            {**self._config, "INFERENCE_PRECISION_HINT": hint}))
                if self.streams is None:
                    optimal = int(compiled[0].get_property("OPTIMAL_NUMBER_OF_INFER_REQUESTS"))
                    self.streams = max(1, min(MAX_STREAMS, optimal))
                    self._config = self._configured(self.streams)
                self._compiled = (shape, compiled)
            requests = [compiled.create_infer_request() for compiled in self._compiled[1]]
            self._requests[stream] = (shape, requests)
            return requests

    def run(self, left: np.ndarray, right: np.ndarray, stream: int = 0, *,
            confidence: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """float32 [N, C, H, W] pair -> float32 [N, 1, H, W] disparity on infer request ``stream`` (one caller at a
        time each); with ``confidence`` (a ``confident`` graph), (that, float32 [N, 1, H, W] confidence in [0, 1]).
        A graph that fails is a ModelError."""
        if confidence and not self.confident:
            raise ModelError(f"{one_line(self.path)}: the graph has no confidence output")
        tensors = {"left": np.ascontiguousarray(left, np.float32), "right": np.ascontiguousarray(right, np.float32)}
        try:
            requests = self._requests_for(left.shape, stream)
            for stage, request in zip(self._stages, requests):
                outputs = request.infer({name: tensors[name] for name in stage.inputs})
                tensors.update(zip(stage.outputs, outputs.values()))
        except RuntimeError as error:
            raise ModelError(f"{one_line(self.path)}: OpenVINO failed at {left.shape[3]}x{left.shape[2]}: "
                             f"{_reason(error)}") from None
        if self.profiling:
            self._record(left.shape, requests)
        # The requests' output buffers are reused by the next frame: hand out copies.
        disparity = np.array(tensors[OUTPUT_NAME], np.float32)
        return (disparity, np.array(tensors[CONFIDENCE_NAME], np.float32)) if confidence else disparity

    def run_confidence(self, left: np.ndarray, right: np.ndarray, stream: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """float32 [N, C, H, W] pair -> (float32 [N, 1, H, W] disparity, float32 [N, 1, H, W] confidence in [0, 1])
        on infer request ``stream``; ModelError for a graph without a confidence output."""
        return self.run(left, right, stream, confidence=True)

    def _outputs(self, left: np.ndarray, right: np.ndarray, stream: int = 0) -> dict[str, np.ndarray]:
        """float32 [N, C, H, W] pair -> the graph's outputs by name (the disparity, and the confidence where it has
        one), on infer request ``stream``: what the load's probe (``session.check_model``) checks."""
        if not self.confident:
            return {OUTPUT_NAME: self.run(left, right, stream)}
        return dict(zip((OUTPUT_NAME, CONFIDENCE_NAME), self.run(left, right, stream, confidence=True)))

    def _record(self, shape: tuple[int, ...], requests: list) -> None:
        """Keep one run's per-node counters (a new frame shape starts the profile afresh)."""
        names = len(requests) > 1  # several stages: their nodes' names get the stage's number
        run = [Layer(f"{index}:{node.node_name}" if names else node.node_name, node.node_type, node.exec_type,
                     node.real_time.total_seconds() * 1000, 0)
               for index, request in enumerate(requests) for node in request.profiling_info]
        with self._lock:
            if self._profile is None or self._profile[0] != shape:
                self._profile = (shape, [])
            self._profile[1].append(run)

    def macs(self, shape: tuple[int, ...]) -> dict[str, tuple[str, int]]:
        """Frame shape [N, C, H, W] -> {node name: (ONNX op type, multiply-accumulates per run of the whole batch)}
        of every counted node (``profile.COUNTED``) by the graph's own node names, from the shapes OpenVINO infers
        for this session's graph reshaped to ``shape``: no run and no second session, the figures of
        ``flops.node_macs`` (ONNX Runtime's record of an unoptimised run)."""
        model = self._model.clone()
        model.reshape({name: list(shape) for name in INPUT_NAMES})
        counted = {}
        for op in model.get_ordered_ops():
            if op.get_type_name() not in _COUNTED:
                continue
            kind, grouped = _COUNTED[op.get_type_name()]
            weight = tuple(op.get_input_shape(1))
            weight = (weight[0] * weight[1], *weight[2:]) if grouped else weight
            # OpenVINO names a node after the ONNX node it came from ("node_conv2d/WithoutBiases")
            counted[op.get_friendly_name().split("/", 1)[0]] = (kind, node_macs(
                kind, (tuple(op.get_input_shape(0)), weight), (tuple(op.get_output_shape(0)),)))
        return counted

    def end_profiling(self) -> Profile:
        """The per-layer profile of the runs at the last frame shape (``profile.aggregate``), each layer's
        multiply-accumulates from the graph's node of its name (``macs``); InputError where the session was not
        opened to profile, or has not run."""
        if not self.profiling or self._profile is None:
            raise InputError("no profile: the session was not opened with profile=True, or has not run")
        shape, runs = self._profile
        profile = aggregate(self.backend, shape, runs)
        macs = self.macs(shape)
        for layer in profile.layers:
            layer.macs = macs.get(layer.name.split(":", 1)[-1].split("/", 1)[0], ("", 0))[1]
        return profile
