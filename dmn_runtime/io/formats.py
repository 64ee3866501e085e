"""Disparity, depth and confidence file formats: KITTI 16-bit PNG, PFM, NPY, a KITTI-colormap visualisation, PLY.

Every writer writes its bytes through ``atomic.write_bytes`` (OpenCV encodes in memory, never opens a file): on
any error no file appears under the target name, and a full disk is one line naming the file. Given ``files`` (an
``atomic_files`` group), a writer stages its file there, to be renamed with the group's other files.
"""
from __future__ import annotations

import io
import math
import re
import warnings
from pathlib import Path

import cv2
import numpy as np

from dmn_runtime.errors import DmnWarning, InputError, OutputError
from dmn_runtime.io.atomic import AtomicFiles, write_bytes
from dmn_runtime.io.calibration import StereoCalibration
from dmn_runtime.io.images import decode_file
from dmn_runtime.validation.arrays import (check_map, check_ndarray, check_same_shape, check_unit_map,
                                          check_written_map)
from dmn_runtime.validation.memory import check_image_memory
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.numbers import check_max_disparity, check_number
from dmn_runtime.validation.paths import Output, check_readable_file, check_suffix

KITTI_SCALE = 256.0  # KITTI stores round(disparity * 256) in uint16, 0 = invalid
DEPTH_PNG_SCALE = 1000.0  # depth PNG: uint16 millimetres, 0 = invalid
CONFIDENCE_PNG_SCALE = 65535.0  # confidence PNG: uint16 round(confidence * 65535)
DISPARITY_SUFFIXES = (".png", ".pfm", ".npy")
PLY_SUFFIXES = (".ply",)


class SaturationWarning(DmnWarning):
    """Values beyond what a 16-bit PNG can hold were clipped (raised as an error where a filter asks: the file is
    then not written)."""


def _uint16_png(values: np.ndarray, scale: float, valid: np.ndarray, what: str, unit: str,
                origin: str = "") -> np.ndarray:
    """float H x W -> uint16 H x W: round(value * scale), at least 1 where valid, 0 where not; a SaturationWarning
    (naming ``origin``, the file, where given) where values are clipped."""
    limit = 65535 / scale  # 255.996 px for disparity, 65.535 m for depth
    saturated = valid & (values > limit)
    if saturated.any():
        named = f"{origin}: " if origin else ""
        warnings.warn(f"{named}{int(saturated.sum())} {what} values above {limit:.6g} {unit} saturated in the "
                      "16-bit PNG", SaturationWarning, stacklevel=3)
    with np.errstate(over="ignore"):  # a value beyond float32 once scaled is inf, saturated as warned above
        encoded = np.clip(np.rint(np.where(valid, values, 0) * scale), 1, 65535).astype(np.uint16)
    encoded[~valid] = 0
    return encoded


def encode_kitti_png(disparity: np.ndarray, origin: str = "") -> np.ndarray:
    """float32 H x W disparity (px) -> uint16 H x W KITTI encoding; <= 0 or non-finite -> 0 (invalid); the
    saturation warning names ``origin`` where given."""
    valid = np.isfinite(disparity) & (disparity > 0)
    return _uint16_png(disparity, KITTI_SCALE, valid, "disparity", "px", origin)


def decode_kitti_png(encoded: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """uint16 H x W KITTI encoding -> (float32 H x W disparity in px, bool H x W valid)."""
    return encoded.astype(np.float32) / np.float32(KITTI_SCALE), encoded > 0


def read_pfm(path: Path) -> np.ndarray:
    """PFM file -> float32 H x W (Pf) or H x W x 3 (PF), top row first; infinities kept."""
    path = Path(path)
    name = one_line(path)
    check_readable_file(path)
    with open(path, "rb") as handle:
        channels, width, height, scale = _pfm_header(handle, name)
        values = width * height * channels
        data_bytes = path.stat().st_size - handle.tell()
        stored = data_bytes // 4
        if stored < values:  # checked before reading: a huge size line must not allocate
            raise InputError(f"{name}: truncated PFM ({stored} of {values} values for {width}x{height})")
        if data_bytes > values * 4:  # a wrong size line would otherwise read a cut of the data
            raise InputError(f"{name}: {data_bytes - values * 4} bytes after the {values} values a "
                             f"{width}x{height} PFM holds")
        if width == 0 or height == 0:
            raise InputError(f"{name}: empty PFM ({width}x{height})")
        data = np.fromfile(handle, "<f4" if scale < 0 else ">f4", values)
    shape = (height, width, 3) if channels == 3 else (height, width)
    return np.flipud(data.reshape(shape)).astype(np.float32)


def _pfm_header(handle, name: str) -> tuple[int, int, int, float]:
    """An open PFM file -> (channels, width, height, scale) from its header, the handle at its first value;
    InputError naming ``name`` for a header that is no PFM's."""
    header = handle.readline().rstrip()
    if header not in (b"Pf", b"PF"):
        raise InputError(f"{name}: not a PFM file")
    dims = handle.readline()
    while dims.startswith(b"#"):
        dims = handle.readline()
    match = re.match(rb"^\s*(\d+)\s+(\d+)\s*$", dims)
    scale_line = handle.readline()
    if not match:
        raise InputError(f"{name}: bad PFM size line")
    try:
        scale = float(scale_line)
    except ValueError:
        scale = math.nan
    if not (math.isfinite(scale) and scale != 0):
        raise InputError(f"{name}: bad PFM scale line")
    return 3 if header == b"PF" else 1, int(match.group(1)), int(match.group(2)), scale


def write_pfm(path: Path, image: np.ndarray, *, files: AtomicFiles | None = None) -> None:
    """float32 H x W (or H x W x 3), inf = unknown -> little-endian PFM, bottom row first as the format says
    (``write_map``); OutputError unless the name ends in .pfm, InputError naming the file for NaN, -inf or a value
    beyond float32 (``check_written_map``)."""
    path = Path(path)
    check_suffix(Output("PFM", path, suffixes=(".pfm",)))
    write_map(path, check_written_map(image, f"{one_line(path)}: image", color=True), "image", files=files)


_NPY_HEADERS = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}


def read_npy(path: Path) -> np.ndarray:
    """.npy file of an H x W array of numbers -> float32 H x W. Its header is checked before any data is read:
    the shape and type, the bytes the file holds for them (a huge shape must not allocate) and the memory to load
    them (``check_image_memory``); a finite value beyond float32 is refused (``check_map``), NaN and inf are kept
    for the caller to judge."""
    path = Path(path)
    name = one_line(path)
    check_readable_file(path)
    try:
        with open(path, "rb") as handle:
            shape, dtype = _npy_header(handle, name)
            stored, needed = path.stat().st_size - handle.tell(), math.prod(shape) * dtype.itemsize
        if stored < needed:
            raise InputError(f"{name}: truncated .npy ({stored} of {needed} bytes for shape {shape})")
        check_image_memory(shape[1], shape[0], name)
        array = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as error:
        reason = next(iter(str(error).splitlines()), "") or "empty"
        raise InputError(f"{name}: not a readable .npy file ({one_line(reason)})") from None
    except MemoryError:
        raise InputError(f"{name}: no memory to load its {shape[1]}x{shape[0]} array") from None
    return check_map(array, f"{name}: the array", finite=False)


def _npy_header(handle, name: str) -> tuple[tuple[int, ...], np.dtype]:
    """An open .npy file -> (shape, dtype) from its header; InputError unless they are an H x W array of
    numbers."""
    version = np.lib.format.read_magic(handle)
    if version not in _NPY_HEADERS:
        raise InputError(f"{name}: not a readable .npy file (format version {version[0]}.{version[1]})")
    shape, _, dtype = _NPY_HEADERS[version](handle)
    if len(shape) != 2 or 0 in shape:
        raise InputError(f"{name}: expected an H x W array, got shape {shape}")
    if not (np.issubdtype(dtype, np.floating) or np.issubdtype(dtype, np.integer)):
        raise InputError(f"{name}: expected numbers, got {dtype} values")
    return shape, dtype


# Huffman coding alone: as small as zlib's default on disparity maps (within 0.1 %), a quarter faster to write.
_PNG16_PARAMS = [cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY]


def _png_values(kind: str, values: np.ndarray, origin: str) -> np.ndarray:
    """float32 H x W map of ``kind`` -> its uint16 PNG encoding: disparity KITTI's (0 where unknown), depth in mm
    (0 where unknown), confidence round(c * 65535)."""
    if kind == "disparity":
        return encode_kitti_png(values, origin)
    if kind == "depth":
        return _uint16_png(values, DEPTH_PNG_SCALE, np.isfinite(values) & (values > 0), "depth", "m", origin)
    return np.rint(values.astype(np.float64) * CONFIDENCE_PNG_SCALE).astype(np.uint16)


def write_map(path: Path, values: np.ndarray, kind: str, *, files: AtomicFiles | None = None) -> None:
    """float32 H x W map of ``kind`` (disparity px or depth m, inf = unknown; a confidence in [0, 1]; for a PFM an
    H x W x 3 "image" too), checked by the caller (``write_disparity``, ``write_depth``, ``write_confidence``,
    ``write_pfm``; a run writes the network's own, checked output to a path its plan checked) -> .png (uint16,
    ``_png_values``), .pfm (little-endian, bottom row first) or .npy (float32, inf kept: the bytes ``np.save``
    writes, its version 1.0 header and the C-order data), chosen by the suffix: the one switch of the three
    formats."""
    suffix = Path(path).suffix.lower()
    if suffix == ".png":
        ok, data = cv2.imencode(".png", _png_values(kind, values, one_line(path)), _PNG16_PARAMS)
        if not ok:
            raise OutputError(f"{path}: OpenCV could not encode the PNG")
        parts = (data,)
    elif suffix == ".pfm":
        header = b"%s\n%d %d\n-1.0\n" % (b"PF" if values.ndim == 3 else b"Pf", values.shape[1], values.shape[0])
        parts = (header, np.ascontiguousarray(np.flipud(values), "<f4"))
    else:
        array, header = np.ascontiguousarray(values), io.BytesIO()
        np.lib.format.write_array_header_1_0(header, np.lib.format.header_data_from_array_1_0(array))
        parts = (header.getvalue(), array)
    write_bytes(path, *parts, files=files)


def write_disparity(path: Path, disparity: np.ndarray, *, files: AtomicFiles | None = None) -> None:
    """float32 H x W disparity (px, inf = unknown) -> .png (KITTI uint16, 0 where unknown), .pfm or .npy (inf
    kept), chosen by suffix; InputError naming the file for NaN, -inf or a value beyond float32."""
    path = Path(path)
    check_suffix(Output("disparity", path, suffixes=DISPARITY_SUFFIXES))
    write_map(path, check_written_map(disparity, f"{one_line(path)}: disparity"), "disparity", files=files)


def read_disparity(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """.png (KITTI uint16), .pfm or .npy -> (float32 H x W disparity in px, bool H x W valid); InputError naming the
    file for a PNG of another encoding (``read_png_samples``)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".pfm":
        disparity = read_pfm(path)
        return disparity, np.isfinite(disparity)
    if suffix == ".npy":
        disparity = read_npy(path)
        return disparity, np.isfinite(disparity)
    return decode_kitti_png(read_png_samples(path, np.uint16, (1,), KITTI_PNG_ENCODING))


KITTI_PNG_ENCODING = "a KITTI disparity PNG (16-bit, 1 channel)"
SINTEL_PNG_ENCODING = "a Sintel disparity PNG (8-bit RGB, d = R * 4 + G / 64 + B / 16384)"


def read_png_samples(path: Path, dtype: type, channels: tuple[int, ...], encoding: str) -> np.ndarray:
    """An encoded map's file -> its samples as OpenCV decodes them (BGR order): ``dtype`` H x W (1 channel) or
    H x W x C, C in ``channels``; InputError naming the file for one that does not decode (unknown format or
    truncated) and for one of another sample depth or channel count, with the ``encoding`` expected: the one check
    of every encoded disparity, mask or truth file, so that no other encoding is decoded into wrong values."""
    name = one_line(path)
    samples = decode_file(path)
    if samples is None:
        raise InputError(f"{name}: not a readable image (unknown format or truncated); expected {encoding}")
    found = 1 if samples.ndim == 2 else samples.shape[2]
    if samples.dtype != dtype or found not in channels:
        kind = "float" if np.issubdtype(samples.dtype, np.floating) else "bit"
        raise InputError(f"{name}: holds {samples.dtype.itemsize * 8}-{kind} {found}-channel pixels, not {encoding}")
    return samples if samples.ndim == 2 or found > 1 else samples[:, :, 0]


def read_sintel_disparity(path: Path) -> np.ndarray:
    """MPI Sintel stereo disparity PNG -> float32 H x W px: R * 4 + G / 2^6 + B / 2^14 (the dataset's encoding, 8-bit
    RGB); InputError naming the file for any other (``read_png_samples``)."""
    image = read_png_samples(Path(path), np.uint8, (3,), SINTEL_PNG_ENCODING)
    blue, green, red = (image[:, :, channel].astype(np.float64) for channel in range(3))
    return (red * 4 + green / 2 ** 6 + blue / 2 ** 14).astype(np.float32)


def disparity_to_depth(disparity: np.ndarray, focal_px: float, baseline_m: float,
                       doffs_px: float = 0.0) -> np.ndarray:
    """float32 H x W disparity (px, NaN or inf = unknown) -> float32 H x W depth (m) = f * B / (d + doffs); inf
    (unknown) where d + doffs <= 0, d is unknown or the depth is beyond float32 (d near 0, as d = 0 gives);
    InputError unless focal and baseline are finite and > 0, their product within float32 and doffs finite
    (``StereoCalibration``'s check) and ``disparity`` a plain array (``check_ndarray``: no masked array)."""
    StereoCalibration(focal_px, baseline_m, doffs_px=doffs_px)  # the one check of these numbers
    check_ndarray(disparity, "disparity")
    shifted = disparity.astype(np.float32) + np.float32(doffs_px)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return np.where(np.isfinite(shifted) & (shifted > 0), np.float32(focal_px * baseline_m) / shifted,
                        np.float32(np.inf))


def write_depth(path: Path, depth: np.ndarray, *, files: AtomicFiles | None = None) -> None:
    """float32 H x W depth (m, inf = invalid) -> .pfm / .npy (metres) or .png (uint16 mm, 0 = invalid); InputError
    naming the file for NaN, -inf or a value beyond float32."""
    path = Path(path)
    check_suffix(Output("depth", path, suffixes=DISPARITY_SUFFIXES))
    write_map(path, check_written_map(depth, f"{one_line(path)}: depth"), "depth", files=files)


def write_confidence(path: Path, confidence: np.ndarray, *, files: AtomicFiles | None = None) -> None:
    """float32 H x W confidence in [0, 1] -> .pfm / .npy (float32) or .png (uint16 round(confidence * 65535))."""
    path = Path(path)
    check_suffix(Output("confidence", path, suffixes=DISPARITY_SUFFIXES))
    write_map(path, check_unit_map(confidence, "confidence"), "confidence", files=files)


# The KITTI devkit's disp_to_color map: RGB anchors and the relative width of each segment.
_KITTI_COLORS = np.array([[0, 0, 0], [0, 0, 1], [1, 0, 0], [1, 0, 1],
                          [0, 1, 0], [0, 1, 1], [1, 1, 0], [1, 1, 1]], np.float32)
_KITTI_WIDTHS = np.array([114, 185, 114, 174, 114, 185, 114], np.float32)


def _kitti_map(value: np.ndarray) -> np.ndarray:
    """float32 [...] in [0, 1] -> uint8 [..., 3] RGB of the KITTI map, computed exactly."""
    widths = _KITTI_WIDTHS / _KITTI_WIDTHS.sum()
    starts = np.concatenate([[0], np.cumsum(widths)[:-1]]).astype(np.float32)
    segment = np.clip(np.searchsorted(starts, value, side="right") - 1, 0, len(widths) - 1)
    fraction = ((value - starts[segment]) / widths[segment])[..., None]
    rgb = _KITTI_COLORS[segment] * (1 - fraction) + _KITTI_COLORS[segment + 1] * fraction
    return np.rint(np.clip(rgb, 0, 1) * 255).astype(np.uint8)


# colorize looks each pixel up in the map sampled at this many steps, a sixth of the exact map's cost per frame:
# the steepest segment moves 2.2 colour levels per 1/1000 of the range, so a step is at most 0.3 of a level.
_COLOR_STEPS = 8192
_COLOR_TABLE = _kitti_map(np.linspace(0, 1, _COLOR_STEPS, dtype=np.float32))


def colorize(disparity: np.ndarray, max_value: float) -> np.ndarray:
    """float32 H x W disparity (px) -> uint8 H x W x 3 RGB, KITTI colormap over the fixed range [0, max_value];
    InputError unless ``max_value`` is a disparity scale (``check_max_disparity``) and ``disparity`` a plain array
    (``check_ndarray``: no masked array)."""
    max_value = check_max_disparity(max_value, "colormap range")
    check_ndarray(disparity, "disparity")
    steps = np.multiply(disparity, np.float32((_COLOR_STEPS - 1) / max_value), dtype=np.float32)
    np.nan_to_num(steps, copy=False, nan=0.0)
    np.clip(steps, 0, _COLOR_STEPS - 1, out=steps)
    steps += np.float32(0.5)  # rounds to the nearest step, as the cast truncates
    return _COLOR_TABLE[steps.astype(np.intp)]


def write_ply(path: Path, depth: np.ndarray, colors: np.ndarray, focal_px: float,
              principal_point: tuple[float, float], *, files: AtomicFiles | None = None) -> int:
    """float32 H x W depth (m) + uint8 H x W (gray) or H x W x 3 RGB -> binary PLY of the finite points; returns
    their count. InputError for a depth and colours of different sizes, a focal length that is no positive finite
    number, a principal point that is no finite number."""
    check_suffix(Output("point cloud", path, suffixes=PLY_SUFFIXES))
    depth = check_map(depth, "depth", finite=False)
    if check_ndarray(colors, "colours").dtype != np.uint8:
        raise InputError(f"colours must be uint8, got {getattr(colors, 'dtype', type(colors).__name__)}")
    check_same_shape(depth, "depth", colors, "colours", dims=2)
    focal_px = check_number(focal_px, "focal length", minimum=0, min_open=True)
    for value, what in zip(principal_point, ("principal point x", "principal point y")):
        check_number(value, what)
    rows, cols = np.nonzero(np.isfinite(depth) & (depth > 0))
    z = depth[rows, cols].astype(np.float32)
    cx, cy = principal_point
    points = np.empty(len(z), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                     ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    points["x"] = (cols - cx) * z / focal_px
    points["y"] = (rows - cy) * z / focal_px
    points["z"] = z
    rgb = colors.reshape(*colors.shape[:2], -1)
    rgb = np.repeat(rgb, 3, axis=2) if rgb.shape[2] == 1 else rgb[:, :, :3]
    points["red"], points["green"], points["blue"] = (rgb[rows, cols, channel] for channel in range(3))
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(z)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
    write_bytes(path, header.encode("ascii"), points, files=files)
    return len(z)


_PNG_SIGNATURE, _PNG_END = b"\x89PNG\r\n\x1a\n", b"IEND\xaeB`\x82"  # the first 8 and last 8 bytes of a whole PNG
_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
              "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}
_HEAD = 4096  # bytes enough for any header these writers write


def _pfm_bytes(head: bytes) -> int | None:
    handle = io.BytesIO(head)
    try:
        channels, width, height, _ = _pfm_header(handle, "")
    except InputError:
        return None
    return handle.tell() + width * height * channels * 4


def _npy_bytes(head: bytes) -> int | None:
    handle = io.BytesIO(head)
    try:
        shape, dtype = _npy_header(handle, "")
    except (InputError, ValueError, EOFError):
        return None
    return handle.tell() + math.prod(shape) * dtype.itemsize


def _ply_bytes(head: bytes) -> int | None:
    end = head.find(b"end_header\n")
    lines = head[:end].decode("ascii", "replace").splitlines() if end > 0 else []
    vertices = [line.split() for line in lines if line.startswith("element vertex ")]
    fields = [line.split() for line in lines if line.startswith("property ")]
    if not lines or lines[0] != "ply" or len(vertices) != 1 or any(len(field) != 3 for field in fields):
        return None
    if not vertices[0][2].isdigit() or any(field[1] not in _PLY_SIZES for field in fields):
        return None
    return end + len(b"end_header\n") + int(vertices[0][2]) * sum(_PLY_SIZES[field[1]] for field in fields)


def incomplete(path: Path) -> str | None:
    """An existing output file -> why it is no whole file of the format its suffix names ('0 bytes', no header of
    its format, fewer or more bytes than its header declares, a PNG without its end), read from its first and last
    bytes and its size alone; None where it is whole (what --skip-existing may keep as written)."""
    size = Path(path).stat().st_size
    if size == 0:
        return "0 bytes"
    suffix = Path(path).suffix.lower()
    with open(path, "rb") as handle:
        head = handle.read(_HEAD)
        handle.seek(max(0, size - len(_PNG_END)))
        tail = handle.read()
    if suffix == ".png":
        whole = head.startswith(_PNG_SIGNATURE) and tail == _PNG_END
        return None if whole else "no PNG signature or no PNG end"
    declared = {".pfm": _pfm_bytes, ".npy": _npy_bytes, ".ply": _ply_bytes}.get(suffix, lambda head: size)(head)
    if declared is None:
        return f"no {suffix[1:].upper()} header"
    return None if declared == size else f"{size} bytes where its header declares {declared}"
