"""Images -> network input: channel conversion, [0, 1] scaling, optional resizing."""
from __future__ import annotations

from typing import Iterable, Sequence

import cv2
import numpy as np

from dmn_runtime.errors import InputError
from dmn_runtime.validation.arrays import check_ndarray
from dmn_runtime.validation.sizes import check_size, scaled_size


# (dtype kind, bytes per sample) of the pixels the network takes (uint8, uint16 in either byte order) -> the factor
# that maps them onto [0, 1].
_UNIT_SCALES = {("u", 1): np.float32(1.0 / 255.0), ("u", 2): np.float32(1.0 / 65535.0)}


def check_image(image: np.ndarray) -> None:
    """Raise InputError unless ``image`` is a plain (``validation.arrays.check_ndarray``: no matrix, no masked
    array) uint8/uint16 H x W or H x W x 1|3|4 array (channels last)."""
    check_ndarray(image, "an image")
    if image.ndim == 3 and image.shape[2] not in (1, 3, 4) and image.shape[0] in (1, 3, 4):
        raise InputError(f"image of shape {image.shape} looks like C x H x W; give H x W x C "
                         "(image.transpose(1, 2, 0))")
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3, 4)):
        raise InputError(f"image of shape {image.shape} is not H x W gray, H x W x 3 RGB or H x W x 4 RGBA")
    if (image.dtype.kind, image.dtype.itemsize) not in _UNIT_SCALES:  # after the shape: one message for both
        raise InputError(f"{image.dtype} images are not supported (uint8 or uint16)")


def check_batch(images: Sequence[np.ndarray] | np.ndarray, what: str) -> list[np.ndarray]:
    """N images (a sequence, or an N x H x W[, C] array) -> a list of the N; InputError naming ``what`` where it is
    one image (an H x W array, or H x W x 1|3|4: a batch of those would be images 1 to 4 px wide) and where it is
    no sequence (None, a number)."""
    if isinstance(images, np.ndarray) and (images.ndim == 2 or (images.ndim == 3 and images.shape[2] in (1, 3, 4))):
        raise InputError(f"{what}: one image of shape {images.shape} where a sequence of images is expected; give "
                         "a list of images or an N x H x W[, C] array (predict takes one pair)")
    if (isinstance(images, (str, bytes)) or not isinstance(images, Iterable)
            or (isinstance(images, np.ndarray) and images.ndim == 0)):
        raise InputError(f"{what} must be a sequence of images or an N x H x W[, C] array, got "
                         f"{type(images).__name__}")
    return list(images)


def check_network_input(left: object, right: object, in_channels: int) -> None:
    """InputError unless ``left`` and ``right`` are a pair as the network takes it, float32 [N, C, H, W] in [0, 1]
    each (what ``to_network`` makes), naming the side for another type, dtype or shape (C = ``in_channels``, N >= 1,
    H, W at least the network's minimum), a value outside [0, 1] (uint8 0..255 given as float32 included) or NaN,
    and for two shapes."""
    for array, what in ((left, "left"), (right, "right")):
        check_ndarray(array, what)
        if array.dtype != np.float32:
            raise InputError(f"{what} must be float32 in [0, 1] (network input; predict takes uint8/uint16 images), "
                             f"got {array.dtype}")
        if array.ndim != 4 or array.shape[0] < 1 or array.shape[1] != in_channels:
            raise InputError(f"{what} must be float32 [N, {in_channels}, H, W] (N >= 1), got shape {array.shape}")
    if left.shape != right.shape:
        raise InputError(f"left has shape {left.shape} but right has shape {right.shape}")
    check_size(left.shape[3], left.shape[2])
    for array, what in ((left, "left"), (right, "right")):
        low, high = float(array.min()), float(array.max())
        if not (low >= 0 and high <= 1):  # NaN fails both
            raise InputError(f"{what} must lie in [0, 1] (pixels / the dtype's maximum), got values from {low:.7g} "
                             f"to {high:.7g}")


def check_pair(left: np.ndarray, right: np.ndarray, scale: float = 1.0) -> tuple[int, int]:
    """Two images H x W[, C] -> the (width, height) the network runs at for them at ``scale``
    (``validation.sizes.check_size``); InputError for two sizes, or a size the network does not take."""
    if left.shape[:2] != right.shape[:2]:
        raise InputError(f"left is {left.shape[1]}x{left.shape[0]} but right is {right.shape[1]}x{right.shape[0]}")
    return check_size(left.shape[1], left.shape[0], scale=scale)


def resize(image: np.ndarray, scale: float) -> np.ndarray:
    """H x W[, C] -> round(H * scale) x round(W * scale)[, C], area filter when shrinking."""
    height, width = image.shape[:2]
    size = scaled_size(width, height, scale)
    interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    resized = cv2.resize(image, size, interpolation=interpolation)
    return resized[:, :, None] if image.ndim == 3 and resized.ndim == 2 else resized


def prepare_pair(left: np.ndarray, right: np.ndarray, in_channels: int,
                 scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Two images H x W[, C] -> two float32 [C, h, w] in [0, 1] at ``scale`` x their size; InputError for two
    sizes, or a size the network does not take at ``scale``."""
    check_pair(left, right, scale)
    return to_network(left, in_channels, scale), to_network(right, in_channels, scale)


def to_network(image: np.ndarray, in_channels: int, scale: float = 1.0) -> np.ndarray:
    """A uint8/uint16 image H x W[, 1|3|4], either byte order, checked by the caller (``check_image``, an image
    ``io.images.read_images`` read; at ``scale`` of a size the network takes: ``check_pair``) -> float32
    [in_channels, h, w] in [0, 1] at ``scale`` x its size: its channels converted (RGB -> luma BT.601, gray ->
    RGB, alpha dropped), resized, then value / the dtype's maximum. The one conversion of inference and training
    alike."""
    if not image.dtype.isnative:  # a big-endian uint16 image: the same values in the machine's byte order
        image = image.astype(image.dtype.newbyteorder("="))
    if image.ndim == 2:
        image = image[:, :, None]
    if image.ndim != 3 or image.shape[2] not in (1, 3, 4):
        raise InputError(f"image of shape {image.shape} is not gray, RGB or RGBA")
    if image.shape[2] == 4:
        image = image[:, :, :3]
    if image.shape[2] != in_channels:
        image = (cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)[:, :, None] if in_channels == 1
                 else np.repeat(image, 3, axis=2))
    if scale != 1.0:
        image = resize(image, scale)
    # One copy into C-contiguous [C, H, W] (astype's default keeps the channels-last memory order, which the
    # session would copy again), then scaled in place.
    unit = np.moveaxis(image, -1, -3).astype(np.float32, order="C")
    unit *= _UNIT_SCALES[image.dtype.kind, image.dtype.itemsize]
    return unit
