"""dmn-train's options, each declared once (``TrainOptions``: the click command is built from it), and the pure
function that checks them into a plan: every value by its spec, the crop, every rule between options, and the
paths the run reads and writes (``dmn_runtime.validation``), before anything is read, built or written. No torch
here."""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

from dmn_eval.datasets import FORMATS
from dmn_runtime.options import THREADS, Option, checked, choice, disparity_scale, flag, number, path, specs
from dmn_runtime.validation.numbers import MAX_SEED, check_number
from dmn_runtime.validation.paths import Input, Output, check_suffix
from dmn_runtime.validation.sizes import parse_size

from dmn_export.errors import TrainingError
from dmn_export.options import WholeChoice
from dmn_export.training.config import DEVICES, OPTIMIZERS, PRECISIONS, SCHEDULES, SUPERVISED_LOSS_NAMES

MIN_CROP = 32  # px, each side of a training crop
# Validation scenes use the random stream 2**31 (loop.VALIDATION_STREAM): no training step may reach it.
MAX_STEPS = 2 ** 31 - 1
# The float hyper-parameters become float32 in torch: a learning rate from 1e-12 (smaller ones round to nothing
# beside float32 weights; 1e-300 is 0) to 1e3, and the loss weights, weight decay, lr decay and batch shares from
# 0 to 1e6 (larger ones overflow float32 losses and steps).
MIN_LR, MAX_LR = 1e-12, 1e3
MAX_FACTOR = 1e6
RENDER_PASSES = ("clean", "final")


def factor(name: str, default: float, help: str | None = None) -> Option:
    """A loss weight, decay or batch share: from 0 to MAX_FACTOR (what float32 holds)."""
    return number(name, minimum=0, maximum=MAX_FACTOR, default=default, show_default=True, help=help)


def count(name: str, default: int | None = None, help: str | None = None, *, minimum: int = 1,
          maximum: int = MAX_STEPS) -> Option:
    """A whole-number option (steps, a batch, an interval), from 1 to MAX_STEPS unless told."""
    return number(name, minimum=minimum, maximum=maximum, whole=True, default=default,
                  show_default=default is not None, help=help)


@dataclass(frozen=True, kw_only=True)
class TrainOptions:
    """dmn-train's command line, as given (None = not given), each option declared once (``dmn_runtime.options``):
    the click command is built from this record and ``plan_training`` checks it (``options.checked``)."""
    output: Path = path("--output", "The trained model (.pt).", short="-o", required=True).field()
    synthetic: bool = flag("--synthetic", "Train on procedural scenes with exact disparity, made on the fly.").field()
    synthetic_weight: float = factor("--synthetic-weight", 1.0, "Share of batches (relative).").field()
    format_name: str | None = choice("--format", FORMATS, help="A dataset in its on-disk layout (the readers of "
                                                               "dmn-eval).").field()
    root: Path | None = path("--root", "The dataset's folder (or list file).").field()
    render_pass: str = choice("--pass", RENDER_PASSES, default="clean", show_default=True,
                              help="SceneFlow and Sintel rendering pass.").field()
    data_weight: float = factor("--data-weight", 1.0, "Share of batches from --format.").field()
    self_supervised: bool = flag("--self-supervised", "Use --format's pairs without their ground truth (a list may "
                                                      "have 'left right' lines).").field()
    pairs: tuple[str, str] | None = Option(
        flag="--pairs", nargs=2, metavar="LEFT RIGHT",
        help="Unlabelled pairs for self-supervised training: two folders, two glob patterns or two videos.").field()
    pairs_weight: float = factor("--pairs-weight", 1.0, "Share of batches from --pairs.").field()
    distill: str | None = choice("--distill", ("sgbm",), help="Self-supervised: also pull towards StereoSGBM's "
                                                              "left-right-checked disparity.").field()
    loss: str = choice("--loss", SUPERVISED_LOSS_NAMES, default="bce", show_default=True,
                       help="Supervised loss: the paper's binary cross-entropy on d / max, or smooth L1 in "
                            "px.").field()
    init: str | None = Option(flag="--init", metavar="NAME|PATH",
                              help="Start from a bundled model, a .pt or a Keras .h5.").field()
    max_disparity: float | None = disparity_scale("--max-disparity", "px that the output 1.0 means. "
                                                                     "[the init's]").field()
    in_channels: int | None = WholeChoice(flag="--in-channels", kind="choice", choices=("1", "3"),
                                          help="1 (gray) or 3 (RGB). [the init's, or 3]").field()
    crop: str = Option(flag="--crop", default="512x256", show_default=True, metavar="WxH",
                       help="Training crop as WxH (width x height, as everywhere), e.g. 512x256.").field()
    batch_size: int = count("--batch", 4).field()
    steps: int | None = count("--steps", help="Optimiser steps.").field()
    epochs: float | None = number("--epochs", minimum=0, min_open=True, help="Passes over the dataset (instead of "
                                                                             "--steps; not with --synthetic "
                                                                             "alone).").field()
    optimizer: str = choice("--optimizer", OPTIMIZERS, default="rmsprop", show_default=True).field()
    lr: float = number("--lr", minimum=MIN_LR, maximum=MAX_LR, default=1e-3, show_default=True).field()
    lr_decay: float = factor("--lr-decay", 1e-6, "With --schedule keras: lr / (1 + decay x step), the paper's "
                                                 "recipe.").field()
    schedule: str = choice("--schedule", SCHEDULES, default="keras", show_default=True).field()
    weight_decay: float = factor("--weight-decay", 0.0).field()
    smoothness_weight: float = factor("--smoothness-weight", 1e-3).field()
    lr_consistency_weight: float = factor("--lr-consistency-weight", 1.0).field()
    distill_weight: float = factor("--distill-weight", 1.0).field()
    seed: int = count("--seed", 0, minimum=0, maximum=MAX_SEED).field()
    device: str = choice("--device", DEVICES, default="auto", show_default=True).field()
    precision: str = choice("--precision", PRECISIONS, default="auto", show_default=True,
                            help="auto: bf16 autocast where the CPU (AVX512-BF16/AMX) or GPU has it, else "
                                 "fp32.").field()
    threads: int | None = replace(THREADS, help="torch intra-op threads.").field()
    checkpoint_every: int = count("--checkpoint-every", 500).field()
    state_dir: Path | None = path("--state-dir", "Where the resumable state lives. [OUTPUT without .pt, + "
                                                 ".train/]").field()
    resume: bool = flag("--resume", "Continue the run whose state is in --state-dir.").field()
    val_format: str | None = choice("--val-format", FORMATS).field()
    val_root: Path | None = path("--val-root", None).field()
    val_max_images: int = count("--val-max-images", 20).field()
    val_synthetic: int | None = count("--val-synthetic", help="Also validate on this many fixed procedural scenes "
                                                              "(seeded apart from training).").field()
    val_every: int = count("--val-every", 500).field()
    log_path: Path | None = path("--log", "CSV log. [OUTPUT without .pt, + .log.csv]").field()
    log_every: int = count("--log-every", 50).field()
    tensorboard: Path | None = path("--tensorboard", "Also log to TensorBoard here.").field()
    name: str | None = Option(flag="--name", kind="name", help="Model name in the metadata. [OUTPUT's "
                                                               "stem]").field()
    overwrite: bool = flag("--overwrite", "Replace an existing OUTPUT, log and state.").field()


FLAGS = {name: spec.flag for name, spec in specs(TrainOptions)}  # a field -> its option (batch_size -> --batch)


@dataclass(frozen=True)
class TrainPlan:
    """Checked options (typed: ints, floats, Paths), the crop, the run's files, and what it reads and writes."""
    options: TrainOptions
    crop_width: int
    crop_height: int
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


def _source_weights(options: TrainOptions) -> None:
    """TrainingError where every source given has weight 0: no batch could be drawn from any (a weight of 0 for
    one of several leaves that one out)."""
    given = [what for what, source in (("synthetic_weight", options.synthetic), ("data_weight", options.format_name),
                                       ("pairs_weight", options.pairs)) if source]
    if given and not any(getattr(options, what) for what in given):
        zeros = ", ".join(f"{FLAGS[what]} 0" for what in given)
        raise TrainingError(f"{zeros}: no batch would come from {'it' if len(given) == 1 else 'any source'}; give "
                            "a training source a weight above 0")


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
    """Options -> the plan: every value checked by its spec (once), then the crop and the rules between options;
    OptionError, InputError or TrainingError naming the first broken one. Pure: reads no file (the files themselves
    are checked by ``run.check_files`` before any work)."""
    options = checked(options)
    width, height = parse_size(options.crop, "--crop")
    check_number(width, "--crop width", minimum=MIN_CROP)
    check_number(height, "--crop height", minimum=MIN_CROP)
    for broken, message in RULES:
        if broken(options):
            raise TrainingError(message)
    _source_weights(options)
    if options.synthetic and options.max_disparity is not None:
        check_scene_disparity(options.max_disparity, width)
    check_suffix(Output("-o", options.output, suffixes=(".pt",)))  # before the log and state are named after it
    stem = options.output.with_suffix("")
    log_path = options.log_path or stem.with_name(stem.name + ".log.csv")
    state_dir = options.state_dir or stem.with_name(stem.name + ".train")
    inputs, outputs = _paths(options, log_path, state_dir)
    return TrainPlan(options, width, height, log_path, state_dir, inputs, outputs)
