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

    @property
    def pairs_per_second(self) -> float:
        return self.done / self.seconds if self.seconds else 0.0

    @property
    def exit_code(self) -> int:
        return 1 if self.failures else 0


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


def run_pairs(model: DisparityModel, pairs: Iterable[StereoPair], folders: Outputs, suffix: str, scale: float,
              vis_video: VideoSink | None = None,
              progress: Callable[[Iterable[StereoPair]], Iterator[StereoPair]] = iter) -> RunSummary:
    """Every pair into ``folders`` (files <name><suffix>), the colour map into ``vis_video`` when given.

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
            try:
                disparity, left = predict_pair(model, pair, scale)
            except DmnError as error:
                summary.failures.append(str(error))
                continue
            if vis_video is not None:  # first: a video that cannot be written stops the run before any file
                vis_video.write(colorize(disparity, folders.vis_max))
            try:
                write_outputs(folders.for_pair(pair.name, suffix), disparity, left)
            except DmnError as error:
                summary.failures.append(str(error))
                continue
            summary.done += 1
        if vis_video is not None:
            vis_video.commit()
    finally:
        if vis_video is not None:
            vis_video.discard()
    summary.seconds = time.perf_counter() - start
    return summary
