"""Reading stereo images and video frames with OpenCV, in RGB order."""
from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from dmn_runtime.errors import InputError, OutputError
from dmn_runtime.io.atomic import AtomicFiles, atomic_output

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".ppm", ".pgm", ".pnm", ".bmp", ".tif", ".tiff", ".webp")
VIS_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".tif", ".tiff", ".webp")  # what write_image writes
VIDEO_OUTPUT_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".m4v")
VIDEO_CODECS = {".mp4": "mp4v", ".m4v": "mp4v", ".mov": "mp4v", ".avi": "MJPG", ".mkv": "MJPG"}


@contextlib.contextmanager
def native_stderr_silenced() -> Iterator[None]:
    """Silence what C libraries print on file descriptor 2 (libpng's 'libpng error: ...' before our message)."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no real stderr (embedded interpreters)
        yield
        return
    with open(os.devnull, "w") as devnull:
        os.dup2(devnull.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)


def decode_file(path: Path, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray | None:
    """An image file as OpenCV decodes it (BGR order, any dtype), or None where it cannot; nothing on stderr."""
    path = Path(path)
    if not path.is_file():
        return None
    data = np.fromfile(path, np.uint8)
    with native_stderr_silenced():
        return cv2.imdecode(data, flags) if data.size else None


def read_image(path: Path) -> np.ndarray:
    """File -> uint8 or uint16 array, H x W (gray), H x W x 3 (RGB) or H x W x 4 (RGBA)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    image = decode_file(path)
    if image is None:
        raise InputError(f"{path}: not a readable image (unknown format or truncated)")
    if image.dtype not in (np.uint8, np.uint16):
        raise InputError(f"{path}: {image.dtype} pixels are not supported (8- or 16-bit only)")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 3:
        code = {3: cv2.COLOR_BGR2RGB, 4: cv2.COLOR_BGRA2RGBA}.get(image.shape[2])
        if code is None:
            raise InputError(f"{path}: {image.shape[2]} channels are not supported")
        image = cv2.cvtColor(image, code)
    return image


def write_image(path: Path, image: np.ndarray, *, files: AtomicFiles | None = None) -> None:
    """uint8/uint16 H x W or H x W x 3 (RGB) -> file, format by suffix, written atomically (staged in ``files``
    when given)."""
    array = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image
    try:
        ok, encoded = cv2.imencode(Path(path).suffix, array)
    except cv2.error:
        ok = False
    if not ok:
        raise OutputError(f"{path}: OpenCV cannot write images with suffix '{Path(path).suffix}'")
    with atomic_output(Path(path), files) as temporary:
        encoded.tofile(temporary)


def open_video(path: Path) -> cv2.VideoCapture:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise InputError(f"{path}: not a readable video")
    return capture


def frame_count(path: Path) -> int | None:
    """Frames the container says it holds; None where it does not say."""
    capture = open_video(path)
    count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    capture.release()
    return count if count > 0 else None


def video_frames(path: Path) -> Iterator[np.ndarray]:
    """Video file -> uint8 H x W x 3 RGB frames, in order."""
    capture = open_video(path)
    try:
        while True:
            ok, frame = capture.read()
            if not ok:
                return
            yield cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    finally:
        capture.release()


def video_fps(path: Path) -> float:
    capture = open_video(path)
    fps = capture.get(cv2.CAP_PROP_FPS)
    capture.release()
    return fps if fps > 0 else 30.0


class VideoSink:
    """uint8 H x W x 3 RGB frames -> a video file, staged under a temporary name beside ``path``.

    ``commit`` checks that the file reads back with every frame written (a full disk or a codec OpenCV lacks
    shows up there, since VideoWriter.write reports nothing) and renames it; ``discard`` removes it.
    """

    def __init__(self, path: Path, fps: float):
        self.path = Path(path)
        self.fps = fps
        self.frames = 0
        self._writer: cv2.VideoWriter | None = None
        self._files = AtomicFiles()
        self._temporary = self._files.stage(self.path)

    def write(self, frame: np.ndarray) -> None:
        if self._writer is None:
            codec = VIDEO_CODECS.get(self.path.suffix.lower(), "mp4v")
            self._writer = cv2.VideoWriter(str(self._temporary), cv2.VideoWriter_fourcc(*codec), self.fps,
                                           (frame.shape[1], frame.shape[0]))
            if not self._writer.isOpened():
                raise OutputError(f"{self.path}: OpenCV cannot write {self.path.suffix} video ({codec})")
        self._writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        self.frames += 1

    def commit(self) -> bool:
        """Rename the finished video over ``path`` -> True; False (and no file) where no frame was written."""
        if self._writer is None:
            self.discard()
            return False
        self._writer.release()
        capture = cv2.VideoCapture(str(self._temporary))
        readable = capture.isOpened() and capture.read()[0]
        count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        capture.release()
        if not readable or count not in (0, self.frames):  # 0: the container does not say
            self.discard()
            raise OutputError(f"{self.path}: the video did not write ({self.frames} frames given, "
                              f"{count if readable else 'none'} readable; disk full?)")
        self._files.commit()
        return True

    def discard(self) -> None:
        if self._writer is not None:
            self._writer.release()
        self._files.discard()
