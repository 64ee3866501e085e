"""A rendered stereo scene with exact disparity: test data with known truth (the bundled sample is the street
of tests/street.py).

Fronto-parallel textured shapes in front of a background and a ground plane whose disparity grows
towards the bottom row. The right view is rendered from the left one layer by layer, far to near, so
occlusions are right; the returned disparity is the left view's, in px.
"""
from __future__ import annotations

import cv2
import numpy as np


def _texture(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """float32 H x W x 3 in [0, 1]: smooth multi-scale colour noise with some fine detail."""
    texture = np.zeros((height, width, 3), np.float32)
    for cell, weight in ((64, 0.5), (16, 0.3), (4, 0.2)):
        coarse = rng.random((height // cell + 2, width // cell + 2, 3)).astype(np.float32)
        texture += weight * cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
    return np.clip(texture, 0, 1)


def render_stereo_pair(width: int = 640, height: int = 360,
                       seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """-> (left uint8 H x W x 3 RGB, right uint8 H x W x 3 RGB, left disparity float32 H x W in px)."""
    rng = np.random.default_rng(seed)
    cols = np.arange(width, dtype=np.float32)[None, :].repeat(height, 0)
    rows = np.arange(height, dtype=np.float32)[:, None].repeat(width, 1)
    horizon = 0.45 * height
    ground = np.where(rows > horizon, 6 + 44 * (rows - horizon) / (height - horizon), 0).astype(np.float32)
    # Layers, far to near: (disparity map, coverage mask, texture), all in left-image coordinates.
    layers = [(np.full((height, width), 5.0, np.float32), np.ones((height, width), bool)),
              (ground, rows > horizon)]
    for _ in range(6):
        disparity = float(rng.uniform(12, 60))
        mask = np.zeros((height, width), np.uint8)
        center = (int(rng.uniform(0.1, 0.9) * width), int(rng.uniform(0.15, 0.8) * height))
        size = (int(rng.uniform(0.05, 0.14) * width), int(rng.uniform(0.08, 0.2) * height))
        if rng.random() < 0.5:
            cv2.ellipse(mask, center, size, float(rng.uniform(0, 180)), 0, 360, 1, -1)
        else:
            cv2.rectangle(mask, (center[0] - size[0], center[1] - size[1]),
                          (center[0] + size[0], center[1] + size[1]), 1, -1)
        layers.append((np.full((height, width), disparity, np.float32), mask.astype(bool)))
    left = np.zeros((height, width, 3), np.float32)
    right = np.zeros((height, width, 3), np.float32)
    truth = np.zeros((height, width), np.float32)
    for disparity, mask in layers:
        texture = _texture(rng, height, width)
        left[mask] = texture[mask]
        truth[mask] = disparity[mask]
        # A right-image pixel x_r shows the left-image point x = x_r + d; the ground's d depends on the row
        # only, so sampling along the row at x_r + d(row) is exact.
        map_x = cols + disparity
        warped = cv2.remap(texture, map_x, rows, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        covered = cv2.remap(mask.astype(np.float32), map_x, rows, cv2.INTER_NEAREST,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0.5
        right[covered] = warped[covered]
    to_uint8 = lambda image: np.rint(image * 255).astype(np.uint8)  # noqa: E731
    return to_uint8(left), to_uint8(right), truth
