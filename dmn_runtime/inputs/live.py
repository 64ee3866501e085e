"""Live stereo input through OpenCV: two cameras or capture URLs (left, right), or one side-by-side stream.

Each stream is read on a thread of its own. In order (the default) every frame is handed out, as from a file;
with ``realtime`` only the newest one is, and every frame superseded unread is counted as dropped.
"""
from __future__ import annotations

import glob
import re
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Protocol

import cv2
import numpy as np

from dmn_runtime.errors import InputError
from dmn_runtime.io.images import native_stderr_silenced
from dmn_runtime.inputs.pairs import StereoPair, check_side_by_side_width, split_side_by_side
from dmn_runtime.inputs.channel import Channel
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.paths import check_name, check_readable_file

QUEUE_FRAMES = 4  # frames read ahead in order (not realtime): enough to hide a slow decode
CHANNEL_CODES = {3: cv2.COLOR_BGR2RGB, 4: cv2.COLOR_BGRA2RGB}


@dataclass(frozen=True)
class StreamSpec:
    """One live stream: a camera index, or an OpenCV capture URL, video path or GStreamer pipeline."""
    camera: int | None = None
    url: str | None = None

    @property
    def label(self) -> str:
        return f"camera {self.camera}" if self.camera is not None else str(self.url)

    @property
    def is_recorded(self) -> bool:
        """A video file or a numbered image sequence: its end is the stream's end, not a failure."""
        return self.url is not None and "://" not in self.url and (Path(self.url).is_file() or "%" in self.url)


def _is_location(url: str) -> bool:
    """Whether OpenCV reads ``url`` as something other than a path: scheme://, a pipeline, a numbered pattern."""
    return "://" in url or "!" in url or "%" in url


def _check_capture_path(url: str) -> None:
    """InputError unless a --capture that is a path names a video file or a camera device (a FIFO would block the
    open beyond any timeout)."""
    if not Path(url).exists():
        raise InputError(f"{one_line(url)}: no such file (a --capture that is no URL, pipeline or pattern is a path)")
    check_readable_file(url, devices=True)


def _check_numbered_pattern(url: str) -> None:
    """InputError unless a numbered image pattern (frame_%06d.png) matches a file, before the outputs are checked
    against its folder: OpenCV would only say later that it does not open."""
    path = Path(url)
    matches = re.sub(r"%0?\d*d", "[0-9]*", glob.escape(path.name).replace("%%", "%"))
    if not path.parent.is_dir() or not any(path.parent.glob(matches)):
        raise InputError(f"{one_line(url)}: no file matches the numbered pattern (looked for "
                         f"{one_line(path.parent / matches)})")


def stream_specs(cameras: tuple[int, ...], captures: tuple[str, ...]) -> list[StreamSpec]:
    """--camera indices (whole numbers in range, checked by the command's plan: ``options.CAMERAS``) and --capture
    URLs -> the streams, left first; InputError for a bad URL or combination."""
    if cameras and captures:
        raise InputError("give --camera twice or --capture twice (left, right), not one of each")
    specs = [StreamSpec(camera=index) for index in cameras] + [StreamSpec(url=url) for url in captures]
    for spec in specs:
        if spec.url is not None and not spec.url.strip():
            raise InputError(f"--capture needs a URL, a video path or a GStreamer pipeline, got {spec.url!r}")
        if spec.url is not None:
            check_name(spec.url, option="--capture")
        if spec.url is not None and not _is_location(spec.url):
            _check_capture_path(spec.url)
        elif spec.url is not None and "%" in spec.url and "://" not in spec.url and "!" not in spec.url:
            _check_numbered_pattern(spec.url)
    if len(specs) > 2:
        raise InputError(f"{len(specs)} live streams: give one side-by-side stream (--sbs) or two (left, right)")
    if len(specs) == 2 and specs[0] == specs[1]:
        raise InputError(f"{specs[0].label} given twice: left and right are two streams")
    return specs


class Stream(Protocol):
    """What a grabber reads: ``read`` -> uint8 H x W x 3 RGB frame, or None where the stream gives none."""
    def read(self) -> np.ndarray | None: ...
    def release(self) -> None: ...


class Capture:
    """An opened OpenCV capture: ``read`` -> uint8 H x W x 3 RGB frames (None at the end); size and rate as it
    reports them (0 where it does not)."""

    def __init__(self, spec: StreamSpec, timeout: float):
        milliseconds = int(timeout * 1000)
        with native_stderr_silenced():  # OpenCV's own warnings would come before our one line
            self._capture = cv2.VideoCapture(spec.url if spec.camera is None else spec.camera, cv2.CAP_ANY,
                                             [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, milliseconds,
                                              cv2.CAP_PROP_READ_TIMEOUT_MSEC, milliseconds])
        if not self._capture.isOpened():
            why = "no such camera, or it is busy" if spec.camera is not None else "OpenCV cannot read it"
            raise InputError(f"{spec.label}: does not open ({why})")
        self.size = int(self._capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(self._capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
        self.fps = self._capture.get(cv2.CAP_PROP_FPS)

    def read(self) -> np.ndarray | None:
        ok, frame = self._capture.read()
        if not ok:
            return None
        code = CHANNEL_CODES.get(frame.shape[2]) if frame.ndim == 3 else None
        return cv2.cvtColor(frame, code) if code is not None else frame

    def release(self) -> None:
        self._capture.release()


class Paced:
    """``stream`` read no faster than ``fps`` frames a second: a recorded video played as a camera would give it."""

    def __init__(self, stream: Stream, fps: float, clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep):
        self._stream, self._fps, self._clock, self._sleep = stream, fps, clock, sleep
        self._start: float | None = None
        self._count = 0

    def read(self) -> np.ndarray | None:
        if self._start is None:
            self._start = self._clock()
        delay = self._start + self._count / self._fps - self._clock()
        if delay > 0:
            self._sleep(delay)
        self._count += 1
        return self._stream.read()

    def release(self) -> None:
        self._stream.release()


@dataclass(frozen=True)
class Frame:
    image: np.ndarray  # uint8 H x W x 3 RGB
    index: int  # position in its stream, from 0
    captured_at: float  # the grabber's clock when the read returned


class Grabber:
    """Reads ``stream`` on a thread of its own from ``start`` to ``close`` (which releases it).

    ``next`` hands out every frame in order, or with ``realtime`` the newest not yet handed out: each frame
    superseded unread, and one left unread at ``close``, counts in ``dropped``; in order, the frames read ahead and
    left at ``close`` count in ``unread`` (after ``close``: handed out + dropped + unread = captured).
    A stream that is not ``finite`` (a camera, a URL) and gives no frame has failed; a finite one has ended.
    """

    def __init__(self, label: str, stream: Stream, realtime: bool, timeout: float, finite: bool,
                 clock: Callable[[], float] = time.perf_counter):
        self.label, self.realtime, self.timeout = label, realtime, timeout
        self.captured = 0
        self.unread = 0
        self._stream, self._finite, self._clock = stream, finite, clock
        self._frames = Channel(1 if realtime else QUEUE_FRAMES, latest=realtime)
        self._left_at_close = 0  # realtime: the newest frame, never handed out
        self._error: str | None = None
        self._closing = False
        self._thread = threading.Thread(target=self._run, name=f"grab {label}", daemon=True)

    @property
    def dropped(self) -> int:
        return self._frames.dropped + self._left_at_close

    def start(self) -> None:
        self._thread.start()

    def _closed(self) -> bool:
        return self._closing

    def _run(self) -> None:
        try:
            while not self._closing:
                try:
                    image = self._stream.read()
                except (cv2.error, InputError) as error:
                    lines = str(error).strip().splitlines()
                    self._error = f"{self.label}: {lines[-1] if lines else type(error).__name__}"
                    return
                captured_at = self._clock()
                if image is None:
                    if not self._finite:
                        self._error = f"{self.label}: stopped giving frames after {self.captured}"
                    return
                frame = Frame(image, self.captured, captured_at)
                self.captured += 1
                if not self._frames.put(frame, self._closed):  # closing: the frame is left unread
                    self._left_at_close += self.realtime
                    self.unread += not self.realtime
                    return
        finally:
            self._stream.release()
            self._frames.end()

    def next(self, stopping: Callable[[], bool] = lambda: False) -> Frame | None:
        """The next frame (realtime: the newest); None at the stream's end or once ``stopping()``.

        InputError where the stream failed or gave no frame for ``timeout`` s.
        """
        try:
            got, frame = self._frames.get(stopping, self.timeout)
        except TimeoutError:
            raise InputError(f"{self.label}: no frame for {self.timeout:g} s") from None
        if got:
            return frame
        if self._error is not None:
            raise InputError(self._error)
        return None

    def close(self) -> None:
        """Stop reading and join the thread; a read that hangs is given ``timeout`` s, then left to the daemon."""
        self._closing = True
        self._frames.wake()
        if self._thread.ident is None:
            self._stream.release()
        else:
            self._thread.join(self.timeout)
        left = self._frames.clear()
        if self.realtime:
            self._left_at_close += left
        else:
            self.unread += left


class LiveStereo:
    """Stereo pairs from live streams: two (left, right) or one side-by-side (``sbs``). Used as a context
    manager: ``pairs`` starts the grabbers, leaving the block stops them and releases every capture."""

    def __init__(self, grabbers: list[Grabber], sbs: bool, size: tuple[int, int], fps: float):
        self.grabbers, self.sbs = grabbers, sbs
        self.size = size  # (width, height) of each side
        self.fps = fps  # frames per second the streams report (30 where they do not)
        self.label = ", ".join(grabber.label for grabber in grabbers)
        self.max_skew: float | None = None  # largest s between a pair's left and right captures (two streams)
        self.end = "not started"  # why the pairs stopped
        self._stopping = False
        self._ended = False  # the pairs stopped of themselves: a later stop keeps their reason

    # Counts per stereo frame: for two streams, the larger of the two streams' counts (final after ``close``).
    @property
    def captured(self) -> int:
        return max(grabber.captured for grabber in self.grabbers)

    @property
    def dropped(self) -> int:
        return max(grabber.dropped for grabber in self.grabbers)

    @property
    def unread(self) -> int:
        return max(grabber.unread for grabber in self.grabbers)

    def stop(self, reason: str) -> None:
        """End ``pairs`` before its next pair (safe in a signal handler: it only sets flags)."""
        if not (self._stopping or self._ended):
            self.end = f"stopped by {reason}"
        self._stopping = True

    def close(self) -> None:
        """Stop every grabber and release its stream (again: nothing happens); the counts are final after it."""
        for grabber in self.grabbers:
            grabber.close()

    def pairs(self, frames: int | None = None, seconds: float | None = None) -> Iterator[StereoPair]:
        """Pairs until the streams end, ``frames`` pairs, ``seconds`` s from the first pull, or ``stop``;
        a stream that fails (or, in order, ends before the other) raises InputError."""
        if self._stopping:  # a signal came first
            return
        for grabber in self.grabbers:
            grabber.start()
        self.end = "the stream ended"
        deadline = None if seconds is None else time.monotonic() + seconds
        count = 0
        try:
            while not self._stopping:
                if frames is not None and count >= frames:
                    self.end = f"stopped after {frames} pairs"
                    return
                if deadline is not None and time.monotonic() >= deadline:
                    self.end = f"stopped after {seconds:g} s"
                    return
                try:
                    got = [grabber.next(lambda: self._stopping) for grabber in self.grabbers]
                    if None in got:
                        if self._stopping or all(frame is None for frame in got) or self.grabbers[0].realtime:
                            return
                        ended, going = (0, 1) if got[0] is None else (1, 0)
                        raise InputError(f"{self.grabbers[ended].label} ended after {count} frames, "
                                         f"{self.grabbers[going].label} goes on")
                    pair = self._pair(got)
                except InputError:
                    self.end = "stopped by an error"
                    raise
                yield pair
                count += 1
        finally:
            self._ended = not self._stopping

    def _pair(self, frames: list[Frame]) -> StereoPair:
        first = frames[0]
        label = f"{self.label} frame {first.index}"
        if self.sbs:
            sides = split_side_by_side(first.image, label)
        else:
            sides = frames[0].image, frames[1].image
            if sides[0].shape[:2] != sides[1].shape[:2]:
                raise InputError(f"{label}: left is {_size(sides[0])} but right is {_size(sides[1])}")
            skew = abs(frames[0].captured_at - frames[1].captured_at)
            self.max_skew = skew if self.max_skew is None else max(self.max_skew, skew)
        return StereoPair(f"frame_{first.index:06d}", label, lambda: sides,
                          captured_at=min(frame.captured_at for frame in frames))

    def end_line(self) -> str:
        """'<streams>: N frames captured[, M read ahead and not run], <why it ended>' (and the largest left-right
        capture skew)."""
        unread = f", {self.unread} read ahead and not run" if self.unread else ""
        skew = "" if self.max_skew is None else f", left-right capture skew max {self.max_skew * 1000:.1f} ms"
        return f"{self.label}: {self.captured} frames captured{unread}, {self.end}{skew}"

    def __enter__(self) -> LiveStereo:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


def _size(image: np.ndarray) -> str:
    return f"{image.shape[1]}x{image.shape[0]}"


def open_live(specs: list[StreamSpec], sbs: bool, realtime: bool, timeout: float) -> LiveStereo:
    """Open the streams (one side-by-side with ``sbs``, else two) and check the sizes they report -> LiveStereo.

    ``timeout``: s a stream may take to open or to give a frame. In realtime a recorded video is read at its frame
    rate, as a camera would give it. InputError names the stream that does not open, or sizes that cannot pair.
    """
    if not specs:
        raise InputError("no live stream given (--camera or --capture)")
    if sbs != (len(specs) == 1):
        raise InputError("one live stream is side-by-side: give it with --sbs; two streams are left and right, "
                         "without --sbs")
    captures: list[Capture] = []
    try:
        for spec in specs:
            captures.append(Capture(spec, timeout))
        sizes = [capture.size for capture in captures]
        if len(sizes) == 2 and 0 not in (*sizes[0], *sizes[1]) and sizes[0] != sizes[1]:
            raise InputError(f"{specs[0].label} gives {sizes[0][0]}x{sizes[0][1]} frames but {specs[1].label} "
                             f"gives {sizes[1][0]}x{sizes[1][1]}")
        width, height = sizes[0]
        if sbs:
            check_side_by_side_width(width, specs[0].label)
    except InputError:
        for capture in captures:
            capture.release()
        raise
    fps = next((capture.fps for capture in captures if capture.fps > 0), 30.0)
    streams: list[Stream] = [Paced(capture, capture.fps if capture.fps > 0 else fps)
                             if realtime and spec.is_recorded else capture for spec, capture in zip(specs, captures)]
    grabbers = [Grabber(spec.label, stream, realtime, timeout, spec.is_recorded)
                for spec, stream in zip(specs, streams)]
    return LiveStereo(grabbers, sbs, (width // 2 if sbs else width, height), fps)
