"""Where stereo pairs come from: two files, two folders or glob patterns paired by file name, two
videos, or one side-by-side video."""
from __future__ import annotations

import functools
import glob
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from dmn_runtime.errors import InputError
from dmn_runtime.inputs.lists import read_list
from dmn_runtime.io.images import IMAGE_SUFFIXES, VIDEO_SUFFIXES, frame_count, read_images, video_frames


@dataclass(frozen=True)
class StereoPair:
    """A pair to run; ``load`` reads it (and raises InputError for a bad one)."""
    name: str   # output file stem
    label: str  # how messages name it
    load: Callable[[], tuple[np.ndarray, np.ndarray]]
    paths: tuple[Path, Path] | None = None  # (left, right) image files; None for video frames
    captured_at: float | None = None  # time.perf_counter() when a live source captured it (latency's start)
    truth: Path | None = None  # the ground-truth file a list line names with it (not read here)

    @property
    def files(self) -> tuple[Path, ...]:
        """Every file the pair is read from or named with (its images, a list line's truth): inputs no output may
        be."""
        return (*(self.paths or ()), *(() if self.truth is None else (self.truth,)))


def argument_kind(argument: str | Path) -> str:
    """What a LEFT or RIGHT argument names: "video" (by its suffix), "pattern" (a glob pattern: an argument that
    names an existing file or folder is that file or folder, whatever characters its name holds), "folder" or
    "file" (whether or not it is there)."""
    text = str(argument)
    if Path(text).suffix.lower() in VIDEO_SUFFIXES:
        return "video"
    if any(character in text for character in "*?[") and not os.path.lexists(text):
        return "pattern"
    return "folder" if Path(text).is_dir() else "file"


def images_in(argument: str) -> dict[str, Path]:
    """A folder or a glob pattern -> {file name: path} of the images in it; InputError where it is neither, or a
    pattern that matches nothing (``not_images``), or one that matches one file name in two folders (pairs are
    matched, and outputs named, by file name: one of them would be dropped)."""
    kind = argument_kind(argument)
    paths = ([Path(match) for match in glob.glob(argument)] if kind == "pattern" else
             list(Path(argument).iterdir()) if kind == "folder" else [])
    if not paths and kind != "folder":
        raise not_images(argument)
    images: dict[str, Path] = {}
    for path in sorted(paths):
        if path.is_file() and path.suffix.lower() in IMAGE_SUFFIXES:
            if path.name in images:
                raise InputError(f"{images[path.name]}, {path} ({argument}): one file name in two folders; pairs "
                                 "are matched and outputs named by file name (rename one, or run each folder alone)")
            images[path.name] = path
    return images


def not_images(argument: str) -> InputError:
    """Why ``argument``, one side of pairs matched by file name, names no folder and no pattern that matches: an
    existing file, a name that is nothing, a pattern (or a file name with glob characters) that matches nothing."""
    if argument_kind(argument) == "pattern":
        return InputError(f"{argument}: no such file, and no file matches it as a pattern")
    if os.path.lexists(argument):
        return InputError(f"{argument}: is a file, not a folder or a pattern (pairs are matched by file name "
                          "between two folders or patterns)")
    return InputError(f"{argument}: no such file or folder")


def file_pair(left: Path, right: Path, name: str | None = None, label: str | None = None) -> StereoPair:
    """Two image files -> a pair named ``name`` (default: the left file's stem), labelled ``label`` (its path)."""
    left, right = Path(left), Path(right)
    return StereoPair(left.stem if name is None else name, str(left) if label is None else label,
                      functools.partial(read_images, left, right), (left, right))


def image_pairs(left: str, right: str) -> tuple[list[StereoPair], list[str]]:
    """Two folders or patterns -> (pairs matched by file name, names found on one side only)."""
    lefts, rights = images_in(left), images_in(right)
    if not lefts and not rights:
        raise InputError(f"{left}, {right}: no images found")
    unmatched = sorted(set(lefts) ^ set(rights))
    matched = sorted(set(lefts) & set(rights))
    by_stem: dict[str, list[str]] = {}
    for name in matched:
        by_stem.setdefault(Path(name).stem, []).append(name)
    clashes = [names for names in by_stem.values() if len(names) > 1]
    if clashes:
        raise InputError(f"{', '.join(clashes[0])} in {left}: both would be written as "
                         f"{Path(clashes[0][0]).stem}.* (outputs are named by file stem; rename one)")
    return [file_pair(lefts[name], rights[name]) for name in matched], unmatched


def video_pairs(left: Path, right: Path | None) -> Iterator[StereoPair]:
    """Two videos (frame by frame) or one side-by-side video (left half, right half) -> pairs.

    Checked before the first frame: the files open, and two videos that say how many frames they hold hold as
    many; a video that ends before the other raises InputError at that frame.
    """
    if right is None:
        frame_count(left)
        return _side_by_side_pairs(left)
    counts = frame_count(left), frame_count(right)
    if None not in counts and counts[0] != counts[1]:
        raise InputError(f"{left} has {counts[0]} frames but {right} has {counts[1]}")
    return _two_video_pairs(left, right)


def check_side_by_side_width(width: int, label: str) -> None:
    """Raise InputError naming ``label`` unless side-by-side frames ``width`` px wide split into two halves."""
    if width % 2:
        raise InputError(f"{label}: side-by-side frames need an even width, got {width}")


def split_side_by_side(frame: np.ndarray, label: str) -> tuple[np.ndarray, np.ndarray]:
    """H x 2W[, C] side-by-side frame -> (left half, right half), each H x W[, C]; InputError for an odd width."""
    check_side_by_side_width(frame.shape[1], label)
    half = frame.shape[1] // 2
    return frame[:, :half], frame[:, half:]


def _side_by_side_pairs(path: Path) -> Iterator[StereoPair]:
    for index, frame in enumerate(video_frames(path)):
        sides = split_side_by_side(frame, str(path))
        yield StereoPair(f"frame_{index:06d}", f"{path} frame {index}", lambda sides=sides: sides)


def _two_video_pairs(left: Path, right: Path) -> Iterator[StereoPair]:
    rights = video_frames(right)
    count = 0
    for left_frame in video_frames(left):
        right_frame = next(rights, None)
        if right_frame is None:
            raise InputError(f"{right} ended after {count} frames, {left} goes on")
        yield StereoPair(f"frame_{count:06d}", f"{left} frame {count}",
                         lambda pair=(left_frame, right_frame): pair)
        count += 1
    if next(rights, None) is not None:
        raise InputError(f"{left} ended after {count} frames, {right} goes on")


def list_pairs(path: Path) -> tuple[list[StereoPair], list[str]]:
    """A list file of 'left right' lines (``dmn_runtime.inputs.lists``: a third field, ground truth, is not read
    but kept as the pair's ``truth``, a file no output may be) -> (pairs labelled 'file:line', problems: lines that
    are not two paths, or name missing files)."""
    listed, problems = read_list(path)
    return [replace(file_pair(entry.left, entry.right, label=entry.where), truth=entry.truth)
            for entry in listed], problems


def check_unique_names(pairs: list[StereoPair]) -> None:
    """Raise InputError where two pairs would write the same files (outputs are named by the left file's stem)."""
    seen: dict[str, StereoPair] = {}
    for pair in pairs:
        if pair.name in seen:
            raise InputError(f"{seen[pair.name].label}, {pair.label}: both would be written as {pair.name}.* "
                             "(outputs are named by the left file's stem; rename one)")
        seen[pair.name] = pair


def sampled_video_pairs(left: Path, right: Path | None, count: int) -> list[StereoPair]:
    """Two videos or one side-by-side video -> up to ``count`` pairs of frames spread evenly over the whole video
    (every frame where it holds fewer), read now; InputError for a video without frames, or two of different
    lengths."""
    frames = frame_count(left) if right is None else None
    if right is not None:
        counts = frame_count(left), frame_count(right)
        if None not in counts and counts[0] != counts[1]:
            raise InputError(f"{left} has {counts[0]} frames but {right} has {counts[1]}")
        frames = counts[0]
    if frames is None:  # the container does not say: read them all, keep an even spread
        pairs = list(video_pairs(left, right))
        chosen = np.unique(np.linspace(0, len(pairs) - 1, min(count, len(pairs))).round().astype(int)) if pairs else []
        pairs = [pairs[index] for index in chosen]
    else:
        wanted = set(np.linspace(0, frames - 1, min(count, frames)).round().astype(int).tolist())
        pairs = [StereoPair(f"frame_{index:06d}", f"{left} frame {index}", lambda pair=pair: pair)
                 for index, pair in zip(sorted(wanted), _kept_frames(left, right, wanted.__contains__))]
    if not pairs:
        raise InputError(f"{left}: the video holds no frames")
    return pairs


def _kept_frames(left: Path, right: Path | None, keep: Callable[[int], bool]) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """The frames ``keep`` keeps, as (left, right) views: each video's, or the halves of a side-by-side one's."""
    if right is None:
        for frame in video_frames(left, keep):
            yield split_side_by_side(frame, str(left))
        return
    yield from zip(video_frames(left, keep), video_frames(right, keep))
