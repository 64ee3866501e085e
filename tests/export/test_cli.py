import os

import onnx
import pytest
from click.testing import CliRunner

from dmn_export.cli import convert_command, export_command

from .keras_h5 import write_keras_h5
from .helpers import BUNDLED_PT, random_state


def test_dmn_export_writes_a_verified_model_from_a_pt(tmp_path):
    result = CliRunner().invoke(export_command, [str(BUNDLED_PT / "kitti2015.pt"), str(tmp_path / "k.onnx")])
    assert result.exit_code == 0, result.output
    assert "k.onnx: kitti2015, 1 channel(s), max disparity 171.434 px; matches PyTorch on 68 sizes" in result.stdout
    assert {p.key: p.value for p in onnx.load(tmp_path / "k.onnx").metadata_props}["name"] == "kitti2015"


def test_dmn_export_static_writes_a_model_fixed_at_its_size(tmp_path):
    result = CliRunner().invoke(export_command, [str(BUNDLED_PT / "kitti2015.pt"), str(tmp_path / "k.onnx"),
                                                 "--static", "40x24"])
    assert result.exit_code == 0, result.output
    assert ("k.onnx: kitti2015, static 40x24, 1 channel(s), max disparity 171.434 px; matches PyTorch on 1 size"
            in result.stdout)
    properties = {p.key: p.value for p in onnx.load(tmp_path / "k.onnx").metadata_props}
    assert (properties["static_size"], properties["static_batch"]) == ("40x24", "1")


@pytest.mark.parametrize("options, message", [
    (["--batch", "2"], "error: --batch fixes a static model's batch: it goes with --static WxH\n"),
    (["--static", "7x8"], "error: --static 7x8 is below the model's minimum of 8x8\n"),
    (["--static", "64"], "error: --static must be WIDTHxHEIGHT (e.g. 1024x436), got '64'\n"),
])
def test_dmn_export_static_options_are_checked_before_any_work(tmp_path, options, message):
    result = CliRunner().invoke(export_command, [str(BUNDLED_PT / "kitti2015.pt"), str(tmp_path / "k.onnx"), *options])
    assert (result.exit_code, result.stderr) == (1, message)
    assert not (tmp_path / "k.onnx").exists()


def test_dmn_export_of_an_unpublished_h5_takes_the_max_disparity(tmp_path):
    write_keras_h5(random_state(3), tmp_path / "mine.h5")
    result = CliRunner().invoke(export_command, [str(tmp_path / "mine.h5"), str(tmp_path / "m.onnx"),
                                                 "--max-disparity", "64", "--trained-on", "my rig"])
    assert result.exit_code == 0, result.output
    assert "m.onnx: mine, 3 channel(s), max disparity 64 px" in result.stdout


@pytest.mark.parametrize("command, name, content, message", [
    (export_command, "w.pt", None, "error: {path}: no such file\n"),
    (export_command, "w.pt", b"junk",
     "error: {path}: not a readable checkpoint (corrupt, or not written by torch.save)\n"),
    (export_command, "w.pt", "fifo", "error: {path}: is a FIFO, not a regular file\n"),
    (export_command, "w.png", "fifo", "error: {path}: is a FIFO, not a regular file\n"),
    (export_command, "w.h5", "fifo", "error: {path}: is a FIFO, not a regular file\n"),
    (convert_command, "w.h5", "fifo", "error: {path}: is a FIFO, not a regular file\n"),
    (convert_command, "w.h5", None, "error: {path}: no such file\n"),
])
def test_dmn_export_errors_are_one_line_and_leave_no_file(tmp_path, command, name, content, message):
    weights = tmp_path / name
    if content == "fifo":
        os.mkfifo(weights)
    elif content is not None:
        weights.write_bytes(content)
    output = tmp_path / ("out.onnx" if command is export_command else "out.pt")
    result = CliRunner().invoke(command, [str(weights), str(output)])
    assert (result.exit_code, result.stderr) == (1, message.format(path=weights))
    assert not output.exists()


def test_dmn_export_to_an_unwritable_place_is_one_line(tmp_path):
    out = tmp_path / "missing" / "m.onnx"
    result = CliRunner().invoke(export_command, [str(BUNDLED_PT / "kitti2015.pt"), str(out)])
    assert result.exit_code == 1
    assert result.stderr == f"error: {out}: cannot write (No such file or directory)\n"


def test_dmn_convert_onto_a_full_disk_is_one_line_and_keeps_the_old_checkpoint(tmp_path, monkeypatch):
    import errno

    from dmn_runtime.io import atomic

    write_keras_h5(random_state(1), tmp_path / "mine.h5")
    (tmp_path / "mine.pt").write_bytes(b"an earlier checkpoint")

    def full(descriptor, data):  # torch.save's bytes meet a full disk
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(atomic.os, "write", full)
    result = CliRunner().invoke(convert_command, [str(tmp_path / "mine.h5"), str(tmp_path / "mine.pt"),
                                                  "--max-disparity", "100", "--trained-on", "rig"])
    assert (result.exit_code, result.stderr) == (
        1, f"error: {tmp_path / 'mine.pt'}: cannot write (No space left on device)\n")
    assert sorted(os.listdir(tmp_path)) == ["mine.h5", "mine.pt"]
    assert (tmp_path / "mine.pt").read_bytes() == b"an earlier checkpoint"


def test_dmn_convert_turns_an_h5_into_a_checkpoint(tmp_path):
    write_keras_h5(random_state(1), tmp_path / "mine.h5")
    result = CliRunner().invoke(convert_command, [str(tmp_path / "mine.h5"), str(tmp_path / "mine.pt"),
                                                  "--max-disparity", "100", "--trained-on", "rig"])
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith(f"{tmp_path / 'mine.pt'}: mine (rig), sha256 ")


def test_dmn_convert_refuses_a_non_h5(tmp_path):
    result = CliRunner().invoke(convert_command, [str(BUNDLED_PT / "driving.pt"), str(tmp_path / "x.pt")])
    assert (result.exit_code, result.stderr) == (1, f"error: {BUNDLED_PT / 'driving.pt'}: expected a Keras .h5 file\n")


@pytest.mark.parametrize("stem", ["driving", "flying", "monkaa", "mpi", "kitti2015"])
def test_dmn_export_of_each_published_h5_reproduces_the_original_network(tmp_path, shared_weights, golden, stem):
    import numpy as np
    import onnxruntime

    out = tmp_path / f"{stem}.onnx"
    result = CliRunner().invoke(export_command, [str(shared_weights / f"{stem}.densemapnet.weights.h5"), str(out)])
    assert result.exit_code == 0, result.output
    session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    props = session.get_modelmeta().custom_metadata_map
    to_input = lambda image: (image.transpose(2, 0, 1)[None] / np.float32(255)).astype(np.float32)  # noqa: E731
    (disparity,) = session.run(["disparity"], {"left": to_input(golden[f"{stem}_left"]),
                                               "right": to_input(golden[f"{stem}_right"])})
    np.testing.assert_allclose(disparity[0, 0] / float(props["max_disparity"]), golden[f"{stem}_output"],
                               rtol=0, atol=1e-4)


def test_dmn_convert_accepts_an_upper_case_suffix(tmp_path):
    write_keras_h5(random_state(1), tmp_path / "MINE.H5")
    result = CliRunner().invoke(convert_command, [str(tmp_path / "MINE.H5"), str(tmp_path / "mine.pt"),
                                                  "--max-disparity", "100", "--trained-on", "rig"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "mine.pt").is_file()


def nan_checkpoint(tmp_path):
    import torch

    from dmn_export.checkpoint import FORMAT, load_checkpoint

    model, metadata = load_checkpoint(BUNDLED_PT / "kitti2015.pt")
    state = model.state_dict()
    state["refine.weight"][0, 0, 0, 0] = float("nan")
    torch.save({"format": FORMAT, "metadata": metadata.to_dict(), "state_dict": state}, tmp_path / "nan.pt")
    return tmp_path / "nan.pt"


@pytest.mark.parametrize("command, case, message", [
    ("convert", "output_suffix", "{tmp}/o.txt: checkpoint output must end in .pt"),
    ("convert", "max_disparity_inf", None),
    ("convert", "max_disparity_nan", None),
    ("convert", "nan_weights", "{tmp}/w.h5: conv2d_17/kernel holds NaN or inf at 1 of 13200 elements"),
    ("convert", "unwritable", "{tmp}/no/o.pt: cannot write (No such file or directory)"),
    ("export", "output_suffix", "{tmp}/o.txt: ONNX output must end in .onnx"),
    ("export", "max_disparity_nan", None),
    ("export", "nan_weights", "{tmp}/nan.pt: refine.weight holds NaN or inf at 1 of 13200 elements"),
])
def test_bad_export_inputs_fail_before_any_work_and_leave_no_file(tmp_path, command, case, message):
    import math

    state = random_state(3)
    if case == "nan_weights" and command == "convert":
        state["refine.weight"][0, 0, 0, 0] = math.nan
    write_keras_h5(state, tmp_path / "w.h5")
    weights = nan_checkpoint(tmp_path) if (case, command) == ("nan_weights", "export") else (
        tmp_path / "w.h5" if command == "convert" else BUNDLED_PT / "kitti2015.pt")
    output = {"output_suffix": tmp_path / "o.txt", "unwritable": tmp_path / "no" / "o.pt"}.get(
        case, tmp_path / ("o.pt" if command == "convert" else "o.onnx"))
    extra = {"max_disparity_inf": ["--max-disparity", "inf"], "max_disparity_nan": ["--max-disparity", "nan"]}.get(
        case, ["--max-disparity", "64"] if command == "convert" else [])
    before = sorted(tmp_path.rglob("*"))
    result = CliRunner().invoke(convert_command if command == "convert" else export_command,
                                [str(weights), str(output), *extra, "--trained-on", "rig"])
    if message is None:  # a usage error from the option itself
        value = extra[1]
        assert result.exit_code == 2
        assert result.stderr == f"error: Invalid value for '--max-disparity': --max-disparity must be a finite number, got {value}.\n"
    else:
        assert (result.exit_code, result.stderr) == (1, f"error: {message.format(tmp=tmp_path)}\n")
    assert sorted(tmp_path.rglob("*")) == before


@pytest.mark.parametrize("command, arguments, message", [
    (convert_command, ["--trained-on", ""], "--trained-on is empty ('' given)"),
    (convert_command, ["--trained-on", "  "], "Invalid value for '--trained-on': --trained-on must be a "
                                              "non-empty text, got '  '."),
    (convert_command, ["--name", ""], "--name is empty ('' given)"),
    (export_command, ["--trained-on", "\t"], "Invalid value for '--trained-on': --trained-on must be a "
                                              "non-empty text, got '\\t'."),
    (export_command, ["--max-disparity", "1e39"], "Invalid value for '--max-disparity': --max-disparity must be >= 0.00390625 and <= 1e+06, got 1e+39."),
])
def test_empty_text_and_out_of_range_numbers_are_usage_errors(tmp_path, command, arguments, message):
    write_keras_h5(random_state(3), tmp_path / "w.h5")
    output = tmp_path / ("o.pt" if command is convert_command else "o.onnx")
    scale = [] if "--max-disparity" in arguments else ["--max-disparity", "64"]  # an option is given once
    result = CliRunner().invoke(command, [str(tmp_path / "w.h5"), str(output), *scale, *arguments])
    assert result.exit_code == 2
    assert result.stderr == f"error: {message}\n"
    assert sorted(tmp_path.iterdir()) == [tmp_path / "w.h5"]


def test_dmn_export_onto_its_own_weights_is_refused(tmp_path):
    (tmp_path / "w.pt").write_bytes((BUNDLED_PT / "kitti2015.pt").read_bytes())
    (tmp_path / "w.onnx").symlink_to(tmp_path / "w.pt")
    before = (tmp_path / "w.pt").read_bytes()
    result = CliRunner().invoke(export_command, [str(tmp_path / "w.pt"), str(tmp_path / "w.onnx")])
    assert (result.exit_code, result.stderr) == (
        1, f"error: {tmp_path / 'w.onnx'} (ONNX): is the input {tmp_path / 'w.pt'} (WEIGHTS); it would be "
           "overwritten\n")
    assert (tmp_path / "w.pt").read_bytes() == before
