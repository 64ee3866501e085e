"""The many-pairs loop as a library: no click, a summary back."""
import os
import sys
import threading
import time

import numpy as np
import pytest

from dmn_runtime import load_model
from dmn_runtime.running import pipeline as batch
from dmn_runtime.running.pipeline import RunSummary, run_pairs
from dmn_runtime.errors import InputError, ModelError, OutputError
from dmn_runtime.io.formats import read_pfm
from dmn_runtime.running.outputs import Outputs
from dmn_runtime.inputs.pairs import StereoPair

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


def into(folder, **given):
    """The pairs' disparity as .npy files in ``folder``."""
    return Outputs(disparity=folder, suffix=".npy", **given)


@pytest.fixture(scope="module")
def model():
    return load_model("kitti2015", provider="cpu")


@pytest.fixture(scope="module", params=["onnxruntime", pytest.param("openvino", marks=pytest.mark.openvino)])
def streamed(request):
    """kitti2015 on two streams of each exact backend."""
    return load_model("kitti2015", provider="cpu", backend=request.param, precision="fp32", streams=2)


def test_good_pairs_are_written_and_a_bad_one_is_recorded_and_skipped(tmp_path, model):
    (tmp_path / "out").mkdir()
    summary = run_pairs(model, [good("a"), broken("b"), good("c")], folders=Outputs(disparity=tmp_path / "out", suffix=".pfm"))
    assert (summary.done, summary.failures, summary.exit_code) == (2, ["b.png: not a readable image"], 1)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["a.pfm", "c.pfm"]
    np.testing.assert_array_equal(read_pfm(tmp_path / "out" / "a.pfm"), model.predict(IMAGE, IMAGE))


def test_a_source_that_fails_part_way_keeps_the_pairs_before_it(tmp_path, model):
    (tmp_path / "out").mkdir()
    summary = run_pairs(model, source_that_fails_after_one(), folders=into(tmp_path / "out"))
    assert (summary.done, summary.failures) == (1, ["r.avi ended after 1 frames, l.avi goes on"])
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["a.npy"]


def test_a_model_error_names_the_pair(tmp_path, model):
    small = StereoPair("s", "s.png", lambda: (IMAGE[:4], IMAGE[:4]))
    summary = run_pairs(model, [small], folders=Outputs(disparity=tmp_path, suffix=".png"))
    assert summary.failures == ["s.png: 32x4 is below the model's minimum of 8x8"]


def test_the_summary_rate():
    assert RunSummary(done=6, seconds=2.0).pairs_per_second == 3.0
    assert (RunSummary().pairs_per_second, RunSummary().exit_code) == (0.0, 0)


def test_the_summary_prints_latency_and_drops_only_for_live_pairs():
    live = RunSummary(done=3, seconds=1.0, dropped=4, latencies=[0.010, 0.020, 0.030])
    assert live.line("cpu") == ("3 pairs done, 0 failed, 3.00 pairs/s on cpu; latency p50 20.0 ms, p90 28.0 ms, "
                                "max 30.0 ms (capture to output), 4 frames dropped")
    assert RunSummary(done=3, seconds=1.0).line("cpu") == "3 pairs done, 0 failed, 3.00 pairs/s on cpu"


@pytest.mark.parametrize("summary, line", [
    (RunSummary(skipped=3), "0 pairs done, 0 failed, 3 skipped (already written): nothing left to run"),
    (RunSummary(skipped=1, failures=["a.png: bad"]), "0 pairs done, 1 failed, 1 skipped (already written)"),
    (RunSummary(failures=["a.png: bad"], seconds=2.0), "0 pairs done, 1 failed"),
    (RunSummary(), "0 pairs done, 0 failed"),
    (RunSummary(done=1, skipped=2, seconds=0.5),
     "1 pairs done, 0 failed, 2 skipped (already written), 2.00 pairs/s on cpu"),
])
def test_the_summary_gives_a_rate_only_where_a_pair_was_done(summary, line):
    assert summary.line("cpu") == line


class Recorder:
    """Wraps the model's inference so that a test sees the order of loads and inferences."""

    def __init__(self, model):
        self.model, self.events = model, []

    def __getattr__(self, name):
        return getattr(self.model, name)

    def run_prepared(self, batch, stream=0):
        self.events.append("infer")
        return self.model.run_prepared(batch, stream)


def recorded(name, events, image=IMAGE):
    def load():
        events.append(f"load {name}")
        return image, image
    return StereoPair(name, f"{name}.png", load)


@pytest.mark.parametrize("streams", [1, 2])
@pytest.mark.parametrize("read_ahead", [True, False])
def test_pairs_finish_in_their_order_with_failures_in_place(tmp_path, model, streamed, read_ahead, streams):
    model = streamed if streams == 2 else model
    names = [f"p{index:02d}" for index in range(12)]
    pairs = [broken(name) if index % 4 == 1 else good(name) for index, name in enumerate(names)]
    finished = []

    def progress(items):
        for item in items:
            finished.append(item.pair.name)
            yield item

    summary = run_pairs(model, pairs, folders=into(tmp_path), progress=progress, read_ahead=read_ahead)
    assert finished == names
    assert summary.failures == [f"{name}.png: not a readable image" for name in names[1::4]]
    assert sorted(p.stem for p in tmp_path.iterdir()) == [name for index, name in enumerate(names) if index % 4 != 1]


def test_reading_runs_ahead_while_a_pair_is_written(tmp_path, model, monkeypatch):
    """The first pair's files are written only once the third pair is loaded: a loop that reads, runs and
    writes one pair at a time would never get there."""
    third_loaded = threading.Event()
    write = batch.write_outputs

    def write_when_the_third_is_loaded(outputs, disparity, left, *, confidence=None):
        if outputs.disparity.stem == "a":
            assert third_loaded.wait(timeout=20), "the third pair was not read while the first was written"
        write(outputs, disparity, left, confidence=confidence)

    def third():
        third_loaded.set()
        return IMAGE, IMAGE

    monkeypatch.setattr(batch, "write_outputs", write_when_the_third_is_loaded)
    pairs = [good("a"), good("b"), StereoPair("c", "c.png", third)]
    summary = run_pairs(model, pairs, folders=into(tmp_path))
    assert (summary.done, summary.failures) == (3, [])


@pytest.mark.parametrize("streams", [1, 2])
def test_without_read_ahead_a_pair_is_read_only_when_the_network_is_free(tmp_path, model, streamed, streams):
    events = []
    recorder = Recorder(streamed if streams == 2 else model)  # realtime: one stream, whatever the model has
    recorder.events = events
    summary = run_pairs(recorder, [recorded(name, events) for name in "abc"], folders=into(tmp_path),
                        read_ahead=False)
    assert summary.done == 3
    assert events == ["load a", "infer", "load b", "infer", "load c", "infer"]


class Racing(Recorder):
    """Stream 0 waits until another stream has finished a pair: the pairs run at once and end out of order."""

    def __init__(self, model):
        super().__init__(model)
        self.other_done = threading.Event()

    def run_prepared(self, batch, stream=0):
        if stream == 0 and not self.other_done.is_set():
            assert self.other_done.wait(timeout=20), "the second stream did not run while the first was busy"
        disparity = self.model.run_prepared(batch, stream)
        self.events.append(f"stream {stream}")
        if stream != 0:
            self.other_done.set()
        return disparity


def test_streams_run_pairs_at_once_and_the_pairs_still_finish_in_their_order(tmp_path, streamed):
    racing = Racing(streamed)
    finished = []

    def progress(items):
        for item in items:
            finished.append(item.pair.name)
            yield item

    images = {name: np.roll(IMAGE, 3 * index, axis=1) for index, name in enumerate("abcd")}
    pairs = [StereoPair(name, f"{name}.png", lambda image=image: (image, image)) for name, image in images.items()]
    summary = run_pairs(racing, pairs, folders=into(tmp_path), progress=progress)
    assert (summary.done, finished) == (4, list("abcd"))
    assert racing.events[0] == "stream 1" and "stream 0" in racing.events  # a ended after b, and still came first
    for name, image in images.items():  # each pair's own disparity, whichever stream ran it
        np.testing.assert_array_equal(np.load(tmp_path / f"{name}.npy"), streamed.predict(image, image))


class FailsOnNarrowPairs(Recorder):
    """The network fails on a pair 8 rows high, on whichever stream runs it."""

    def run_prepared(self, batch, stream=0):
        if batch.input_size[0] == 8:
            raise ModelError(f"the graph failed on stream {stream}")
        return self.model.run_prepared(batch, stream)


def test_a_pair_the_network_fails_on_fails_alone_and_in_its_place(tmp_path, streamed):
    pairs = [good("a"), StereoPair("n", "n.png", lambda: (IMAGE[:8], IMAGE[:8])), good("b"), good("c")]
    summary = run_pairs(FailsOnNarrowPairs(streamed), pairs, folders=into(tmp_path))
    assert summary.done == 3 and len(summary.failures) == 1
    # the pair named first, then the model's own line (fuzz M5: it was the model's line alone)
    assert summary.failures[0] in ("n.png: the graph failed on stream 0", "n.png: the graph failed on stream 1")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npy", "b.npy", "c.npy"]


def test_live_pairs_get_their_capture_to_output_latency(tmp_path, model):
    now = time.perf_counter()
    pairs = [StereoPair(name, name, lambda: (IMAGE, IMAGE), captured_at=now) for name in "ab"]
    summary = run_pairs(model, pairs, folders=into(tmp_path), read_ahead=False)
    assert len(summary.latencies) == 2
    assert 0 < summary.latencies[0] <= summary.latencies[1] < time.perf_counter() - now


@pytest.mark.parametrize("error", [RuntimeError("a bug"), KeyboardInterrupt()])
def test_an_unexpected_error_in_a_stage_stops_the_run_and_is_raised(tmp_path, model, error):
    def load():
        raise error

    video = FakeVideo()
    with pytest.raises(type(error)):
        run_pairs(model, [good("a"), StereoPair("b", "b.png", load), good("c")], folders=into(tmp_path),
                  vis_video=video)
    assert not [thread.name for thread in threading.enumerate() if thread.name.startswith("dmn-")]
    assert all(path.suffix == ".npy" for path in tmp_path.iterdir())  # no temporary file left
    assert video.calls[-1] == "discard" and "commit" not in video.calls


class FakeVideo:
    """A VideoSink that only records what the runner asks of it."""

    def __init__(self):
        self.calls = []

    def write(self, frame):
        self.calls.append("write")

    def commit(self):
        self.calls.append("commit")

    def discard(self):
        self.calls.append("discard")


def test_a_good_run_commits_its_video_after_every_frame(tmp_path, model):
    video = FakeVideo()
    summary = run_pairs(model, [good("a"), good("b")], folders=into(tmp_path, vis_max=10.0), vis_video=video)
    assert (summary.done, video.calls) == (2, ["write", "write", "commit", "discard"])


def test_a_writer_that_fails_halts_a_source_waiting_for_input(tmp_path, model, monkeypatch):
    halted = threading.Event()

    def stalled_source():
        yield good("a")
        assert halted.wait(timeout=20), "the source was not told the run had halted"

    def failing_write(outputs, disparity, left, *, confidence=None):
        raise RuntimeError("a bug in writing")

    monkeypatch.setattr(batch, "write_outputs", failing_write)
    with pytest.raises(RuntimeError, match="a bug in writing"):
        run_pairs(model, stalled_source(), folders=into(tmp_path), read_ahead=False, on_halt=halted.set)
    assert halted.is_set()


def test_a_run_that_ends_with_its_source_is_not_halted(tmp_path, model):
    calls = []
    summary = run_pairs(model, [good("a")], folders=into(tmp_path), on_halt=lambda: calls.append("halt"))
    assert (summary.done, calls) == (1, [])


def test_a_second_ctrl_c_during_the_clean_up_still_waits_for_the_stages():
    class Stage:
        joins = 0

        def is_alive(self):
            return self.joins < 2

        def join(self):
            self.joins += 1
            if self.joins == 1:
                raise KeyboardInterrupt

    stage = Stage()
    assert isinstance(batch._join([stage]), KeyboardInterrupt) and stage.joins == 2


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="a thread has a niceness of its own on Linux only")
def test_the_reading_and_writing_threads_yield_to_the_network(tmp_path, model, monkeypatch):
    niceness = {}
    write = batch.write_outputs

    def write_and_look(outputs, disparity, left, *, confidence=None):
        niceness["writer"] = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
        write(outputs, disparity, left, confidence=confidence)

    monkeypatch.setattr(batch, "write_outputs", write_and_look)
    run_pairs(model, [good("a")], folders=into(tmp_path))
    assert niceness == {"writer": min(19, os.getpriority(os.PRIO_PROCESS, 0) + batch.STAGE_NICENESS)}


@pytest.mark.parametrize("min_confidence", [None, 0.5])
def test_the_pipelines_batch_of_two_gives_the_single_pairs_files(tmp_path, model, min_confidence):
    for engine in ("pipeline", "one", "single"):
        for kind in ("d", "c"):
            (tmp_path / engine / kind).mkdir(parents=True)
    folders = {engine: Outputs(disparity=tmp_path / engine / "d", confidence=tmp_path / engine / "c", suffix=".npy",
                               min_confidence=min_confidence) for engine in ("pipeline", "one", "single")}
    summary = run_pairs(model, [good("a")], folders=folders["pipeline"])
    assert (summary.done, summary.failures) == (1, [])
    assert batch.run_one(model, good("a"), folders["one"]) is None
    disparity = batch.run_pair(model, good("a"), folders["single"].for_pair("a"))
    np.testing.assert_array_equal(disparity, model.predict(IMAGE, IMAGE))
    for kind in ("d/a.npy", "c/a.npy"):
        single = np.load(tmp_path / "single" / kind)
        np.testing.assert_array_equal(np.load(tmp_path / "pipeline" / kind), single)
        np.testing.assert_array_equal(np.load(tmp_path / "one" / kind), single)
    confidence = np.load(tmp_path / "single" / "c" / "a.npy")
    expected = disparity if min_confidence is None else np.where(confidence < 0.5, np.float32(np.inf), disparity)
    np.testing.assert_array_equal(np.load(tmp_path / "single" / "d" / "a.npy"), expected)


def test_a_folder_in_a_files_place_is_not_already_written(tmp_path):
    (tmp_path / "out" / "a.png").mkdir(parents=True)
    assert not batch.already_written(Outputs(disparity=tmp_path / "out"), "a")
    (tmp_path / "out" / "b.png").write_bytes(b"")  # a file, but no whole output: kept, and its pair fails
    with pytest.raises(OutputError) as raised:
        batch.already_written(Outputs(disparity=tmp_path / "out"), "b")
    assert str(raised.value) == (f"{tmp_path / 'out' / 'b.png'}: is there but is no whole -o file (0 bytes); "
                                 "--skip-existing keeps it: remove it to run the pair")
