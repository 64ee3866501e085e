"""dmn-train's options, as plain data, and the pure function that checks them into a plan: every rule between
options, every number and the crop, and the paths the run reads and writes (``dmn_runtime.validation``),
before anything is read, built or written. No torch here."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from dmn_runtime.validation.numbers import (MAX_SEED, MAX_THREADS, check_max_disparity, check_number,
                                           check_optional)
from dmn_runtime.validation.paths import Input, Output, check_suffix
from dmn_runtime.validation.sizes import parse_size

from dmn_export.errors import TrainingError
from dmn_export.training.config import DEVICES, OPTIMIZERS, PRECISIONS, SCHEDULES, SUPERVISED_LOSS_NAMES

MIN_CROP = 32  # px, each side of a training crop
# Validation scenes use the random stream 2**31 (loop.VALIDATION_STREAM): no training step may reach it.
MAX_STEPS = 2 ** 31 - 1
# The float hyper-parameters become float32 in torch: a learning rate from 1e-12 (smaller ones round to nothing
# beside float32 weights; 1e-300 is 0) to 1e3, and the loss weights, weight decay, lr decay and batch shares from
# 0 to 1e6 (larger ones overflow float32 losses and steps). dmn-train's click types use the same bounds.
MIN_LR, MAX_LR = 1e-12, 1e3
MAX_FACTOR = 1e6
FACTORS = ("synthetic_weight", "data_weight", "pairs_weight", "lr_decay", "weight_decay", "smoothness_weight",
           "lr_consistency_weight", "distill_weight")
# Whole-number options -> (minimum, maximum), None = not given allowed; dmn-train's click types use the same.
COUNTS: dict[str, tuple[int, int]] = {
    "batch_size": (1, MAX_STEPS), "seed": (0, MAX_SEED), "threads": (1, MAX_THREADS),
    "checkpoint_every": (1, MAX_STEPS), "val_every": (1, MAX_STEPS), "log_every": (1, MAX_STEPS),
    "val_max_images": (1, MAX_STEPS), "val_synthetic": (1, MAX_STEPS)}
# Options that name one of a fixed set -> the set.
CHOICES: dict[str, tuple[str, ...]] = {"optimizer": OPTIMIZERS, "schedule": SCHEDULES, "loss": SUPERVISED_LOSS_NAMES,
                                       "device": DEVICES, "precision": PRECISIONS, "render_pass": ("clean", "final")}


@dataclass(frozen=True)
class TrainOptions:
    """dmn-train's options as given (None = not given); ``plan_training`` checks them."""
    output: Path
    synthetic: bool = False
    synthetic_weight: float = 1.0
    format_name: str | None = None
    root: Path | None = None
    render_pass: str = "clean"
    data_weight: float = 1.0
    self_supervised: bool = False
    pairs: tuple[str, str] | None = None
    pairs_weight: float = 1.0
    distill: str | None = None
    loss: str = "bce"
    init: str | None = None
    max_disparity: float | None = None
    in_channels: int | None = None
    crop: str = "512x256"
    batch_size: int = 4
    steps: int | None = None
    epochs: float | None = None
    optimizer: str = "rmsprop"
    lr: float = 1e-3
    lr_decay: float = 1e-6
    schedule: str = "keras"
    weight_decay: float = 0.0
    smoothness_weight: float = 1e-3
    lr_consistency_weight: float = 1.0
    distill_weight: float = 1.0
    seed: int = 0
    device: str = "auto"
    precision: str = "auto"
    threads: int | None = None
    checkpoint_every: int = 500
    state_dir: Path | None = None
    resume: bool = False
    val_format: str | None = None
    val_root: Path | None = None
    val_max_images: int = 20
    val_synthetic: int | None = None
    val_every: int = 500
    log_path: Path | None = None
    log_every: int = 50
    tensorboard: Path | None = None
    name: str | None = None
    overwrite: bool = False


@dataclass(frozen=True)
class TrainPlan:
    """Checked options: the crop, the run's files, and what it reads and writes."""
    options: TrainOptions
    crop_width: int
    crop_height: int
    max_disparity: float | None  # None: the init's
    log_path: Path
    state_dir: Path
    inputs: tuple[Input, ...]
    outputs: tuple[Output, ...]

    @property
    def state_path(self) -> Path:
        return self.state_dir / "state.pt"

    @property
    def passes(self) -> int:
        """Network runs a step makes: self-supervised steps run it twice (left and right views)."""
        return 2 if self.options.self_supervised or self.options.pairs else 1


# (broken, message): the rules between options, in the order they are checked.
RULES: tuple[tuple[Callable[[TrainOptions], bool], str], ...] = (
    (lambda o: o.in_channels not in (None, 1, 3), "--in-channels must be 1 or 3"),
    (lambda o: (o.format_name is None) != (o.root is None), "--format and --root go together"),
    (lambda o: (o.val_format is None) != (o.val_root is None), "--val-format and --val-root go together"),
    (lambda o: o.self_supervised and o.format_name is None,
     "--self-supervised uses the pairs of --format/--root; give them (or use --pairs)"),
    (lambda o: bool(o.distill) and not (o.self_supervised or o.pairs),
     "--distill is for self-supervised data (--self-supervised or --pairs)"),
    (lambda o: not (o.synthetic or o.format_name or o.pairs),
     "no training data: give --synthetic, --format/--root or --pairs"),
    (lambda o: (o.steps is None) == (o.epochs is None), "give exactly one of --steps and --epochs"),
    (lambda o: o.epochs is not None and not (o.format_name or o.pairs),
     "--epochs needs a dataset (procedural scenes have no epoch); use --steps"),
    (lambda o: o.init is None and o.max_disparity is None,
     "--max-disparity is needed when training from scratch (no --init)"),
)


def check_scene_disparity(max_disparity: float, crop_width: int) -> None:
    """TrainingError unless procedural scenes of ``max_disparity`` fit a crop ``crop_width`` px wide: a pixel
    whose disparity reaches the crop's width has no match in the right view, so nothing can be learnt there (and
    each scene's textures are the crop width plus the max disparity wide)."""
    if max_disparity > crop_width:
        raise TrainingError(f"--synthetic: a max disparity of {max_disparity:g} px is above the crop width "
                            f"({crop_width} px), which no procedural scene can show; use a smaller "
                            "--max-disparity or a wider --crop")


def option_name(field: str) -> str:
    """A TrainOptions field -> its dmn-train option (``batch_size`` -> ``--batch``)."""
    return {"batch_size": "--batch", "render_pass": "--pass"}.get(field, f"--{field.replace('_', '-')}")


def _choices(options: TrainOptions) -> None:
    """TrainingError unless each option that names one of a set names one of it."""
    for what, allowed in CHOICES.items():
        if getattr(options, what) not in allowed:
            raise TrainingError(f"{option_name(what)} must be one of {', '.join(allowed)}, "
                                f"got {getattr(options, what)!r}")


def _source_weights(options: TrainOptions) -> None:
    """TrainingError where every source given has weight 0: no batch could be drawn from any (a weight of 0 for
    one of several leaves that one out)."""
    given = [what for what, source in (("synthetic_weight", options.synthetic), ("data_weight", options.format_name),
                                       ("pairs_weight", options.pairs)) if source]
    if given and not any(getattr(options, what) for what in given):
        zeros = ", ".join(f"{option_name(what)} 0" for what in given)
        raise TrainingError(f"{zeros}: no batch would come from {'it' if len(given) == 1 else 'any source'}; give "
                            "a training source a weight above 0")


def _numbers(options: TrainOptions) -> float | None:
    """Every number option through the one check (the API's values as the command line's) -> the max disparity."""
    for what in FACTORS:
        check_number(getattr(options, what), option_name(what), minimum=0, maximum=MAX_FACTOR)
    _source_weights(options)
    check_number(options.lr, "--lr", minimum=MIN_LR, maximum=MAX_LR)
    check_optional(options.epochs, "--epochs", minimum=0, min_open=True)
    check_optional(options.steps, "--steps", minimum=1, maximum=MAX_STEPS, whole=True)
    for what, (minimum, maximum) in COUNTS.items():
        check_optional(getattr(options, what), option_name(what), minimum=minimum, maximum=maximum, whole=True)
    if options.max_disparity is None:
        return None
    max_disparity = check_max_disparity(options.max_disparity, "--max-disparity")
    if options.synthetic:
        check_scene_disparity(max_disparity, parse_size(options.crop, "--crop")[0])
    return max_disparity


def _paths(options: TrainOptions, log_path: Path, state_dir: Path) -> tuple[tuple[Input, ...], tuple[Output, ...]]:
    """What the run reads (its files listed by a dataset are added once read) and what it writes."""
    read = [("--root", options.root), ("--val-root", options.val_root),
            *(("--pairs", Path(side)) for side in options.pairs or ())]
    outputs = [Output("-o", options.output, suffixes=(".pt",)), Output("--log", log_path, suffixes=(".csv",)),
               Output("--state-dir", state_dir, folder=True)]
    if options.tensorboard is not None:
        outputs.append(Output("--tensorboard", options.tensorboard, folder=True))
    return tuple(Input(option, path) for option, path in read if path is not None), tuple(outputs)


def plan_training(options: TrainOptions) -> TrainPlan:
    """Options -> the plan; TrainingError (or InputError for a number or the crop) naming the first broken rule.
    Pure: reads no file (the files themselves are checked by ``run.check_files`` before any work)."""
    width, height = parse_size(options.crop, "--crop")
    check_number(width, "--crop width", minimum=MIN_CROP)
    check_number(height, "--crop height", minimum=MIN_CROP)
    for broken, message in RULES:
        if broken(options):
            raise TrainingError(message)
    _choices(options)
    max_disparity = _numbers(options)
    check_suffix(Output("-o", options.output, suffixes=(".pt",)))  # before the log and state are named after it
    stem = options.output.with_suffix("")
    log_path = options.log_path or stem.with_name(stem.name + ".log.csv")
    state_dir = options.state_dir or stem.with_name(stem.name + ".train")
    inputs, outputs = _paths(options, log_path, state_dir)
    return TrainPlan(options, width, height, max_disparity, log_path, state_dir, inputs, outputs)
