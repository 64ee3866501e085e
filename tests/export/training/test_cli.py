import json
import os

import cv2
import numpy as np
import onnx
import pytest
import torch
from click.testing import CliRunner

from dmn_export.checkpoint import load_checkpoint
from dmn_export.cli import export_command
from dmn_export.training.cli import train_command

from ..helpers import BUNDLED_PT

TINY = ["--crop", "64x32", "--batch", "2", "--threads", "1", "--precision", "fp32", "--log-every", "1"]


def invoke(arguments):
    return CliRunner().invoke(train_command, [str(argument) for argument in arguments])


def write_pairs(folder, count=2, size=(48, 80), channels=3):
    """count random pairs as PNG files and a 'left right' list -> the list's path."""
    rng = np.random.default_rng(0)
    lines = []
    for index in range(count):
        shape = size + ((channels,) if channels == 3 else ())
        for side in ("l", "r"):
            cv2.imwrite(str(folder / f"{side}{index}.png"), rng.integers(0, 255, shape, dtype=np.uint8))
        lines.append(f"l{index}.png r{index}.png")
    (folder / "pairs.txt").write_text("\n".join(lines) + "\n")
    return folder / "pairs.txt"


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    folder = tmp_path_factory.mktemp("trained")
    result = invoke(["--synthetic", "--max-disparity", "24", "--steps", "2", *TINY, "-o", folder / "m.pt"])
    assert result.exit_code == 0, result.output
    return folder, result


def test_dmn_train_writes_a_model_with_its_metadata_log_and_state(trained):
    folder, result = trained
    model, metadata = load_checkpoint(folder / "m.pt")
    assert (metadata.name, metadata.max_disparity, metadata.in_channels) == ("m", 24.0, 3)
    assert metadata.training_steps == 2 and metadata.init_sha256 == ""
    assert json.loads(metadata.training_config)["crop_height"] == 32
    assert metadata.trained_on.startswith("procedural synthetic scenes")
    assert (folder / "m.log.csv").read_text().splitlines()[0].startswith("step,elapsed_s,source,loss")
    assert (folder / "m.train" / "state.pt").is_file()
    assert f"{folder / 'm.pt'}: 2 steps in" in result.stderr


def test_a_run_from_scratch_is_the_same_for_the_same_seed(tmp_path):
    def weights(name, seed):
        result = invoke(["--synthetic", "--max-disparity", "16", "--steps", "1", *TINY, "--seed", seed,
                         "-o", tmp_path / name])
        assert result.exit_code == 0, result.output
        return load_checkpoint(tmp_path / name)[0].state_dict()

    first, again, other = weights("a.pt", 3), weights("b.pt", 3), weights("c.pt", 4)
    assert all(torch.equal(first[key], again[key]) for key in first)  # the initial weights too come from --seed
    assert not torch.equal(first["left_features.weight"], other["left_features.weight"])


def test_a_trained_model_exports_and_passes_the_exports_verification(trained, tmp_path):
    folder, _ = trained
    result = CliRunner().invoke(export_command, [str(folder / "m.pt"), str(tmp_path / "m.onnx")])
    assert result.exit_code == 0, result.output
    assert "m.onnx: m, 3 channel(s), max disparity 24 px; matches PyTorch on 68 sizes" in result.stdout
    props = {p.key: p.value for p in onnx.load(tmp_path / "m.onnx").metadata_props}
    assert props["training_steps"] == "2" and json.loads(props["training_config"])["steps"] == 2


def test_self_supervised_adaptation_from_a_bundled_model(tmp_path):
    pairs = write_pairs(tmp_path)
    result = invoke(["--self-supervised", "--format", "list", "--root", pairs, "--init", "sintel", "--steps", "2",
                     *TINY, "-o", tmp_path / "a.pt"])
    assert result.exit_code == 0, result.output
    _, metadata = load_checkpoint(tmp_path / "a.pt")
    assert metadata.max_disparity == 255.0 and len(metadata.init_sha256) == 64
    assert "unlabelled pairs" in metadata.trained_on and "initialised from sintel" in metadata.trained_on


def test_self_supervised_with_sgbm_distillation_on_folders(tmp_path):
    write_pairs(tmp_path, size=(64, 96))
    (tmp_path / "left").mkdir()
    (tmp_path / "right").mkdir()
    for index in range(2):
        (tmp_path / f"l{index}.png").rename(tmp_path / "left" / f"{index}.png")
        (tmp_path / f"r{index}.png").rename(tmp_path / "right" / f"{index}.png")
    result = invoke(["--pairs", tmp_path / "left", tmp_path / "right", "--distill", "sgbm", "--max-disparity", "16",
                     "--steps", "2", *TINY, "-o", tmp_path / "d.pt"])
    assert result.exit_code == 0, result.output
    header, *rows = (tmp_path / "d.log.csv").read_text().splitlines()
    assert rows and all(row.split(",")[header.split(",").index("distillation")] != "" for row in rows)


@pytest.mark.parametrize("arguments, message", [
    ([], "no training data: give --synthetic, --format/--root or --pairs"),
    (["--synthetic"], "--max-disparity is needed when training from scratch (no --init)"),
    (["--synthetic", "--max-disparity", "16", "--crop", "abc"], "--crop must be WIDTHxHEIGHT (e.g. 1024x436), got 'abc'"),
    (["--synthetic", "--max-disparity", "16", "--crop", "16x16"], "--crop width must be >= 32, got 16"),
    (["--synthetic", "--max-disparity", "100000"], "--synthetic: a max disparity of 100000 px is above the crop "
     "width (64 px), which no procedural scene can show; use a smaller --max-disparity or a wider --crop"),
    (["--synthetic", "--init", "sintel"], "--synthetic: a max disparity of 255 px is above the crop width (64 px), "
     "which no procedural scene can show; use a smaller --max-disparity or a wider --crop"),
    (["--synthetic", "--max-disparity", "16", "--init", "kitti2015", "--in-channels", "3"],
     "--in-channels 3, but --init kitti2015 has 1 input channel(s)"),
    (["--synthetic", "--init", "nosuchmodel"], "--init nosuchmodel: no such file, and not a bundled model "
     "(driving, flying, kitti2015, monkaa, sintel, synthetic)"),
    (["--synthetic", "--max-disparity", "16", "--init", "{tmp}/fifo.pt"], "{tmp}/fifo.pt: is a FIFO, not a regular file"),
    (["--synthetic", "--max-disparity", "16", "--init", "{tmp}/gray"], "{tmp}/gray: is a folder, not a regular file"),
    (["--synthetic", "--max-disparity", "16", "--epochs", "1"],
     "--epochs needs a dataset (procedural scenes have no epoch); use --steps"),
    (["--format", "kitti2015", "--root", "{tmp}/nowhere", "--max-disparity", "16"],
     "{tmp}/nowhere: no such dataset folder"),
    (["--format", "kitti2015", "--root", "{tmp}/gray", "--max-disparity", "16"],
     "{tmp}/gray: no kitti2015 samples found (see dmn-eval --help for the layout)"),
    (["--format", "kitti2015", "--root", "{tmp}", "--max-disparity", "16"],
     "{tmp}/m.pt (-o): lies inside the input folder {tmp} (--root)"),
    (["--self-supervised", "--format", "list", "--root", "{tmp}/gray.txt", "--max-disparity", "16", "--in-channels",
      "1", "--state-dir", "{tmp}/gray"], "{tmp}/gray (--state-dir): the output folder holds the input "
     "{tmp}/gray/l0.png (data)"),
    (["--synthetic", "--max-disparity", "16", "--log", "{tmp}/m.train/m.csv"],
     "{tmp}/m.train/m.csv (--log): lies inside the --state-dir output folder {tmp}/m.train"),
    (["--synthetic", "--max-disparity", "16", "--tensorboard", "{tmp}/m.train"],
     "{tmp}/m.train: given to both --state-dir and --tensorboard"),
    (["--format", "kitti2015", "--max-disparity", "16"], "--format and --root go together"),
    (["--self-supervised", "--max-disparity", "16"],
     "--self-supervised uses the pairs of --format/--root; give them (or use --pairs)"),
    (["--self-supervised", "--format", "list", "--root", "{tmp}/empty.txt", "--max-disparity", "16"],
     "{tmp}/empty.txt: the list names no pairs"),
    (["--self-supervised", "--format", "list", "--root", "{tmp}/pairs.txt", "--max-disparity", "16",
      "--crop", "128x64"], "{tmp}/pairs.txt:1: 80x48 is smaller than the crop 128x64 (use a smaller --crop)"),
    (["--self-supervised", "--format", "list", "--root", "{tmp}/gray.txt", "--max-disparity", "16"],
     "pairs: the images are single-channel, but the model takes RGB (--in-channels 1, or an RGB init)"),
    (["--synthetic", "--distill", "sgbm", "--max-disparity", "16"],
     "--distill is for self-supervised data (--self-supervised or --pairs)"),
    (["--synthetic", "--max-disparity", "16", "--device", "cuda"], "--device cuda: this torch build sees no CUDA GPU"),
    (["--format", "list", "--root", "{tmp}/small_truth.txt", "--max-disparity", "16"],
     "{tmp}/small.npy: ground truth is 40x24 but {tmp}/l0.png is 80x48"),
    (["--format", "list", "--root", "{tmp}/unknown_truth.txt", "--max-disparity", "16"],
     "{tmp}/unknown.npy: no pixel with valid ground truth"),
    # validation truth is held to the same rule, before the first step (it logged an EPE of NaN)
    (["--synthetic", "--max-disparity", "16", "--val-format", "list", "--val-root", "{tmp}/unknown_truth.txt"],
     "--val-root {tmp}/unknown_truth.txt: {tmp}/unknown.npy: no pixel with valid ground truth"),
    (["--synthetic", "--max-disparity", "16", "--val-format", "list", "--val-root", "{tmp}/nan_truth.txt"],
     "--val-root {tmp}/nan_truth.txt: {tmp}/nan.npy: ground truth holds 3840 of 3840 values that are no disparity "
     "(e.g. nan; each must be 0, within 1.17549e-38 and 1e+06 px, or inf where unknown)"),
    (["--synthetic", "--synthetic-weight", "0", "--max-disparity", "16"],
     "--synthetic-weight 0: no batch would come from it; give a training source a weight above 0"),
    (["--synthetic", "--synthetic-weight", "0", "--format", "list", "--root", "{tmp}/pairs.txt", "--data-weight", "0",
      "--self-supervised", "--max-disparity", "16"],
     "--synthetic-weight 0, --data-weight 0: no batch would come from any source; give a training source a weight "
     "above 0"),
    (["--synthetic", "--max-disparity", "16", "--resume"], "--resume: no saved state at {tmp}/m.train/state.pt"),
    (["--synthetic", "--max-disparity", "16", "--crop", "100000x100000"],
     "100000x100000 x 4 needs about 178813.9 GiB for training, more than the {avail} available; "
     "use a smaller --crop or --batch"),
    (["--synthetic", "--max-disparity", "16", "--crop", "512x512", "--batch", "1", "--val-synthetic", "10000000"],
     "512x512 x 10000000 needs about 39062.5 GiB for held scenes, more than the {avail} available; "
     "use a smaller --val-synthetic or --crop"),
])
def test_bad_input_is_one_line_a_non_zero_exit_and_no_model(tmp_path, arguments, message):
    write_pairs(tmp_path)
    gray = tmp_path / "gray"
    gray.mkdir()
    write_pairs(gray, channels=1)
    (tmp_path / "gray.txt").write_text("gray/l0.png gray/r0.png\n")
    (tmp_path / "empty.txt").write_text("# nothing\n")
    np.save(tmp_path / "small.npy", np.ones((24, 40), np.float32))  # the pairs are 80x48
    np.save(tmp_path / "unknown.npy", np.full((48, 80), np.inf, np.float32))
    (tmp_path / "small_truth.txt").write_text("l0.png r0.png small.npy\n")
    (tmp_path / "unknown_truth.txt").write_text("l0.png r0.png unknown.npy\n")
    np.save(tmp_path / "nan.npy", np.full((48, 80), np.nan, np.float32))
    (tmp_path / "nan_truth.txt").write_text("l0.png r0.png nan.npy\n")
    os.mkfifo(tmp_path / "fifo.pt")
    steps = [] if "--epochs" in arguments else ["--steps", "1"]
    crop = [] if "--crop" in arguments else TINY[:2]
    arguments = [str(a).replace("{tmp}", str(tmp_path)) for a in arguments]
    result = invoke([*arguments, *steps, *crop, "-o", tmp_path / "m.pt"])
    expected = message.format(tmp=tmp_path, avail="{avail}")
    if "{avail}" in expected:  # the free memory of the moment, as the command read it
        expected = expected.replace("{avail}", result.stderr.split("more than the ")[1].split(" available")[0])
    assert (result.exit_code, result.stderr) == (1, f"error: {expected}\n"), result.output
    assert not (tmp_path / "m.pt").exists() and not (tmp_path / "m.train").exists()


@pytest.mark.parametrize("option, value, message", [
    ("--max-disparity", "nan", "--max-disparity must be a finite number, got nan."),
    ("--max-disparity", "inf", "--max-disparity must be a finite number, got inf."),
    ("--max-disparity", "0", "--max-disparity must be >= 0.00390625 and <= 1e+06, got 0."),
    ("--max-disparity", "-4", "--max-disparity must be >= 0.00390625 and <= 1e+06, got -4."),
    ("--lr", "nan", "--lr must be a finite number, got nan."),
    ("--lr", "0", "--lr must be >= 1e-12 and <= 1000, got 0."),
    ("--lr", "1e39", "--lr must be >= 1e-12 and <= 1000, got 1e+39."),
    ("--lr", "1e-300", "--lr must be >= 1e-12 and <= 1000, got 1e-300."),
    ("--weight-decay", "1e39", "--weight-decay must be >= 0 and <= 1e+06, got 1e+39."),
    ("--lr-decay", "1e7", "--lr-decay must be >= 0 and <= 1e+06, got 1e+07."),
    ("--distill-weight", "2e6", "--distill-weight must be >= 0 and <= 1e+06, got 2e+06."),
    ("--seed", "-1", "--seed must be >= 0 and <= 4294967295, got -1."),
    ("--threads", "0", "--threads must be >= 1 and <= 256, got 0."),
    ("--log-every", "0.5", "--log-every must be a whole number, got 0.5."),
    ("--in-channels", "2", "'2' is not one of '1', '3'."),
    ("--synthetic-weight", "-1", "--synthetic-weight must be >= 0 and <= 1e+06, got -1."),
    ("--smoothness-weight", "inf", "--smoothness-weight must be a finite number, got inf."),
    ("--max-disparity", "1e39", "--max-disparity must be >= 0.00390625 and <= 1e+06, got 1e+39."),
    ("--epochs", "inf", "--epochs must be a finite number, got inf."),
    ("--steps", "2147483648", "--steps must be >= 1 and <= 2147483647, got 2147483648."),
    ("--name", " ", "--name must be a non-empty text, got ' '."),
    ("--crop", "abc", None),
])
def test_bad_numbers_are_usage_errors(tmp_path, option, value, message):
    base = {"--steps": "1", "--max-disparity": "16"}
    base.pop(option, None)  # an option is given once
    result = invoke(["--synthetic", *[text for pair in base.items() for text in pair], "-o", tmp_path / "m.pt",
                     option, value])
    if message is None:  # --crop is parsed by the command: a typed error, exit 1
        assert (result.exit_code, result.stderr) == (
            1, "error: --crop must be WIDTHxHEIGHT (e.g. 1024x436), got 'abc'\n")
    else:
        assert result.exit_code == 2
        assert f"Invalid value for '{option}': {message}" in result.stderr
    assert not (tmp_path / "m.pt").exists()


@pytest.mark.parametrize("output, message", [
    ("m.txt", "{tmp}/m.txt: -o output must end in .pt"),
    ("missing/m.pt", "{tmp}/missing/m.pt: cannot write (No such file or directory)"),
    ("exists.pt", "-o {tmp}/exists.pt: exists (give --overwrite to replace it)"),
    ("folder.pt", "{tmp}/folder.pt: is a folder, expected a file name"),
])
def test_unusable_outputs_are_refused_before_any_work(tmp_path, output, message):
    (tmp_path / "exists.pt").write_bytes(b"keep me")
    (tmp_path / "folder.pt").mkdir()
    result = invoke(["--synthetic", "--max-disparity", "16", "--steps", "1", "-o", tmp_path / output])
    assert (result.exit_code, result.stderr) == (1, f"error: {message.format(tmp=tmp_path)}\n")
    assert (tmp_path / "exists.pt").read_bytes() == b"keep me"
    assert not (tmp_path / "m.train").exists()


def test_an_existing_state_is_not_overwritten_without_resume(trained):
    folder, _ = trained
    result = invoke(["--synthetic", "--max-disparity", "24", "--steps", "2", *TINY, "-o", folder / "other.pt",
                     "--state-dir", folder / "m.train", "--log", folder / "other.csv"])
    assert result.exit_code == 1
    assert "a run's state is already there (give --resume to continue it, or --overwrite" in result.stderr


def test_an_output_onto_the_init_is_refused_and_the_init_kept(tmp_path):
    (tmp_path / "init.pt").write_bytes((BUNDLED_PT / "synthetic.pt").read_bytes())
    before = (tmp_path / "init.pt").read_bytes()
    result = invoke(["--synthetic", "--init", tmp_path / "init.pt", "--max-disparity", "16", "--steps", "1", *TINY,
                     "--overwrite", "-o", tmp_path / "init.pt"])
    assert (result.exit_code, result.stderr) == (
        1, f"error: {tmp_path / 'init.pt'} (-o): is the input {tmp_path / 'init.pt'} (--init); it would be "
           "overwritten\n")
    assert (tmp_path / "init.pt").read_bytes() == before


def test_a_learning_rate_that_makes_the_weights_infinite_stops_the_run_and_writes_no_model(tmp_path):
    result = invoke(["--synthetic", "--max-disparity", "16", "--lr", "1000", "--optimizer", "adamw", "--weight-decay",
                     "1e6", "--steps", "5", *TINY, "--checkpoint-every", "1", "-o", tmp_path / "m.pt"])
    assert (result.exit_code, result.stderr.splitlines()[-1]) == (
        1, f"error: step 2: the weights are NaN or inf after it, so neither they nor a model is written (the state "
           f"of step 1 is in {tmp_path / 'm.train' / 'state.pt'}); lower --lr or check the data")
    assert not (tmp_path / "m.pt").exists()
