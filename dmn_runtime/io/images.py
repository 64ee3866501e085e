"""Reading stereo images and video frames with OpenCV, in RGB order."""
from __future__ import annotations

import contextlib
import itertools
import os
import sys
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

from dmn_runtime.errors import InputError, OutputError
from dmn_runtime.io.atomic import AtomicFiles, write_bytes
from dmn_runtime.io.containers import recorded_length
from dmn_runtime.io.headers import Header, read_header
from dmn_runtime.validation import memory
from dmn_runtime.validation.arrays import check_written_image
from dmn_runtime.validation.messages import one_line, os_reason
from dmn_runtime.validation.paths import cannot_write, check_readable_file

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".ppm", ".pgm", ".pnm", ".bmp", ".tif", ".tiff", ".webp")
VIS_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".tif", ".tiff", ".webp")  # what write_image writes
# Videos: what a LEFT/RIGHT video may end in (anything OpenCV's FFmpeg reads), and what a --vis video may end in
# (the containers VIDEO_CODECS writes; OpenCV has no WebM encoder it can rely on, so .webm is read, never written).
VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".webm", ".m4v")
VIDEO_OUTPUT_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".m4v")
VIDEO_CODECS = {".mp4": "mp4v", ".m4v": "mp4v", ".mov": "mp4v", ".avi": "MJPG", ".mkv": "MJPG"}
# OpenCV's FFmpeg prints what it finds wrong with a video on its own ('[mov,mp4,m4a,3gp,3g2,mj2 @ 0x...] moov atom not
# found', '[mjpeg @ 0x...] huffman table decode error'), on opening and on each frame read, before the one line
# that reports it here: it is told to print nothing (AV_LOG_QUIET), unless the user set the level. OpenCV reads the
# variable when FFmpeg is first used, which is after this module is imported.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")


@contextlib.contextmanager
def native_stderr_silenced() -> Iterator[None]:
    """Silence what C libraries print on file descriptor 2 (libpng's 'libpng error: ...', OpenCV's own '[ WARN:0@...]'
    and '[ERROR:0@...]' lines of a capture or writer that does not open) before our message."""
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
    """An image file as OpenCV decodes it (BGR order, any dtype), or None where it cannot; nothing on stderr.

    InputError, before decoding, for what is no readable regular file and for a header beyond OpenCV's limits, the
    memory or one frame (``_decode``); also for an error OpenCV raises while decoding."""
    path = Path(path)
    check_readable_file(path)
    return _decode(path, flags, memory.available_memory())[0]


def _decode(path: Path, flags: int, available: int | None) -> tuple[np.ndarray | None, Header | None]:
    """A readable regular file -> (its image as OpenCV decodes it with ``flags``, BGR order, any dtype, or None
    where it cannot; the file's header, or None where read_header does not know its format). Before decoding,
    InputError where the header's size is beyond OpenCV's limits or would not fit in ``available`` bytes
    (``memory.check_image_memory``), or where the file holds more than one frame."""
    name = one_line(path)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise InputError(f"{name}: cannot be read ({os_reason(error).lower()})") from None
    header = read_header(data)
    if header is not None:
        width, height = header.width, header.height
        memory.check_image_memory(width, height, name, available)
        if max(width, height) > OPENCV_MAX_SIDE or width * height > OPENCV_MAX_PIXELS:
            raise InputError(f"{name}: its header says {width}x{height}, beyond what OpenCV decodes (at most "
                             f"{OPENCV_MAX_SIDE} px a side and {OPENCV_MAX_PIXELS} pixels)")
    if not data:
        return None, header
    frames = _opencv_frames(path) if header is None else header.frames
    if frames > 1:
        raise InputError(f"{name}: holds {frames} frames; give one image per file")
    try:
        with native_stderr_silenced():
            return cv2.imdecode(np.frombuffer(data, np.uint8), flags), header
    except cv2.error as error:
        raise InputError(f"{name}: OpenCV cannot decode it ({opencv_reason(error)})") from None


def _opencv_limit(variable: str, default: int) -> int:
    """One of the size limits OpenCV's image decoders read from the environment when the module loads."""
    value = os.environ.get(variable, "")
    return int(value) if value.isdigit() else default


# OpenCV refuses (returning no image) a header beyond these, whatever the memory.
OPENCV_MAX_SIDE = min(_opencv_limit("CV_IO_MAX_IMAGE_WIDTH", 1 << 20),
                      _opencv_limit("CV_IO_MAX_IMAGE_HEIGHT", 1 << 20))
OPENCV_MAX_PIXELS = _opencv_limit("CV_IO_MAX_IMAGE_PIXELS", 1 << 30)


def _opencv_frames(path: Path) -> int:
    """The frames OpenCV counts in a file of a format read_header does not know (an AVIF sequence); 1 where it
    cannot count them."""
    try:
        with native_stderr_silenced():
            return cv2.imcount(os.fspath(path))
    except cv2.error:
        return 1


def opencv_reason(error: cv2.error) -> str:
    """A cv2.error -> the first line of its reason, without OpenCV's source location."""
    lines = (line.strip("> ").strip() for line in str(getattr(error, "err", None) or error).splitlines())
    return one_line(next((line for line in lines if line), "unknown error"))


def read_image(path: Path) -> np.ndarray:
    """File -> uint8 or uint16 array, H x W (gray), H x W x 3 (RGB) or H x W x 4 (RGBA); a PNM file whose maxval is
    neither 255 nor 65535 comes back as uint16 over the full range (see ``full_range``). InputError for what is no
    readable image (``read_images``)."""
    return read_images(path)[0]


def read_images(*paths: Path) -> tuple[np.ndarray, ...]:
    """Image files (a pair's left and right) -> uint8/uint16 H x W, H x W x 3 (RGB) or H x W x 4 (RGBA) images, one
    per file, as ``read_image`` gives them; the memory available is read once for all their headers. InputError
    naming the file for what is no readable regular file (checked for every file before any is read), no image, or
    one the header checks refuse (``_decode``)."""
    paths = tuple(Path(path) for path in paths)
    for path in paths:
        check_readable_file(path)
    available, images = memory.available_memory(), []
    for path in paths:
        name = one_line(path)
        image, header = _decode(path, cv2.IMREAD_UNCHANGED, available)
        if image is None:
            raise InputError(f"{name}: not a readable image (unknown format or truncated)")
        if image.dtype not in (np.uint8, np.uint16):
            raise InputError(f"{name}: {image.dtype} pixels are not supported (8- or 16-bit only)")
        if header is not None and header.maxval not in (None, 255, 65535):
            image = full_range(image, header.maxval, name)
        if image.ndim == 3 and image.shape[2] == 1:
            image = image[:, :, 0]
        if image.ndim == 3:
            code = {3: cv2.COLOR_BGR2RGB, 4: cv2.COLOR_BGRA2RGBA}.get(image.shape[2])
            if code is None:
                raise InputError(f"{name}: {image.shape[2]} channels are not supported")
            image = cv2.cvtColor(image, code)
        images.append(image)
    return tuple(images)


def full_range(image: np.ndarray, maxval: int, origin: str) -> np.ndarray:
    """uint8/uint16 H x W[, C] with samples in [0, maxval] -> uint16 H x W[, C] in [0, 65535]: each sample
    round(value * 65535 / maxval), so that value / maxval is what the network sees; InputError naming ``origin``
    for a sample above maxval."""
    if not 1 <= maxval <= 65535:
        raise InputError(f"{origin}: its header's maxval {maxval} is not from 1 to 65535")
    top = int(image.max(initial=0))
    if top > maxval:
        raise InputError(f"{origin}: holds samples up to {top}, above its header's maxval {maxval}")
    wide = image.astype(np.uint32)
    wide *= 65535
    wide += maxval // 2
    wide //= maxval
    return wide.astype(np.uint16)


def write_image(path: Path, image: np.ndarray, *, files: AtomicFiles | None = None) -> None:
    """uint8/uint16 H x W or H x W x 3 (RGB) -> file, format by suffix, written atomically (staged in ``files``
    when given); InputError for any other array."""
    check_written_image(image, f"{one_line(path)}: the image")
    try:
        array = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image
        ok, encoded = cv2.imencode(Path(path).suffix, array)
    except cv2.error:
        ok = False
    if not ok:
        raise OutputError(f"{path}: OpenCV cannot write images with suffix '{Path(path).suffix}'")
    write_bytes(Path(path), encoded, files=files)


def open_video(path: Path) -> cv2.VideoCapture:
    """A video file -> an opened cv2.VideoCapture; InputError for what is no readable regular file or video."""
    path = Path(path)
    check_readable_file(path)
    with native_stderr_silenced():
        capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise InputError(f"{one_line(path)}: not a readable video")
    return capture


def frame_count(path: Path) -> int | None:
    """Frames the container says it holds; None where it does not say."""
    capture = open_video(path)
    count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    capture.release()
    return count if count > 0 else None


def video_frames(path: Path, keep: Callable[[int], bool] | None = None) -> Iterator[np.ndarray]:
    """Video file -> uint8 H x W x 3 RGB frames, in order; with ``keep``, only the frames whose index it keeps (the
    others are demuxed and passed over, not converted)."""
    capture = open_video(path)
    try:
        for index in itertools.count():
            if keep is not None and not keep(index):
                if not capture.grab():
                    return
                continue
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


def _frames_read_back(path: Path) -> int:
    """The frames OpenCV decodes from the video file at ``path``, nothing on stderr."""
    with native_stderr_silenced():
        capture = cv2.VideoCapture(str(path))
        count = 0
        while capture.isOpened() and capture.grab():
            count += 1
        capture.release()
    return count


def _check_whole(temporary: Path, path: Path, frames: int) -> None:
    """The finished video ``temporary`` (for ``path``) holds every byte its container records and every one of
    ``frames``; else OutputError naming ``path``: the system's reason where it refuses to make the file longer (a
    full disk, the file size limit: what the writer met, as OpenCV does not say), or what is missing."""
    size, recorded = temporary.stat().st_size, recorded_length(temporary)
    read_back = _frames_read_back(temporary) if recorded == size else None
    if read_back == frames:
        return
    descriptor = os.open(temporary, os.O_WRONLY)
    try:
        os.posix_fallocate(descriptor, size, max(1, (recorded or size) - size))
    except OSError as error:
        raise cannot_write(path, error) from None
    finally:
        os.close(descriptor)
    whole = (f"{size} bytes, no readable {path.suffix} header" if recorded is None else
             f"{size} of the {recorded} bytes its container records" if read_back is None else
             f"{read_back} of {frames} frames read back")
    raise OutputError(f"{one_line(path)}: the video did not write whole ({whole})")


class VideoSink:
    """uint8 H x W x 3 RGB frames -> a video file, staged under a temporary name beside ``path``.

    ``commit`` checks that the file is whole (``_check_whole``: VideoWriter.write reports nothing, so a full disk,
    the file size limit or a codec OpenCV lacks shows up there) and only then renames it over an earlier file
    (``AtomicFiles``, as every output); ``discard`` removes it.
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
            with native_stderr_silenced():  # OpenCV's '[ERROR:0@...] ... Could not open codec' lines
                self._writer = cv2.VideoWriter(str(self._temporary), cv2.VideoWriter_fourcc(*codec), self.fps,
                                               (frame.shape[1], frame.shape[0]))
            if not self._writer.isOpened():
                raise OutputError(f"{self.path}: OpenCV cannot write {self.path.suffix} video ({codec})")
        self._writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        self.frames += 1

    def commit(self) -> bool:
        """Rename the finished video over ``path`` -> True; False (and no file) where no frame was written.
        OutputError (and the earlier file at ``path`` kept) where the file is not whole: fewer bytes than its
        container records, or fewer frames read back than written."""
        if self._writer is None:
            self.discard()
            return False
        self._writer.release()
        try:
            _check_whole(self._temporary, self.path, self.frames)
        except BaseException:
            self.discard()
            raise
        self._files.commit()
        return True

    def discard(self) -> None:
        if self._writer is not None:
            self._writer.release()
        self._files.discard()
