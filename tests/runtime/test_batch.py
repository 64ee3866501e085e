"""The many-pairs loop as a library: no click, a summary back."""
import numpy as np
import pytest

from dmn_runtime import load_model
from dmn_runtime.batch import RunSummary, run_pairs
from dmn_runtime.errors import InputError
from dmn_runtime.formats import read_pfm
from dmn_runtime.pipeline import Outputs
from dmn_runtime.sources import StereoPair

IMAGE = np.random.default_rng(0).integers(0, 256, (24, 32), np.uint8)


def good(name):
    return StereoPair(name, f"{name}.png", lambda: (IMAGE, IMAGE))


def broken(name):
    def load():
        raise InputError(f"{name}.png: not a readable image")
    return StereoPair(name, f"{name}.png", load)


def source_that_fails_after_one():
    yield good("a")
    raise InputError("r.avi ended after 1 frames, l.avi goes on")


@pytest.fixture(scope="module")
def model():
    return load_model("kitti2015", provider="cpu")


def test_good_pairs_are_written_and_a_bad_one_is_recorded_and_skipped(tmp_path, model):
    (tmp_path / "out").mkdir()
    summary = run_pairs(model, [good("a"), broken("b"), good("c")], Outputs(tmp_path / "out"), ".pfm", 1.0)
    assert (summary.done, summary.failures, summary.exit_code) == (2, ["b.png: not a readable image"], 1)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["a.pfm", "c.pfm"]
    np.testing.assert_array_equal(read_pfm(tmp_path / "out" / "a.pfm"), model.predict(IMAGE, IMAGE))


def test_a_source_that_fails_part_way_keeps_the_pairs_before_it(tmp_path, model):
    (tmp_path / "out").mkdir()
    summary = run_pairs(model, source_that_fails_after_one(), Outputs(tmp_path / "out"), ".npy", 1.0)
    assert (summary.done, summary.failures) == (1, ["r.avi ended after 1 frames, l.avi goes on"])
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["a.npy"]


def test_a_model_error_names_the_pair(tmp_path, model):
    small = StereoPair("s", "s.png", lambda: (IMAGE[:4], IMAGE[:4]))
    summary = run_pairs(model, [small], Outputs(tmp_path), ".png", 1.0)
    assert summary.failures == ["s.png: 32x4 is below the model's minimum of 8x8"]


def test_the_summary_rate():
    assert RunSummary(done=6, seconds=2.0).pairs_per_second == 3.0
    assert (RunSummary().pairs_per_second, RunSummary().exit_code) == (0.0, 0)
