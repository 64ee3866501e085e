"""dmn-adapt's run of a checked plan (``plan.plan_adapt``): the pairs read and taught (``pairs``), the start chosen
by the no-truth score (``start``), the frozen base run once per pair, the head trained within the budget
(``loop``), and the adapted model written only where it beats its start (or with --force)."""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from dmn_runtime.io.digest import sha256_of
from dmn_runtime.registry import resolve_model

from dmn_export.adapt.pairs import Images, read_pairs, spread, teacher_maps
from dmn_export.adapt.plan import AdaptPlan
from dmn_export.adapt.start import SCORE_PAIRS, choose_init, head_scorer
from dmn_export.errors import TrainingError
from dmn_export.options import Report, check_run_files, hold_state


class NotBetter(TrainingError):
    """The adapted model does not beat its start on the no-truth score: nothing is written."""


def check_files(plan: AdaptPlan) -> None:
    """What an existing output or state allows, before any work (a resumed run replaces what its first part
    wrote)."""
    options = plan.options
    check_run_files([("-o", options.output, True), ("--vis", options.vis, True)], plan.state_path,
                    overwrite=options.overwrite, resume=options.resume)


def _prepared(images: list[Images], bases: list[np.ndarray], teachers: list[np.ndarray]) -> list:
    from dmn_export.adapt.data import prepare_pair

    return [prepare_pair(pair.label, pair.left, pair.right, base, teacher)
            for pair, base, teacher in zip(images, bases, teachers)]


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
    """The run's progress on stderr: on a terminal one line kept up to date (``stream``, ended by ``close``), else a
    line through ``report`` every ``every_s`` seconds of training."""

    def __init__(self, report: Report, budget_s: float, before: float, stream=None, every_s: float = 15.0):
        self.report, self.budget_s, self.before, self.stream, self.every_s = report, budget_s, before, stream, every_s
        self._last = -math.inf

    def __call__(self, progress, parts: dict[str, float]) -> None:
        if self.stream is None and progress.seconds - self._last < self.every_s:
            return
        self._last = progress.seconds
        left = max(0.0, self.budget_s - progress.seconds)
        best = "-" if not math.isfinite(progress.best_score) else f"{progress.best_score:.4f}"
        line = (f"step {progress.step}, {int(left // 60)}:{int(left % 60):02d} left, teacher loss "
                f"{parts['teacher']:.3f} px, photometric {parts['photometric']:.4f}; score {best} "
                f"(start {self.before:.4f})")
        if self.stream is None:
            self.report(line)
            return
        self.stream.write(f"\r{line}\x1b[K")
        self.stream.flush()

    def close(self) -> None:
        """End the terminal's progress line."""
        if self.stream is not None and math.isfinite(self._last):
            self.stream.write("\n")
            self.stream.flush()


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

    printer = StepPrinter(report, budget, before, sys.stderr if sys.stderr.isatty() else None)
    loop = Loop(head, pairs, settings, budget, score, save, printer)
    stop: list[str] = []
    try:
        with hold_state(plan.state_path), signals_stop(stop.append):  # one live run per state
            progress = train(loop, optimizer, progress, lambda: bool(stop))
    finally:
        printer.close()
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
