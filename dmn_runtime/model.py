"""The runtime's Python API: a DenseMapNet ONNX model that maps stereo images to disparity in pixels."""
from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from dmn_runtime.contract import ModelMetadata
from dmn_runtime.registry import DEFAULT_MODEL, ResolvedModel, resolve
from dmn_runtime.errors import InputError, ModelError
from dmn_runtime.extras import installed
from dmn_runtime.preprocess import check_batch, check_image, check_network_input, check_pair, to_network
from dmn_runtime.backends.choice import (ModelFacts, Request, Variant, check_request, check_stream, check_streams,
                                         choose)
from dmn_runtime.backends.onnxruntime_session import AVAILABLE_PROVIDERS, OnnxRuntimeSession, read_metadata
from dmn_runtime.backends.session import Session, in_disparity_range
from dmn_runtime import cpu as cpus
from dmn_runtime.validation.choices import check_flag
from dmn_runtime.validation.memory import check_memory
from dmn_runtime.validation.messages import one_line, option
from dmn_runtime.validation.numbers import check_max_disparity, check_scale, check_threads
from dmn_runtime.validation.sizes import check_static_shape


@dataclass(frozen=True)
class PreparedBatch:
    """Network input of N checked pairs: float32 [N, C, h, w] in [0, 1] each, and the images' (H, W)."""
    left: np.ndarray
    right: np.ndarray
    input_size: tuple[int, int]


def _resized(frames: np.ndarray, width: int, height: int) -> np.ndarray:
    """float32 [N, h, w] -> float32 [N, height, width], bilinear."""
    return np.stack([cv2.resize(frame, (width, height), interpolation=cv2.INTER_LINEAR) for frame in frames])


class DisparityModel:
    """Stereo images (uint8/uint16, H x W[, C], RGB order) -> float32 H x W disparity in px of the input; made by
    ``load_model`` (or from a command's plan).

    ``variant``: the backend and precision its session runs, and why (``backends.choice``); ``streams``: how many
    callers run it at once (``run_prepared(..., stream=i)``; callers of one stream take turns); ``provider``,
    ``precision``, ``backend``, ``confident``: its session's (fixed at load), ``confident``: whether the model gives
    its own confidence (a second graph output: a dmn-adapt model)."""

    def __init__(self, model: ResolvedModel, request: Request, *, threads: int | None, streams: int | None,
                 max_disparity: float | None, profile: bool = False, busy_wait: bool = True):
        """A resolved model and checked values (``load_model``'s door, or a command's plan), opened in the variant
        ``choose`` picks; nothing is checked again. ``max_disparity``: an override in px (None: the stored one)."""
        self.variant = variant = _variant(model, request, max_disparity)
        path = model.file(variant.precision)
        pinned = model.pinned(path)  # a bundled file of the registry's bytes: graph and metadata checked when bundled
        if variant.backend == "openvino":
            from dmn_runtime.backends.openvino_session import OpenVinoSession

            self.session: Session = OpenVinoSession(path, precision=variant.precision, threads=threads,
                                                    streams=streams, max_disparity=max_disparity, profile=profile,
                                                    note=variant.note, pinned=pinned)
        else:
            self.session = OnnxRuntimeSession(path, provider=request.provider, threads=threads, streams=streams,
                                              profile=profile, busy_wait=busy_wait, note=variant.note, pinned=pinned)
        session = self.session
        self.metadata: ModelMetadata = session.metadata
        self.max_disparity = self.metadata.max_disparity if max_disparity is None else max_disparity
        # The graph scales by the stored max (its probe at load stays within it); an override rescales its output,
        # which then stays within the override, in validation.numbers' range: no float32 overflow.
        self._rescale = np.float32(self.max_disparity / self.metadata.max_disparity)
        self._static = self.metadata.static_shape  # (N, H, W) of a static model, else None
        self.provider, self.precision, self.backend = session.provider, session.precision, session.backend
        self.streams, self.confident = session.streams, session.confident
        self._on_cpu = self.provider == "cpu"
        self._fitting: set[tuple[int, int, int]] = set()  # (batch, width, height) whose memory check passed
        # Callers of one stream take turns: its session's buffers (ONNX Runtime's IO binding, OpenVINO's infer
        # request) serve one frame at a time; two threads on one stream got each other's disparity, or hung
        self._turns = tuple(threading.Lock() for _ in range(self.streams))

    def check_shape(self, batch: int, width: int, height: int, *, hint: str | None = None) -> None:
        """InputError unless this model takes a network input of ``batch`` x width x height: any, or a static
        model's one shape (``hint``: what to do instead, in place of the default)."""
        check_static_shape(self._static, batch, width, height, one_line(self.session.path), hint=hint)

    def run_arrays(self, left: np.ndarray, right: np.ndarray, stream: int = 0, *,
                   confidence: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """float32 [N, C, H, W] in [0, 1] pair -> float32 [N, H, W] disparity in px, on ``stream`` (checked); with
        ``confidence`` (a ``confident`` model), (that, float32 [N, H, W] confidence in [0, 1]). InputError for any
        other input (``preprocess.check_network_input``: dtype, shape, range) or a static model's other size;
        non-finite output (also one that an override's rescaling overflows): ModelError. No memory probe: the
        benchmark times this call."""
        confidence = check_flag(confidence, "confidence")
        check_network_input(left, right, self.metadata.in_channels)
        self.check_shape(left.shape[0], left.shape[3], left.shape[2])
        return self.run_prepared(PreparedBatch(left, right, left.shape[2:]), check_stream(stream, self.streams),
                                 confidence=confidence)

    def predict(self, left: np.ndarray, right: np.ndarray, *, scale: float = 1.0,
                confidence: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """One pair -> float32 H x W disparity in px of the input image (also when ``scale`` != 1); with
        ``confidence``, (that disparity, float32 H x W confidence in [0, 1]): the model's own where it gives one,
        else from one batch of 2, the pair and its mirrored, swapped twin (``dmn_runtime.confidence``). InputError
        for a ``confidence`` that is not True or False (``check_flag``)."""
        if check_flag(confidence, "confidence"):
            from dmn_runtime.confidence import predict_with_confidence

            return predict_with_confidence(self, left, right, scale=scale)
        return self.predict_batch([left], [right], scale=scale)[0]

    def predict_batch(self, lefts: Sequence[np.ndarray], rights: Sequence[np.ndarray], *,
                      scale: float = 1.0, stream: int = 0) -> np.ndarray:
        """N pairs of one size (lists, or [N, H, W[, C]] arrays) -> float32 [N, H, W] disparity in px, on
        ``stream`` (0 to streams - 1; InputError for another); ``scale`` resizes the network's input."""
        stream = check_stream(stream, self.streams)
        return self.run_prepared(self.prepare_batch(lefts, rights, scale=scale), stream)

    def prepare_batch(self, lefts: Sequence[np.ndarray], rights: Sequence[np.ndarray], *,
                      scale: float = 1.0) -> PreparedBatch:
        """N pairs of one size (uint8/uint16 H x W[, C]) -> PreparedBatch; every argument is checked here (the
        door of predict and predict_batch), then ``prepare_images``.

        Touches no session: a pipeline runs it in another thread than ``run_prepared``.
        """
        lefts, rights = check_batch(lefts, "lefts"), check_batch(rights, "rights")
        if len(lefts) != len(rights) or len(lefts) == 0:
            raise InputError(f"{len(lefts)} left and {len(rights)} right images")
        scale = check_scale(scale)
        for image in (*lefts, *rights):
            check_image(image)
        return self.prepare_images(lefts, rights, scale)

    def prepare_images(self, lefts: list[np.ndarray], rights: list[np.ndarray], scale: float) -> PreparedBatch:
        """N >= 1 pairs of uint8/uint16 H x W[, C] images, as ``io.images.read_image`` reads them (or checked by
        ``prepare_batch``), and a checked ``scale`` -> PreparedBatch; InputError for pairs of other sizes, a size
        the network or a static model does not take, or one that does not fit in memory (checked once per size:
        the memory of every stream, as a pipeline runs them)."""
        sizes = {image.shape[:2] for image in lefts}
        if len(sizes) != 1:
            raise InputError(f"a batch needs images of one size, got {sorted(sizes)}")
        for left, right in zip(lefts, rights):
            net_width, net_height = check_pair(left, right, scale)
        shape = (len(lefts), net_width, net_height)
        if shape not in self._fitting:
            if self._static is not None:  # a dynamic model takes any size check_pair lets through
                check_static_shape(self._static, *shape, one_line(self.session.path))
            if self._on_cpu:
                check_memory("inference", net_width, net_height, batch=len(lefts) * self.streams, scale=scale,
                             reserve=self.session.ADDRESS_SPACE_RESERVE)
            self._fitting.add(shape)
        channels = self.metadata.in_channels
        sides = [[to_network(image, channels, scale) for image in images] for images in (lefts, rights)]
        # One pair's frames become views (no copy on the per-frame path); more are stacked.
        left, right = (frames[0][None] if len(frames) == 1 else np.stack(frames) for frames in sides)
        return PreparedBatch(left, right, lefts[0].shape[:2])

    def run_prepared(self, batch: PreparedBatch, stream: int = 0, *,
                     confidence: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """PreparedBatch -> float32 [N, H, W] disparity in px of the input images' size, on ``stream``; with
        ``confidence`` (a ``confident`` model), (that, float32 [N, H, W] confidence in [0, 1] at the same size).
        ModelError for a non-finite output (also one that an override's rescaling overflows) or a disparity outside
        [0, the run's max disparity]."""
        with self._turns[stream]:
            if confidence:
                disparity, certainty = self.session.run_confidence(batch.left, batch.right, stream)
                certainty = certainty[:, 0]
            else:
                disparity, certainty = self.session.run(batch.left, batch.right, stream), None
        disparity = disparity[:, 0]
        if self._rescale != 1:
            disparity = disparity * self._rescale
        # The output contract (never written otherwise): finite, and a disparity in [0, the run's max disparity] (a
        # graph of one's own that is not DenseMapNet's scaled sigmoid is refused)
        low, high = float(disparity.min()), float(disparity.max())
        if not np.isfinite((low, high)).all() or (certainty is not None and not np.isfinite(certainty).all()):
            raise ModelError(f"{one_line(self.session.path)}: the network's output holds NaN or inf (broken weights?)")
        if not in_disparity_range(low, high, self.max_disparity):
            raise ModelError(f"{one_line(self.session.path)}: the network's output is {low:.3g} to {high:.3g} px, "
                             f"outside the model's [0, {self.max_disparity:g}] px (not DenseMapNet's scaled sigmoid?)")
        height, width = batch.input_size
        if disparity.shape[1:] != (height, width):
            # Back to the input's size, and from the network's pixels to the input's.
            ratio = np.float32(width / disparity.shape[2])
            disparity = _resized(disparity, width, height) * ratio
            certainty = None if certainty is None else np.clip(_resized(certainty, width, height), 0, 1)
        return disparity if certainty is None else (disparity, certainty)


def _variant(model: ResolvedModel, request: Request, max_disparity: float | None) -> Variant:
    """The variant of a resolved model for a checked ``request`` on this CPU (``backends.choice.choose``), from
    what the choice reads of the model: a bundled name's registry card, a path's own metadata."""
    card = model.card
    facts = (ModelFacts(card.name, card.name, card.max_disparity, card.bf16_stages is not None, int8_artifact=card.int8)
             if card is not None else ModelFacts.of(model.given, read_metadata(model.path)))
    openvino = installed("openvino")
    cpu = cpus.this_cpu()
    if cpu.flags is None and openvino:  # no /proc/cpuinfo: OpenVINO's word for the instructions
        from dmn_runtime.backends.openvino_session import capabilities

        cpu = cpus.with_capabilities(cpu, capabilities())
    gpu = request.provider == "auto" and "cuda" in AVAILABLE_PROVIDERS
    return choose(cpu, request, facts, max_disparity=max_disparity, openvino=openvino, gpu=gpu)


def _resolved(name_or_path: str | Path | ResolvedModel, request: Request) -> ResolvedModel:
    """The door's resolution of a model (one resolved already, ``registry.resolve``'s, is not resolved again): its
    file there, and for int8 a bundled name's int8 artifact."""
    model = name_or_path if isinstance(name_or_path, ResolvedModel) else resolve(name_or_path)
    model.check_file()
    if request.precision == "int8":
        model.file("int8")  # a bundled name without an int8 artifact: refused here
    return model


def choose_variant(name_or_path: str | Path | ResolvedModel, request: Request,
                   max_disparity: float | None = None) -> Variant:
    """The variant ``load_model`` runs the model in for ``request`` on this CPU (``backends.choice.choose``)."""
    request = check_request(request)
    return _variant(_resolved(name_or_path, request), request, max_disparity)


def load_model(name_or_path: str | Path | ResolvedModel = DEFAULT_MODEL, *, provider: str = "auto",
               backend: str = "auto", precision: str = "auto", threads: int | None = None, streams: int | None = 1,
               max_disparity: float | None = None, profile: bool = False, busy_wait: bool = True) -> DisparityModel:
    """A bundled name or .onnx path (or a model ``registry.resolve`` resolved) -> DisparityModel on ``provider``
    (auto, cpu, cuda, tensorrt) in the variant ``choose_variant`` picks for ``backend`` (auto, onnxruntime,
    openvino) and ``precision`` (auto: the fastest within the accuracy budget on this CPU; fp32: exact; bf16, int8: OpenVINO on the CPU's instructions, where the
    CPU lacks them the exact fp32 model with a note). ``streams``: sessions (or infer requests) that callers may run
    at once, ``threads`` shared out among them (None: the backend's best number for this CPU); ``profile``: per-layer
    counters of one stream (``session.end_profiling``); ``busy_wait=False`` lets ONNX Runtime's idle threads sleep,
    for a pipeline (OnnxRuntimeSession). Every argument is checked here, once."""
    max_disparity = None if max_disparity is None else check_max_disparity(max_disparity)
    profile, busy_wait = check_flag(profile, "profile"), check_flag(busy_wait, "busy_wait")
    threads = check_threads(threads)
    streams = check_streams(streams, threads)
    if profile and streams != 1:
        raise InputError(f"{option('profile')} times one stream, not {option('streams', streams)}")
    request = check_request(Request(backend, precision, provider))
    return DisparityModel(_resolved(name_or_path, request), request, threads=threads, streams=streams,
                          max_disparity=max_disparity, profile=profile, busy_wait=busy_wait)
