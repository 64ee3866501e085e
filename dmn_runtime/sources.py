"""Where stereo pairs come from: two files, two folders or glob patterns paired by file name, two
videos, or one side-by-side video."""
from __future__ import annotations

import glob
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from .errors import InputError
from .imageio import IMAGE_SUFFIXES, read_image, video_frames

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".webm", ".m4v")


@dataclass(frozen=True)
class StereoPair:
    """A pair to run; ``load`` reads it (and raises InputError for a bad one)."""
    name: str   # output file stem
    label: str  # how messages name it
    load: Callable[[], tuple[np.ndarray, np.ndarray]]


def is_video(path: str | Path) -> bool:
    return Path(path).suffix.lower() in VIDEO_SUFFIXES


def _is_pattern(text: str) -> bool:
    return any(character in text for character in "*?[")


def _images(argument: str) -> dict[str, Path]:
    """A folder or a glob pattern -> {file name: path} of the images in it."""
    if _is_pattern(argument):
        paths = [Path(match) for match in glob.glob(argument)]
    elif Path(argument).is_dir():
        paths = list(Path(argument).iterdir())
    else:
        raise InputError(f"{argument}: no such folder (the other side is a folder or a pattern)")
    return {path.name: path for path in sorted(paths) if path.is_file() and path.suffix.lower() in IMAGE_SUFFIXES}


def _file_pair(left: Path, right: Path) -> StereoPair:
    return StereoPair(left.stem, str(left), lambda: (read_image(left), read_image(right)))


def image_pairs(left: str, right: str) -> tuple[list[StereoPair], list[str]]:
    """Two folders or patterns -> (pairs matched by file name, names found on one side only)."""
    lefts, rights = _images(left), _images(right)
    if not lefts and not rights:
        raise InputError(f"{left}, {right}: no images found")
    unmatched = sorted(set(lefts) ^ set(rights))
    return [_file_pair(lefts[name], rights[name]) for name in sorted(set(lefts) & set(rights))], unmatched


def video_pairs(left: Path, right: Path | None) -> Iterator[StereoPair]:
    """Two videos (frame by frame) or one side-by-side video (left half, right half) -> pairs."""
    if right is None:
        for index, frame in enumerate(video_frames(left)):
            if frame.shape[1] % 2:
                raise InputError(f"{left}: side-by-side frames need an even width, got {frame.shape[1]}")
            half = frame.shape[1] // 2
            yield StereoPair(f"frame_{index:06d}", f"{left} frame {index}",
                             lambda frame=frame, half=half: (frame[:, :half], frame[:, half:]))
        return
    for index, (left_frame, right_frame) in enumerate(zip(video_frames(left), video_frames(right))):
        yield StereoPair(f"frame_{index:06d}", f"{left} frame {index}",
                         lambda pair=(left_frame, right_frame): pair)


def list_pairs(path: Path) -> tuple[list[StereoPair], list[str]]:
    """A text file of 'left right' lines ('#' comments; a third field, e.g. ground truth, is ignored),
    paths relative to the file -> (pairs, problems: lines that are not two paths, or name missing files)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such list file")
    try:
        lines = path.read_text().splitlines()
    except (UnicodeDecodeError, OSError) as error:
        raise InputError(f"{path}: not a readable text list ({error.__class__.__name__})") from None
    pairs, problems = [], []
    for number, line in enumerate(lines, 1):
        fields = line.split("#", 1)[0].split()
        if not fields:
            continue
        if len(fields) not in (2, 3):
            problems.append(f"{path}:{number}: expected 'left right', got {line.strip()!r}")
            continue
        left, right = (path.parent / field for field in fields[:2])
        missing = [str(side) for side in (left, right) if not side.is_file()]
        if missing:
            problems.append(f"{path}:{number}: missing {', '.join(missing)}")
        else:
            pairs.append(StereoPair(left.stem, f"{path}:{number}", lambda left=left, right=right: (
                read_image(left), read_image(right))))
    if not pairs and not problems:
        raise InputError(f"{path}: the list names no pairs")
    return pairs, problems


def single_pair(left: Path, right: Path) -> StereoPair:
    return _file_pair(Path(left), Path(right))


def is_many(left: str, right: str) -> bool:
    """Whether the two arguments name many pairs (folders or patterns) rather than two image files."""
    return _is_pattern(left) or _is_pattern(right) or Path(left).is_dir() or Path(right).is_dir()
