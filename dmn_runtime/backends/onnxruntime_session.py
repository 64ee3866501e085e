"""ONNX Runtime sessions: provider choice that never falls back silently, and IO binding with buffers
kept across frames. The only module of dmn_runtime that imports onnxruntime."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnxruntime

from dmn_runtime.contract import INPUT_NAMES, OUTPUT_NAME, ModelMetadata
from dmn_runtime.errors import ModelError, ProviderError
from dmn_runtime.backends.providers import PROVIDER_CHOICES, PROVIDERS, check_threads


def available_providers() -> list[str]:
    """Short names of the providers this onnxruntime build has (not a promise that they run)."""
    built = set(onnxruntime.get_available_providers())
    return [name for name, provider in PROVIDERS.items() if provider in built]


def runtime_version() -> str:
    return onnxruntime.__version__


@dataclass(frozen=True)
class SessionChoice:
    provider: str   # short name of the provider that actually runs the graph
    note: str       # why, where "auto" passed over one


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
    options.log_severity_level = 3  # ORT's own fallback warnings are replaced by our explicit report
    return options


_ORT = onnxruntime.capi.onnxruntime_pybind11_state
_LOAD_ERRORS = (_ORT.Fail, _ORT.InvalidArgument, _ORT.InvalidProtobuf, _ORT.InvalidGraph, _ORT.NoSuchFile)
_RUN_ERRORS = (_ORT.Fail, _ORT.InvalidArgument, _ORT.RuntimeException)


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
        raise ModelError(f"{path}: cannot be loaded by ONNX Runtime ({str(error).splitlines()[0][:200]})") from None
    if session.get_providers()[0] != PROVIDERS[provider]:
        raise ProviderError(f"{provider}: requested, but ONNX Runtime runs this model on "
                            f"{session.get_providers()[0]} (is onnxruntime-gpu and CUDA installed?)")
    return session


class DisparitySession:
    """float32 (left, right) [N, C, H, W] in [0, 1] -> float32 disparity [N, 1, H, W] in px (stored scale).

    ``busy_wait``: idle intra-op threads spin (the fastest for the network alone) or sleep (for a pipeline whose
    other threads need the CPU).
    """

    precision = "fp32"  # exact; the reduced precisions run in openvino_session.OpenVinoSession

    def __init__(self, path: Path, provider: str = "auto", threads: int | None = None, profile: bool = False,
                 busy_wait: bool = True):
        path = Path(path)
        if not path.is_file():
            raise ModelError(f"{path}: no such model file")
        if provider not in PROVIDER_CHOICES:
            raise ProviderError(f"{provider}: unknown provider (choose from {', '.join(PROVIDER_CHOICES)})")
        check_threads(threads)
        self.path = path
        self.choice, self._session = self._choose(path, provider, threads, profile, busy_wait)
        self.metadata = ModelMetadata.from_properties(
            self._session.get_modelmeta().custom_metadata_map, str(path))
        if self.metadata.precision is not None:
            raise ModelError(f"{path}: an {self.metadata.precision} model (quantized by dmn-quantize); "
                             f"pass --precision {self.metadata.precision}")
        self._check_signature()
        device = "cpu" if self.choice.provider == "cpu" else "cuda"
        self._binding = _BoundBuffers(self._session, device)

    @staticmethod
    def _choose(path: Path, provider: str, threads: int | None, profile: bool,
                busy_wait: bool) -> tuple[SessionChoice, onnxruntime.InferenceSession]:
        if provider != "auto":
            return SessionChoice(provider, ""), _open(path, provider, threads, profile, busy_wait)
        if "cuda" in available_providers():
            try:
                session = _open(path, "cuda", threads, profile, busy_wait)
                _smoke_test(session)
                return SessionChoice("cuda", ""), session
            except (ProviderError, _ORT.RuntimeException, *_LOAD_ERRORS) as error:
                note = f"cuda did not run ({str(error).splitlines()[0][:120]}); using cpu"
                return SessionChoice("cpu", note), _open(path, "cpu", threads, profile, busy_wait)
        return SessionChoice("cpu", ""), _open(path, "cpu", threads, profile, busy_wait)

    def _check_signature(self) -> None:
        inputs = {value.name: value.shape for value in self._session.get_inputs()}
        outputs = {value.name: value.shape for value in self._session.get_outputs()}
        if set(inputs) != set(INPUT_NAMES) or list(outputs) != [OUTPUT_NAME]:
            raise ModelError(f"{self.path}: graph has inputs {sorted(inputs)} and outputs {list(outputs)}, "
                             f"expected left, right -> disparity")
        expected = {**{name: self.metadata.in_channels for name in INPUT_NAMES}, OUTPUT_NAME: 1}
        for name, shape in {**inputs, **outputs}.items():
            if len(shape) != 4 or shape[1] != expected[name] or any(isinstance(dim, int) for dim in
                                                                    (shape[0], shape[2], shape[3])):
                raise ModelError(f"{self.path}: {name} has shape {shape}, expected [N, {expected[name]}, H, W] "
                                 "with symbolic N, H, W")

    @property
    def provider(self) -> str:
        return self.choice.provider

    def run(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """float32 [N, C, H, W] pair -> float32 [N, 1, H, W]; a failing graph or another shape: ModelError."""
        try:
            return self._binding.run(left, right)
        except _RUN_ERRORS as error:
            raise ModelError(f"{self.path}: the graph failed at {left.shape[3]}x{left.shape[2]} "
                             f"({str(error).splitlines()[0][:200]})") from None

    def end_profiling(self) -> str:
        """Path of the ORT profile (JSON trace), when the session was opened with profile=True."""
        return self._session.end_profiling()


def _smoke_test(session: onnxruntime.InferenceSession) -> None:
    """Run once at the minimum size: a CUDA session can load and still fail at its first kernel."""
    channels = session.get_inputs()[0].shape[1]
    frame = np.zeros((1, channels, 8, 8), np.float32)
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
        if left.shape != right.shape:
            raise ValueError(f"left {left.shape} and right {right.shape} differ")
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
