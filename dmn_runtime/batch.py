"""Many pairs in one run (folders, patterns, videos): each pair's outputs written or the pair reported and
skipped, never the run stopped; the caller gets a summary."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Iterable, Iterator

import numpy as np

from .errors import DmnError, InputError, ProviderError
from .formats import colorize
from .imageio import VideoSink
from .model import DisparityModel
from .pipeline import Outputs, write_outputs
from .sources import StereoPair


@dataclass
class RunSummary:
    done: int = 0
    failures: list[str] = field(default_factory=list)  # one line each, naming the pair or file
    seconds: float = 0.0
    skipped: int = 0  # pairs whose files were all there already (--skip-existing)
    dropped: int = 0  # live frames never run because a newer one came first (--realtime)
    latencies: list[float] = field(default_factory=list)  # s from capture to written, for live pairs

    def latency_line(self) -> str:
        """'latency p50 .. ms, p90 .. ms, max .. ms (capture to output), N frames dropped'; '' without live pairs."""
        if not self.latencies:
            return ""
        p50, p90 = np.percentile(self.latencies, [50, 90]) * 1000
        return (f"latency p50 {p50:.1f} ms, p90 {p90:.1f} ms, max {max(self.latencies) * 1000:.1f} ms "
                f"(capture to output), {self.dropped} frames dropped")

    @property
    def pairs_per_second(self) -> float:
        return self.done / self.seconds if self.seconds else 0.0

    @property
    def exit_code(self) -> int:
        return 1 if self.failures else 0

    def line(self, provider: str) -> str:
        """The run's last line: pairs done, failed (and skipped), pairs per second."""
        skipped = f"{self.skipped} skipped (already written), " if self.skipped else ""
        latency = f"; {self.latency_line()}" if self.latencies else ""
        return (f"{self.done} pairs done, {len(self.failures)} failed, {skipped}{self.pairs_per_second:.2f} pairs/s "
                f"on {provider}{latency}")


def predict_pair(model: DisparityModel, pair: StereoPair, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Load and predict one pair -> (float32 H x W disparity in px, its left image); an error names the pair."""
    try:
        left, right = pair.load()
        return model.predict(left, right, scale), left
    except (InputError, ProviderError) as error:
        # Errors about the model name it already; these get the pair's name unless they have it.
        if str(error).startswith(pair.label):
            raise
        raise type(error)(f"{pair.label}: {error}") from None


def run_pair(model: DisparityModel, pair: StereoPair, outputs: Outputs, scale: float) -> np.ndarray:
    """Load, predict and write one pair -> float32 H x W disparity (px)."""
    disparity, left = predict_pair(model, pair, scale)
    write_outputs(outputs, disparity, left)
    return disparity


def already_written(folders: Outputs, suffix: str, name: str) -> bool:
    """Whether every file the pair ``name`` would write into ``folders`` exists (what --skip-existing skips)."""
    return all(path.exists() for path in folders.for_pair(name, suffix).paths().values())


def run_one(model: DisparityModel, pair: StereoPair, folders: Outputs, suffix: str, scale: float,
            vis_video: VideoSink | None = None) -> str | None:
    """Predict one pair and write its files into ``folders`` (its colour map into ``vis_video`` first) -> None,
    or the line that says why the pair failed. Both engines run each pair through this.

    An error of the video itself is raised: it stops the run before any file of the pair is written.
    """
    try:
        disparity, left = predict_pair(model, pair, scale)
    except DmnError as error:
        return str(error)
    if vis_video is not None:
        vis_video.write(colorize(disparity, folders.vis_max))
    try:
        write_outputs(folders.for_pair(pair.name, suffix), disparity, left)
    except DmnError as error:
        return str(error)
    return None


def run_pairs(model: DisparityModel, pairs: Iterable[StereoPair], folders: Outputs, suffix: str, scale: float,
              vis_video: VideoSink | None = None,
              progress: Callable[[Iterable[StereoPair]], Iterator[StereoPair]] = iter,
              skip_existing: bool = False) -> RunSummary:
    """Every pair into ``folders`` (files <name><suffix>), the colour map into ``vis_video`` when given;
    with ``skip_existing`` a pair whose files are all there is counted as skipped and not run.

    A bad pair is recorded in the summary and skipped; so is a source that fails part-way (a video that
    ends early): the pairs before it count. The video is committed (or, without frames, discarded) at the end.
    """
    summary = RunSummary()
    start = time.perf_counter()
    iterator = progress(pairs)
    try:
        while True:
            try:
                pair = next(iterator)
            except StopIteration:
                break
            except DmnError as error:
                summary.failures.append(str(error))
                break
            if skip_existing and already_written(folders, suffix, pair.name):
                summary.skipped += 1
                continue
            failure = run_one(model, pair, folders, suffix, scale, vis_video)
            if failure is None:
                summary.done += 1
                if pair.captured_at is not None:
                    summary.latencies.append(time.perf_counter() - pair.captured_at)
            else:
                summary.failures.append(failure)
        if vis_video is not None:
            vis_video.commit()
    finally:
        if vis_video is not None:
            vis_video.discard()
    summary.seconds = time.perf_counter() - start
    return summary
