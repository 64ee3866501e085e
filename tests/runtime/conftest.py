from pathlib import Path

import numpy as np
import pytest

from dmn_runtime.io.images import read_image
from dmn_runtime.registry import bundled_file

from ..helpers import SAMPLES, without_metadata


@pytest.fixture(scope="session")
def sample_pair() -> tuple[np.ndarray, np.ndarray]:
    return read_image(SAMPLES / "left.png"), read_image(SAMPLES / "right.png")


@pytest.fixture
def model_without_metadata(tmp_path) -> Path:
    """kitti2015's graph with its metadata removed."""
    (tmp_path / "bare.onnx").write_bytes(without_metadata(bundled_file("kitti2015").read_bytes()))
    return tmp_path / "bare.onnx"


@pytest.fixture(scope="session")
def small_pair(sample_pair) -> tuple[np.ndarray, np.ndarray]:
    """A 160x96 crop of the sample, so that videos stay quick."""
    return tuple(np.ascontiguousarray(image[100:196, 200:360]) for image in sample_pair)
