from pathlib import Path

import numpy as np

import pytest

from dmn_export.errors import TrainingError
from dmn_export.training.plan import TrainOptions, plan_training
from dmn_runtime.errors import InputError, OutputError
from dmn_runtime.options import OptionError
from dmn_runtime.validation.paths import Input, Output

SCRATCH = {"synthetic": True, "max_disparity": 16.0, "steps": 10}
DATA = {"format_name": "kitti2015", "root": Path("data"), "init": "kitti2015", "steps": 10}


def options(**changes) -> TrainOptions:
    return TrainOptions(**{"output": Path("out/m.pt"), **changes})


@pytest.mark.parametrize("changes, message", [
    ({}, "no training data: give --synthetic, --format/--root or --pairs"),
    ({"synthetic": True, "steps": 1}, "--max-disparity is needed when training from scratch (no --init)"),
    ({**SCRATCH, "crop": "abc"}, "--crop must be WIDTHxHEIGHT (e.g. 1024x436), got 'abc'"),
    ({**SCRATCH, "crop": "256"}, "--crop must be WIDTHxHEIGHT (e.g. 1024x436), got '256'"),
    ({**SCRATCH, "crop": "16x64"}, "--crop width must be >= 32, got 16"),
    ({**SCRATCH, "crop": "64x31"}, "--crop height must be >= 32, got 31"),
    ({**SCRATCH, "in_channels": 2}, "--in-channels 2: one of 1, 3"),
    ({**SCRATCH, "format_name": "kitti2015"}, "--format and --root go together"),
    ({**SCRATCH, "root": Path("data")}, "--format and --root go together"),
    ({**SCRATCH, "val_format": "kitti2015"}, "--val-format and --val-root go together"),
    ({**SCRATCH, "self_supervised": True}, "--self-supervised uses the pairs of --format/--root; give them "
                                           "(or use --pairs)"),
    ({**SCRATCH, "distill": "sgbm"}, "--distill is for self-supervised data (--self-supervised or --pairs)"),
    ({**DATA, "distill": "sgbm"}, "--distill is for self-supervised data (--self-supervised or --pairs)"),
    ({"synthetic": True, "max_disparity": 16.0}, "give exactly one of --steps and --epochs"),
    ({**SCRATCH, "epochs": 2.0}, "give exactly one of --steps and --epochs"),
    ({**SCRATCH, "steps": None, "epochs": 2.0}, "--epochs needs a dataset (procedural scenes have no epoch); "
                                                "use --steps"),
    ({**SCRATCH, "max_disparity": 1e39}, "--max-disparity must be >= 0.00390625 and <= 1e+06, got 1e+39"),
    ({**SCRATCH, "max_disparity": float("nan")}, "--max-disparity must be a finite number, got nan"),
    ({**SCRATCH, "max_disparity": 0.0}, "--max-disparity must be >= 0.00390625 and <= 1e+06, got 0"),
    ({**SCRATCH, "max_disparity": 100000.0}, "--synthetic: a max disparity of 100000 px is above the crop width "
     "(512 px), which no procedural scene can show; use a smaller --max-disparity or a wider --crop"),
    ({**SCRATCH, "max_disparity": 65.0, "crop": "64x512"}, "--synthetic: a max disparity of 65 px is above the "
     "crop width (64 px), which no procedural scene can show; use a smaller --max-disparity or a wider --crop"),
    ({**SCRATCH, "lr": 0.0}, "--lr must be >= 1e-12 and <= 1000, got 0"),
    ({**SCRATCH, "lr": 1e39}, "--lr must be >= 1e-12 and <= 1000, got 1e+39"),
    ({**SCRATCH, "lr": 1e-300}, "--lr must be >= 1e-12 and <= 1000, got 1e-300"),
    ({**SCRATCH, "weight_decay": 1e39}, "--weight-decay must be >= 0 and <= 1e+06, got 1e+39"),
    ({**SCRATCH, "seed": -1}, "--seed must be >= 0 and <= 4294967295, got -1"),
    ({**SCRATCH, "seed": 0.5}, "--seed must be a whole number, got 0.5"),
    ({**SCRATCH, "threads": 0}, "--threads must be >= 1 and <= 256, got 0"),
    ({**SCRATCH, "checkpoint_every": 0}, "--checkpoint-every must be >= 1 and <= 2147483647, got 0"),
    ({**SCRATCH, "val_every": 0}, "--val-every must be >= 1 and <= 2147483647, got 0"),
    ({**SCRATCH, "log_every": float("nan")}, "--log-every must be a finite number, got nan"),
    ({**SCRATCH, "val_max_images": 0}, "--val-max-images must be >= 1 and <= 2147483647, got 0"),
    ({**SCRATCH, "val_synthetic": 0}, "--val-synthetic must be >= 1 and <= 2147483647, got 0"),
    ({**SCRATCH, "optimizer": "sgd"}, "--optimizer sgd: one of rmsprop, adam, adamw"),
    ({**SCRATCH, "schedule": "step"}, "--schedule step: one of keras, cosine, constant"),
    ({**SCRATCH, "loss": "l2"}, "--loss l2: one of bce, smooth-l1"),
    ({**SCRATCH, "device": "tpu"}, "--device tpu: one of auto, cpu, cuda"),
    ({**SCRATCH, "precision": "int8"}, "--precision int8: one of auto, fp32, bf16, fp16"),
    ({**SCRATCH, "lr": float("inf")}, "--lr must be a finite number, got inf"),
    ({**SCRATCH, "smoothness_weight": -1.0}, "--smoothness-weight must be >= 0 and <= 1e+06, got -1"),
    ({**SCRATCH, "distill_weight": float("nan")}, "--distill-weight must be a finite number, got nan"),
    ({**SCRATCH, "steps": 2 ** 31}, "--steps must be >= 1 and <= 2147483647, got 2147483648"),
    ({**SCRATCH, "steps": 0}, "--steps must be >= 1 and <= 2147483647, got 0"),
    ({**SCRATCH, "batch_size": 0}, "--batch must be >= 1 and <= 2147483647, got 0"),
    ({**DATA, "steps": None, "epochs": float("inf")}, "--epochs must be a finite number, got inf"),
    ({**SCRATCH, "output": Path(".")}, ".: -o output must end in .pt"),
    ({**SCRATCH, "output": Path("out/m")}, "out/m: -o output must end in .pt"),
])
def test_each_broken_rule_is_refused_with_its_message(changes, message):
    with pytest.raises((TrainingError, InputError, OutputError)) as error:
        plan_training(options(**changes))
    assert str(error.value) == message


@pytest.mark.parametrize("changes", [SCRATCH, DATA, {**DATA, "steps": None, "epochs": 0.5},
                                     {"pairs": ("l/", "r/"), "distill": "sgbm", "init": "synthetic", "steps": 3},
                                     {**SCRATCH, "max_disparity": 512.0},
                                     {**SCRATCH, "init": "sintel", "max_disparity": None}])
def test_consistent_options_make_a_plan(changes):
    assert plan_training(options(**changes)).options == options(**changes)


def test_the_plan_names_every_path_the_run_reads_and_writes():
    plan = plan_training(options(**DATA, crop="384x192", pairs=("l/*.png", "r/"), val_format="list",
                                 val_root=Path("val.txt"), tensorboard=Path("tb")))
    assert (plan.crop_width, plan.crop_height, plan.passes) == (384, 192, 2)
    assert (plan.log_path, plan.state_dir, plan.state_path) == (
        Path("out/m.log.csv"), Path("out/m.train"), Path("out/m.train/state.pt"))
    assert plan.inputs == (Input("--root", Path("data")), Input("--val-root", Path("val.txt")),
                           Input("--pairs", Path("l/*.png")), Input("--pairs", Path("r/")))
    assert plan.outputs == (Output("-o", Path("out/m.pt"), suffixes=(".pt",)),
                            Output("--log", Path("out/m.log.csv"), suffixes=(".csv",)),
                            Output("--state-dir", Path("out/m.train"), folder=True),
                            Output("--tensorboard", Path("tb"), folder=True))


def test_given_log_and_state_paths_replace_the_defaults():
    plan = plan_training(options(**SCRATCH, log_path=Path("l.csv"), state_dir=Path("s")))
    assert (plan.log_path, plan.state_path, plan.passes) == (Path("l.csv"), Path("s/state.pt"), 1)


@pytest.mark.parametrize("changes, typed", [
    ({"in_channels": "1"}, {"in_channels": 1}),
    ({"in_channels": np.int64(3)}, {"in_channels": 3}),
    ({"steps": np.float64(10.0), "seed": "7"}, {"steps": 10, "seed": 7}),
    ({"pairs": ["l/", "r/"], "init": "synthetic", "max_disparity": None}, {"pairs": ("l/", "r/")}),
    ({"output": "out/m.pt", "root": "data", "format_name": "list"}, {"output": Path("out/m.pt"), "root": Path("data")}),
])
def test_the_plan_holds_typed_values(changes, typed):
    checked = plan_training(options(**{**SCRATCH, **changes})).options
    assert {key: getattr(checked, key) for key in typed} == typed
    assert all(type(getattr(checked, key)) is type(value) for key, value in typed.items())


@pytest.mark.parametrize("changes, message", [
    ({"pairs": ("l/",)}, "--pairs takes 2 values (LEFT RIGHT), got ('l/',)"),
    ({"pairs": "l/ r/"}, "--pairs takes 2 values (LEFT RIGHT), got 'l/ r/'"),
    ({"in_channels": 3.0}, "--in-channels 3.0: one of 1, 3"),
    ({"in_channels": True}, "--in-channels True: one of 1, 3"),
    ({"name": " "}, "--name must be a non-empty text, got ' '"),
])
def test_a_value_its_spec_refuses_is_named_by_its_option(changes, message):
    with pytest.raises(OptionError) as error:
        plan_training(options(**SCRATCH, **changes))
    assert str(error.value) == message
