import numpy as np
import pytest


@pytest.mark.parametrize("channels", [1, 3])
def test_the_files_benchmark_writes_distinct_pairs_of_the_size_and_channels(tmp_path, channels):
    from dmn_bench.files_timing import write_pairs

    pairs = write_pairs(tmp_path, width=40, height=24, channels=channels, count=3)
    assert [pair.name for pair in pairs] == ["pair_000", "pair_001", "pair_002"]
    images = [pair.load() for pair in pairs]
    assert {(left.shape, right.shape) for left, right in images} == {
        ((24, 40), (24, 40)) if channels == 1 else ((24, 40, 3), (24, 40, 3))}
    assert not np.array_equal(images[0][0], images[1][0])
