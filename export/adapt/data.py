"""The pairs an adaptation fits the head to, prepared once: gray views, the frozen base's disparity and the
teacher's, as tensors; and the strips a training step takes from them."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from dmn_runtime.preprocess import to_network

STRIP_MULTIPLE = 4  # strip heights and offsets keep the head's 1/4-resolution grid where inference has it


@dataclass(frozen=True)
class AdaptPair:
    """One pair, prepared: each tensor float32 [1, 1, H, W]; views in [0, 1], disparities in px (teacher NaN where it
    has none; filled: the teacher's holes filled along their rows, ``sgbm.fill_holes``, NaN where a row has none)."""
    label: str
    left: torch.Tensor
    right: torch.Tensor
    base: torch.Tensor
    teacher: torch.Tensor
    filled: torch.Tensor

    @property
    def size(self) -> tuple[int, int]:
        """(H, W)"""
        return int(self.left.shape[2]), int(self.left.shape[3])


def gray_tensor(image: np.ndarray) -> torch.Tensor:
    """uint8/uint16 H x W[, C] RGB image -> float32 [1, 1, H, W] gray in [0, 1], the luma ``RefineHead`` computes."""
    unit = to_network(image, 3)  # [3, H, W]
    luma = np.tensordot(np.asarray((0.299, 0.587, 0.114), np.float32), unit, axes=1)
    return torch.from_numpy(np.ascontiguousarray(luma, np.float32))[None, None]


def prepare_pair(label: str, left: np.ndarray, right: np.ndarray, base: np.ndarray,
                 teacher: np.ndarray) -> AdaptPair:
    """uint8/uint16 H x W[, C] pair, float32 H x W base and teacher disparity px -> AdaptPair."""
    from dmn_runtime.sgbm import fill_holes

    as_tensor = lambda array: torch.from_numpy(np.ascontiguousarray(array, np.float32))[None, None]  # noqa: E731
    return AdaptPair(label, gray_tensor(left), gray_tensor(right), as_tensor(base), as_tensor(teacher),
                     as_tensor(fill_holes(teacher)))


@dataclass(frozen=True)
class Strips:
    """A training step's data: float32 [S, 1, rows, W] each, channels-last (teacher and filled NaN where they have
    none)."""
    left: torch.Tensor
    right: torch.Tensor
    base: torch.Tensor
    teacher: torch.Tensor
    filled: torch.Tensor


def strip_rows(height: int, wanted: int) -> int:
    """The rows of a strip from an image ``height`` rows high: ``wanted``, or the whole height cut to a multiple of
    STRIP_MULTIPLE where the image is lower."""
    return min(wanted, height - height % STRIP_MULTIPLE) if height >= STRIP_MULTIPLE else height


def draw_strips(pairs: list[AdaptPair], rng: np.random.Generator, count: int, rows: int) -> Strips:
    """``count`` full-width strips of ``rows`` rows (``strip_rows``) from one pair drawn at random -> Strips.

    Full width keeps every match inside the strip; the rows start at a multiple of STRIP_MULTIPLE.
    """
    pair = pairs[int(rng.integers(len(pairs)))]
    height = pair.size[0]
    rows = strip_rows(height, rows)
    tops = rng.integers(0, (height - rows) // STRIP_MULTIPLE + 1, count) * STRIP_MULTIPLE

    def cut(tensor: torch.Tensor) -> torch.Tensor:
        return torch.cat([tensor[:, :, top:top + rows] for top in tops]).contiguous(memory_format=torch.channels_last)
    return Strips(cut(pair.left), cut(pair.right), cut(pair.base), cut(pair.teacher), cut(pair.filled))
