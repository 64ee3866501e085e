"""DenseMapNet runtime: stereo disparity with ONNX Runtime, without torch.

    from dmn_runtime import load_model
    model = load_model()                     # the default model; or a bundled name, or an exported .onnx
    disparity = model.predict(left, right)   # uint8 H x W x 3 RGB -> float32 H x W, px
"""
from __future__ import annotations

from typing import Any

__all__ = ["load_model", "DisparityModel", "ModelMetadata", "BUNDLED", "DEFAULT_MODEL"]


def __getattr__(name: str) -> Any:
    # Lazy: the CLIs import this package for --help without paying for onnxruntime and OpenCV.
    if name in ("load_model", "DisparityModel"):
        from dmn_runtime import model
        return getattr(model, name)
    if name == "ModelMetadata":
        from dmn_runtime import contract
        return contract.ModelMetadata
    if name in ("BUNDLED", "DEFAULT_MODEL"):
        from dmn_runtime import registry
        return getattr(registry, name)
    raise AttributeError(f"module 'dmn_runtime' has no attribute {name!r}")
