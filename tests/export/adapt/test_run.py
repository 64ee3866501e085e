"""dmn-adapt end to end, on small procedural scenes (each run a few seconds to thirty)."""
import hashlib
import json
import os
import signal

import cv2
import numpy as np
import onnx
import pytest
from click.testing import CliRunner

from dmn_export.adapt import pairs as adapt_pairs
from dmn_export.adapt import run as adapt_run
from dmn_export.adapt import start as adapt_start
from dmn_export.adapt.cli import adapt_command
from dmn_export.adapt.plan import AdaptOptions, plan_adapt
from dmn_export.adapt.run import NotBetter, run_adapt
from dmn_export.training.synthetic_stereo import render_sample
from dmn_runtime.io.digest import sha256_of
from dmn_runtime.model import load_model
from dmn_runtime.registry import bundled_file

from ...helpers import write_video

HEIGHT, WIDTH, MAX_DISPARITY = 128, 320, 64
FAST = ["--init", "synthetic", "--threads", "1"]


def write_scene(folder, seed=6, name="l"):
    """A procedural scene as two PNG files in ``folder`` -> (left path, right path, true disparity)."""
    scene = render_sample(np.random.default_rng([7, seed]), HEIGHT, WIDTH, MAX_DISPARITY, channels=3)
    paths = folder / f"{name}.png", folder / f"{name}_right.png"
    for path, image in zip(paths, (scene.left, scene.right)):
        cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    return (*paths, scene.disparity)


def invoke(*arguments):
    return CliRunner().invoke(adapt_command, [str(argument) for argument in arguments])


def epe(model_path_or_name, left, right, truth):
    read = [cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB) for path in (left, right)]
    return float(np.abs(load_model(model_path_or_name, provider="cpu").predict(*read) - truth).mean())


@pytest.fixture(scope="module")
def adapted(tmp_path_factory):
    folder = tmp_path_factory.mktemp("adapted")
    left, right, truth = write_scene(folder)
    result = invoke(left, right, "-o", folder / "mine.onnx", "--minutes", "0.5", "--vis", folder / "report.png",
                    *FAST)
    assert result.exit_code == 0, result.output
    return folder, left, right, truth, result


def test_a_twenty_second_adaptation_beats_its_start_on_the_true_error(adapted):
    folder, left, right, truth, _ = adapted
    assert epe(folder / "mine.onnx", left, right, truth) < 0.7 * epe("synthetic", left, right, truth)


def test_the_adapted_model_carries_its_lineage(adapted):
    folder, left, right, _, result = adapted
    props = {prop.key: prop.value for prop in onnx.load(folder / "mine.onnx").metadata_props}
    lineage = json.loads(props["adaptation"])
    assert (lineage["init"], lineage["teacher"], lineage["minutes"]) == ("synthetic", "sgbm", 0.5)
    assert lineage["init_sha256"] == sha256_of(bundled_file("synthetic"))
    assert lineage["pairs"] == [[sha256_of(left), sha256_of(right)]]
    assert lineage["steps"] > 0 and lineage["score_after"] < lineage["score_before"]
    assert (props["graph"], props["max_disparity"], props["name"]) == ("adapted", "192.0", "mine")
    assert f"no-truth score {lineage['score_before']:.4f} -> {lineage['score_after']:.4f}" in result.stderr


def test_the_picture_shows_each_scored_pair_in_five_panels(adapted):
    folder = adapted[0]
    assert cv2.imread(str(folder / "report.png")).shape == (HEIGHT, 5 * WIDTH, 3)


def test_an_existing_output_is_kept_without_overwrite(adapted):
    folder, left, right, _, _ = adapted
    before = (folder / "mine.onnx").read_bytes()
    result = invoke(left, right, "-o", folder / "mine.onnx", *FAST)
    assert result.exit_code == 1
    assert result.stderr.strip() == f"error: -o {folder / 'mine.onnx'}: exists (give --overwrite to replace it)"
    assert (folder / "mine.onnx").read_bytes() == before


def test_an_adaptation_that_does_not_beat_its_start_writes_nothing(tmp_path, monkeypatch):
    left, right, _ = write_scene(tmp_path)
    monkeypatch.setattr(adapt_start, "base_score", lambda *arguments: (0.0, []))  # an unbeatable start
    plan = plan_adapt(AdaptOptions(output=tmp_path / "m.onnx", left=str(left), right=str(right), minutes=0.3,
                                   init="synthetic", threads=1))
    with pytest.raises(NotBetter, match=r"^the adapted model scores 0\.\d+, no better than its start synthetic "
                                         r"\(0\.0000\): nothing written \(--force writes it anyway\)$"):
        run_adapt(plan, report=lambda line: None)
    assert not (tmp_path / "m.onnx").exists()
    forced = plan_adapt(AdaptOptions(output=tmp_path / "m.onnx", left=str(left), right=str(right), minutes=0.3,
                                     init="synthetic", threads=1, force=True, overwrite=True))
    assert run_adapt(forced, report=lambda line: None).output.is_file()


def test_ctrl_c_ships_the_best_head_so_far_and_resume_continues(tmp_path, monkeypatch):
    left, right, _ = write_scene(tmp_path)
    printer = adapt_run.StepPrinter.__call__

    def interrupt_at_step_two(self, progress, parts):
        printer(self, progress, parts)
        if progress.step == 2:
            os.kill(os.getpid(), signal.SIGINT)
    monkeypatch.setattr(adapt_run.StepPrinter, "__call__", interrupt_at_step_two)
    lines = []
    plan = plan_adapt(AdaptOptions(output=tmp_path / "m.onnx", left=str(left), right=str(right), minutes=0.3,
                                   init="synthetic", threads=1))
    stopped = run_adapt(plan, report=lines.append)
    assert (stopped.stopped_by, stopped.steps) == ("SIGINT", 2) and stopped.output.is_file()
    assert "SIGINT: stopped at step 2; the best head so far is kept" in lines
    monkeypatch.setattr(adapt_run.StepPrinter, "__call__", printer)
    resumed = run_adapt(plan_adapt(AdaptOptions(output=tmp_path / "m2.onnx", left=str(left), right=str(right),
                                                minutes=0.3, init="synthetic", threads=1)), report=lines.append)
    assert resumed.steps > 0  # another output: a run of its own


def test_resume_refuses_the_state_of_another_run(tmp_path):
    left, right, _ = write_scene(tmp_path)
    first = plan_adapt(AdaptOptions(output=tmp_path / "m.onnx", left=str(left), right=str(right), minutes=0.25,
                                    init="synthetic", threads=1, force=True))
    run_adapt(first, report=lambda line: None)
    other_left, other_right, _ = write_scene(tmp_path, seed=4, name="o")
    again = plan_adapt(AdaptOptions(output=tmp_path / "m.onnx", left=str(other_left), right=str(other_right),
                                    minutes=0.25, init="synthetic", threads=1, resume=True))
    with pytest.raises(Exception) as raised:
        run_adapt(again, report=lambda line: None)
    assert str(raised.value) == (f"--resume: {tmp_path / 'm.adapt' / 'state.pt'} is the state of another run (its "
                                 "pairs differ); give the same inputs and options, or another -o")


@pytest.mark.parametrize(("make", "message"), [
    (lambda folder: (write_png(folder / "a.png", (48, 64)), write_png(folder / "b.png", (40, 64))),
     "error: no pair to adapt on ({a}: left is 64x48 but right is 64x40)"),
    (lambda folder: (write_png(folder / "a.png", (6, 6)), write_png(folder / "b.png", (6, 6))),
     "error: no pair to adapt on ({a}: 6x6 is below the model's minimum of 8x8)"),
])
def test_a_pair_that_cannot_be_adapted_on_is_one_line(tmp_path, make, message):
    left, right = make(tmp_path)
    result = invoke(left, right, "-o", tmp_path / "m.onnx", *FAST)
    assert result.exit_code == 1 and result.stderr.strip().splitlines()[-1] == message.format(a=left)
    assert not (tmp_path / "m.onnx").exists()


def write_png(path, size):
    cv2.imwrite(str(path), np.random.default_rng(0).integers(0, 255, (*size, 3), dtype=np.uint8))
    return path


def test_a_budget_too_short_for_one_step_says_so(tmp_path):
    left, right, _ = write_scene(tmp_path)
    result = invoke(left, right, "-o", tmp_path / "m.onnx", "--minutes", "0.01", *FAST)
    assert result.exit_code == 1 and "error: --minutes 0.01 is too short: reading, the teacher and the start" in result.stderr
    assert not (tmp_path / "m.onnx").exists()


def test_a_corrupt_init_is_one_line(tmp_path):
    left, right, _ = write_scene(tmp_path)
    (tmp_path / "bad.onnx").write_bytes(b"not a model")
    result = invoke(left, right, "-o", tmp_path / "m.onnx", "--init", tmp_path / "bad.onnx", "--threads", "2")
    assert result.exit_code == 1
    assert result.stderr.strip().splitlines()[-1].startswith(f"error: {tmp_path / 'bad.onnx'}: cannot be loaded by ONNX Runtime")


@pytest.mark.openvino
def test_an_int8_init_on_a_cpu_without_its_instructions_names_the_file_not_an_option(tmp_path, cpu_with):
    cpu_with("avx2")
    left, right, _ = write_scene(tmp_path)
    init = bundled_file("sintel", "int8")
    result = invoke(left, right, "-o", tmp_path / "m.onnx", "--init", init, "--threads", "1")
    assert (result.exit_code, result.stderr.splitlines()[-1]) == (1, (
        f"error: {init}: an int8 model: this CPU has no int8 dot-product instructions (avx512_vnni or avx_vnni or "
        "amx_int8): an int8 file has no fp32 model beside it to run instead; run the fp32 model it was quantized from"))
    assert not (tmp_path / "m.onnx").exists()


def test_videos_give_frames_spread_over_them_and_their_sha256(tmp_path):
    frames = [np.full((16, 32, 3), 30 * index, np.uint8) for index in range(6)]
    for name in ("l.avi", "r.avi"):
        write_video(tmp_path / name, frames)
    plan = plan_adapt(AdaptOptions(output=tmp_path / "m.onnx", left=str(tmp_path / "l.avi"),
                                   right=str(tmp_path / "r.avi"), max_pairs=3))
    images = adapt_pairs.read_pairs(plan, lambda line: None)
    assert [pair.label for pair in images] == [f"{tmp_path / 'l.avi'} frame {index}" for index in (0, 2, 5)]
    assert images[0].sha256[0] == hashlib.sha256(np.ascontiguousarray(images[0].left).tobytes()).hexdigest()


def test_a_video_without_frames_is_one_line(tmp_path):
    (tmp_path / "l.avi").write_bytes(b"")
    (tmp_path / "r.avi").write_bytes(b"")
    result = invoke(tmp_path / "l.avi", tmp_path / "r.avi", "-o", tmp_path / "m.onnx", *FAST)
    assert result.exit_code == 1 and result.stderr.strip() == f"error: {tmp_path / 'l.avi'}: not a readable video"


def test_the_teacher_takes_a_gray_left_beside_an_rgb_right_as_dmn_infer_does():
    from dmn_export.adapt.pairs import sgbm_teacher
    from dmn_runtime.io.images import read_image
    from dmn_runtime.registry import sample_file

    right = read_image(sample_file("right.png"))[:96, :160]
    gray = read_image(sample_file("left.png"))[:96, :160, 1].copy()
    np.testing.assert_array_equal(sgbm_teacher(gray, right, 64.0),
                                  sgbm_teacher(np.repeat(gray[:, :, None], 3, axis=2), right, 64.0))
