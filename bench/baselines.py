"""Baselines timed beside the exported model: the naive export, PyTorch eager, and OpenCV's StereoSGBM."""
from __future__ import annotations

import warnings
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

# StereoSGBM as benchmarked: OpenCV's documented smoothness terms P1 = 8*cn*b^2, P2 = 32*cn*b^2 for a
# block size b and cn channels, the fast 3-way mode, 128 disparities (a multiple of 16, as it requires;
# fewer on images under 256 px wide, where OpenCV needs the range to stay below the width).
SGBM_BLOCK = 5
SGBM_DISPARITIES = 128


def sgbm_range(wanted: float, width: int) -> int:
    """StereoSGBM's disparity range: ``wanted`` rounded up to a multiple of 16, kept below half the width."""
    rounded = -(-int(np.ceil(wanted)) // 16) * 16
    return max(16, min(rounded, (width // 2) // 16 * 16))


def sgbm_matcher(channels: int, num_disparities: int = SGBM_DISPARITIES) -> cv2.StereoSGBM:
    """OpenCV's semi-global matcher in the configuration above."""
    return cv2.StereoSGBM_create(
        minDisparity=0, numDisparities=num_disparities, blockSize=SGBM_BLOCK,
        P1=8 * channels * SGBM_BLOCK ** 2, P2=32 * channels * SGBM_BLOCK ** 2, disp12MaxDiff=1,
        uniquenessRatio=10, speckleWindowSize=100, speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)


def sgbm_disparity(matcher: cv2.StereoSGBM, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """uint8 H x W[, 3] RGB pair -> float32 H x W disparity in px; holes (no match) are NaN."""
    fixed = matcher.compute(left, right)  # int16, 4 fractional bits, minDisparity - 1 where invalid
    disparity = fixed.astype(np.float32) / 16.0
    disparity[fixed < matcher.getMinDisparity() * 16] = np.nan
    return disparity


def bundled_checkpoint(name: str) -> Path:
    from importlib import resources

    return Path(str(resources.files("dmn_export") / "models" / f"{name}.pt"))


def export_naive(name: str, out_path: Path) -> Path:
    """The straightforward port, exported with torch's legacy TorchScript exporter: the speed baseline."""
    import torch

    from dmn_export.checkpoint import load_checkpoint
    from dmn_export.onnx_export import PixelDisparity, metadata_props
    from dmn_runtime.contract import INPUT_NAMES, OUTPUT_NAME

    model, metadata = load_checkpoint(bundled_checkpoint(name))
    example = (torch.rand(1, model.in_channels, 44, 60), torch.rand(1, model.in_channels, 44, 60))
    axes = {name: {0: "batch", 2: "height", 3: "width"} for name in (*INPUT_NAMES, OUTPUT_NAME)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation notice
        torch.onnx.export(PixelDisparity(model, metadata["max_disparity"]).eval(), example, str(out_path),
                          input_names=list(INPUT_NAMES), output_names=[OUTPUT_NAME], dynamic_axes=axes,
                          dynamo=False, opset_version=17)
    import onnx

    proto = onnx.load(str(out_path))
    onnx.helper.set_model_props(proto, metadata_props(metadata, "naive"))
    onnx.save(proto, str(out_path))
    return out_path


def torch_eager(name: str, threads: int | None) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """PyTorch eager with the bundled weights: float32 [N, C, H, W] pair in [0, 1] -> float32 [N, 1, H, W] px."""
    import torch

    from dmn_export.checkpoint import load_checkpoint

    if threads:
        torch.set_num_threads(threads)
    model, metadata = load_checkpoint(bundled_checkpoint(name))

    def run(left: np.ndarray, right: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return (model(torch.from_numpy(left), torch.from_numpy(right)) * metadata["max_disparity"]).numpy()
    return run
