"""dmn-adapt's run of a checked plan (``plan.plan_adapt``): the pairs read (a bad one reported and skipped), the
teacher's disparity, the start chosen by the no-truth score, the frozen base run once per pair, the head trained
within the budget, and the adapted model written only where it beats its start (or with --force)."""
from __future__ import annotations

import hashlib
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from dmn_runtime.errors import InputError
from dmn_runtime.inputs.pairs import StereoPair, sampled_video_pairs
from dmn_runtime.io.digest import sha256_of
from dmn_runtime.model import DisparityModel, load_model
from dmn_runtime.preprocess import check_pair
from dmn_runtime.registry import BUNDLED, resolve_model
from dmn_runtime.scoring import score_pair
from dmn_runtime.sgbm import sgbm_disparity, sgbm_matcher, sgbm_range
from dmn_runtime.validation.memory import check_memory

from dmn_export.adapt.plan import INIT_AUTO, AdaptPlan
from dmn_export.errors import TrainingError
from dmn_export.options import Report

SCORE_PAIRS = 4  # pairs, spread over the input, that the no-truth score is taken on


class NotBetter(TrainingError):
    """The adapted model does not beat its start on the no-truth score: nothing is written."""


@dataclass(frozen=True)
class Images:
    """A pair read for adaptation: uint8/uint16 H x W[, C] RGB views, the sha256 of each."""
    label: str
    left: np.ndarray
    right: np.ndarray
    sha256: tuple[str, str]


def check_files(plan: AdaptPlan) -> None:
    """What an existing output or state allows, before any work."""
    options = plan.options
    replaces = options.overwrite or options.resume  # a resumed run replaces what its first part wrote
    if Path(options.output).exists() and not replaces:
        raise TrainingError(f"-o {options.output}: exists (give --overwrite to replace it)")
    if options.vis is not None and Path(options.vis).exists() and not replaces:
        raise TrainingError(f"--vis {options.vis}: exists (give --overwrite to replace it)")
    if plan.state_path.exists() and not (options.resume or options.overwrite):
        raise TrainingError(f"{plan.state_path}: a run's state is already there (give --resume to continue it, or "
                            "--overwrite to start again)")
    if options.resume and not plan.state_path.is_file():
        raise TrainingError(f"--resume: no saved state at {plan.state_path}")


def spread(count: int, wanted: int) -> list[int]:
    """Up to ``wanted`` indices of 0 .. count - 1, spread evenly (all of them where there are fewer)."""
    return sorted({int(index) for index in np.linspace(0, count - 1, min(count, wanted)).round()}) if count else []


def _listed(plan: AdaptPlan) -> list[StereoPair]:
    options = plan.options
    if plan.source == "videos":
        right = None if options.sbs else Path(options.right)
        return sampled_video_pairs(Path(options.left), right, options.max_pairs)
    return [plan.pairs[index] for index in spread(len(plan.pairs), options.max_pairs)]


def _digest(pair: StereoPair, views: tuple[np.ndarray, np.ndarray]) -> tuple[str, str]:
    if pair.paths is not None:
        return sha256_of(pair.paths[0]), sha256_of(pair.paths[1])
    return tuple(hashlib.sha256(np.ascontiguousarray(view).tobytes()).hexdigest() for view in views)


def read_pairs(plan: AdaptPlan, report: Report) -> list[Images]:
    """The pairs to adapt on, read; a pair that cannot be read, whose sides differ in size, or that is below the
    minimum is reported and skipped; TrainingError where none is left."""
    for problem in plan.problems:
        report(f"skipped: {problem}")
    read, skipped = [], []
    for pair in _listed(plan):
        try:
            left, right = pair.load()
            check_pair(left, right)
        except InputError as error:
            skipped.append(f"{pair.label}: {error}")
            report(f"skipped: {pair.label}: {error}")
            continue
        read.append(Images(pair.label, left, right, _digest(pair, (left, right))))
    if not read:
        raise TrainingError("no pair to adapt on" + (f" ({skipped[0]})" if skipped else ""))
    largest = max(read, key=lambda images: images.left.shape[0] * images.left.shape[1]).left.shape
    check_memory("inference", largest[1], largest[0], hint="adapt on smaller images")
    return read


TEACHER_MARGIN = 1.25  # the teacher's second pass searches its first pass's 99.5th percentile times this (+16 px)


def sgbm_teacher(left: np.ndarray, right: np.ndarray, max_disparity: float) -> np.ndarray:
    """uint8/uint16 H x W[, C] RGB pair -> StereoSGBM's left-right-checked disparity (float32 H x W px, NaN where it
    has none), in two passes: over [0, max_disparity], then over the range that pass found (rounded up to 16, with
    a margin), because SGBM leaves the first ``range`` columns of every row empty."""
    channels = 1 if left.ndim == 2 else min(left.shape[2], 3)
    views = [view if view.dtype == np.uint8 else (view >> 8).astype(np.uint8) for view in (left, right)]
    first_range = sgbm_range(max_disparity, left.shape[1])
    first = sgbm_disparity(sgbm_matcher(channels, first_range), *views)
    known = first[np.isfinite(first)]
    if not known.size:
        return first
    second_range = sgbm_range(float(np.percentile(known, 99.5)) * TEACHER_MARGIN + 16, left.shape[1])
    return first if second_range >= first_range else sgbm_disparity(sgbm_matcher(channels, second_range), *views)


def teacher_maps(images: list[Images], teacher: str, max_disparity: float) -> list[np.ndarray]:
    """The teacher's disparity of each pair (``sgbm_teacher``), or all-NaN maps with --teacher none."""
    return [sgbm_teacher(pair.left, pair.right, max_disparity) if teacher == "sgbm"
            else np.full(pair.left.shape[:2], np.nan, np.float32) for pair in images]


def base_score(model: DisparityModel, images: list[Images], teachers: list[np.ndarray],
               indices: list[int]) -> tuple[float, list[np.ndarray]]:
    """A model's mean no-truth score on the pairs ``indices`` -> (the score, its disparity of each of them)."""
    maps = [model.predict(images[index].left, images[index].right) for index in indices]
    scores = [score_pair(images[index].left, images[index].right, disparity, teachers[index]).total
              for index, disparity in zip(indices, maps)]
    return float(np.mean(scores)), maps


def choose_init(plan: AdaptPlan, images: list[Images], teachers: list[np.ndarray], indices: list[int],
                report: Report) -> tuple[str, DisparityModel, float]:
    """--init -> (its name as given, the loaded model, its no-truth score); auto: the bundled model that scores
    best, each one's score reported."""
    options = plan.options
    load: Callable[[str], DisparityModel] = lambda name: load_model(  # noqa: E731
        name, provider="cpu", threads=options.threads)
    if options.init != INIT_AUTO:
        model = load(options.init)
        if model.metadata.adaptation is not None:
            raise TrainingError(f"--init {options.init}: already adapted by dmn-adapt; adapt from its start "
                                "(its metadata's adaptation names it) on all the pairs, or --resume its run")
        return options.init, model, base_score(model, images, teachers, indices)[0]
    best = ("", None, math.inf)
    for name in BUNDLED:
        model = load(name)
        score = base_score(model, images, teachers, indices)[0]
        report(f"init {name}: no-truth score {score:.4f}")
        if score < best[2]:
            best = (name, model, score)
    report(f"init: {best[0]} scores best ({best[2]:.4f})")
    return best


def _prepared(images: list[Images], bases: list[np.ndarray], teachers: list[np.ndarray]) -> list:
    from dmn_export.adapt.data import prepare_pair

    return [prepare_pair(pair.label, pair.left, pair.right, base, teacher)
            for pair, base, teacher in zip(images, bases, teachers)]


def head_scorer(pairs: list, teachers: list[np.ndarray], indices: list[int]) -> Callable:
    """-> score(head): the head's mean no-truth score on the pairs ``indices`` (eval mode, no gradients)."""
    import torch

    from dmn_runtime.scoring import score_map

    def score(head) -> float:
        was_training = head.training
        head.eval()
        totals = []
        with torch.no_grad():
            for index in indices:
                pair = pairs[index]
                disparity = head(pair.left, pair.right, pair.base)[0][0, 0].numpy()
                totals.append(score_map(pair.left[0, 0].numpy(), pair.right[0, 0].numpy(), disparity,
                                        teachers[index]).total)
        head.train(was_training)
        return float(np.mean(totals))
    return score


def identity(plan: AdaptPlan, images: list[Images], init: str, init_sha256: str, settings, config) -> dict:
    """What makes a run this run: --resume continues only a state of the same identity."""
    return {"init": init, "init_sha256": init_sha256, "pairs": [list(pair.sha256) for pair in images],
            "teacher": plan.options.teacher, "settings": asdict(settings), "head": asdict(config),
            "minutes": float(plan.options.minutes)}


@dataclass(frozen=True)
class Adapted:
    """A finished run: where the model went (None where it was not written), its start and both scores."""
    output: Path | None
    init: str
    before: float
    after: float
    steps: int
    train_seconds: float
    seconds: float
    stopped_by: str | None


def adapted_metadata(plan: AdaptPlan, base, lineage: dict, images: list[Images]):
    """The adapted model's ModelMetadata: the base's facts, the head's range, the run's lineage."""
    import dataclasses
    import json

    from dmn_runtime.contract import ModelMetadata

    heights_widths = {pair.left.shape[:2] for pair in images}
    native = "x".join(map(str, next(iter(heights_widths))[::-1])) if len(heights_widths) == 1 else "mixed"
    return dataclasses.replace(
        ModelMetadata.from_dict(base.to_dict(), "base"), name=plan.options.name or Path(plan.options.output).stem,
        max_disparity=lineage["head"]["cells"] * float(lineage["head"]["cell_px"]),
        max_disparity_source="the refinement head's range (its cost volume's shifts)", max_disparity_certain=True,
        trained_on=f"{base.name}, adapted by dmn-adapt on {len(images)} pair(s)", native_resolution=native,
        training_config=json.dumps(lineage["settings"], sort_keys=True), training_steps=lineage["steps"],
        init_sha256=lineage["init_sha256"], graph="adapted", bf16_stages=None,
        adaptation=json.dumps(lineage, sort_keys=True))


class StepPrinter:
    """The run's progress on stderr: one line kept up to date on a terminal, a line every ``every_s`` elsewhere."""

    def __init__(self, report: Report, budget_s: float, before: float, live: bool, every_s: float = 15.0):
        self.report, self.budget_s, self.before, self.live, self.every_s = report, budget_s, before, live, every_s
        self._last = -math.inf

    def __call__(self, progress, parts: dict[str, float]) -> None:
        if not self.live and progress.seconds - self._last < self.every_s:
            return
        self._last = progress.seconds
        left = max(0.0, self.budget_s - progress.seconds)
        best = "-" if not math.isfinite(progress.best_score) else f"{progress.best_score:.4f}"
        line = (f"step {progress.step}, {int(left // 60)}:{int(left % 60):02d} left, teacher loss "
                f"{parts['teacher']:.3f} px, photometric {parts['photometric']:.4f}; score {best} "
                f"(start {self.before:.4f})")
        self.report(line)


# Seconds the end of a run needs beyond training and scoring: writing, checking and verifying the model.
FINISH_SECONDS = 8.0


def _budget(plan: AdaptPlan, started: float, step_seconds: float, score_seconds: float) -> float:
    """Training seconds left in --minutes once the setup is done and the finish (the final scoring, the picture,
    writing the model) is set aside; TrainingError where not even one step fits."""
    spent = time.perf_counter() - started
    finish = FINISH_SECONDS + 2 * score_seconds
    budget = plan.seconds - spent - finish
    if budget < step_seconds:
        raise TrainingError(f"--minutes {plan.options.minutes:g} is too short: reading, the teacher and the start "
                            f"took {spent:.0f} s, a training step takes {step_seconds:.1f} s and the finish about "
                            f"{finish:.0f} s; give more --minutes")
    return budget


def _step_seconds(head, strips, settings, give_up: float = math.inf) -> float:
    """Seconds of one training step (forward and backward of ``strips``, no update), measured on the second of two
    (the first pays for the kernels' set-up); inf where the first already took ``give_up`` seconds or more."""
    from dmn_export.adapt.loop import step_loss

    seconds = math.inf
    for attempt in range(2):
        started = time.perf_counter()
        loss, _ = step_loss(head, strips, settings)
        loss.backward()
        head.zero_grad(set_to_none=True)
        seconds = time.perf_counter() - started
        if attempt == 0 and seconds >= give_up:
            return math.inf
    return seconds


def _fastest_threads(head, pairs: list, settings, threads: int | None, report: Report) -> float:
    """Set torch's threads (--threads, or whichever of one and all cores makes a step faster: many threads lose
    to one on a machine that other work keeps busy, and are given up on as soon as their first step is twice as
    slow) -> the seconds of a step."""
    import torch

    from dmn_export.adapt.data import draw_strips

    strips = draw_strips(pairs, np.random.default_rng(0), settings.strips, settings.rows)
    counts = [threads] if threads else sorted({1, torch.get_num_threads()})
    timed: list[tuple[float, int]] = []
    for count in counts:
        torch.set_num_threads(count)
        timed.append((_step_seconds(head, strips, settings, give_up=2 * timed[0][0] if timed else math.inf), count))
    seconds, count = min(timed)
    torch.set_num_threads(count)
    report(f"training on {count} thread{'s' if count > 1 else ''}: {seconds:.2f} s a step")
    return seconds


def _train(plan: AdaptPlan, head, pairs: list, settings, teachers: list[np.ndarray], indices: list[int],
           run_identity: dict, before: float, started: float, report: Report):
    """The head trained within the budget (or what a resumed state leaves of it) -> (Progress, the signal that
    stopped it or None); the state saved every CHECKPOINT_SECONDS and at the end."""
    import sys

    import torch

    from dmn_runtime.running.signals import signals_stop

    from dmn_export.adapt.loop import Loop, Progress, keep_if_better, load_state, save_state, train
    from dmn_export.adapt.prior import fit_prior

    optimizer = torch.optim.Adam(head.parameters(), lr=settings.lr)
    progress, budget = Progress(), None
    if plan.options.resume:
        state = load_state(plan.state_path, run_identity)
        head.load_state_dict(state["head"])
        optimizer.load_state_dict(state["optimizer"])
        progress, budget = Progress(**state["progress"]), state["budget_s"]
        report(f"resumed at step {progress.step} ({progress.seconds:.0f} of {budget:.0f} training seconds)")
    score = head_scorer(pairs, teachers, indices)
    step_seconds = _fastest_threads(head, pairs, settings, plan.options.threads, report)
    if budget is None:
        gain, weight, fitted = fit_prior(head, pairs, teachers, indices)
        report(f"head: matching gain {gain:g}, prior {weight:g} per px around the base (no-truth score {fitted:.4f})")
        timed = time.perf_counter()
        keep_if_better(progress, head, score(head))  # the untrained head: adaptation never ends below it
        budget = _budget(plan, started, step_seconds, time.perf_counter() - timed)
    plan.state_dir.mkdir(parents=True, exist_ok=True)

    def save(now: Progress, optimiser) -> None:
        save_state(plan.state_path, {**run_identity}, head.config, head, optimiser, now, budget)

    loop = Loop(head, pairs, settings, budget, score, save,
                StepPrinter(report, budget, before, sys.stderr.isatty()))
    stop: list[str] = []
    with signals_stop(stop.append):
        progress = train(loop, optimizer, progress, lambda: bool(stop))
    return progress, (stop[0] if stop else None)


def _lineage(plan: AdaptPlan, run_identity: dict, progress, before: float, started: float) -> dict:
    return {**run_identity, "method": METHOD, "steps": progress.step, "train_seconds": round(progress.seconds, 1),
            "seconds": round(time.perf_counter() - started, 1), "score_before": round(before, 6),
            "score_after": round(progress.best_score, 6)}


METHOD = ("refinement head on the frozen base: 1/4-resolution correlation of learnt features with a prior around the "
          "base disparity, full-resolution local refinement and confidence; trained on full-width strips against "
          "the teacher where it has a value, photometric error elsewhere, edge-aware smoothness")


def run_adapt(plan: AdaptPlan, *, report: Report, started: float | None = None) -> Adapted:
    """Run a checked plan: read, teach, choose the start, train, score, and write the adapted model where it beats
    its start (else NotBetter, nothing written, unless --force); the budget counts from ``started``
    (time.perf_counter(), default now)."""
    import torch

    from dmn_export.adapt.export import write_adapted
    from dmn_export.adapt.head import HeadConfig, RefineHead
    from dmn_export.adapt.loop import AdaptSettings

    started, options = time.perf_counter() if started is None else started, plan.options
    check_files(plan)
    if options.threads:
        torch.set_num_threads(options.threads)
    torch.manual_seed(options.seed)
    images = read_pairs(plan, report)
    config, settings = HeadConfig(), AdaptSettings(seed=options.seed)
    teachers = teacher_maps(images, options.teacher, config.max_disparity)
    indices = spread(len(images), SCORE_PAIRS)
    init, base, before = choose_init(plan, images, teachers, indices, report)
    base_file = resolve_model(init)
    pairs = _prepared(images, [base.predict(pair.left, pair.right) for pair in images], teachers)
    run_identity = identity(plan, images, init, sha256_of(base_file), settings, config)
    report(f"adapting {base.metadata.name} on {len(images)} pair(s), teacher {options.teacher}, "
           f"{options.minutes:g} min; no-truth score of the start {before:.4f}")
    head = RefineHead(config).to(memory_format=torch.channels_last)
    progress, stopped_by = _train(plan, head, pairs, settings, teachers, indices, run_identity, before, started, report)
    if stopped_by:
        report(f"{stopped_by}: stopped at step {progress.step}; the best head so far is kept")
    after = progress.best_score
    if not after < before and not options.force:
        raise NotBetter(f"the adapted model scores {after:.4f}, no better than its start {init} ({before:.4f}): "
                        "nothing written (--force writes it anyway)")
    metadata = adapted_metadata(plan, base.metadata, _lineage(plan, run_identity, progress, before, started), images)
    write_adapted(base_file, head, metadata, Path(options.output))
    if options.vis is not None:
        from dmn_export.adapt.picture import write_report

        write_report(Path(options.vis), head, pairs, [images[index] for index in indices], indices, teachers)
    return Adapted(Path(options.output), init, before, after, progress.step, progress.seconds,
                   time.perf_counter() - started, stopped_by)
