"""What several export test modules share: random DenseMapNet weights, checkpoint metadata, the bundled .pt
folder, and procedural scenes with whole-pixel disparities."""
from pathlib import Path

import cv2
import numpy as np
import torch

from dmn_export.model import DenseMapNet
from dmn_export.training.synthetic_stereo import TEXTURE_KINDS, Plane, make_texture
from dmn_runtime.contract import FORMAT_VERSION

BUNDLED_PT = Path(__file__).resolve().parents[2] / "export" / "models"


def random_state(in_channels: int) -> dict[str, torch.Tensor]:
    """A DenseMapNet state_dict of random weights (seeded by ``in_channels``), batch-norm variances in [0.5, 1.5)."""
    torch.manual_seed(in_channels)
    model = DenseMapNet(in_channels)
    state = model.state_dict()
    for key, value in state.items():
        if key.endswith("running_var"):
            state[key] = torch.rand_like(value) + 0.5
        elif value.dtype.is_floating_point:
            state[key] = torch.randn_like(value) * 0.2
    return state


def metadata(**changes):
    """A checkpoint's metadata that the contract accepts, with ``changes``."""
    base = {"format_version": FORMAT_VERSION, "name": "test", "in_channels": 3, "max_disparity": 192.0,
            "max_disparity_source": "test", "max_disparity_certain": True, "trained_on": "nothing",
            "native_resolution": "64x32", "input_normalization": "uint8 / 255 -> [0, 1]", "color_order": "RGB",
            "source_file": "w.h5", "source_sha256": "0" * 64, "license": "MIT"}
    return {**base, **changes}


def warp_right_to_left(right: np.ndarray, disparity: np.ndarray) -> np.ndarray:
    """numpy reference: right sampled at x - d(x, y), bilinear."""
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
