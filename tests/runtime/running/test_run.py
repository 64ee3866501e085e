"""run_plan: what a planned dmn-infer run writes and says, for many pairs (folders, patterns, a list, videos,
live streams): a bad pair is reported and skipped, and has none of its files."""
import contextlib
import os
import re
import shutil
import signal
import threading
from pathlib import Path

import numpy as np
import pytest

from dmn_runtime import load_model
from dmn_runtime.backends.budget import check_accuracy
from dmn_runtime.confidence import predict_with_confidence
from dmn_runtime.errors import InputError, OutputError
from dmn_runtime.io.formats import colorize, read_pfm
from dmn_runtime.io.images import video_frames, write_image
from dmn_runtime.registry import DEFAULT_MODEL, card
from dmn_runtime.running import run as running
from dmn_runtime.running.plan import InferOptions, plan_infer
from dmn_runtime.running.run import run_plan
from dmn_runtime.running.signals import signals_stop

from ...helpers import DEFAULT_LINE, EXACT, SAMPLES, write_video

LEFT, RIGHT = str(SAMPLES / "left.png"), str(SAMPLES / "right.png")
DEFAULT_RANGE = card(DEFAULT_MODEL).max_disparity  # px


VARIANT_LINE = re.compile(r"(fp32|bf16|int8) on (ONNX Runtime|OpenVINO): .+")


def run(**given):
    """-> (exit code, the lines the run said after its first, the variant's line, which it checks is there); exact
    ONNX Runtime fp32 unless ``given`` says otherwise, whose files are the same bits on any number of streams."""
    lines = []
    code = run_plan(plan_infer(InferOptions(**{**EXACT, **given})), say=lines.append)
    assert VARIANT_LINE.fullmatch(lines[0]), lines
    return code, lines[1:]


@pytest.fixture(scope="module")
def expected(sample_pair):
    return load_model(DEFAULT_MODEL, **EXACT).predict(*sample_pair)


def folders(tmp_path, names, broken=()):
    for side, source in (("left", LEFT), ("right", RIGHT)):
        (tmp_path / side).mkdir()
        for name in names:
            if side == "left" and name in broken:
                (tmp_path / side / name).write_bytes(b"broken")
            else:
                shutil.copy(source, tmp_path / side / name)
    return str(tmp_path / "left"), str(tmp_path / "right")


def names(folder):
    return sorted(path.name for path in folder.iterdir())


def test_folders_are_paired_by_name_and_a_bad_pair_is_reported_and_skipped(tmp_path, expected):
    left, right = folders(tmp_path, ["a.png", "b.png", "c.png"], broken=["c.png"])
    shutil.copy(LEFT, tmp_path / "left" / "only_left.png")
    code, lines = run(left=left, right=right, output=tmp_path / "out", file_format="pfm", vis=tmp_path / "vis")
    assert code == 1
    assert names(tmp_path / "out") == ["a.pfm", "b.pfm"] and names(tmp_path / "vis") == ["a.png", "b.png"]
    np.testing.assert_array_equal(read_pfm(tmp_path / "out" / "b.pfm"), expected)
    assert lines[1:3] == ["failed: only_left.png: no partner on the other side",
                          f"failed: {tmp_path / 'left' / 'c.png'}: not a readable image (unknown format or truncated)"]
    assert re.fullmatch(r"2 pairs done, 2 failed, \d+\.\d\d pairs/s on cpu", lines[3]), lines


@pytest.mark.parametrize("streams", [1, 2])
def test_a_pair_whose_file_cannot_be_put_in_place_has_none_of_its_files(tmp_path, streams):
    left, right = folders(tmp_path, ["a.png", "b.png"])
    (tmp_path / "vis" / "b.png").mkdir(parents=True)  # b's colour map cannot be renamed into place
    code, lines = run(left=left, right=right, output=tmp_path / "out", vis=tmp_path / "vis", streams=streams)
    assert code == 1
    assert lines[1] == f"failed: {tmp_path / 'vis' / 'b.png'}: cannot write (Is a directory)"
    assert names(tmp_path / "out") == ["a.png"] and names(tmp_path / "vis") == ["a.png", "b.png"]
    assert list((tmp_path / "vis" / "b.png").iterdir()) == []


def test_glob_patterns_select_pairs(tmp_path):
    left, right = folders(tmp_path, ["0.png"])
    shutil.copy(LEFT, tmp_path / "left" / "0.jpg")
    code, lines = run(left=f"{left}/*.png", right=f"{right}/*.png", output=tmp_path / "out")
    assert code == 0, lines
    assert names(tmp_path / "out") == ["0.png"]


@pytest.mark.parametrize("many, busy_wait", [(False, True), (True, False)])
def test_many_pairs_load_the_model_with_sleeping_idle_threads(tmp_path, monkeypatch, many, busy_wait):
    asked = []
    load = running.DisparityModel

    def recording_load(*args, **kwargs):
        asked.append(kwargs["busy_wait"])
        return load(*args, **kwargs)

    monkeypatch.setattr(running, "DisparityModel", recording_load)
    if many:
        left, right = folders(tmp_path, ["a.png"])
        code, _ = run(left=left, right=right, output=tmp_path / "out")
    else:
        code, _ = run(left=LEFT, right=RIGHT, output=tmp_path / "d.png")
    assert (code, asked) == (0, [busy_wait])


def test_a_list_file_runs_its_pairs_and_reports_its_bad_lines(tmp_path, expected):
    for name in ("a", "b"):
        shutil.copy(LEFT, tmp_path / f"{name}_l.png"), shutil.copy(RIGHT, tmp_path / f"{name}_r.png")
    (tmp_path / "pairs.txt").write_text("# left right\na_l.png a_r.png\nb_l.png b_r.png truth.pfm\n"
                                        "c_l.png c_r.png\nonly_one.png\n")
    code, lines = run(list_file=tmp_path / "pairs.txt", output=tmp_path / "out", file_format="pfm")
    assert code == 1
    assert names(tmp_path / "out") == ["a_l.pfm", "b_l.pfm"]
    np.testing.assert_array_equal(read_pfm(tmp_path / "out" / "b_l.pfm"), expected)
    assert lines[-3:-1] == [
        f"failed: {tmp_path / 'pairs.txt'}:4: missing {tmp_path / 'c_l.png'}, {tmp_path / 'c_r.png'}",
        f"failed: {tmp_path / 'pairs.txt'}:5: expected 'left right [truth(.pfm|.png|.npy)]', got 'only_one.png'"]
    assert lines[-1].startswith("2 pairs done, 2 failed, ")


def test_two_videos_give_each_frames_disparity_and_a_visualisation_video(tmp_path, small_pair):
    left, right = small_pair
    write_video(tmp_path / "l.avi", [left, left[::-1].copy()])
    write_video(tmp_path / "r.avi", [right, right[::-1].copy()])
    code, lines = run(left=str(tmp_path / "l.avi"), right=str(tmp_path / "r.avi"), output=tmp_path / "out",
                      file_format="pfm", vis=tmp_path / "vis.avi", vis_max=300.0)
    assert code == 0, lines
    assert lines[-1].startswith("2 pairs done, 0 failed")
    assert names(tmp_path / "out") == ["frame_000000.pfm", "frame_000001.pfm"]
    model = load_model(DEFAULT_MODEL, **EXACT)
    frames = zip(video_frames(tmp_path / "l.avi"), video_frames(tmp_path / "r.avi"))
    expected = [model.predict(l_frame, r_frame) for l_frame, r_frame in frames]
    for index, disparity in enumerate(expected):
        np.testing.assert_array_equal(read_pfm(tmp_path / "out" / f"frame_{index:06d}.pfm"), disparity)
    vis = list(video_frames(tmp_path / "vis.avi"))
    assert len(vis) == 2
    # MJPG is lossy: each frame is close to its own colour map, much further from the other frame's.
    distance = [[np.abs(frame.astype(int) - colorize(disparity, 300)).mean() for disparity in expected]
                for frame in vis]
    assert max(distance[0][0], distance[1][1]) < 12, distance
    assert min(distance[0][1], distance[1][0]) > 2 * max(distance[0][0], distance[1][1]), distance
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_side_by_side_video_is_split_in_halves_left_first(tmp_path, small_pair):
    write_video(tmp_path / "sbs.avi", [np.concatenate(small_pair, axis=1)])
    code, lines = run(left=str(tmp_path / "sbs.avi"), sbs=True, output=tmp_path / "out", file_format="npy")
    assert code == 0, lines
    frame = next(video_frames(tmp_path / "sbs.avi"))
    model = load_model(DEFAULT_MODEL, **EXACT)
    got = np.load(tmp_path / "out" / "frame_000000.npy")
    np.testing.assert_array_equal(got, model.predict(frame[:, :160], frame[:, 160:]))
    assert np.abs(got - model.predict(frame[:, 160:], frame[:, :160])).mean() > 1  # swapped halves differ


@pytest.mark.parametrize("given, message", [
    pytest.param(dict(left="{tmp}/l.avi", right="{tmp}/short.avi", output="{tmp}/out"),
                 "{tmp}/l.avi has 3 frames but {tmp}/short.avi has 2", id="unequal_videos"),
    pytest.param(dict(left="{tmp}/nope.avi", right="{tmp}/l.avi", output="{tmp}/out"), "{tmp}/nope.avi: no such file",
                 id="missing_video"),
    pytest.param(dict(captures=("{tmp}/l.avi",), output="{tmp}/out"), "one live stream is side-by-side: give it with "
                 "--sbs; two streams are left and right, without --sbs", id="one_stream_without_sbs"),
])
def test_a_source_that_cannot_run_is_refused_before_any_file(tmp_path, small_pair, given, message):
    write_video(tmp_path / "l.avi", [small_pair[0]] * 3)
    write_video(tmp_path / "short.avi", [small_pair[1]] * 2)
    fill = {key: tuple(item.format(tmp=tmp_path) for item in value) if isinstance(value, tuple)
            else value.format(tmp=tmp_path) for key, value in given.items()}
    with pytest.raises(InputError) as raised:
        run(**fill)
    assert str(raised.value) == message.format(tmp=tmp_path)
    assert names(tmp_path) == ["l.avi", "short.avi"]


NO_DEPTH = "calib.txt:3: doffs -1e+06 leaves no valid depth: disparity + doffs <= 0 for every disparity from 0 to {} px"


@pytest.mark.parametrize("many, given, message", [
    pytest.param(False, {}, NO_DEPTH.format(f"{DEFAULT_RANGE:g}"), id="one_pair"),
    pytest.param(True, dict(scale=0.5), NO_DEPTH.format(f"{2 * DEFAULT_RANGE:g}"), id="many_pairs_at_half_scale"),
    pytest.param(True, dict(engine="ray"), NO_DEPTH.format(f"{DEFAULT_RANGE:g}"), id="ray", marks=pytest.mark.ray),
])
def test_a_calibration_that_leaves_no_valid_depth_is_refused_before_the_first_pair(tmp_path, monkeypatch, many,
                                                                                 given, message):
    monkeypatch.chdir(tmp_path)
    Path("calib.txt").write_text("cam0=[100 0 32; 0 100 24; 0 0 1]\nbaseline=100\ndoffs=-1000000\n")
    left, right = folders(tmp_path, ["a.png"]) if many else (LEFT, RIGHT)
    with pytest.raises(InputError) as raised:
        run(left=left, right=right, output="out" if many else "out.pfm", depth="depth" if many else "depth.pfm",
            calib="calib.txt", **given)
    assert str(raised.value) == message
    assert names(tmp_path) == (["calib.txt", "left", "right"] if many else ["calib.txt"])


def test_a_run_where_every_pair_fails_leaves_no_folders_and_no_video(tmp_path):
    left, right = folders(tmp_path, ["a.png", "b.png"], broken=("a.png", "b.png"))
    code, lines = run(left=left, right=right, output=tmp_path / "out" / "disparity", vis=tmp_path / "vis")
    assert code == 1 and lines[-1] == "0 pairs done, 2 failed"
    assert names(tmp_path) == ["left", "right"]
    write_video(tmp_path / "l.avi", [np.zeros((6, 64, 3), np.uint8)])  # below the minimum: the frame fails
    write_video(tmp_path / "r.avi", [np.zeros((6, 64, 3), np.uint8)])
    code, lines = run(left=str(tmp_path / "l.avi"), right=str(tmp_path / "r.avi"), vis=tmp_path / "vis.mp4")
    assert code == 1
    assert lines[1] == f"failed: {tmp_path / 'l.avi'} frame 0: 64x6 is below the model's minimum of 8x8"
    assert names(tmp_path) == ["l.avi", "left", "r.avi", "right"]


class ClosedWriter:
    def __init__(self, *args):
        pass

    def isOpened(self):
        return False

    def release(self):
        pass


class SilentWriter(ClosedWriter):
    """A full disk: VideoWriter opens and takes every frame without a word, and the file holds nothing."""

    def isOpened(self):
        return True

    def write(self, frame):
        pass


@pytest.mark.parametrize("writer, outputs, message", [
    pytest.param(ClosedWriter, {"output": "out"}, "{vis}: OpenCV cannot write .mp4 video (mp4v)", id="does_not_open"),
    pytest.param(SilentWriter, {}, "{vis}: the video did not write whole (0 bytes, no readable .mp4 header)",
                 id="does_not_read_back"),
])
def test_a_video_that_does_not_write_is_an_error_and_leaves_nothing(tmp_path, small_pair, monkeypatch, writer,
                                                                     outputs, message):
    from dmn_runtime.io import images as imageio

    write_video(tmp_path / "l.avi", [small_pair[0]] * 2)
    write_video(tmp_path / "r.avi", [small_pair[1]] * 2)
    monkeypatch.setattr(imageio.cv2, "VideoWriter", writer)
    with pytest.raises(OutputError) as raised:
        run(left=str(tmp_path / "l.avi"), right=str(tmp_path / "r.avi"), vis=tmp_path / "vis.mp4",
            **{option: tmp_path / name for option, name in outputs.items()})
    assert str(raised.value) == message.format(vis=tmp_path / "vis.mp4")
    assert names(tmp_path) == ["l.avi", "r.avi"]


def test_live_capture_writes_each_frame_like_a_video_and_reports_latency(tmp_path, small_pair):
    frames = [np.roll(np.concatenate(small_pair, axis=1), shift, axis=0) for shift in (0, 4, 8)]
    sbs = write_video(tmp_path / "sbs.avi", frames)
    code, lines = run(captures=(str(sbs),), sbs=True, frames=2, output=tmp_path / "out", file_format="npy",
                      vis=tmp_path / "vis.avi")
    assert code == 0, lines
    assert names(tmp_path / "out") == ["frame_000000.npy", "frame_000001.npy"]
    model = load_model(DEFAULT_MODEL, **EXACT)
    for index, frame in zip(range(2), video_frames(sbs)):
        np.testing.assert_array_equal(np.load(tmp_path / "out" / f"frame_{index:06d}.npy"),
                                      model.predict(frame[:, :160], frame[:, 160:]))
    assert len(list(video_frames(tmp_path / "vis.avi"))) == 2
    end, summary = lines[-2:]
    captured, unread = re.fullmatch(rf"{re.escape(str(sbs))}: (\d+) frames captured(?:, (\d+) read ahead and "
                                    r"not run)?, stopped after 2 pairs", end).groups()
    assert int(captured) == 2 + int(unread or 0)
    assert summary.startswith("2 pairs done, 0 failed, ") and " on cpu; latency p50 " in summary
    assert summary.endswith(" ms (capture to output), 0 frames dropped")


def test_two_live_streams_that_end_apart_keep_the_pairs_before_and_fail(tmp_path, small_pair):
    write_video(tmp_path / "l.avi", [small_pair[0]] * 3)
    write_video(tmp_path / "r.avi", [small_pair[1]] * 2)
    code, lines = run(captures=(str(tmp_path / "l.avi"), str(tmp_path / "r.avi")), output=tmp_path / "out")
    assert code == 1
    assert names(tmp_path / "out") == ["frame_000000.png", "frame_000001.png"]
    assert f"failed: {tmp_path / 'r.avi'} ended after 2 frames, {tmp_path / 'l.avi'} goes on" in lines
    assert lines[-1].startswith("2 pairs done, 1 failed")


def test_a_live_run_holds_the_signal_stop_around_its_pairs(tmp_path, small_pair):
    sbs = write_video(tmp_path / "sbs.avi", [np.concatenate(small_pair, axis=1)] * 3)
    held = []

    class Stop:
        def __init__(self, stop):
            self.stop = stop

        def __enter__(self):
            held.append("enter")
            self.stop("SIGINT")  # as a Ctrl-C before the first pair would

        def __exit__(self, *exc_info):
            held.append("exit")

    lines = []
    code = run_plan(plan_infer(InferOptions(captures=(str(sbs),), sbs=True, output=tmp_path / "out", **EXACT)),
                    say=lines.append, stop_on_signals=Stop)
    assert (code, held) == (0, ["enter", "exit"]) and VARIANT_LINE.fullmatch(lines[0])
    assert lines[-2:] == [f"{sbs}: 0 frames captured, stopped by SIGINT",
                          "0 pairs done, 0 failed"]


class StopOnEnter:
    """A signal stop that hears ``name`` as the run enters it, as a signal before the first pair would."""

    def __init__(self, name):
        self.name = name

    def __call__(self, stop):
        stop(self.name)
        return contextlib.nullcontext()


@pytest.mark.parametrize("name, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_folder_run_stopped_by_a_signal_says_so_in_its_summary_and_exits_as_the_signal(tmp_path, name, code):
    left, right = folders(tmp_path, ["a.png", "b.png", "c.png"])
    lines = []
    got = run_plan(plan_infer(InferOptions(left=left, right=right, output=tmp_path / "out", **EXACT)),
                   say=lines.append, stop_on_signals=StopOnEnter(name))
    assert (got, lines[-1]) == (code, f"interrupted by {name}: 0 pairs done, 0 failed, 3 left")
    assert not (tmp_path / "out").exists()  # the folders it made for nothing are gone


def test_a_real_sigint_ends_a_folder_run_after_the_pairs_it_took_with_a_summary(tmp_path, small_pair):
    for side, image in zip(("left", "right"), small_pair):
        (tmp_path / side).mkdir()
        for index in range(16):
            write_image(tmp_path / side / f"{index:02d}.png", image)
    heard = threading.Event()

    def stop_on_signals(stop):
        return signals_stop(lambda signal_name: (stop(signal_name), heard.set()))

    def interrupt_after_the_first(items, label, length):
        for index, item in enumerate(items):
            if index == 1:
                os.kill(os.getpid(), signal.SIGINT)  # heard by the main thread's handler
                assert heard.wait(10)
            yield item

    lines = []
    got = run_plan(plan_infer(InferOptions(left=str(tmp_path / "left"), right=str(tmp_path / "right"),
                                           output=tmp_path / "out", **EXACT)),
                   say=lines.append, progress=interrupt_after_the_first, stop_on_signals=stop_on_signals)
    done, left = map(int, re.fullmatch(r"interrupted by SIGINT: (\d+) pairs done, 0 failed, (\d+) left, "
                                       r"[0-9.]+ pairs/s on cpu", lines[-1]).groups())
    assert (got, done + left) == (130, 16) and 1 <= done < 16 and len(names(tmp_path / "out")) == done
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the run's handler is gone


def every_file(folder):
    return {str(path.relative_to(folder)): path.read_bytes() for path in sorted(folder.rglob("*")) if path.is_file()}


def confident_outputs(folder, many):
    """-o, --confidence and --depth into ``folder``: folders for many pairs, files for one."""
    if many:
        return dict(output=folder / "d", confidence=folder / "c", depth=folder / "z", file_format="npy")
    return dict(output=folder / "d" / "a.npy", confidence=folder / "c" / "a.npy", depth=folder / "z" / "a.npy")


def test_the_pipeline_and_the_single_pair_write_the_same_confident_files(tmp_path, sample_pair):
    left, right = folders(tmp_path, ["a.png"])
    for kind in "dcz":
        (tmp_path / "one" / kind).mkdir(parents=True)
    masked = dict(min_confidence=0.5, focal=700.0, baseline=0.5)
    code, one = run(left=LEFT, right=RIGHT, **confident_outputs(tmp_path / "one", many=False), **masked)
    assert code == 0
    code, many = run(left=left, right=right, **confident_outputs(tmp_path / "many", many=True), **masked)
    assert code == 0
    confident = "confidence on (left-right check, a batch of 2 per pair, pixels below 0.5 invalid)"
    assert one[0] == f"{DEFAULT_LINE}, {confident}"
    assert re.fullmatch(rf"{re.escape(DEFAULT_LINE)}(, \d+ streams)?, {re.escape(confident)}", many[0])
    assert every_file(tmp_path / "one") == every_file(tmp_path / "many")
    disparity, confidence = predict_with_confidence(load_model(DEFAULT_MODEL, **EXACT), *sample_pair)
    np.testing.assert_array_equal(np.load(tmp_path / "many" / "c" / "a.npy"), confidence)
    np.testing.assert_array_equal(np.load(tmp_path / "many" / "d" / "a.npy"),
                                  np.where(confidence < 0.5, np.float32(np.inf), disparity))


@pytest.mark.parametrize("many", [False, True])
def test_the_disparity_with_confidence_is_the_disparity_without(tmp_path, expected, many):
    left, right = folders(tmp_path, ["a.png"]) if many else (LEFT, RIGHT)
    target = tmp_path / "d" if many else tmp_path / "d.npy"
    code, lines = run(left=left, right=right, output=target, confidence=tmp_path / ("c" if many else "c.png"),
                      file_format="npy")
    assert code == 0
    np.testing.assert_array_equal(np.load(tmp_path / "d" / "a.npy" if many else target), expected)
    assert "confidence on (left-right check, a batch of 2 per pair)" in lines[0]


def test_live_input_writes_each_frames_confidence(tmp_path, small_pair):
    sbs = write_video(tmp_path / "sbs.avi", [np.concatenate(small_pair, axis=1)] * 2)
    code, lines = run(captures=(str(sbs),), sbs=True, confidence=tmp_path / "c", file_format="npy")
    assert code == 0
    assert names(tmp_path / "c") == ["frame_000000.npy", "frame_000001.npy"]
    frame = next(video_frames(sbs))
    half = frame.shape[1] // 2
    _, confidence = predict_with_confidence(load_model(DEFAULT_MODEL, **EXACT), frame[:, :half], frame[:, half:])
    np.testing.assert_array_equal(np.load(tmp_path / "c" / "frame_000000.npy"), confidence)
    assert lines[0].endswith(", confidence on (left-right check, a batch of 2 per pair)")


@pytest.mark.parametrize("backend", ["auto", "onnxruntime", pytest.param("openvino", marks=pytest.mark.openvino)])
def test_the_default_keeps_the_budget_and_each_exact_backend_is_exact_on_its_streams(tmp_path, expected, backend):
    left, right = folders(tmp_path, ["a.png", "b.png"])
    code, lines = run(left=left, right=right, output=tmp_path / "out", file_format="pfm", backend=backend,
                      precision="auto" if backend == "auto" else "fp32")
    assert code == 0, lines
    for name in ("a", "b"):
        disparity = read_pfm(tmp_path / "out" / f"{name}.pfm")
        if backend == "auto":  # the fastest variant on this CPU within the accuracy budget
            check_accuracy(disparity, expected, "the default variant")
        else:  # OpenVINO's compiled models for other streams and batches round otherwise: within 1e-3 px
            np.testing.assert_allclose(disparity, expected, rtol=0, atol=1e-3)
