"""Where training batches come from: procedural scenes, a benchmark's ground truth, or unlabelled pairs.

Each source draws one crop at a time from a ``numpy.random.Generator``; the batch of step s is drawn from
``default_rng([seed, s])`` alone, so any step's batch can be made again (``--resume`` relies on it) and
batches can be made ahead of the training step in a thread.
"""
from __future__ import annotations

import queue
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np

from dmn_runtime.errors import DmnError, InputError
from dmn_runtime.preprocess import to_network
from dmn_runtime.inputs.pairs import StereoPair

from dmn_export.errors import TrainingError
from dmn_export.training.synthetic_stereo import render_sample


@dataclass
class Crop:
    """One training crop: images uint8 or uint16 H x W x C as read; disparity float32 H x W px (NaN = no truth)
    or None."""
    left: np.ndarray
    right: np.ndarray
    disparity: np.ndarray | None
    teacher: np.ndarray | None = None  # float32 H x W px from StereoSGBM (NaN = none), for --distill


@dataclass
class Batch:
    kind: str             # "supervised" or "self-supervised"
    source: str
    left: np.ndarray      # float32 N x C x H x W in [0, 1]
    right: np.ndarray
    disparity: np.ndarray | None  # float32 N x 1 x H x W px, NaN where unknown
    teacher: np.ndarray | None


class SyntheticSource:
    """``dmn-train --synthetic``: a new random scene for every crop."""
    kind = "supervised"
    files = ()  # made, not read

    def __init__(self, height: int, width: int, max_disparity: float, channels: int):
        self.height, self.width, self.max_disparity, self.channels = height, width, max_disparity, channels
        self.name = "synthetic"

    def describe(self) -> str:
        return f"procedural synthetic scenes (dmn_export.training.synthetic_stereo), disparity 0-{self.max_disparity:g} px"

    def draw(self, rng: np.random.Generator) -> Crop:
        sample = render_sample(rng, self.height, self.width, self.max_disparity, self.channels)
        return Crop(sample.left, sample.right, sample.disparity)


class PairSource:
    """Stereo pairs read from disk, with ground truth (supervised) or without (self-supervised).

    ``items`` are (label, load) with ``load() -> (left, right, disparity or None)``. A pair that cannot be
    read, or is smaller than the crop, is reported once and never drawn again.
    """

    def __init__(self, name: str, description: str, kind: str, items: Sequence, height: int, width: int,
                 channels: int, distill_range: float | None = None, problems: Sequence[str] = (),
                 files: Sequence[Path] = ()):
        if not items:
            raise TrainingError(f"{name}: no training pairs")
        self.name, self.description, self.kind = name, description, kind
        self.items, self.height, self.width, self.channels = list(items), height, width, channels
        self.distill_range = distill_range  # StereoSGBM's search range in px; None = no teacher
        self.problems = list(problems)  # what the reader left out, for the caller to report
        self.files = tuple(files)  # every file the items read (none for video frames)
        self.report: Callable[[str], None] = lambda message: None  # told of each pair dropped while training
        self.bad: dict[int, str] = {}
        self._teachers: dict[int, np.ndarray] = {}  # drawn by one thread only: DataMix.batches' producer

    def describe(self) -> str:
        return self.description

    def check_first(self) -> int:
        """Read the first pair now, so that a wrong crop or unreadable data fails before any training;
        -> its channel count (1 for gray images)."""
        label, load = self.items[0]
        try:
            left, right, _ = load()
            self._check_size(label, left, right)
        except DmnError as error:
            raise TrainingError(str(error)) from None
        return 1 if left.ndim == 2 else left.shape[2]

    def _check_size(self, label: str, left: np.ndarray, right: np.ndarray) -> None:
        if left.shape[:2] != right.shape[:2]:
            raise InputError(f"{label}: left is {left.shape[1]}x{left.shape[0]}, "
                             f"right {right.shape[1]}x{right.shape[0]}")
        if left.shape[0] < self.height or left.shape[1] < self.width:
            raise InputError(f"{label}: {left.shape[1]}x{left.shape[0]} is smaller than the crop "
                             f"{self.width}x{self.height} (use a smaller --crop)")

    def _teacher(self, index: int, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """StereoSGBM's disparity of pair ``index`` (its whole uint8/uint16 images), computed once per pair."""
        from dmn_runtime.sgbm import sgbm_disparity, sgbm_matcher, sgbm_range, sgbm_views

        if index not in self._teachers:
            # SGBM's own left-right check (disp12MaxDiff) leaves NaN where it is not sure.
            *views, channels = sgbm_views(left, right)
            matcher = sgbm_matcher(channels, sgbm_range(self.distill_range, left.shape[1]))
            self._teachers[index] = sgbm_disparity(matcher, *views)
        return self._teachers[index]

    def draw(self, rng: np.random.Generator) -> Crop:
        while True:
            good = [index for index in range(len(self.items)) if index not in self.bad]
            if not good:
                raise TrainingError(f"{self.name}: every pair failed to load ({next(iter(self.bad.values()))})")
            index = int(good[rng.integers(len(good))])
            label, load = self.items[index]
            try:
                left, right, disparity = load()
                self._check_size(label, left, right)
                break
            except DmnError as error:
                self.bad[index] = str(error)
                self.report(f"skipped for the rest of the run: {error}")
        top = int(rng.integers(0, left.shape[0] - self.height + 1))
        start = int(rng.integers(0, left.shape[1] - self.width + 1))
        box = (slice(top, top + self.height), slice(start, start + self.width))
        teacher = self._teacher(index, left, right)[box] if self.distill_range else None
        # The views as read: ``DataMix.batch`` gives them the model's channels (``to_network``).
        return Crop(left[box], right[box], None if disparity is None else disparity[box], teacher)


def sample_files(samples: Sequence) -> list[Path]:
    """Every file dmn-eval's samples name: views, truth, masks, calibration."""
    return [path for sample in samples for path in (sample.left, sample.right, sample.truth, sample.nonoccluded,
                                                    sample.calib) if path is not None]


def dataset_source(format_name: str, root: Path, height: int, width: int, channels: int, *, supervised: bool,
                   distill_range: float | None = None, render_pass: str = "clean") -> PairSource:
    """A benchmark in its on-disk layout (dmn-eval's readers); without supervision its truth is not read."""
    from dmn_eval.datasets import load_sample, read_dataset

    samples, problems = read_dataset(format_name, root, render_pass)
    if not samples:
        raise TrainingError(f"{root}: no usable {format_name} samples ({'; '.join(problems[:3])})")

    def loader(sample):
        def load():  # the views and the truth of one size, the truth with a valid pixel (load_sample)
            left, right, loaded = load_sample(sample, truth=supervised)
            truth = None if loaded is None else np.where(loaded.valid, loaded.disparity, np.nan).astype(np.float32)
            return left, right, truth
        return load

    kind = "supervised" if supervised else "self-supervised"
    return PairSource(format_name, f"{format_name} ({root}, {len(samples)} pairs, {kind})", kind,
                      [(sample.name, loader(sample)) for sample in samples], height, width, channels, distill_range,
                      problems, sample_files(samples))


def unlabelled_source(pairs: list[StereoPair], origin: str, height: int, width: int, channels: int, *,
                      distill_range: float | None = None) -> PairSource:
    """Pairs without ground truth (folders, globs, videos, a list file) for self-supervised training."""
    def loader(pair: StereoPair):
        return lambda: (*pair.load(), None)
    return PairSource("pairs", f"unlabelled pairs ({origin}, {len(pairs)} pairs, self-supervised)",
                      "self-supervised", [(pair.label, loader(pair)) for pair in pairs], height, width, channels,
                      distill_range, files=[path for pair in pairs for path in pair.files])


@dataclass
class DataMix:
    """Sources with weights: each step's whole batch comes from one source, drawn by weight."""
    sources: list
    weights: list[float]
    batch_size: int
    seed: int

    def __post_init__(self):
        total = float(sum(self.weights))
        if not self.sources:
            raise TrainingError("no training data: give --synthetic, --format/--root or --pairs")
        if total <= 0:
            raise TrainingError("no training source has a weight above 0: no batch could be drawn")
        self.probabilities = np.asarray(self.weights, np.float64) / total

    def describe(self) -> str:
        """The trained_on text: every source with its share of the batches."""
        return "; ".join(f"{source.describe()}: {share:.0%} of batches"
                         for source, share in zip(self.sources, self.probabilities))

    def batch(self, step: int) -> Batch:
        """The batch of ``step``: the same for the same seed and step, whatever ran before."""
        rng = np.random.default_rng([self.seed, step])
        source = self.sources[int(rng.choice(len(self.sources), p=self.probabilities))]
        crops = [source.draw(rng) for _ in range(self.batch_size)]
        # The runtime's own scaling to [0, 1] (value / the dtype's maximum): a pixel gives the network the same
        # input in training as in inference, 8- or 16-bit.
        left = np.stack([to_network(crop.left, source.channels) for crop in crops])
        right = np.stack([to_network(crop.right, source.channels) for crop in crops])
        disparity = None if crops[0].disparity is None else np.stack([c.disparity for c in crops])[:, None]
        teacher = None if crops[0].teacher is None else np.stack([c.teacher for c in crops])[:, None]
        return Batch(source.kind, source.name, left, right, disparity, teacher)

    def batches(self, first_step: int, last_step: int, ahead: int = 2) -> Iterator[Batch]:
        """Batches of steps first_step .. last_step - 1, made ``ahead`` steps early in a thread."""
        made: queue.Queue = queue.Queue(maxsize=ahead)
        stop = threading.Event()

        def produce():
            for step in range(first_step, last_step):
                try:
                    item = self.batch(step)
                except Exception as error:  # handed to the training thread, which raises it there
                    item = error
                while not stop.is_set():
                    try:
                        made.put(item, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set() or isinstance(item, Exception):
                    return

        worker = threading.Thread(target=produce, daemon=True)
        worker.start()
        try:
            for _ in range(first_step, last_step):
                item = made.get()
                if isinstance(item, Exception):
                    raise item
                yield item
        finally:
            stop.set()
            worker.join(timeout=5)

