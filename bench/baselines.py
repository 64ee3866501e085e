"""Baselines timed beside the exported model: the naive export and PyTorch eager (StereoSGBM: dmn_runtime.sgbm)."""
from __future__ import annotations

import warnings
from pathlib import Path
from typing import Callable

import numpy as np

def export_naive(name: str, out_path: Path) -> Path:
    """The straightforward port, exported with torch's legacy TorchScript exporter: the speed baseline."""
    import torch

    from dmn_export.checkpoint import bundled_checkpoint, load_checkpoint
    from dmn_export.onnx_export import PixelDisparity, metadata_props
    from dmn_runtime.contract import INPUT_NAMES, OUTPUT_NAME

    model, metadata = load_checkpoint(bundled_checkpoint(name))
    example = (torch.rand(1, model.in_channels, 44, 60), torch.rand(1, model.in_channels, 44, 60))
    axes = {name: {0: "batch", 2: "height", 3: "width"} for name in (*INPUT_NAMES, OUTPUT_NAME)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation notice
        torch.onnx.export(PixelDisparity(model, metadata.max_disparity).eval(), example, str(out_path),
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

    from dmn_export.checkpoint import bundled_checkpoint, load_checkpoint

    if threads:
        torch.set_num_threads(threads)
    model, metadata = load_checkpoint(bundled_checkpoint(name))

    def run(left: np.ndarray, right: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return (model(torch.from_numpy(left), torch.from_numpy(right)) * metadata.max_disparity).numpy()
    return run
