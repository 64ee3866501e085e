"""Arrays given to the API: the one check that an array is a plain numpy array (``check_ndarray``: no matrix, no
masked array), and that a disparity, error or confidence map is a real-valued one of the expected number of
dimensions, finite where asked, within [0, 1] where it is a share (a confidence), of
the same shape as its partner, and fit to be written (no NaN or -inf, nothing beyond float32)."""
from __future__ import annotations

import numpy as np

from dmn_runtime.errors import InputError
from dmn_runtime.validation.numbers import FLOAT32_TINY, MAX_MAX_DISPARITY


def check_ndarray(array: object, what: str) -> np.ndarray:
    """A plain numpy array -> itself; InputError naming ``what`` for anything else, a numpy.matrix (always 2-D: its
    rows are no image) and a masked array included: the values under its mask are whatever the array holds there,
    and they would be used as given, so the caller fills them (``array.filled(value)``) with what they should be."""
    if isinstance(array, np.ma.MaskedArray):
        raise InputError(f"{what} is a masked array: its masked samples would be used as the values stored under "
                         "the mask; give array.filled(value)")
    if not isinstance(array, np.ndarray) or isinstance(array, np.matrix):
        raise InputError(f"{what} must be a numpy array, got {type(array).__name__}")
    return array


def check_map(array: object, what: str, *, ndim: int | None = 2, finite: bool = True) -> np.ndarray:
    """A real numpy array of ``ndim`` dimensions (any number where None) -> float32 array of the same shape (no copy where it is float32
    already); InputError naming ``what`` unless it is one (``check_ndarray``), where a finite value overflows
    float32, or, with ``finite``, where it holds NaN or inf."""
    check_ndarray(array, what)
    if array.dtype == np.bool_ or not (np.issubdtype(array.dtype, np.integer)
                                       or np.issubdtype(array.dtype, np.floating)):
        raise InputError(f"{what} must hold real numbers, got {array.dtype}")
    if ndim is not None and array.ndim != ndim:
        raise InputError(f"{what} must have {ndim} dimension{'s' if ndim != 1 else ''}, got shape {array.shape}")
    if finite:
        bad = int(np.count_nonzero(~np.isfinite(array)))
        if bad:
            raise InputError(f"{what} holds NaN or inf at {bad} of {array.size} elements")
    with np.errstate(over="ignore"):
        values = array.astype(np.float32, copy=False)
    overflows = int(np.count_nonzero(np.isfinite(array) & ~np.isfinite(values)))
    if overflows:
        raise InputError(f"{what} holds {overflows} value{'s' if overflows != 1 else ''} beyond float32's range "
                         f"(+-{np.finfo(np.float32).max:g})")
    return values


def check_written_map(array: object, what: str, *, color: bool = False) -> np.ndarray:
    """A real H x W map (or H x W x 3 with ``color``) to write to a file -> float32 array; InputError naming
    ``what`` unless it is one and non-empty, where a finite value overflows float32 (``check_map``), or where it
    holds NaN or -inf (+inf is kept: the formats' mark of an unknown value)."""
    values = check_map(array, what, ndim=None, finite=False)
    if not (values.ndim == 2 or (color and values.ndim == 3 and values.shape[2] == 3)):
        raise InputError(f"{what} must be H x W{' or H x W x 3' if color else ''}, got shape {values.shape}")
    if not values.size:
        raise InputError(f"{what} is empty (shape {values.shape})")
    bad = int(np.count_nonzero(np.isnan(values) | np.isneginf(values)))
    if bad:
        raise InputError(f"{what} holds NaN or -inf at {bad} of {values.size} elements (inf marks an unknown value)")
    return values


def check_written_image(image: object, what: str) -> np.ndarray:
    """A uint8/uint16 H x W (gray) or H x W x 3 (RGB) non-empty image to write to a file -> itself; InputError
    naming ``what`` unless it is one (``check_ndarray``)."""
    check_ndarray(image, what)
    if image.dtype not in (np.uint8, np.uint16):
        raise InputError(f"{what} must be uint8 or uint16, got {image.dtype}")
    if not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
        raise InputError(f"{what} must be H x W or H x W x 3, got shape {image.shape}")
    if not image.size:
        raise InputError(f"{what} is empty (shape {image.shape})")
    return image


def check_same_shape(first: np.ndarray, first_what: str, second: np.ndarray, second_what: str, *,
                     dims: int | None = None) -> None:
    """InputError unless ``first`` and ``second`` have one shape (its first ``dims`` sizes where given: an H x W
    map and its H x W x 3 image)."""
    if first.shape[:dims] != second.shape[:dims]:
        raise InputError(f"{first_what} has shape {first.shape} but {second_what} has shape {second.shape}")


def check_unit_map(array: object, what: str, *, ndim: int | None = 2) -> np.ndarray:
    """``check_map`` and every value in [0, 1] (a confidence) -> float32 array; InputError naming ``what`` and the
    range it holds otherwise."""
    values = check_map(array, what, ndim=ndim)
    if values.size and (values.min() < 0 or values.max() > 1):
        raise InputError(f"{what} must lie in [0, 1], got values from {values.min():.7g} to {values.max():.7g}")
    return values


def check_disparity_map(disparity: np.ndarray, what: str) -> None:
    """float32 H x W disparity in px, inf where unknown (as Middlebury marks it); InputError naming ``what`` unless
    it has one channel and every value is 0, within [FLOAT32_TINY, MAX_MAX_DISPARITY] or inf (NaN and -inf are
    refused, and so is a subnormal value: no disparity but the trace of bytes read in the wrong order)."""
    if disparity.ndim == 3:
        raise InputError(f"{what} has {disparity.shape[2]} channels, a disparity map has one")
    if disparity.ndim != 2:
        raise InputError(f"{what} is no H x W disparity map (shape {disparity.shape})")
    bad = ~(np.isposinf(disparity) | (disparity == 0)
            | ((disparity >= FLOAT32_TINY) & (disparity <= MAX_MAX_DISPARITY)))
    count = int(np.count_nonzero(bad))
    if count:
        example = float(disparity[bad].flat[0])
        raise InputError(f"{what} holds {count} of {disparity.size} values that are no disparity (e.g. {example:g}; "
                         f"each must be 0, within {FLOAT32_TINY:g} and {MAX_MAX_DISPARITY:g} px, or inf where "
                         "unknown)")
