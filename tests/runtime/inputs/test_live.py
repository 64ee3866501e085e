import itertools
import os
import threading
import time

import cv2
import numpy as np
import pytest

from dmn_runtime.inputs.live import Grabber, Paced, StreamSpec, open_live, stream_specs
from dmn_runtime.errors import InputError

WIDTH, HEIGHT, FRAMES = 64, 32, 24  # per side


def write_lossless_video(path, frames, fps=25):
    """uint8 H x W x 3 RGB frames -> an FFV1 .avi, which OpenCV reads back bit for bit."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), fps, frames[0].shape[1::-1])
    for frame in frames:
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    writer.release()


@pytest.fixture(scope="module")
def sides():
    """FRAMES (left, right) views, every frame different."""
    rng = np.random.default_rng(0)
    return [tuple(rng.integers(0, 256, (HEIGHT, WIDTH, 3), np.uint8) for _ in range(2)) for _ in range(FRAMES)]


@pytest.fixture(scope="module")
def videos(tmp_path_factory, sides):
    """{'sbs': the side-by-side video, 'left'/'right': the two views, 'short': the right view's first half,
    'narrow': a video of narrower frames} at 25 fps; 'fast': the side-by-side one at 200 fps."""
    folder = tmp_path_factory.mktemp("videos")
    paths = {name: folder / f"{name}.avi" for name in ("sbs", "left", "right", "short", "narrow", "fast")}
    write_lossless_video(paths["sbs"], [np.concatenate(pair, axis=1) for pair in sides])
    write_lossless_video(paths["fast"], [np.concatenate(pair, axis=1) for pair in sides], fps=200)
    write_lossless_video(paths["left"], [left for left, _ in sides])
    write_lossless_video(paths["right"], [right for _, right in sides])
    write_lossless_video(paths["short"], [right for _, right in sides[:FRAMES // 2]])
    write_lossless_video(paths["narrow"], [right[:, :48].copy() for _, right in sides])
    return {name: str(path) for name, path in paths.items()}


def live(*urls, sbs=False, realtime=False, timeout=5.0):
    return open_live(stream_specs((), urls), sbs, realtime, timeout)


@pytest.mark.parametrize("layout", ["sbs", "two"])
def test_in_order_every_frame_is_handed_out_exactly_with_its_capture_time(videos, sides, layout):
    urls = (videos["sbs"],) if layout == "sbs" else (videos["left"], videos["right"])
    before = time.perf_counter()
    with live(*urls, sbs=layout == "sbs") as source:
        assert source.size == (WIDTH, HEIGHT)
        pairs = list(source.pairs())
    assert [pair.name for pair in pairs] == [f"frame_{index:06d}" for index in range(FRAMES)]
    for pair, (left, right) in zip(pairs, sides):
        got = pair.load()
        np.testing.assert_array_equal(got[0], left)
        np.testing.assert_array_equal(got[1], right)
    times = [pair.captured_at for pair in pairs]
    assert before < times[0] and times == sorted(times)
    assert (source.captured, source.dropped, source.unread) == (FRAMES, 0, 0)  # per stereo frame
    assert source.end_line().startswith(f"{', '.join(urls)}: {FRAMES} frames captured, the stream ended")


def test_frames_stops_after_that_many_pairs(videos):
    with live(videos["sbs"], sbs=True) as source:
        assert [pair.name for pair in source.pairs(frames=3)] == ["frame_000000", "frame_000001", "frame_000002"]
    assert source.end == "stopped after 3 pairs"


def test_after_close_the_frames_read_ahead_and_not_run_are_counted(videos):
    with live(videos["sbs"], sbs=True) as source:
        done = len(list(source.pairs(frames=3)))
        source.close()
        assert source.captured == done + source.unread and source.dropped == 0
    assert source.end_line() == (f"{videos['sbs']}: {source.captured} frames captured"
                                 f"{f', {source.unread} read ahead and not run' if source.unread else ''}, "
                                 "stopped after 3 pairs")


def test_a_stop_after_the_stream_ended_keeps_the_reason_it_ended(videos):
    with live(videos["sbs"], sbs=True) as source:
        assert len(list(source.pairs())) == FRAMES
        source.stop("SIGINT")
    assert source.end == "the stream ended"


def test_seconds_stops_the_pairs_once_it_has_passed(videos):
    with live(videos["sbs"], sbs=True) as source:
        assert list(source.pairs(seconds=1e-9)) == []
    assert source.end == "stopped after 1e-09 s"


def test_stop_ends_the_pairs_before_the_next_one(videos):
    with live(videos["sbs"], sbs=True) as source:
        pairs = source.pairs()
        next(pairs)
        source.stop("SIGINT")
        assert list(pairs) == []
    assert source.end == "stopped by SIGINT"


def test_a_stop_before_the_first_pull_gives_no_pair_and_keeps_its_reason(videos):
    with live(videos["sbs"], sbs=True) as source:
        source.stop("SIGTERM")
        assert list(source.pairs()) == []
    assert source.end_line() == f"{videos['sbs']}: 0 frames captured, stopped by SIGTERM"


def test_realtime_with_a_slow_consumer_drops_frames_and_hands_out_ever_newer_ones(videos):
    """The 200 fps video is read at its rate while each pair is held until two newer frames were captured (or the
    stream has given its last): every pair but the last supersedes one frame at least."""
    with live(videos["fast"], sbs=True, realtime=True) as source:
        indices, tick = [], threading.Event()
        for pair in source.pairs():
            indices.append(int(pair.name.split("_")[1]))
            deadline = time.monotonic() + 20
            while source.captured < min(FRAMES, indices[-1] + 3) and time.monotonic() < deadline:
                tick.wait(0.005)
    assert source.dropped > 0 and len(indices) + source.dropped == source.captured == FRAMES
    assert indices == sorted(set(indices))


def test_two_videos_in_order_that_end_apart_are_an_error_at_the_shorter_ones_end(videos):
    with live(videos["left"], videos["short"]) as source:
        pairs = source.pairs()
        assert len(list(itertools.islice(pairs, FRAMES // 2))) == FRAMES // 2
        with pytest.raises(InputError, match=f"^{videos['short']} ended after {FRAMES // 2} frames, "
                                             f"{videos['left']} goes on$"):
            next(pairs)
    assert source.end == "stopped by an error"


@pytest.mark.parametrize("cameras, captures, message", [
    ((0,), ("x.avi",), "give --camera twice or --capture twice (left, right), not one of each"),
    ((), ("",), "--capture needs a URL, a video path or a GStreamer pipeline, got ''"),
    ((), ("missing.avi",), "missing.avi: no such file (a --capture that is no URL, pipeline or pattern is a path)"),
    ((0, 1, 2), (), "3 live streams: give one side-by-side stream (--sbs) or two (left, right)"),
    ((1, 1), (), "camera 1 given twice: left and right are two streams"),
])
def test_bad_stream_arguments_are_one_line(cameras, captures, message):
    with pytest.raises(InputError, match=f"^{message}$".replace("(", r"\(").replace(")", r"\)")):
        stream_specs(cameras, captures)


@pytest.mark.parametrize("kind, message", [
    ("fifo", "{path}: is a FIFO, not a regular file"),
    ("folder", "{path}: is a folder, not a regular file"),
])
def test_a_capture_path_that_is_no_video_file_is_refused_before_it_is_opened(tmp_path, kind, message):
    path = tmp_path / "capture.png"
    os.mkfifo(path) if kind == "fifo" else path.mkdir()
    with pytest.raises(InputError) as raised:
        stream_specs((), (str(path),))
    assert str(raised.value) == message.format(path=path)


def test_a_capture_path_that_is_a_device_is_a_camera():
    assert stream_specs((), ("/dev/null",)) == [StreamSpec(url="/dev/null")]


def test_a_url_a_pipeline_and_an_image_pattern_are_not_taken_for_missing_files(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "frames").mkdir()
    (tmp_path / "frames" / "0001.png").write_bytes(b"")
    urls = ("rtsp://camera.local/stream", "videotestsrc ! appsink", "frames/%04d.png")
    assert stream_specs((), urls[:2]) == [StreamSpec(url=url) for url in urls[:2]]
    assert stream_specs((), urls[2:]) == [StreamSpec(url=urls[2])]


@pytest.mark.parametrize("case", ["camera", "not_a_video", "refused_url", "one_without_sbs", "two_with_sbs",
                                  "sizes", "odd_width"])
def test_streams_that_cannot_make_pairs_are_one_line_before_any_frame(tmp_path, videos, case):
    specs, sbs = [StreamSpec(url=videos["sbs"])], True
    if case == "camera":
        specs, message = [StreamSpec(camera=99)], "camera 99: does not open (no such camera, or it is busy)"
    elif case == "not_a_video":
        (tmp_path / "notes.avi").write_text("not a video")
        specs = [StreamSpec(url=str(tmp_path / "notes.avi"))]
        message = f"{tmp_path / 'notes.avi'}: does not open (OpenCV cannot read it)"
    elif case == "refused_url":
        specs, message = [StreamSpec(url="rtsp://127.0.0.1:9/none")], (
            "rtsp://127.0.0.1:9/none: does not open (OpenCV cannot read it)")
    elif case in ("one_without_sbs", "two_with_sbs"):
        sbs = case == "two_with_sbs"
        specs = specs * (2 if sbs else 1)
        message = ("one live stream is side-by-side: give it with --sbs; two streams are left and right, "
                   "without --sbs")
    elif case == "sizes":
        specs, sbs = [StreamSpec(url=videos["left"]), StreamSpec(url=videos["narrow"])], False
        message = f"{videos['left']} gives 64x32 frames but {videos['narrow']} gives 48x32"
    else:  # OpenCV writes no odd-width video; a numbered image sequence is an odd-width stream
        for index in range(2):
            cv2.imwrite(str(tmp_path / f"odd_{index}.png"), np.zeros((16, 65, 3), np.uint8))
        specs = [StreamSpec(url=str(tmp_path / "odd_%d.png"))]
        message = f"{tmp_path / 'odd_%d.png'}: side-by-side frames need an even width, got 65"
    with pytest.raises(InputError) as error:
        open_live(specs, sbs, False, 2.0)
    assert str(error.value) == message


class GatedStream:
    """Frames 0, 1, ... (2 x 2, every value its index), each read only when the test lets it through."""

    def __init__(self):
        self._gate, self._begun = threading.Semaphore(0), threading.Semaphore(0)
        self._index = 0
        self._ended = False
        self.released = False

    def read(self):
        self._begun.release()
        self._gate.acquire()
        if self._ended:
            return None
        self._index += 1
        return np.full((2, 2, 3), self._index - 1, np.uint8)

    def release(self):
        self.released = True

    def wait_for_read(self):
        assert self._begun.acquire(timeout=30)

    def let_through(self, count):
        """Let ``count`` frames be read and wait until the grabber holds them (it has begun the next read)."""
        for _ in range(count):
            self._gate.release()
            self.wait_for_read()

    def end(self):
        self._ended = True
        self._gate.release()


@pytest.fixture
def gated():
    """(stream, start): start(realtime, finite=True, timeout=30) -> a started Grabber over the stream, its clock
    100, 101, ... at each capture; closed at the end."""
    stream, grabbers = GatedStream(), []

    def start(realtime, finite=True, timeout=30.0):
        grabber = Grabber("fake", stream, realtime, timeout, finite, itertools.count(100).__next__)
        grabbers.append(grabber)
        grabber.start()
        stream.wait_for_read()
        return grabber

    yield stream, start
    stream.end()
    for grabber in grabbers:
        grabber.close()


def test_realtime_hands_out_the_newest_frame_and_counts_each_superseded_one(gated):
    stream, start = gated
    grabber = start(realtime=True)
    stream.let_through(3)
    frame = grabber.next()
    assert (frame.index, int(frame.image.max()), frame.captured_at) == (2, 2, 102)
    assert (grabber.captured, grabber.dropped) == (3, 2)
    stream.let_through(1)
    assert grabber.next().index == 3 and grabber.dropped == 2
    stream.let_through(2)  # frame 4 superseded by 5; 5 left unread at close
    stream.end()
    grabber.close()
    assert (grabber.captured, grabber.dropped) == (6, 4)  # 2 handed out + 4 dropped
    assert stream.released


def test_in_order_hands_out_every_frame(gated):
    stream, start = gated
    grabber = start(realtime=False)
    stream.let_through(3)
    assert [grabber.next().index for _ in range(3)] == [0, 1, 2]
    stream.end()
    assert grabber.next() is None
    assert (grabber.captured, grabber.dropped) == (3, 0)


def test_a_live_stream_that_stops_giving_frames_is_an_error_after_its_last_frame(gated):
    stream, start = gated
    grabber = start(realtime=False, finite=False)
    stream.let_through(1)
    stream.end()
    assert grabber.next().index == 0
    with pytest.raises(InputError, match="^fake: stopped giving frames after 1$"):
        grabber.next()


def test_a_stream_that_gives_no_frame_in_time_is_an_error_not_a_hang(gated):
    stream, start = gated
    grabber = start(realtime=True, timeout=0.2)
    with pytest.raises(InputError, match="^fake: no frame for 0.2 s$"):
        grabber.next()


def test_a_stopped_run_stops_waiting_for_a_frame(gated):
    stream, start = gated
    assert start(realtime=True).next(stopping=lambda: True) is None


def test_a_grabber_never_started_releases_its_stream_at_close():
    stream = GatedStream()
    Grabber("fake", stream, True, 1.0, True).close()
    assert stream.released


class DecodingStream:
    """Frames that each take 30 ms (of the fake clock) to decode."""

    def __init__(self, now):
        self.now = now

    def read(self):
        self.now[0] += 0.03
        return np.zeros((2, 2, 3), np.uint8)

    def release(self):
        pass


def test_a_recorded_video_in_realtime_is_read_at_its_frame_rate():
    now, sleeps = [0.0], []

    def sleep(seconds):
        sleeps.append(seconds)
        now[0] += seconds

    stream = Paced(DecodingStream(now), 10, lambda: now[0], sleep)
    for _ in range(4):
        stream.read()
    assert sleeps == pytest.approx([0.07, 0.07, 0.07])  # 100 ms a frame: 30 decoding, 70 waiting


class FailingStream:
    """A stream whose first read raises ``error``."""

    def __init__(self, error):
        self.error = error

    def read(self):
        raise self.error

    def release(self):
        pass


@pytest.mark.parametrize("error, message", [
    (InputError(""), "fake: InputError"),
    (cv2.error(), "fake: error"),
    (InputError("first\nlast"), "fake: last"),
])
def test_a_stream_that_fails_is_an_error_naming_its_last_line_or_its_type(error, message):
    grabber = Grabber("fake", FailingStream(error), False, 30.0, True, itertools.count().__next__)
    grabber.start()
    with pytest.raises(InputError) as caught:
        grabber.next()
    grabber.close()
    assert str(caught.value) == message


@pytest.mark.parametrize("pattern, written", [("f_%04d.png", []), ("f_%04d.png", ["g_0000.png"]),
                                              ("no/f_%04d.png", [])])
def test_a_numbered_pattern_that_matches_no_file_is_refused_for_that_first(tmp_path, pattern, written):
    for name in written:
        (tmp_path / name).write_bytes(b"")
    url = str(tmp_path / pattern)
    with pytest.raises(InputError) as raised:
        stream_specs((), (url,))
    assert str(raised.value) == (f"{url}: no file matches the numbered pattern (looked for "
                                 f"{tmp_path / pattern.replace('%04d', '[0-9]*')})")
    (tmp_path / "f_0003.png").write_bytes(b"")  # one file that matches is enough here; OpenCV reads the rest
    if not pattern.startswith("no/"):
        assert stream_specs((), (url,)) == [StreamSpec(url=url)]
