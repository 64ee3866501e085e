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


@pytest.fixture(scope="session")
def small_pair(sample_pair) -> tuple[np.ndarray, np.ndarray]:
    """A 160x96 crop of the sample, so that videos stay quick."""
    return tuple(np.ascontiguousarray(image[100:196, 200:360]) for image in sample_pair)


def write_video(path: Path, frames: list[np.ndarray], fps: float = 5) -> Path:
    """uint8 H x W x 3 RGB frames -> an MJPG video at ``path``."""
    import cv2

    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, frames[0].shape[1::-1])
    for frame in frames:
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    writer.release()
    return path
