"""Stereo calibration for depth: focal length, baseline, principal point and disparity offset.

Reads the KITTI formats (``calib_cam_to_cam.txt`` with P_rect_02/P_rect_03, or the object/odometry
``P2:``/``P3:`` lines) and Middlebury's ``calib.txt`` (cam0/cam1 matrices, doffs, baseline in mm).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dmn_runtime.errors import InputError


@dataclass(frozen=True)
class StereoCalibration:
    focal_px: float
    baseline_m: float
    principal_point: tuple[float, float] | None = None  # (cx, cy) px; None = image centre
    doffs_px: float = 0.0      # Middlebury: x-difference of the principal points; depth = f B / (d + doffs)
    ndisp: int | None = None   # Middlebury's conservative disparity range, when given

    def check(self, origin: str) -> "StereoCalibration":
        """Raise InputError naming ``origin`` unless focal and baseline are finite and > 0, the rest finite."""
        for what, value in (("focal length", self.focal_px), ("baseline", self.baseline_m)):
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"{origin}: {what} must be a finite number > 0, got {value:g}")
        if not all(math.isfinite(value) for value in (self.doffs_px, *(self.principal_point or ()))):
            raise InputError(f"{origin}: principal point and doffs must be finite numbers")
        return self


def _numbers(text: str) -> np.ndarray:
    return np.array([float(value) for value in re.split(r"[\s;\[\],]+", text.strip()) if value])


def _key_values(path: Path) -> dict[str, str]:
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text calibration file") from None
    values = {}
    for line in text.splitlines():
        match = re.match(r"^\s*([A-Za-z0-9_]+)\s*[:=]\s*(.*)$", line)
        if match:
            values[match.group(1)] = match.group(2)
    return values


def read_calibration(path: Path) -> StereoCalibration:
    """KITTI or Middlebury calibration file -> StereoCalibration (baseline in metres)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such calibration file")
    try:
        values = _key_values(path)
        if "cam0" in values and "baseline" in values:
            cam0, cam1 = _numbers(values["cam0"]).reshape(3, 3), _numbers(values["cam1"]).reshape(3, 3)
            return StereoCalibration(
                focal_px=float(cam0[0, 0]), baseline_m=float(values["baseline"]) / 1000.0,
                principal_point=(float(cam0[0, 2]), float(cam0[1, 2])),
                doffs_px=float(values.get("doffs", cam1[0, 2] - cam0[0, 2])),
                ndisp=_ndisp(values, path)).check(str(path))
        for left_key, right_key in (("P_rect_02", "P_rect_03"), ("P2", "P3")):
            if left_key in values and right_key in values:
                left, right = _numbers(values[left_key]).reshape(3, 4), _numbers(values[right_key]).reshape(3, 4)
                focal = float(left[0, 0])
                # P[0, 3] = -f * x_camera: the baseline is the difference of the two x offsets.
                baseline = (left[0, 3] - right[0, 3]) / focal
                return StereoCalibration(focal, float(baseline),
                                         (float(left[0, 2]), float(left[1, 2]))).check(str(path))
    except (ValueError, KeyError) as error:
        raise InputError(f"{path}: malformed calibration ({error})") from None
    raise InputError(f"{path}: not a KITTI (P_rect_02/P_rect_03 or P2/P3) or Middlebury (cam0, baseline) "
                     "calibration file")


def _ndisp(values: dict[str, str], path: Path) -> int | None:
    if "ndisp" not in values:
        return None
    try:
        ndisp = float(values["ndisp"])
    except ValueError:
        raise InputError(f"{path}: ndisp={values['ndisp']!r} is not a number") from None
    if not (math.isfinite(ndisp) and ndisp >= 1):
        raise InputError(f"{path}: ndisp must be a finite number >= 1, got {values['ndisp']}")
    return int(ndisp)


def read_ndisp(path: Path) -> int | None:
    """Middlebury's disparity range from a calib.txt (the only field StereoSGBM needs); None where absent."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such calibration file")
    return _ndisp(_key_values(path), path)
