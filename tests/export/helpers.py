"""What the torch side's test modules share: seeded random weights, the bundled .pt files, checkpoint metadata,
and procedural scenes at whole-pixel disparities with their numpy warp."""
from __future__ import annotations

from importlib import resources
from pathlib import Path

import cv2
import numpy as np
import torch

from dmn_export.model import DenseMapNet
from dmn_export.training.synthetic_stereo import TEXTURE_KINDS, Plane, make_texture
from dmn_runtime.contract import FORMAT_VERSION, ModelMetadata

BUNDLED_PT = Path(str(resources.files("dmn_export") / "models"))


def random_state(in_channels: int) -> dict[str, torch.Tensor]:
    """A DenseMapNet state dict of ``in_channels`` with random weights (seeded by ``in_channels``) and positive
    running variances."""
    torch.manual_seed(in_channels)
    model = DenseMapNet(in_channels)
    state = model.state_dict()
    for key, value in state.items():
        if key.endswith("running_var"):
            state[key] = torch.rand_like(value) + 0.5
        elif value.dtype.is_floating_point:
            state[key] = torch.randn_like(value) * 0.2
    return state


def metadata_dict(**changes) -> dict:
    """Complete checkpoint metadata of a test model as a ``.pt`` stores it, with ``changes`` applied."""
    base = {"format_version": FORMAT_VERSION, "name": "test", "in_channels": 3, "max_disparity": 192.0,
            "max_disparity_source": "test", "max_disparity_certain": True, "trained_on": "nothing",
            "native_resolution": "64x32", "input_normalization": "uint8 / 255 -> [0, 1]", "color_order": "RGB",
            "source_file": "w.h5", "source_sha256": "0" * 64, "license": "MIT"}
    return {**base, **changes}


def metadata(**changes) -> ModelMetadata:
    """Complete ModelMetadata of a test model, with ``changes`` applied."""
    return ModelMetadata.from_dict(metadata_dict(**changes), "test")


def warp_right_to_left(right: np.ndarray, disparity: np.ndarray) -> np.ndarray:
    """H x W x C right view, H x W float32 disparity (px) -> H x W x C float32: the right view sampled at
    x - d(x, y), bilinear (the numpy reference)."""
    rows, cols = np.mgrid[0:disparity.shape[0], 0:disparity.shape[1]].astype(np.float32)
    return cv2.remap(right.astype(np.float32), cols - disparity, rows, cv2.INTER_LINEAR)


def integer_scene(seed: int, height: int = 64, width: int = 128) -> list[Plane]:
    """Random fronto-parallel planes at whole-pixel disparities, textures of every kind, random shapes."""
    rng = np.random.default_rng(seed)
    planes = [Plane(0.0, 0.0, 3.0, 0, 0, None, make_texture(rng, height, width + 40, "octaves"))]
    for number, kind in enumerate(TEXTURE_KINDS):
        top, left = int(rng.integers(0, height - 16)), int(rng.integers(0, width))
        mask = (rng.random((16, 24)) < 0.8).astype(np.uint8)
        planes.append(Plane(0.0, 0.0, float(4 + 3 * number), top, left, mask, make_texture(rng, 16, 24, kind)))
    return planes
