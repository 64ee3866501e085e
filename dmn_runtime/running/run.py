"""dmn-infer's run as a library: ``run_plan`` runs what ``plan.plan_infer`` planned (one pair, many pairs here or
on Ray, videos, live streams) and says what it did, line by line, through the caller's ``say``."""
from __future__ import annotations

import contextlib
from dataclasses import replace
from pathlib import Path
from typing import Callable, ContextManager, Iterable, Iterator

from dmn_runtime.errors import DmnError
from dmn_runtime.io.atomic import create_folder, remove_if_empty
from dmn_runtime.io.calibration import StereoCalibration, check_depth_range, read_calibration
from dmn_runtime.io.images import VideoSink, video_fps
from dmn_runtime.model import DisparityModel
from dmn_runtime.running.outputs import Outputs
from dmn_runtime.running.pipeline import RunSummary, already_written, run_pair, run_pairs
from dmn_runtime.running.options import InferOptions
from dmn_runtime.running.plan import InferPlan
from dmn_runtime.validation.messages import one_line, option

Progress = Callable[[Iterable, str, "int | None"], Iterator]


def _load(plan: InferPlan, say: Callable[[str], None]) -> DisparityModel:
    """The model, loaded; its variant said first ('bf16 on OpenVINO: AMX'), then the model and its notes. Many pairs
    run as a pipeline on ``plan.model_streams`` streams: ONNX Runtime's idle threads sleep, leaving the CPU to reading and
    writing. The ray engine's actors load their own models (each choosing on its node's CPU); this one checks the
    model before Ray starts."""
    options, ray = plan.options, plan.options.engine == "ray"
    request = replace(plan.request, provider="cpu") if ray else plan.request
    model = DisparityModel(plan.model, request, threads=options.threads, streams=plan.model_streams,
                           max_disparity=options.max_disparity, busy_wait=plan.source == "pair")
    meta = model.metadata
    say(model.variant.line() + (" (here; each Ray actor chooses on its node)" if ray else ""))
    streams = f", {model.streams} streams" if model.streams > 1 else ""
    confidence = ""
    if plan.outputs.needs_confidence:
        below = "" if options.min_confidence is None else f", pixels below {options.min_confidence:g} invalid"
        how = "the model's own" if model.confident else "left-right check, a batch of 2 per pair"
        confidence = f", confidence on ({how}{below})"
    say(f"model {meta.name} ({meta.trained_on}), max disparity {model.max_disparity:g} px"
        f"{'' if ray else f', provider {model.provider}{streams}'}{confidence}")
    if not ray and model.session.choice.note:
        say(f"note: {model.session.choice.note}")
    if options.max_disparity is None and not meta.max_disparity_certain:
        say(f"note: the stored max disparity is uncertain ({meta.max_disparity_source}); {option('max_disparity')} "
            "overrides it")
    return model


def _source(plan: InferPlan, resources: contextlib.ExitStack,
            stop_on_signals: Callable[[Callable[[str], None]], ContextManager]):
    """Many pairs -> (the pairs, the live source or None): live streams opened (and closed with ``resources``),
    videos checked; a live run's first Ctrl-C, SIGTERM or SIGHUP ends it after the pairs already read."""
    options = plan.options
    if plan.source == "live":
        from dmn_runtime.inputs.live import open_live
        from dmn_runtime.options import DEFAULT_TIMEOUT

        source = resources.enter_context(open_live(list(plan.streams), options.sbs, options.realtime,
                                                   options.timeout or DEFAULT_TIMEOUT))
        resources.enter_context(stop_on_signals(source.stop))
        return source.pairs(options.frames, options.seconds), source
    if plan.source == "videos":
        from dmn_runtime.inputs.pairs import video_pairs

        return video_pairs(Path(options.left), None if options.sbs else Path(options.right)), None
    return list(plan.pairs), None


def _existing(pairs: list, folders: Outputs) -> tuple[list, list[str | None]]:
    """--skip-existing on the ray engine -> (the pairs to run, one entry per pair not run: None for one whose files
    are all there, the line of one with a file that is there but no whole file, kept)."""
    todo, kept = [], []
    for pair in pairs:
        try:
            written = already_written(folders, pair.name)
        except DmnError as error:
            kept.append(f"{one_line(pair.label)}: {error}")
            continue
        if written:
            kept.append(None)
        else:
            todo.append(pair)
    return todo, kept


def _run_on_ray(options: InferOptions, pairs: list, folders: Outputs, *, say: Callable[[str], None],
                progress: Progress, heard: list[str]) -> tuple[RunSummary, str]:
    """The ray engine over image-file pairs -> (RunSummary, the provider the actors ran on); a stop signal's name
    in ``heard`` ends it after the pairs already back."""
    from dmn_runtime.running.ray_engine import RayJob, plan_actors, run_pairs_on_ray

    todo, kept = (list(pairs), []) if not options.skip_existing else _existing(pairs, folders)
    if not todo:  # nothing to run: no cluster to start
        return RunSummary(skipped=kept.count(None), failures=list(filter(None, kept))), options.provider
    job = RayJob(plan_for=lambda cpus, gpus: plan_actors(cpus, gpus, options.provider, options.actors,
                                                         options.threads),
                 model_options=dict(model=options.model, backend=options.backend, precision=options.precision,
                                    max_disparity=options.max_disparity, scale=options.scale),
                 address=options.ray_address, batch=options.batch or 4)
    run = run_pairs_on_ray(todo, folders, job=job, progress=lambda rows: progress(rows, "pairs", len(todo)),
                           note=say, heard=heard)
    run.summary.skipped, run.summary.failures[:0] = kept.count(None), list(filter(None, kept))
    first = "no pair back" if run.first_result_seconds is None else (
        f"first pair back after {run.first_result_seconds:.1f} s (actors start, models load)")
    if not heard:
        say(f"ray: cluster {run.cluster_seconds:.1f} s, {first}, all {len(todo)} after {run.summary.seconds:.1f} s")
    return run.summary, run.provider


def _run_many(plan: InferPlan, model: DisparityModel, outputs: Outputs, pairs, live, *,
              say: Callable[[str], None], progress: Progress, resources: contextlib.ExitStack,
              heard: list[str]) -> int:
    """Many pairs into the output folders (and a --vis video) -> exit code; every failure is said as a line, and a
    run that a signal stopped (its name in ``heard``) says so and exits as the signal (130, 143)."""
    options = plan.options
    sink = None
    if plan.vis_video:
        sink = VideoSink(options.vis, live.fps if live else video_fps(Path(options.left)))
        resources.callback(sink.discard)
    folders = replace(outputs, vis=None) if plan.vis_video else outputs
    created = [made for folder in folders.paths.values() for made in create_folder(folder)]
    try:
        if options.engine == "ray":
            summary, provider = _run_on_ray(options, pairs, folders, say=say, progress=progress, heard=heard)
        else:
            length = None if plan.video else len(pairs)
            summary = run_pairs(model, pairs, folders=folders, scale=options.scale, heard=heard,
                                vis_video=sink, progress=lambda items: progress(items, "pairs", length),
                                skip_existing=options.skip_existing, read_ahead=not options.realtime,
                                on_halt=(lambda: live.stop("an error")) if live else None)
            provider = model.provider
    finally:
        remove_if_empty(created)
    if heard:
        summary.interrupted = heard[0]
        summary.left = None if plan.video else (len(pairs) - summary.done - len(summary.failures)
                                                - summary.skipped)
    summary.failures[:0] = plan.unmatched
    if live:
        live.close()  # the grabbers stop counting
        summary.dropped = live.dropped
        say(live.end_line())
    for message in summary.failures:
        say(f"failed: {message}")
    say(summary.line(provider))
    return summary.exit_code


def _no_progress(items: Iterable, label: str, length: int | None) -> Iterator:
    return iter(items)


def run_plan(plan: InferPlan, *, say: Callable[[str], None], progress: Progress = _no_progress,
             stop_on_signals: Callable[[Callable[[str], None]], ContextManager] = contextlib.nullcontext) -> int:
    """Run ``plan`` -> exit code (0: every pair done, 1: some failed). ``say`` prints each line the run reports,
    ``progress(items, label, length)`` wraps the stream of pairs, and ``stop_on_signals(stop)`` is held around a
    run of many pairs so that a signal ends it through ``stop(name)`` (a live one's source; any other after the
    pairs it took, its summary saying so, and the exit code the signal's). Inputs are read, streams opened and the model
    loaded in this order before any file is written; live captures are released on every path; a
    calibration that leaves no valid depth over the model's disparities is refused before the first pair."""
    options = plan.options
    with contextlib.ExitStack() as resources:
        calibration = (read_calibration(options.calib) if options.calib is not None else None if options.focal is None
                       else StereoCalibration(options.focal, options.baseline))
        one = plan.source == "pair"
        pairs, live = (plan.pairs, None) if one else _source(plan, resources, stop_on_signals)
        heard: list[str] = []  # a live run's stop is its source's (_source); any other ends after the pairs it took
        if not (one or live):
            resources.enter_context(stop_on_signals(heard.append))
        model = _load(plan, say)
        if calibration is not None:  # the output's disparities, in px of the input, reach max disparity / scale
            check_depth_range(calibration, model.max_disparity / options.scale)
        vis_max = model.max_disparity if plan.outputs.vis_max is None else plan.outputs.vis_max
        outputs = replace(plan.outputs, vis_max=vis_max, calibration=calibration)
        if not one:
            return _run_many(plan, model, outputs, pairs, live, say=say, progress=progress, resources=resources,
                             heard=heard)
        disparity = run_pair(model, plan.pairs[0], outputs, scale=options.scale)
        written = ", ".join(str(path) for path in outputs.paths.values())
        say(f"{options.left}: {disparity.shape[1]}x{disparity.shape[0]}, disparity {disparity.min():.2f} .. "
            f"{disparity.max():.2f} px -> {written}")
        return 0
