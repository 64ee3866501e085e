"""ONNX Runtime sessions: provider choice that never falls back silently, and IO binding with buffers
kept across frames. The only module of dmn_runtime that imports onnxruntime."""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import onnxruntime

from dmn_runtime.contract import CONFIDENCE_NAME, INPUT_NAMES, MIN_SIZE, OUTPUT_NAME, ModelMetadata
from dmn_runtime.errors import ModelError, ProviderError
from dmn_runtime.backends import flops
from dmn_runtime.backends.choice import onnxruntime_streams
from dmn_runtime.backends.profile import Layer, Profile, aggregate, node_macs, read_trace
from dmn_runtime.backends.providers import PROVIDERS
from dmn_runtime.backends.session import Port, SessionChoice, check_model
from dmn_runtime import cpu as cpus
from dmn_runtime.validation.messages import library_reason, one_line, option


# Short names of the providers this onnxruntime build has (not a promise that they run), read once at import
AVAILABLE_PROVIDERS = tuple(name for name, provider in PROVIDERS.items()
                            if provider in onnxruntime.get_available_providers())


def runtime_version() -> str:
    return onnxruntime.__version__


# ONNX Runtime's own log, per session: fatal lines only. Its errors reach the caller as exceptions, which become one
# line each; at ERROR it also printed each of them itself first, in colour ('[E:onnxruntime:, sequential_executor.cc
# ...] Non-zero status code returned while running Reshape node'), and at WARNING its fallbacks, replaced by our report.
LOG_SEVERITY = 4


_ORT = onnxruntime.capi.onnxruntime_pybind11_state
_LOAD_ERRORS = (_ORT.Fail, _ORT.InvalidArgument, _ORT.InvalidProtobuf, _ORT.InvalidGraph, _ORT.NoSuchFile)
# run_with_iobinding reports a failing graph as a plain RuntimeError ("Error in execution: ...")
_RUN_ERRORS = (_ORT.Fail, _ORT.InvalidArgument, _ORT.RuntimeException, RuntimeError)


def _open(path: Path, provider: str, threads: int | None, profile: bool,
          busy_wait: bool) -> onnxruntime.InferenceSession:
    """A session of the file on ``provider`` (nodes it lacks on the CPU), all graph optimisations on, ``threads``
    intra-op threads (None: ONNX Runtime's default); ProviderError where the provider does not run it."""
    if provider not in AVAILABLE_PROVIDERS:
        raise ProviderError(f"{provider}: requested, but this onnxruntime build has no {PROVIDERS[provider]} "
                            f"(it has {', '.join(AVAILABLE_PROVIDERS)}; install onnxruntime-gpu for cuda/tensorrt)")
    options = onnxruntime.SessionOptions()
    options.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_ENABLE_ALL
    if threads:
        options.intra_op_num_threads = threads
    # The graph is a chain: parallel node execution only adds scheduling cost.
    options.execution_mode = onnxruntime.ExecutionMode.ORT_SEQUENTIAL
    # Without busy_wait idle intra-op threads sleep instead of spinning: the network alone runs 10-15 % slower, but
    # the CPU they would burn is what dmn-infer's reading and writing threads run on (docs/PERFORMANCE.md).
    options.add_session_config_entry("session.intra_op.allow_spinning", "1" if busy_wait else "0")
    options.enable_profiling = profile
    if profile:  # ONNX Runtime's trace goes to the temporary folder, not into the caller's working folder
        options.profile_file_prefix = str(Path(tempfile.gettempdir()) / "dmn-onnxruntime-profile")
    options.log_severity_level = LOG_SEVERITY
    # CPU stays second so that nodes the GPU provider lacks can run; the first provider is checked below.
    providers = [PROVIDERS[provider]] if provider == "cpu" else [PROVIDERS[provider], PROVIDERS["cpu"]]
    try:
        session = onnxruntime.InferenceSession(str(path), options, providers=providers)
    except _LOAD_ERRORS as error:
        raise ModelError(f"{one_line(path)}: cannot be loaded by ONNX Runtime "
                         f"({one_line(str(error).splitlines()[0][:200])})") from None
    if session.get_providers()[0] != PROVIDERS[provider]:
        raise ProviderError(f"{provider}: requested, but ONNX Runtime runs this model on "
                            f"{session.get_providers()[0]} (is onnxruntime-gpu and CUDA installed?)")
    return session


# ONNX Runtime's element types ("tensor(float)") by numpy's names
_DTYPES = {"float": "float32", "double": "float64"}


def _ports(values: list[onnxruntime.NodeArg]) -> list[Port]:
    """ONNX Runtime's declared inputs or outputs -> Ports (an unnamed symbolic dimension is "?")."""
    kinds = [value.type.removeprefix("tensor(").removesuffix(")") for value in values]
    return [Port(value.name, _DTYPES.get(kind, kind),
                 None if value.shape is None else tuple("?" if dim is None else dim for dim in value.shape))
            for value, kind in zip(values, kinds)]


def read_metadata(path: Path) -> ModelMetadata:
    """The ModelMetadata an .onnx file carries, read by ONNX Runtime without optimising or running the graph (what
    the backend choice reads of a model that is not bundled); ModelError for a file it cannot load."""
    path = Path(path)  # a readable file: registry.ResolvedModel.check_file, at the door
    options = onnxruntime.SessionOptions()
    options.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_DISABLE_ALL
    options.log_severity_level = 3
    try:
        session = onnxruntime.InferenceSession(str(path), options, providers=[PROVIDERS["cpu"]])
    except _LOAD_ERRORS as error:
        raise ModelError(f"{one_line(path)}: cannot be loaded by ONNX Runtime "
                         f"({one_line(str(error).splitlines()[0][:200])})") from None
    return ModelMetadata.from_properties(session.get_modelmeta().custom_metadata_map, str(path))


class OnnxRuntimeSession:
    """float32 (left, right) [N, C, H, W] in [0, 1] -> float32 disparity [N, 1, H, W] in px (stored scale).

    ``streams`` sessions of the one model (None: ``choice.onnxruntime_streams`` on the CPU, one on a GPU),
    ``threads`` shared out among them, each run by one caller at a time (``run(..., stream=i)``). ``busy_wait``:
    idle intra-op threads spin (the fastest for the network alone) or sleep (for a pipeline whose other threads need
    the CPU). ``profile``: ONNX Runtime's trace of stream 0 (``end_profiling``). ``note``: why this session runs
    where the caller did not ask (appended to the provider choice's note). ``pinned``: a file whose bytes the
    registry pins (``registry.ResolvedModel.pinned``), whose graph and metadata were checked when it was bundled:
    no load-time probe of the graph (``session.check_model``), its metadata read, not checked again.
    """
    # The address space ONNX Runtime maps of its own at a new input size beside the activations (its arena and
    # threads), measured as OpenVinoSession's: 64 MiB at 640x360, 82 MiB at 1280x720 (120 MiB at 320x180, the
    # loading's own peak).
    ADDRESS_SPACE_RESERVE = ("ONNX Runtime", 128 * 2 ** 20)
    precision = "fp32"  # exact; the reduced precisions run in openvino_session.OpenVinoSession
    backend = "onnxruntime"

    def __init__(self, path: Path, *, provider: str = "auto", threads: int | None = None, streams: int | None = 1,
                 profile: bool = False, busy_wait: bool = True, note: str = "", pinned: bool = False):
        path = Path(path)  # a readable file and a known provider: checked at the door (model.load_model)
        self.path = path
        on_gpu = provider in ("cuda", "tensorrt") or (provider == "auto" and "cuda" in AVAILABLE_PROVIDERS)
        self.streams = streams or (1 if on_gpu else onnxruntime_streams(cpus.this_cpu().cores, threads))
        # Each session's intra-op threads: --threads (None: the CPUs this process may use) shared out, at least one
        # each; None (ONNX Runtime's default) for one stream without --threads.
        each = threads if self.streams == 1 else max(1, (threads or cpus.this_cpu().cores) // self.streams)
        if provider == "auto" and "cuda" in AVAILABLE_PROVIDERS:
            choice, self._session = self._cuda_or_cpu(path, each, profile, busy_wait)
        else:  # auto, on a build without CUDA, is the CPU
            choice = SessionChoice("cpu" if provider == "auto" else provider)
            self._session = _open(path, choice.provider, each, profile, busy_wait)
        self.choice = SessionChoice(choice.provider, "; ".join(filter(None, (choice.note, note))))
        self.provider = self.choice.provider
        self.metadata = ModelMetadata.from_properties(self._session.get_modelmeta().custom_metadata_map, str(path),
                                                      pinned=pinned)
        if self.metadata.precision is not None:
            raise ModelError(f"{one_line(path)}: an {self.metadata.precision} model (quantized by dmn-quantize); "
                             f"pass {option('precision', self.metadata.precision)}")
        self.confident = CONFIDENCE_NAME in [value.name for value in self._session.get_outputs()]
        if not pinned:
            check_model(path, self.metadata, inputs=_ports(self._session.get_inputs()),
                        outputs=_ports(self._session.get_outputs()), run=self._run_unbound)
        sessions = [self._session] + [_open(path, self.choice.provider, each, False, busy_wait)
                                      for _ in range(self.streams - 1)]
        device = "cpu" if self.choice.provider == "cpu" else "cuda"
        names = (OUTPUT_NAME, CONFIDENCE_NAME) if self.confident else (OUTPUT_NAME,)
        self._bindings = [_BoundBuffers(session, device, names) for session in sessions]
        self._profiled = (None, 0)  # stream 0's frame shape and its runs at that shape, for end_profiling

    @staticmethod
    def _cuda_or_cpu(path: Path, threads: int | None, profile: bool,
                     busy_wait: bool) -> tuple[SessionChoice, onnxruntime.InferenceSession]:
        """Provider auto on a build with CUDA: a CUDA session that runs its smoke test, else the CPU's, with a note."""
        try:
            session = _open(path, "cuda", threads, profile, busy_wait)
            _smoke_test(session)
            return SessionChoice("cuda"), session
        except (ProviderError, _ORT.RuntimeException, *_LOAD_ERRORS) as error:
            note = f"cuda did not run ({one_line(str(error).splitlines()[0][:120])}); using cpu"
            return SessionChoice("cpu", note), _open(path, "cpu", threads, profile, busy_wait)

    def _failed(self, left: np.ndarray, error: Exception) -> ModelError:
        return ModelError(f"{one_line(self.path)}: the graph failed at {left.shape[3]}x{left.shape[2]} "
                          f"({library_reason(error, 200)})")

    def _run_unbound(self, left: np.ndarray, right: np.ndarray) -> dict[str, np.ndarray]:
        """float32 [N, C, H, W] pair -> the graph's disparity (and confidence, where it has one) by name, as they
        come (any shape or type), without IO binding."""
        names = [OUTPUT_NAME, CONFIDENCE_NAME] if self.confident else [OUTPUT_NAME]
        try:
            return dict(zip(names, self._session.run(names, {"left": left, "right": right})))
        except _RUN_ERRORS as error:
            raise self._failed(left, error) from None

    def run(self, left: np.ndarray, right: np.ndarray, stream: int = 0, *,
            confidence: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """float32 [N, C, H, W] pair -> float32 [N, 1, H, W] disparity on session ``stream`` (one caller at a time
        each); with ``confidence`` (a ``confident`` graph), (that, float32 [N, 1, H, W] confidence in [0, 1]). A
        failing graph or another shape: ModelError."""
        if confidence and not self.confident:
            raise ModelError(f"{one_line(self.path)}: the graph has no confidence output")
        if stream == 0:
            shape, runs = self._profiled
            self._profiled = (left.shape, runs + 1 if shape == left.shape else 1)
        try:
            outputs = self._bindings[stream].run(left, right)
        except _RUN_ERRORS as error:
            raise self._failed(left, error) from None
        return outputs if confidence else outputs[0]

    def run_confidence(self, left: np.ndarray, right: np.ndarray, stream: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """float32 [N, C, H, W] pair -> (float32 [N, 1, H, W] disparity, float32 [N, 1, H, W] confidence in [0, 1])
        on session ``stream``; ModelError for a graph without a confidence output."""
        return self.run(left, right, stream, confidence=True)

    def macs(self, shape: tuple[int, ...]) -> dict[str, tuple[str, int]]:
        """Frame shape [N, C, H, W] -> {node name: (op type, multiply-accumulates per run of the whole batch)} of
        every counted node of this session's file (``flops.node_macs``: ONNX Runtime exposes no graph shapes, so
        they come from a profiled run of the unoptimised graph in a session of its own)."""
        return flops.node_macs(self.path, *shape)

    def end_profiling(self) -> Profile:
        """The per-layer profile of stream 0's runs at its last frame shape (``profile.aggregate``), from ONNX
        Runtime's trace (each node's multiply-accumulates from the shapes it records); the trace's path in
        ``trace``. Ends the profiling."""
        shape, runs = self._profiled
        trace = Path(self._session.end_profiling())
        events = read_trace(trace)[-runs:] if runs else []
        return aggregate(self.backend, tuple(shape or ()), [
            [Layer(event.name, event.op, event.op, event.microseconds / 1000,
                   node_macs(event.op, event.inputs, event.outputs)) for event in run] for run in events], trace)


def _smoke_test(session: onnxruntime.InferenceSession) -> None:
    """Run once at the minimum size: a CUDA session can load and still fail at its first kernel."""
    channels = session.get_inputs()[0].shape[1]
    frame = np.zeros((1, channels, MIN_SIZE, MIN_SIZE), np.float32)
    session.run([OUTPUT_NAME], {"left": frame, "right": frame})


class _BoundBuffers:
    """IO binding with the output buffer, and on a GPU the input buffers, kept while the frame shape is unchanged.

    On the CPU the session reads the caller's arrays in place (nothing to copy); on a GPU each frame is
    copied into input buffers that stay on the device.
    """

    def __init__(self, session: onnxruntime.InferenceSession, device: str, names: tuple[str, ...] = (OUTPUT_NAME,)):
        self._session = session
        self._device = device
        self._names = names  # the outputs bound: the disparity, and a confidence where the graph has one
        self._binding = session.io_binding()
        self._shape: tuple[int, ...] | None = None
        self._inputs: dict[str, onnxruntime.OrtValue] = {}
        self._outputs: list[onnxruntime.OrtValue] = []

    def _allocate(self, shape: tuple[int, ...]) -> None:
        self._binding.clear_binding_outputs()
        if self._device != "cpu":
            self._binding.clear_binding_inputs()
            self._inputs = {name: onnxruntime.OrtValue.ortvalue_from_shape_and_type(shape, np.float32, self._device, 0)
                            for name in INPUT_NAMES}
            for name, value in self._inputs.items():
                self._binding.bind_ortvalue_input(name, value)
        out_shape = (shape[0], 1, shape[2], shape[3])
        self._outputs = [onnxruntime.OrtValue.ortvalue_from_shape_and_type(out_shape, np.float32, self._device, 0)
                         for _ in self._names]
        for name, value in zip(self._names, self._outputs):
            self._binding.bind_ortvalue_output(name, value)
        self._shape = shape

    @property
    def buffers_shape(self) -> tuple[int, ...] | None:
        return self._shape

    def run(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, ...]:
        """float32 [N, C, H, W] pair -> each bound output, float32 [N, 1, H, W]."""
        frames = {"left": np.ascontiguousarray(left, np.float32), "right": np.ascontiguousarray(right, np.float32)}
        if left.shape != self._shape:
            self._allocate(left.shape)
        for name, frame in frames.items():
            if self._device == "cpu":
                self._binding.bind_cpu_input(name, frame)
            else:
                self._inputs[name].update_inplace(frame)
        self._session.run_with_iobinding(self._binding)
        # The output buffers are reused by the next frame: hand out copies.
        return tuple(output.numpy().copy() for output in self._outputs)
