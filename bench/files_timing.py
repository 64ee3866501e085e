"""Timing dmn-infer's many-pairs pipeline on files: PNG pairs read, the network run, KITTI PNGs written."""
from __future__ import annotations

import warnings
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

# Pairs per timed call: the pipeline fills and drains once per call, a few % of 16 pairs at 1024x436.
PAIRS_PER_CALL = 16


def write_pairs(folder: Path, *, width: int, height: int, channels: int, count: int = PAIRS_PER_CALL) -> list:
    """``count`` PNG pairs of width x height in ``folder`` (the bundled sample resized, each with its own noise,
    so that no two files compress alike) -> their StereoPairs, named pair_000 ..."""
    from dmn_runtime.io.images import read_image, write_image
    from dmn_runtime.registry import sample_file
    from dmn_runtime.inputs.pairs import file_pair

    rng = np.random.default_rng(0)
    pairs = []
    for index in range(count):
        paths = []
        for side in ("left", "right"):
            image = cv2.resize(read_image(sample_file(f"{side}.png")), (width, height), interpolation=cv2.INTER_AREA)
            if channels == 1:
                image = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
            noisy = np.clip(image.astype(np.int16) + rng.integers(-3, 4, image.shape), 0, 255).astype(np.uint8)
            paths.append(folder / f"{side}_{index:03d}.png")
            write_image(paths[-1], noisy)
        pairs.append(file_pair(*paths, name=f"pair_{index:03d}"))
    return pairs


def files_call(model, *, width: int, height: int, folder: Path) -> Callable[[], object]:
    """-> a call that runs ``model`` through run_pairs over PAIRS_PER_CALL PNG pairs of width x height written into
    ``folder``, their disparity written there as KITTI PNGs (the files are made once, here)."""
    from dmn_runtime.running.pipeline import run_pairs
    from dmn_runtime.errors import DmnError
    from dmn_runtime.io.formats import SaturationWarning
    from dmn_runtime.running.outputs import Outputs

    pairs = write_pairs(folder, width=width, height=height, channels=model.metadata.in_channels)
    outputs = Outputs(disparity=folder / "out")
    outputs.disparity.mkdir()

    def call():
        with warnings.catch_warnings():
            # Saturated PNG values (above 255.996 px) are what the format holds: noise in a benchmark.
            warnings.simplefilter("ignore", SaturationWarning)
            summary = run_pairs(model, pairs, folders=outputs)
        if summary.failures:
            raise DmnError(f"the files pipeline failed: {summary.failures[0]}")
    return call
