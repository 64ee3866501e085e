"""The runtime's Python API: a DenseMapNet ONNX model that maps stereo images to disparity in pixels."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from dmn_runtime.contract import ModelMetadata
from dmn_runtime.registry import BUNDLED, DEFAULT_MODEL, resolve_model
from dmn_runtime.errors import InputError, ModelError, ProviderError
from dmn_runtime.preprocess import (check_batch, check_image, check_network_input, check_pair, network_size,
                                    prepare_pair)
from dmn_runtime.backends.providers import check_budget, check_precision
from dmn_runtime.backends.onnxruntime_session import DisparitySession
from dmn_runtime.backends.session import Session
from dmn_runtime.validation.memory import check_memory
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.numbers import check_max_disparity, check_scale


def _batch(frames: list[np.ndarray]) -> np.ndarray:
    """N float32 [C, h, w] -> [N, C, h, w]; one frame becomes a view (no copy on the per-frame path)."""
    return frames[0][None] if len(frames) == 1 else np.stack(frames)


@dataclass(frozen=True)
class PreparedBatch:
    """Network input of N checked pairs: float32 [N, C, h, w] in [0, 1] each, and the images' (H, W)."""
    left: np.ndarray
    right: np.ndarray
    input_size: tuple[int, int]


def _override(max_disparity: object) -> float | None:
    """None (the stored max disparity) or an override in px, in validation.numbers' range."""
    return None if max_disparity is None else check_max_disparity(max_disparity)


class DisparityModel:
    """Stereo images (uint8/uint16, H x W[, C], RGB order) -> float32 H x W disparity in px of the input."""

    def __init__(self, session: Session, *, max_disparity: float | None = None):
        max_disparity = _override(max_disparity)
        self.session = session
        self.metadata: ModelMetadata = session.metadata
        self.max_disparity = self.metadata.max_disparity if max_disparity is None else max_disparity
        # The graph scales by the stored max (its probe at load stays within it); an override rescales its output,
        # which then stays within the override, in validation.numbers' range: no float32 overflow.
        self._rescale = np.float32(self.max_disparity / self.metadata.max_disparity)

    @property
    def provider(self) -> str:
        return self.session.provider

    @property
    def precision(self) -> str:
        return self.session.precision

    def run_arrays(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """float32 [N, C, H, W] in [0, 1] pair -> float32 [N, H, W] disparity in px; InputError for any other input
        (``preprocess.check_network_input``: dtype, shape, range); non-finite output (also one that an override's
        rescaling overflows): ModelError. No memory probe: the benchmark times this call."""
        check_network_input(left, right, self.metadata.in_channels)
        return self._run(left, right)

    def _run(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """float32 [N, C, H, W] in [0, 1] pair, already checked (``prepare_batch``'s) -> float32 [N, H, W] disparity
        in px, as ``run_arrays``."""
        disparity = self.session.run(left, right)[:, 0]
        if self._rescale != 1:
            disparity = disparity * self._rescale
        if not np.isfinite(disparity).all():
            raise ModelError(f"{one_line(self.session.path)}: the network's output holds NaN or inf (broken weights?)")
        return disparity

    def predict(self, left: np.ndarray, right: np.ndarray, *, scale: float = 1.0,
                confidence: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """One pair -> float32 H x W disparity in px of the input image (also when ``scale`` != 1); with
        ``confidence``, (that disparity, float32 H x W confidence in [0, 1]) from one batch of 2: the pair and its
        mirrored, swapped twin (``dmn_runtime.confidence``)."""
        if confidence:
            from dmn_runtime.confidence import predict_with_confidence

            return predict_with_confidence(self, left, right, scale=scale)
        return self.predict_batch([left], [right], scale=scale)[0]

    def predict_batch(self, lefts: Sequence[np.ndarray], rights: Sequence[np.ndarray], *,
                      scale: float = 1.0) -> np.ndarray:
        """N pairs of one size (lists, or [N, H, W[, C]] arrays) -> float32 [N, H, W] disparity in px;
        ``scale`` resizes the network's input."""
        return self.run_prepared(self.prepare_batch(lefts, rights, scale=scale))

    def prepare_batch(self, lefts: Sequence[np.ndarray], rights: Sequence[np.ndarray], *,
                      scale: float = 1.0) -> PreparedBatch:
        """N pairs of one size (uint8/uint16 H x W[, C]) -> PreparedBatch; every check happens here.

        Touches no session: a pipeline runs it in another thread than ``run_prepared``.
        """
        lefts, rights = check_batch(lefts, "lefts"), check_batch(rights, "rights")
        if len(lefts) != len(rights) or len(lefts) == 0:
            raise InputError(f"{len(lefts)} left and {len(rights)} right images")
        scale = check_scale(scale)
        for image in (*lefts, *rights):
            check_image(image)
        sizes = {image.shape[:2] for image in lefts}
        if len(sizes) != 1:
            raise InputError(f"a batch needs images of one size, got {sorted(sizes)}")
        for left, right in zip(lefts, rights):
            check_pair(left, right)
        height, width = lefts[0].shape[:2]
        net_width, net_height = network_size(width, height, scale)
        if self.provider == "cpu":
            check_memory("inference", net_width, net_height, batch=len(lefts), scale=scale)
        pairs = [prepare_pair(left, right, self.metadata.in_channels, scale) for left, right in zip(lefts, rights)]
        return PreparedBatch(_batch([pair[0] for pair in pairs]), _batch([pair[1] for pair in pairs]),
                             (height, width))

    def run_prepared(self, batch: PreparedBatch) -> np.ndarray:
        """PreparedBatch -> float32 [N, H, W] disparity in px of the input images' size."""
        disparity = self._run(batch.left, batch.right)
        height, width = batch.input_size
        if disparity.shape[1:] == (height, width):
            return disparity
        # Back to the input's size, and from the network's pixels to the input's.
        ratio = np.float32(width / disparity.shape[2])
        return np.stack([cv2.resize(frame, (width, height), interpolation=cv2.INTER_LINEAR) * ratio
                         for frame in disparity])


def load_model(name_or_path: str | Path = DEFAULT_MODEL, *, provider: str = "auto", threads: int | None = None,
               max_disparity: float | None = None, profile: bool = False,
               precision: str = "fp32", busy_wait: bool = True) -> DisparityModel:
    """A bundled name or .onnx path -> DisparityModel on ``provider`` (auto, cpu, cuda, tensorrt) in ``precision``
    (fp32: ONNX Runtime, exact; bf16: OpenVINO on the CPU; int8: a dmn-quantize model in OpenVINO on the CPU; where
    the CPU lacks the precision's instructions, the exact fp32 model with a note); ``busy_wait=False`` lets ONNX
    Runtime's idle threads sleep, for a pipeline (DisparitySession)."""
    check_precision(precision, provider)
    max_disparity = _override(max_disparity)
    if precision != "fp32" and profile:
        raise InputError("--profile writes ONNX Runtime's trace: it goes with --precision fp32")
    path = resolve_model(name_or_path, precision=precision)
    missing = ""
    if precision != "fp32":
        # Imports the precision's engine: a missing extra is an error, a CPU without the instructions is not.
        from dmn_runtime.backends.openvino_session import OpenVinoSession, missing_instructions

        missing = missing_instructions(precision)
        if not missing:
            return DisparityModel(OpenVinoSession(path, precision=precision, threads=threads,
                                                  max_disparity=max_disparity), max_disparity=max_disparity)
        if precision == "int8" and str(name_or_path) not in BUNDLED:
            raise ProviderError(f"{missing}: an int8 file has no fp32 model beside it to run instead; run the fp32 "
                                "model it was quantized from")
    session = DisparitySession(resolve_model(name_or_path), provider=provider, threads=threads, profile=profile,
                               busy_wait=busy_wait, note=f"{missing}; running fp32 (exact)" if missing else "")
    model = DisparityModel(session, max_disparity=max_disparity)
    if precision == "bf16" and missing:  # the same refusal as where the CPU has bf16: the answer does not depend on it
        check_budget(precision, model.metadata, model.max_disparity)
    return model
