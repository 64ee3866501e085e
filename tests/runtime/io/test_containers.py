import numpy as np
import pytest

from dmn_runtime.io.containers import recorded_length
from dmn_runtime.io.images import VideoSink


def write_sink(path, count=6):
    sink = VideoSink(path, fps=10)
    rng = np.random.default_rng(0)
    for _ in range(count):
        sink.write(rng.integers(0, 255, (80, 96, 3), np.uint8))
    assert sink.commit()
    return path


@pytest.mark.parametrize("suffix", [".avi", ".mkv", ".mp4", ".mov", ".m4v"])
def test_a_finished_video_records_its_length_and_every_cut_is_seen(tmp_path, suffix):
    data = write_sink(tmp_path / f"v{suffix}").read_bytes()
    assert recorded_length(tmp_path / f"v{suffix}") == len(data)
    for cut in [*range(0, len(data), 997), len(data) - 8, len(data) - 1]:  # an index or trailer lost included
        (tmp_path / f"cut{suffix}").write_bytes(data[:cut])
        assert recorded_length(tmp_path / f"cut{suffix}") != cut
