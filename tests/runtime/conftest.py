from pathlib import Path

import numpy as np
import onnx
import pytest

from dmn_runtime.io.images import read_image
from dmn_runtime.registry import bundled_file

SAMPLES = Path(__file__).resolve().parents[2] / "dmn_runtime" / "samples"


@pytest.fixture(scope="session")
def sample_pair() -> tuple[np.ndarray, np.ndarray]:
    return read_image(SAMPLES / "left.png"), read_image(SAMPLES / "right.png")


@pytest.fixture
def model_without_metadata(tmp_path) -> Path:
    proto = onnx.load(bundled_file("kitti2015"))
    del proto.metadata_props[:]
    onnx.save(proto, tmp_path / "bare.onnx")
    return tmp_path / "bare.onnx"
