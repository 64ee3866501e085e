"""Many pairs in one run (folders, patterns, videos, live streams): each pair's outputs written or the pair
reported and skipped, never the run stopped; the caller gets a summary.

``run_pairs`` is a pipeline of three stages joined by bounded queues: reading and preprocessing, inference and
writing overlap, since OpenCV, numpy and the sessions release the GIL. Reading and writing are one thread each;
inference runs in the calling thread, or with a model of several streams on one thread per stream, and the writer
takes the pairs in the order they were read, so pairs finish in their order.
"""
from __future__ import annotations

import os
import queue
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Iterable, Iterator, Sequence

import numpy as np

from dmn_runtime.confidence import lr_confidence, mirrored_batch, predict_with_confidence, split_views
from dmn_runtime.errors import DmnError, InputError, OutputError, ProviderError
from dmn_runtime.io.formats import colorize, incomplete
from dmn_runtime.io.images import VideoSink
from dmn_runtime.model import DisparityModel, PreparedBatch
from dmn_runtime.inputs.channel import Channel
from dmn_runtime.validation.messages import one_line
from dmn_runtime.running.outputs import OPTIONS, Outputs, write_outputs
from dmn_runtime.inputs.pairs import StereoPair
from dmn_runtime.running.signals import signal_exit_code, until_stopped


def latency_ms(latencies: Iterable[float]) -> dict[str, float]:
    """Seconds from capture to output, one per pair (at least one) -> {'p50', 'p90', 'p99', 'max'} in ms."""
    seconds = np.asarray(list(latencies), np.float64)
    p50, p90, p99 = np.percentile(seconds, [50, 90, 99]) * 1000
    return {"p50": float(p50), "p90": float(p90), "p99": float(p99), "max": float(seconds.max() * 1000)}


@dataclass
class RunSummary:
    done: int = 0
    failures: list[str] = field(default_factory=list)  # one line each, naming the pair or file
    seconds: float = 0.0
    skipped: int = 0  # pairs whose files were all there already (--skip-existing)
    dropped: int = 0  # live frames never run because a newer one came first (--realtime)
    latencies: list[float] = field(default_factory=list)  # s from capture to written, for live pairs
    interrupted: str | None = None  # the stop signal that ended the run early ('SIGINT')
    left: int | None = None  # with ``interrupted``: the pairs never run, where the run knew how many it had

    def latency_line(self) -> str:
        """'latency p50 .. ms, p90 .. ms, max .. ms (capture to output), N frames dropped'; '' without live pairs."""
        if not self.latencies:
            return ""
        latency = latency_ms(self.latencies)
        return (f"latency p50 {latency['p50']:.1f} ms, p90 {latency['p90']:.1f} ms, max {latency['max']:.1f} ms "
                f"(capture to output), {self.dropped} frames dropped")

    @property
    def pairs_per_second(self) -> float:
        return self.done / self.seconds if self.seconds else 0.0

    @property
    def exit_code(self) -> int:
        """128 + N where a stop signal ended the run (SIGINT: 130), else 1 where a pair failed, else 0."""
        if self.interrupted:
            return signal_exit_code(self.interrupted)
        return 1 if self.failures else 0

    def line(self, provider: str) -> str:
        """The run's last line: pairs done, failed (and skipped), and the pairs per second where a pair was done (a
        rate of 0.00 would say the run was slow, not that nothing was left to run); led by 'interrupted by SIGINT: '
        and with the pairs left where a signal ended it."""
        skipped = f", {self.skipped} skipped (already written)" if self.skipped else ""
        latency = f"; {self.latency_line()}" if self.latencies else ""
        left = "" if self.left is None else f", {self.left} left"
        done = (f"interrupted by {self.interrupted}: " if self.interrupted else "") + (
            f"{self.done} pairs done, {len(self.failures)} failed{skipped}{left}")
        if not self.done:
            return done + (": nothing left to run" if self.skipped and not (self.failures or self.interrupted) else "")
        return f"{done}, {self.pairs_per_second:.2f} pairs/s on {provider}{latency}"


# Pairs each queue holds: enough to ride out one slow read or write (and at least one per stream, so that every
# stream has a pair); a 1024x436 pair in flight is ~10 MB.
QUEUE_DEPTH = 2
STAGE_NICENESS = 10  # the reading and writing threads' niceness above the calling thread's


def _named(pair: StereoPair, error: DmnError) -> DmnError:
    """An error of ``pair`` -> the same error, its line led by the pair's name unless it has it (one about the
    model, in a run of many pairs, then names the pair and the model: 'L/01.png: m.onnx: ... NaN')."""
    label = one_line(pair.label)
    return error if str(error).startswith(label) else type(error)(f"{label}: {error}")


def run_pair(model: DisparityModel, pair: StereoPair, outputs: Outputs, *, scale: float = 1.0) -> np.ndarray:
    """Load, predict and write one pair, with its float32 H x W confidence in [0, 1] where
    ``outputs.needs_confidence`` (``confidence.predict_with_confidence``: the model's own, or one batch of 2) ->
    float32 H x W disparity (px); an input or provider error names the pair."""
    try:
        left, right = pair.load()
        if outputs.needs_confidence:
            disparity, confidence = predict_with_confidence(model, left, right, scale=scale)
        else:
            disparity, confidence = model.run_prepared(model.prepare_images([left], [right], scale))[0], None
    except (InputError, ProviderError) as error:
        raise _named(pair, error) from None
    write_outputs(outputs, disparity, left, confidence=confidence)
    return disparity


def already_written(folders: Outputs, name: str) -> bool:
    """Whether every file the pair ``name`` would write into ``folders`` is there as a whole file (what
    --skip-existing skips; a folder in a file's place is not a written file, so the pair runs and reports it);
    OutputError naming a file of the pair that is there but is no whole file of its format (empty, cut short:
    ``formats.incomplete``): --skip-existing keeps what is there, so the pair fails and the file stays."""
    paths = folders.for_pair(name).paths
    for kind, path in paths.items():
        reason = incomplete(path) if path.is_file() else None
        if reason is not None:
            raise OutputError(f"{one_line(path)}: is there but is no whole {OPTIONS[kind]} file ({reason}); "
                              "--skip-existing keeps it: remove it to run the pair")
    return all(path.is_file() for path in paths.values())


def write_pair(folders: Outputs, pair: StereoPair, disparity: np.ndarray, left: np.ndarray, *,
               vis_video: VideoSink | None = None, confidence: np.ndarray | None = None) -> str | None:
    """float32 H x W disparity (px), the pair's left image and (where ``folders`` needs it) its float32 H x W
    confidence in [0, 1] -> its files in ``folders`` (its colour map into ``vis_video`` first) -> None, or the
    line that says why they could not be written.

    An error of the video itself is raised: it stops the run before any file of the pair is written.
    """
    if vis_video is not None:
        vis_video.write(colorize(disparity, folders.vis_max))
    try:
        write_outputs(folders.for_pair(pair.name), disparity, left, confidence=confidence)
    except DmnError as error:
        return str(error)
    return None


def run_one(model: DisparityModel, pair: StereoPair, folders: Outputs, *, scale: float = 1.0) -> str | None:
    """Predict one pair and write its files into ``folders`` -> None, or the line that says why the pair failed
    (the ray engine runs each pair through this)."""
    try:
        run_pair(model, pair, folders.for_pair(pair.name), scale=scale)
    except DmnError as error:
        return str(_named(pair, error))
    return None


@dataclass
class _Item:
    """One pair on its way through the pipeline; ``failure`` ends its journey early (it is only reported)."""
    pair: StereoPair | None  # None: the source itself failed
    failure: str | None = None
    skipped: bool = False
    left: np.ndarray | None = None  # the left image, for the point cloud's colours
    batch: PreparedBatch | None = None  # the pair, or with a left-right confidence the pair and its mirrored swap
    disparity: np.ndarray | None = None
    right_disparity: np.ndarray | None = None  # with a left-right confidence: the right view's
    confidence: np.ndarray | None = None  # with a model's own confidence


def _read(model: DisparityModel, pairs: Iterable[StereoPair], folders: Outputs, scale: float,
          skip_existing: bool) -> Iterator[_Item]:
    """Stage 1: each pair loaded and turned into network input, or its failure; a source that fails part-way
    ends the stream with its failure."""
    iterator = iter(pairs)
    while True:
        try:
            pair = next(iterator)
        except StopIteration:
            return
        except DmnError as error:
            yield _Item(None, str(error))
            return
        try:
            if skip_existing and already_written(folders, pair.name):
                yield _Item(pair, skipped=True)
                continue
            left, right = pair.load()
            mirrored = folders.needs_confidence and not model.confident
            lefts, rights = mirrored_batch(left, right) if mirrored else ([left], [right])
            item = _Item(pair, left=left, batch=model.prepare_images(lefts, rights, scale))
        except DmnError as error:
            item = _Item(pair, str(_named(pair, error)))
        yield item


def _infer(model: DisparityModel, item: _Item, confidence: bool, stream: int = 0) -> _Item:
    """Stage 2: the network on the item's input, on ``stream`` (the only caller of that stream); with
    ``confidence``, the model's own, or (the input then a ``mirrored_batch``) both views' disparity."""
    if item.batch is not None:
        try:
            if confidence and model.confident:
                disparity, certainty = model.run_prepared(item.batch, stream, confidence=True)
                item.disparity, item.confidence = disparity[0], certainty[0]
            elif confidence:
                item.disparity, item.right_disparity = split_views(model.run_prepared(item.batch, stream))
            else:
                item.disparity = model.run_prepared(item.batch, stream)[0]
        except DmnError as error:
            item.failure = str(_named(item.pair, error))
        item.batch = None
    return item


class _Inference:
    """Stage 2 on ``streams`` streams of the model: with one, each item runs in the calling thread as it is
    submitted; with more, on a pool of one thread per stream, each taking a free stream. The futures come back in
    the order of submission, whatever order the pairs end in."""

    def __init__(self, model: DisparityModel, confidence: bool, streams: int):
        self._model, self._confidence = model, confidence
        self._free: queue.SimpleQueue[int] = queue.SimpleQueue()
        for stream in range(streams):
            self._free.put(stream)
        self._pool = ThreadPoolExecutor(streams, thread_name_prefix="dmn-infer") if streams > 1 else None

    def submit(self, item: _Item) -> Future:
        if self._pool is not None:
            return self._pool.submit(self._run, item)
        done: Future = Future()
        done.set_result(_infer(self._model, item, self._confidence))
        return done

    def _run(self, item: _Item) -> _Item:
        stream = self._free.get()  # never waits: the pool runs at most one item per stream
        try:
            return _infer(self._model, item, self._confidence, stream)
        finally:
            self._free.put(stream)

    def close(self) -> None:
        """Wait for the items running (one per stream at most); those not started are dropped."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)


def _write(item: _Item, folders: Outputs, vis_video: VideoSink | None, summary: RunSummary) -> None:
    """Stage 3: the item's files written and counted in ``summary``."""
    if item.skipped:
        summary.skipped += 1
        return
    failure = item.failure
    if failure is None:
        confidence = (item.confidence if item.right_disparity is None
                      else lr_confidence(item.disparity, item.right_disparity))
        failure = write_pair(folders, item.pair, item.disparity, item.left, vis_video=vis_video,
                             confidence=confidence)
    if failure is not None:
        summary.failures.append(failure)
        return
    summary.done += 1
    if item.pair.captured_at is not None:
        summary.latencies.append(time.perf_counter() - item.pair.captured_at)


class _Halt:
    """The run's stop: set once, by a stage that fails or by the calling thread leaving early; ``on_halt`` then
    lets a source that is waiting for input (a stalled live stream) give up instead of waiting out its timeout."""

    def __init__(self, on_halt: Callable[[], None] | None):
        self._event = threading.Event()
        self._lock = threading.Lock()
        self._on_halt = on_halt

    def __call__(self) -> None:
        with self._lock:
            if self._event.is_set():
                return
            self._event.set()
        if self._on_halt is not None:
            self._on_halt()

    def is_set(self) -> bool:
        return self._event.is_set()


def _yield_to_inference() -> None:
    """Lower the calling thread's priority (Linux: nice is per thread): reading and writing then run on the CPU
    the network leaves idle rather than pre-empting its threads, which stalls every one of them at the next
    barrier. Where a thread has no priority of its own, it keeps the process's."""
    try:
        thread = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, thread, min(19, os.getpriority(os.PRIO_PROCESS, thread) + STAGE_NICENESS))
    except (AttributeError, OSError):  # no os.setpriority (Windows), or a thread id that is no process id (macOS)
        return


class _Stage(threading.Thread):
    """A pipeline thread: an error in it halts the run and is raised again by the calling thread."""

    def __init__(self, name: str, work: Callable[[], None], halt: _Halt):
        super().__init__(name=name, daemon=True)
        self._work, self._halt = work, halt
        self.error: BaseException | None = None

    def run(self) -> None:
        _yield_to_inference()
        try:
            self._work()
        except BaseException as error:  # handed to the calling thread, which raises it
            self.error = error  # recorded before the halt, so whoever sees the halt finds the error
            self._halt()


def _join(stages: list[_Stage]) -> BaseException | None:
    """Wait until every stage has ended, through Ctrl-C too, whose exception is handed back: a halted stage ends
    within one pair, and only then are its temporary files gone."""
    interrupted = None
    for stage in stages:
        while stage.is_alive():
            try:
                stage.join()
            except (KeyboardInterrupt, SystemExit) as error:
                interrupted = error
    return interrupted


def run_pairs(model: DisparityModel, pairs: Iterable[StereoPair], *, folders: Outputs, scale: float = 1.0,
              vis_video: VideoSink | None = None, progress: Callable[[Iterable], Iterator] = iter,
              skip_existing: bool = False, read_ahead: bool = True,
              on_halt: Callable[[], None] | None = None, heard: Sequence[str] = ()) -> RunSummary:
    """Every pair into ``folders`` (files <name><folders.suffix>), the colour map into ``vis_video`` when given;
    where ``folders.needs_confidence`` a model with its own confidence gives it, any other runs each pair with
    its mirrored swap, one batch of 2, and the writing stage turns the two views into the confidence; with ``skip_existing`` a pair whose files are all there is counted as skipped and not run. ``progress``
    wraps the writing stage's stream of items, one per pair, taken as each is about to be written.

    A bad pair is recorded in the summary and skipped; so is a source that fails part-way (a video that
    ends early): the pairs before it count. The video is committed (or, without frames, discarded) at the end.
    Without ``read_ahead`` (a live source in realtime) the next pair is taken only when the network is free, so
    that it is the newest frame, not one that waited in a queue. ``on_halt`` is called once if the run ends
    before its source does (a stage failed, Ctrl-C). A stop signal's name in ``heard`` (``signals_stop``) ends the
    run after the pairs already taken, whose files are written; the video, which would hold a part of its source
    under its whole name, is then discarded.
    """
    pairs = until_stopped(pairs, heard)
    summary, start, halt = RunSummary(), time.perf_counter(), _Halt(on_halt)
    streams = model.streams if read_ahead else 1  # realtime: one stream, each pair the newest frame
    loaded, predicted = Channel(max(QUEUE_DEPTH, streams)), Channel(max(QUEUE_DEPTH, streams))

    def read_into_queue() -> None:
        for item in _read(model, pairs, folders, scale, skip_existing):
            if not loaded.put(item, halt.is_set):
                return
        loaded.end()

    def write_behind() -> None:
        for item in progress(future.result() for future in predicted.items(halt.is_set)):
            _write(item, folders, vis_video, summary)

    stages = [_Stage("dmn-write", write_behind, halt), *([_Stage("dmn-read", read_into_queue, halt)] * read_ahead)]
    for stage in stages:
        stage.start()
    inference = _Inference(model, folders.needs_confidence, streams)
    finished = False
    try:
        items = loaded.items(halt.is_set) if read_ahead else _read(model, pairs, folders, scale, skip_existing)
        for item in items:
            if not predicted.put(inference.submit(item), halt.is_set):
                break
        predicted.end()
        stages[0].join()  # the writer finishes every pair before the video is committed
        _raise_stage_error(stages)
        if vis_video is not None and not heard:
            vis_video.commit()
        finished = True
    finally:
        if not finished:
            halt()
        inference.close()
        interrupted = _join(stages)
        if vis_video is not None:
            vis_video.discard()
        if interrupted is not None:
            raise interrupted  # a second Ctrl-C during the clean-up: it ends the run once the stages have ended
    _raise_stage_error(stages)
    summary.seconds = time.perf_counter() - start
    return summary


def _raise_stage_error(stages: list[_Stage]) -> None:
    for stage in stages:
        if stage.error is not None:
            raise stage.error
