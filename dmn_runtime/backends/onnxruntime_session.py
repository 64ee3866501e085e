"""ONNX Runtime sessions: provider choice that never falls back silently, and IO binding with buffers
kept across frames. The only module of dmn_runtime that imports onnxruntime."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime

from dmn_runtime.contract import INPUT_NAMES, MIN_SIZE, OUTPUT_NAME, ModelMetadata
from dmn_runtime.errors import ModelError, ProviderError
from dmn_runtime.backends.providers import PROVIDER_CHOICES, PROVIDERS
from dmn_runtime.backends.session import Port, SessionChoice, check_model
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.numbers import check_threads
from dmn_runtime.validation.paths import check_readable_file


def available_providers() -> list[str]:
    """Short names of the providers this onnxruntime build has (not a promise that they run)."""
    built = set(onnxruntime.get_available_providers())
    return [name for name, provider in PROVIDERS.items() if provider in built]


def runtime_version() -> str:
    return onnxruntime.__version__


# ONNX Runtime's own log, per session: fatal lines only. Its errors reach the caller as exceptions, which become one
# line each; at ERROR it also printed each of them itself first, in colour ('[E:onnxruntime:, sequential_executor.cc
# ...] Non-zero status code returned while running Reshape node'), and at WARNING its fallbacks, replaced by our report.
LOG_SEVERITY = 4


def _session_options(threads: int | None, profile: bool, busy_wait: bool) -> onnxruntime.SessionOptions:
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
    options.log_severity_level = LOG_SEVERITY
    return options


_ORT = onnxruntime.capi.onnxruntime_pybind11_state
_LOAD_ERRORS = (_ORT.Fail, _ORT.InvalidArgument, _ORT.InvalidProtobuf, _ORT.InvalidGraph, _ORT.NoSuchFile)
# run_with_iobinding reports a failing graph as a plain RuntimeError ("Error in execution: ...")
_RUN_ERRORS = (_ORT.Fail, _ORT.InvalidArgument, _ORT.RuntimeException, RuntimeError)


def _open(path: Path, provider: str, threads: int | None, profile: bool,
          busy_wait: bool) -> onnxruntime.InferenceSession:
    if provider not in available_providers():
        raise ProviderError(f"{provider}: requested, but this onnxruntime build has no {PROVIDERS[provider]} "
                            f"(it has {', '.join(available_providers())}; install onnxruntime-gpu for cuda/tensorrt)")
    # CPU stays second so that nodes the GPU provider lacks can run; the first provider is checked below.
    providers = [PROVIDERS[provider]] if provider == "cpu" else [PROVIDERS[provider], PROVIDERS["cpu"]]
    try:
        session = onnxruntime.InferenceSession(str(path), _session_options(threads, profile, busy_wait),
                                               providers=providers)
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
    def dtype(kind: str) -> str:
        name = kind.removeprefix("tensor(").removesuffix(")")
        return _DTYPES.get(name, name)
    return [Port(value.name, dtype(value.type),
                 None if value.shape is None else tuple("?" if dim is None else dim for dim in value.shape))
            for value in values]


class DisparitySession:
    """float32 (left, right) [N, C, H, W] in [0, 1] -> float32 disparity [N, 1, H, W] in px (stored scale).

    ``busy_wait``: idle intra-op threads spin (the fastest for the network alone) or sleep (for a pipeline whose
    other threads need the CPU). ``note``: why this session runs where the caller did not ask (appended to the
    provider choice's note).
    """

    precision = "fp32"  # exact; the reduced precisions run in openvino_session.OpenVinoSession

    def __init__(self, path: Path, *, provider: str = "auto", threads: int | None = None, profile: bool = False,
                 busy_wait: bool = True, note: str = ""):
        path = Path(path)
        check_readable_file(path, "model file")
        if provider not in PROVIDER_CHOICES:
            raise ProviderError(f"{one_line(provider)}: unknown provider (choose from {', '.join(PROVIDER_CHOICES)})")
        threads = check_threads(threads)
        self.path = path
        choice, self._session = self._choose(path, provider, threads, profile, busy_wait)
        self.choice = choice.noted(note)
        self.metadata = ModelMetadata.from_properties(
            self._session.get_modelmeta().custom_metadata_map, str(path))
        if self.metadata.precision is not None:
            raise ModelError(f"{one_line(path)}: an {self.metadata.precision} model (quantized by dmn-quantize); "
                             f"pass --precision {self.metadata.precision}")
        check_model(path, self.metadata, inputs=_ports(self._session.get_inputs()),
                    outputs=_ports(self._session.get_outputs()), run=self._run_unbound)
        device = "cpu" if self.choice.provider == "cpu" else "cuda"
        self._binding = _BoundBuffers(self._session, device)

    @staticmethod
    def _choose(path: Path, provider: str, threads: int | None, profile: bool,
                busy_wait: bool) -> tuple[SessionChoice, onnxruntime.InferenceSession]:
        if provider != "auto":
            return SessionChoice(provider), _open(path, provider, threads, profile, busy_wait)
        if "cuda" in available_providers():
            try:
                session = _open(path, "cuda", threads, profile, busy_wait)
                _smoke_test(session)
                return SessionChoice("cuda"), session
            except (ProviderError, _ORT.RuntimeException, *_LOAD_ERRORS) as error:
                note = f"cuda did not run ({one_line(str(error).splitlines()[0][:120])}); using cpu"
                return SessionChoice("cpu", note), _open(path, "cpu", threads, profile, busy_wait)
        return SessionChoice("cpu"), _open(path, "cpu", threads, profile, busy_wait)

    @property
    def provider(self) -> str:
        return self.choice.provider

    def _failed(self, left: np.ndarray, error: Exception) -> ModelError:
        return ModelError(f"{one_line(self.path)}: the graph failed at {left.shape[3]}x{left.shape[2]} "
                          f"({one_line(str(error).splitlines()[0][:200])})")

    def _run_unbound(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """float32 [N, C, H, W] pair -> the graph's output as it comes (any shape or type), without IO binding."""
        try:
            return self._session.run([OUTPUT_NAME], {"left": left, "right": right})[0]
        except _RUN_ERRORS as error:
            raise self._failed(left, error) from None

    def run(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """float32 [N, C, H, W] pair -> float32 [N, 1, H, W]; a failing graph or another shape: ModelError."""
        try:
            return self._binding.run(left, right)
        except _RUN_ERRORS as error:
            raise self._failed(left, error) from None

    def end_profiling(self) -> str:
        """Path of the ORT profile (JSON trace), when the session was opened with profile=True."""
        return self._session.end_profiling()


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

    def __init__(self, session: onnxruntime.InferenceSession, device: str):
        self._session = session
        self._device = device
        self._binding = session.io_binding()
        self._shape: tuple[int, ...] | None = None
        self._inputs: dict[str, onnxruntime.OrtValue] = {}
        self._output: onnxruntime.OrtValue | None = None

    def _allocate(self, shape: tuple[int, ...]) -> None:
        self._binding.clear_binding_outputs()
        if self._device != "cpu":
            self._binding.clear_binding_inputs()
            self._inputs = {name: onnxruntime.OrtValue.ortvalue_from_shape_and_type(shape, np.float32, self._device, 0)
                            for name in INPUT_NAMES}
            for name, value in self._inputs.items():
                self._binding.bind_ortvalue_input(name, value)
        out_shape = (shape[0], 1, shape[2], shape[3])
        self._output = onnxruntime.OrtValue.ortvalue_from_shape_and_type(out_shape, np.float32, self._device, 0)
        self._binding.bind_ortvalue_output(OUTPUT_NAME, self._output)
        self._shape = shape

    @property
    def buffers_shape(self) -> tuple[int, ...] | None:
        return self._shape

    def run(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        frames = {"left": np.ascontiguousarray(left, np.float32), "right": np.ascontiguousarray(right, np.float32)}
        if left.shape != self._shape:
            self._allocate(left.shape)
        for name, frame in frames.items():
            if self._device == "cpu":
                self._binding.bind_cpu_input(name, frame)
            else:
                self._inputs[name].update_inplace(frame)
        self._session.run_with_iobinding(self._binding)
        # The output buffer is reused by the next frame: hand out a copy.
        return self._output.numpy().copy()
