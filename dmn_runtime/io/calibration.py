"""Stereo calibration for depth: focal length, baseline, principal point and disparity offset.

Reads the KITTI formats (``calib_cam_to_cam.txt`` with P_rect_02/P_rect_03, or the object/odometry
``P2:``/``P3:`` lines) and Middlebury's ``calib.txt`` (cam0, baseline in mm, doffs or cam1, ndisp). Every number is
checked where it is read and a bad one named by file:line; a key given twice is refused, and so is a KITTI
camera's projection given in both spellings (P_rect_02 and P2, P_rect_03 and P3). The file is read as every text
input is (``io.text.read_text``: UTF-8, a byte-order mark skipped).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from dmn_runtime.errors import InputError
from dmn_runtime.io.text import read_text
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.numbers import (MAX_MAX_DISPARITY, check_float32, check_max_disparity, check_number,
                                            check_product)

# Middlebury's ndisp: a whole number of px, held to the project's disparity range.
NDISP_LIMITS = {"minimum": 1, "maximum": MAX_MAX_DISPARITY, "whole": True}


@dataclass(frozen=True)
class StereoCalibration:
    """Checked when made: focal length and baseline finite and > 0, their product within float32 (depth is
    computed in float32), principal point and doffs finite, each of them within float32, ndisp (when given) a whole
    number within [1, MAX_MAX_DISPARITY]; ``source`` and ``lines`` (field -> line number) name
    where a calibration file gave them."""
    focal_px: float
    baseline_m: float
    principal_point: tuple[float, float] | None = None  # (cx, cy) px; None = image centre
    doffs_px: float = 0.0      # Middlebury: x-difference of the principal points; depth = f B / (d + doffs)
    ndisp: int | None = None   # Middlebury's conservative disparity range, when given
    source: str | None = field(default=None, compare=False, repr=False)
    lines: Mapping[str, int] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        check_float32(self.focal_px, f"{self.where('focal_px')}focal length", minimum=0, min_open=True)
        check_float32(self.baseline_m, f"{self.where('baseline_m')}baseline", minimum=0, min_open=True)
        check_float32(self.doffs_px, f"{self.where('doffs_px')}doffs")
        for value in self.principal_point or ():
            check_float32(value, f"{self.where('principal_point')}principal point")
        if self.ndisp is not None:
            check_number(self.ndisp, f"{self.where('ndisp')}ndisp", **NDISP_LIMITS)
        check_product(f"{self.where('focal_px', 'baseline_m')}focal length x baseline", self.focal_px,
                      self.baseline_m)

    def where(self, *fields: str) -> str:
        """'file:line,line: ' of the lines that gave ``fields``, 'file: ' without them, '' for no file."""
        if self.source is None:
            return ""
        lines = sorted({self.lines[name] for name in fields if name in self.lines})
        return f"{self.source}{':' if lines else ''}{','.join(map(str, lines))}: "


def check_depth_range(calibration: StereoCalibration, max_disparity: float) -> None:
    """Before any work: InputError unless a disparity in [0, max_disparity] px gives a valid depth
    (disparity + doffs > 0), and the nearest depth, f B / (max_disparity + doffs), does not underflow float32."""
    max_disparity = check_max_disparity(max_disparity)
    shifted = max_disparity + calibration.doffs_px
    if not shifted > 0:
        raise InputError(f"{calibration.where('doffs_px')}doffs {calibration.doffs_px:g} leaves no valid depth: "
                         f"disparity + doffs <= 0 for every disparity from 0 to {max_disparity:g} px")
    check_product(f"{calibration.where('focal_px', 'baseline_m', 'doffs_px')}the nearest depth, focal length x "
                  "baseline / (max disparity + doffs)", calibration.focal_px * calibration.baseline_m, 1 / shifted)


@dataclass(frozen=True)
class _Entry:
    text: str
    line: int


class _CalibrationFile:
    """A calibration file's ``key: value`` / ``key=value`` lines; every number read is checked and named."""

    def __init__(self, path: Path):
        self.name = one_line(path)
        text = read_text(path, "calibration file")
        self.entries: dict[str, _Entry] = {}
        for number, line in enumerate(text.splitlines(), 1):
            match = re.match(r"^\s*([A-Za-z0-9_]+)\s*[:=]\s*(.*)$", line)
            if not match:
                continue
            key = match.group(1)
            if key in self.entries:
                raise InputError(f"{self.name}:{number}: {one_line(key)} is given twice (lines "
                                 f"{self.entries[key].line} and {number})")
            self.entries[key] = _Entry(match.group(2), number)

    def has(self, *keys: str) -> bool:
        return all(key in self.entries for key in keys)

    def line(self, key: str) -> int:
        return self.entries[key].line

    def numbers(self, key: str, shape: tuple[int, ...]) -> np.ndarray:
        """float64 array of ``shape`` from ``key``'s line; InputError naming file:line for a word that is no
        number, a wrong count or a number that is not finite."""
        where = f"{self.name}:{self.line(key)}: {key}"
        words = [word for word in re.split(r"[\s;\[\],]+", self.entries[key].text.strip()) if word]
        values = []
        for word in words:
            try:
                values.append(float(word))
            except ValueError:
                raise InputError(f"{where} holds {one_line(repr(word))}, not a number") from None
        count = int(np.prod(shape))
        if len(values) != count:
            kind = "one number" if count == 1 else f"{count} numbers (a {'x'.join(map(str, shape))} matrix)"
            raise InputError(f"{where} must be {kind}, got {len(values)}")
        for value in values:
            check_float32(value, where if count == 1 else f"{self.name}:{self.line(key)}: each of {key}'s numbers")
        return np.array(values).reshape(shape)

    def number(self, key: str, **limits) -> float | int:
        """The one number on ``key``'s line, checked against ``limits`` (see check_number)."""
        return check_number(float(self.numbers(key, (1,))[0]), f"{self.name}:{self.line(key)}: {key}", **limits)

    def ndisp(self) -> int | None:
        return self.number("ndisp", **NDISP_LIMITS) if self.has("ndisp") else None


# The two spellings of KITTI's rectified colour cameras' projections: cam-to-cam's, then object/odometry's.
_KITTI_KEYS = (("P_rect_02", "P_rect_03"), ("P2", "P3"))


def _check_one_spelling(file: _CalibrationFile) -> None:
    """InputError where a camera's projection is given in both spellings (P_rect_02 and P2, or P_rect_03 and P3):
    like a key given twice, whatever the values."""
    for long_key, short_key in zip(*_KITTI_KEYS):
        if file.has(long_key, short_key):
            (first_line, first), (second_line, second) = sorted((file.line(key), key) for key in (long_key, short_key))
            raise InputError(f"{file.name}:{first_line},{second_line}: {first} and {second} are one camera's "
                             "projection given twice (give one spelling)")


def read_calibration(path: Path) -> StereoCalibration:
    """KITTI or Middlebury calibration file -> StereoCalibration (baseline in metres)."""
    file = _CalibrationFile(Path(path))
    if file.has("cam0", "baseline"):
        return _middlebury(file)
    _check_one_spelling(file)
    for left_key, right_key in _KITTI_KEYS:
        if file.has(left_key, right_key):
            return _kitti(file, left_key, right_key)
    raise InputError(f"{file.name}: not a KITTI (P_rect_02/P_rect_03 or P2/P3) or Middlebury (cam0, baseline) "
                     "calibration file")


def _middlebury(file: _CalibrationFile) -> StereoCalibration:
    cam0 = file.numbers("cam0", (3, 3))
    focal = check_number(cam0[0, 0], f"{file.name}:{file.line('cam0')}: focal length (cam0[0, 0])", minimum=0,
                         min_open=True)
    baseline_mm = file.number("baseline", minimum=0, min_open=True)
    if file.has("doffs"):
        doffs, doffs_line = file.number("doffs"), file.line("doffs")
    elif file.has("cam1"):  # doffs is the difference of the principal points' x
        doffs, doffs_line = float(file.numbers("cam1", (3, 3))[0, 2] - cam0[0, 2]), file.line("cam1")
    else:
        raise InputError(f"{file.name}: gives neither doffs nor cam1 (whose cx - cam0's cx is doffs)")
    lines = {"focal_px": file.line("cam0"), "principal_point": file.line("cam0"),
             "baseline_m": file.line("baseline"), "doffs_px": doffs_line}
    return StereoCalibration(float(focal), baseline_mm / 1000.0, (float(cam0[0, 2]), float(cam0[1, 2])),
                             float(doffs), file.ndisp(), source=file.name, lines=lines)


def _kitti(file: _CalibrationFile, left_key: str, right_key: str) -> StereoCalibration:
    left, right = file.numbers(left_key, (3, 4)), file.numbers(right_key, (3, 4))
    focal = check_number(left[0, 0], f"{file.name}:{file.line(left_key)}: focal length ({left_key}[0, 0])",
                         minimum=0, min_open=True)
    # P[0, 3] = -f * x_camera: the baseline is the difference of the two x offsets.
    both = f"{file.name}:{file.line(left_key)},{file.line(right_key)}"
    baseline = check_number((left[0, 3] - right[0, 3]) / focal,
                            f"{both}: baseline ({left_key}[0, 3] - {right_key}[0, 3]) / focal length", minimum=0,
                            min_open=True)
    lines = {"focal_px": file.line(left_key), "principal_point": file.line(left_key),
             "baseline_m": file.line(right_key)}
    return StereoCalibration(float(focal), float(baseline), (float(left[0, 2]), float(left[1, 2])),
                             source=file.name, lines=lines)


def read_ndisp(path: Path) -> int | None:
    """Middlebury's disparity range from a calib.txt (the only field StereoSGBM needs); None where absent."""
    return _CalibrationFile(Path(path)).ndisp()
