import numpy as np
import pytest

from dmn_export.training.data import DataMix, SyntheticSource, unlabelled_source
from dmn_runtime.inputs.pairs import StereoPair
from dmn_runtime.preprocess import prepare_pair


@pytest.mark.parametrize("dtype, channels", [(np.uint8, 3), (np.uint16, 3), (np.uint16, 1)])
def test_a_pixel_gives_the_network_the_same_input_in_training_as_in_inference(dtype, channels):
    rng = np.random.default_rng(0)
    top = np.iinfo(dtype).max
    left, right = (rng.integers(0, top, (32, 64, 3), dtype=dtype, endpoint=True) for _ in range(2))
    # 16-bit values that a high byte / 255 would map apart from value / 65535: near black and near white.
    left[0, :2] = [[1, 2, 3], [top - 1, top, top // 2]]
    pair = StereoPair("p", "p", lambda: (left, right))
    batch = DataMix([unlabelled_source([pair], "test", 32, 64, channels)], [1.0], 1, 0).batch(0)
    inference = prepare_pair(left, right, channels)  # what dmn_runtime feeds the network for this pair
    assert np.array_equal(batch.left[0], inference[0]) and np.array_equal(batch.right[0], inference[1])
    assert batch.left.dtype == np.float32 and batch.left.shape == (1, channels, 32, 64)


def test_a_synthetic_batch_is_its_scenes_times_float32_1_over_255_as_ever():
    source = SyntheticSource(32, 48, 8.0, 3)
    batch = DataMix([source], [1.0], 2, 5).batch(3)
    rng = np.random.default_rng([5, 3])
    rng.choice(1, p=[1.0])  # the draw of the source, as DataMix.batch makes it
    crops = [source.draw(rng) for _ in range(2)]
    scaled = [crop.left.transpose(2, 0, 1).astype(np.float32) * np.float32(1 / 255) for crop in crops]
    assert np.array_equal(batch.left, np.stack(scaled))
    assert batch.disparity.shape == (2, 1, 32, 48) and batch.kind == "supervised"


def test_a_source_knows_the_files_its_pairs_read(tmp_path):
    pair = StereoPair("p", "p", lambda: None, (tmp_path / "l.png", tmp_path / "r.png"))
    frame = StereoPair("f", "f", lambda: None)
    assert unlabelled_source([pair, frame], "test", 32, 32, 3).files == (tmp_path / "l.png", tmp_path / "r.png")
