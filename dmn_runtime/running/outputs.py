"""Everything dmn-infer writes for one pair: disparity, visualisation, depth and point cloud.

The outputs are checked (suffixes, writable folders) before any inference by ``check_file_outputs`` or
``check_folder_outputs``, and one pair's files are written all or none by ``write_outputs``.
"""
from __future__ import annotations

import contextlib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dmn_runtime.io.calibration import StereoCalibration
from dmn_runtime.errors import InputError, OutputError
from dmn_runtime.io.atomic import atomic_output, check_writable_file, check_writable_folder
from dmn_runtime.io.formats import DISPARITY_SUFFIXES, colorize, disparity_to_depth, write_depth, write_disparity, write_ply
from dmn_runtime.io.images import VIDEO_OUTPUT_SUFFIXES, VIS_SUFFIXES, write_image

PLY_SUFFIXES = (".ply",)
FILE_SUFFIXES = {"disparity": DISPARITY_SUFFIXES, "vis": VIS_SUFFIXES, "depth": DISPARITY_SUFFIXES,
                 "ply": PLY_SUFFIXES}
OPTIONS = {"disparity": "-o", "vis": "--vis", "depth": "--depth", "ply": "--ply"}


@dataclass(frozen=True)
class Outputs:
    """Paths to write (None = skip) and how; ``vis_max`` fixes the colour range across frames."""
    disparity: Path | None = None
    vis: Path | None = None
    vis_max: float = 0.0
    depth: Path | None = None
    ply: Path | None = None
    calibration: StereoCalibration | None = None

    def paths(self) -> dict[str, Path]:
        """{kind: path} of the outputs that are set (kind: disparity, vis, depth, ply)."""
        return {kind: path for kind in OPTIONS if (path := getattr(self, kind)) is not None}

    def for_pair(self, name: str, suffix: str) -> "Outputs":
        """The per-pair files inside output folders: <folder>/<name><suffix> (vis: .png)."""
        def inside(folder: Path | None, ending: str) -> Path | None:
            return None if folder is None else folder / f"{name}{ending}"
        return replace(self, disparity=inside(self.disparity, suffix), vis=inside(self.vis, ".png"),
                       depth=inside(self.depth, suffix), ply=inside(self.ply, ".ply"))

    def needs_calibration(self) -> bool:
        return self.depth is not None or self.ply is not None


def check_file_outputs(outputs: Outputs) -> None:
    """One pair: every output has its kind's suffix, a folder that takes new files, and a path of its own."""
    seen: dict[Path, str] = {}
    for kind, path in outputs.paths().items():
        allowed = FILE_SUFFIXES[kind]
        if path.suffix.lower() not in allowed:
            raise OutputError(f"{path}: {OPTIONS[kind]} output must end in {', '.join(allowed)}")
        if path.resolve() in seen:
            raise OutputError(f"{path}: given to both {seen[path.resolve()]} and {OPTIONS[kind]}")
        seen[path.resolve()] = OPTIONS[kind]
        check_writable_file(path)


def check_folder_outputs(outputs: Outputs, vis_video: bool) -> None:
    """Many pairs: every output is a folder (vis: a video file too when ``vis_video``), none a file name."""
    for kind, path in outputs.paths().items():
        suffix = path.suffix.lower()
        if kind == "vis" and vis_video and suffix:
            if suffix not in VIDEO_OUTPUT_SUFFIXES:
                raise OutputError(f"{path}: with videos, --vis is a folder or a video file "
                                  f"({', '.join(VIDEO_OUTPUT_SUFFIXES)})")
            check_writable_file(path)
            continue
        if suffix in (*DISPARITY_SUFFIXES, *VIS_SUFFIXES, *PLY_SUFFIXES, *VIDEO_OUTPUT_SUFFIXES) and not path.is_dir():
            raise OutputError(f"{path}: with many pairs, {OPTIONS[kind]} names a folder, not a file")
        check_writable_folder(path)


def to_uint8_rgb(image: np.ndarray) -> np.ndarray:
    """uint8/uint16 H x W[, C] -> uint8 H x W x 3 (for point colours)."""
    if image.dtype == np.uint16:
        image = (image // 257).astype(np.uint8)
    if image.ndim == 2 or image.shape[2] == 1:
        return np.repeat(image.reshape(*image.shape[:2], 1), 3, axis=2)
    return image[:, :, :3]


def write_outputs(outputs: Outputs, disparity: np.ndarray, left: np.ndarray) -> None:
    """float32 H x W disparity (px) and its uint8/uint16 left image -> the files ``outputs`` names, all or none.

    Each file is written under a temporary name; they are renamed into place only once all are written.
    """
    calibration = outputs.calibration
    if outputs.needs_calibration() and calibration is None:
        raise InputError("depth and point cloud need --focal and --baseline, or --calib")
    with contextlib.ExitStack() as stack:
        def temporary(path: Path) -> Path:
            return stack.enter_context(atomic_output(path))

        if outputs.disparity is not None:
            write_disparity(temporary(outputs.disparity), disparity)
        if outputs.vis is not None:
            write_image(temporary(outputs.vis), colorize(disparity, outputs.vis_max))
        if not outputs.needs_calibration():
            return
        depth = disparity_to_depth(disparity, calibration.focal_px, calibration.baseline_m, calibration.doffs_px)
        if outputs.depth is not None:
            write_depth(temporary(outputs.depth), depth)
        if outputs.ply is not None:
            height, width = disparity.shape
            center = calibration.principal_point or ((width - 1) / 2, (height - 1) / 2)
            write_ply(temporary(outputs.ply), depth, to_uint8_rgb(left), calibration.focal_px, center)
