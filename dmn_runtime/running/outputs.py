"""Everything dmn-infer writes for one pair: disparity, visualisation, depth, point cloud and confidence.

``path_plan`` turns the outputs into the entries ``validation.paths.check_paths`` checks before any inference,
and ``write_outputs`` writes one pair's files all or none (one ``atomic_files`` group).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from dmn_runtime.confidence import mask_below
from dmn_runtime.errors import InputError, OutputError
from dmn_runtime.io.atomic import atomic_files
from dmn_runtime.io.calibration import StereoCalibration
from dmn_runtime.io.formats import DISPARITY_SUFFIXES, PLY_SUFFIXES, colorize, disparity_to_depth, write_map, write_ply
from dmn_runtime.io.images import VIDEO_OUTPUT_SUFFIXES, VIS_SUFFIXES, write_image
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.paths import Output, check_suffix

FILE_SUFFIXES = {"disparity": DISPARITY_SUFFIXES, "vis": VIS_SUFFIXES, "depth": DISPARITY_SUFFIXES,
                 "ply": PLY_SUFFIXES, "confidence": DISPARITY_SUFFIXES}
OPTIONS = {"disparity": "-o", "vis": "--vis", "depth": "--depth", "ply": "--ply", "confidence": "--confidence"}


@dataclass(frozen=True, kw_only=True)
class Outputs:
    """Paths to write (None = skip) and how; ``vis_max`` (px) fixes the colour range across frames (required where
    ``vis`` is written: ``colorize`` refuses None); ``suffix`` is the file type of disparity, depth and confidence
    written into folders; ``min_confidence`` marks the disparity, depth and point cloud invalid where the confidence
    is below it (the colour map shows every pixel). Made once with the record: ``paths``, {kind: path} of the
    outputs that are set (kind: disparity, vis, depth, ply, confidence), and ``needs_confidence``, whether the
    pair's confidence is computed (written, or marking pixels invalid)."""
    disparity: Path | None = None
    vis: Path | None = None
    vis_max: float | None = None
    depth: Path | None = None
    ply: Path | None = None
    calibration: StereoCalibration | None = None
    suffix: str = ".png"
    confidence: Path | None = None
    min_confidence: float | None = None
    paths: dict[str, Path] = field(init=False, repr=False, compare=False)
    needs_confidence: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "paths", {kind: path for kind in OPTIONS if (path := getattr(self, kind)) is not None})
        object.__setattr__(self, "needs_confidence", self.confidence is not None or self.min_confidence is not None)

    def for_pair(self, name: str) -> "Outputs":
        """The per-pair files inside output folders: <folder>/<name><suffix> (vis: .png, ply: .ply)."""
        def inside(folder: Path | None, ending: str) -> Path | None:
            return None if folder is None else folder / f"{name}{ending}"
        return replace(self, disparity=inside(self.disparity, self.suffix), vis=inside(self.vis, ".png"),
                       depth=inside(self.depth, self.suffix), ply=inside(self.ply, ".ply"),
                       confidence=inside(self.confidence, self.suffix))


# Suffixes that make an output a file name, where many pairs need a folder.
FILE_NAME_SUFFIXES = (*DISPARITY_SUFFIXES, *VIS_SUFFIXES, *PLY_SUFFIXES, *VIDEO_OUTPUT_SUFFIXES)


def _folder_entry(kind: str, path: Path, vis_video: bool) -> Output:
    """Many pairs: the output folder (or, for a ``vis_video`` --vis, the video file); OutputError for a file name."""
    suffix = Path(path).suffix.lower()
    if kind == "vis" and vis_video:
        video = Output(OPTIONS[kind], path, suffixes=VIDEO_OUTPUT_SUFFIXES)
        check_suffix(video)
        return video
    if suffix in FILE_NAME_SUFFIXES and not Path(path).is_dir():
        raise OutputError(f"{one_line(path)}: with many pairs, {OPTIONS[kind]} names a folder, not a file")
    return Output(OPTIONS[kind], path, folder=True)


def path_plan(outputs: Outputs, *, folders: bool, vis_video: bool = False) -> list[Output]:
    """The outputs as ``check_paths`` entries: files with their kind's suffixes, or with ``folders`` folders (a
    ``vis_video`` --vis: one video file); OutputError where many pairs are given a file name."""
    if folders:
        return [_folder_entry(kind, path, vis_video) for kind, path in outputs.paths.items()]
    return [Output(OPTIONS[kind], path, suffixes=FILE_SUFFIXES[kind]) for kind, path in outputs.paths.items()]


def to_uint8_rgb(image: np.ndarray) -> np.ndarray:
    """uint8/uint16 H x W[, C] -> uint8 H x W x 3 (for point colours)."""
    if image.dtype == np.uint16:
        image = (image // 257).astype(np.uint8)
    if image.ndim == 2 or image.shape[2] == 1:
        return np.repeat(image.reshape(*image.shape[:2], 1), 3, axis=2)
    return image[:, :, :3]


def write_outputs(outputs: Outputs, disparity: np.ndarray, left: np.ndarray, *,
                  confidence: np.ndarray | None = None) -> None:
    """float32 H x W disparity (px), its uint8/uint16 left image and, where ``outputs.needs_confidence``, its
    float32 H x W confidence in [0, 1] -> the files ``outputs`` names, all or none. The maps are the network's own
    (checked finite where it ran) and the paths the plan's (checked), so neither is checked again.

    Every file is staged in one ``atomic_files`` group: they are renamed into place only once all are written,
    and a rename that fails puts back the files the ones before it replaced (an earlier run's files stay).
    """
    calibration = outputs.calibration
    calibrated = outputs.depth is not None or outputs.ply is not None
    if calibrated and calibration is None:
        raise InputError("depth and point cloud need --focal and --baseline, or --calib")
    if outputs.needs_confidence and confidence is None:
        raise InputError("--confidence and --min-confidence need the pair's confidence")
    shown = disparity
    if outputs.min_confidence is not None:
        disparity = mask_below(disparity, confidence, outputs.min_confidence)
    with atomic_files() as files:
        if outputs.disparity is not None:
            write_map(outputs.disparity, disparity, "disparity", files=files)
        if outputs.vis is not None:
            write_image(outputs.vis, colorize(shown, outputs.vis_max), files=files)
        if outputs.confidence is not None:
            write_map(outputs.confidence, confidence, "confidence", files=files)
        if not calibrated:
            return
        depth = disparity_to_depth(disparity, calibration.focal_px, calibration.baseline_m, calibration.doffs_px)
        if outputs.depth is not None:
            write_map(outputs.depth, depth, "depth", files=files)
        if outputs.ply is not None:
            height, width = disparity.shape
            center = calibration.principal_point or ((width - 1) / 2, (height - 1) / 2)
            write_ply(outputs.ply, depth, to_uint8_rgb(left), calibration.focal_px, center, files=files)
