"""dmn-bench's runs: a checked plan -> its report ({"machine", "results": rows, "notes"}); no printing here."""
from __future__ import annotations

import os
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable

from dmn_runtime.options import DEFAULT_TIMEOUT
from dmn_runtime.extras import require_modules
from dmn_runtime.validation.memory import check_memory
from dmn_runtime.validation.paths import check_paths
from dmn_runtime.io.scratch import Scratch

from dmn_bench.harness import Row, machine_info, make_row, time_alternating
from dmn_bench.plan import COMPARE, BenchPlan, Run
from dmn_bench.profiling import profile_all

LIVE_HINT = "the live frames are too large to time on this machine"


def run_bench(plan: BenchPlan, say: Callable[[str], None] = lambda line: None) -> dict:
    """Check every path and the extras the plan needs, then time it -> the report; ``say`` gets each model's variant
    line as it is loaded ('sintel at 1024x436: bf16 on OpenVINO: AMX'), the first lines of the run."""
    check_paths(plan.inputs, plan.outputs)
    options = plan.options
    if plan.mode == "train" or {"naive", "torch"} & set(options.compare):
        require_modules("--train" if plan.mode == "train" else "--compare naive/torch", "export", "onnx", "torch")
    if plan.mode == "train":
        report = train_report(plan)
    else:
        report = (stream_report if plan.mode == "live" else rows_report)(plan, say)
    if options.profile_dir:
        report["profiles"], notes = profile_all(plan)
        report["notes"] += notes
    return report


def _machine(plan: BenchPlan, measure_peak: bool) -> dict:
    import importlib.metadata

    from dmn_runtime.backends.onnxruntime_session import AVAILABLE_PROVIDERS, runtime_version

    machine = machine_info(runtime_version(), list(AVAILABLE_PROVIDERS), measure_peak)
    try:
        machine["openvino"] = importlib.metadata.version("openvino")
    except importlib.metadata.PackageNotFoundError:
        machine["openvino"] = None
    return machine


def train_report(plan: BenchPlan) -> dict:
    """dmn-bench --train: training samples/s per crop x batch x precision."""
    from dmn_bench.train_timing import train_precisions, train_rows

    options = plan.options
    crops = [(run.height, run.width) for run in plan.runs]
    device, precisions, notes = train_precisions(options.train_precisions, options.provider)
    rows = [row for batch in plan.batches for row in train_rows(
        crops, batch=batch, precisions=precisions, device=device, threads=options.threads, budget=plan.budget)]
    return {"machine": _machine(plan, False), "results": rows,
            "notes": [*notes, "--train: hz is training samples/s (forward, loss, backward, update) at the crop WxH"]}


def _macs(model, height: int, width: int) -> int:
    """A loaded model's multiply-accumulates per frame at height x width, counted by its session from the file it
    runs (OpenVINO: from its own graph, no second session; ONNX Runtime: ``flops.node_macs``)."""
    return sum(count for _, count in model.session.macs((1, model.metadata.in_channels, height, width)).values())


def stream_report(plan: BenchPlan, say: Callable[[str], None]) -> dict:
    """dmn-bench on live input: capture -> model -> disparity in memory, for --seconds or --iters pairs; one row,
    its ``extra["stream"]`` the latency capture to disparity and the frames captured and dropped."""
    import numpy as np

    from dmn_runtime import load_model
    from dmn_runtime.running.signals import signals_stop
    from dmn_runtime.inputs.live import open_live, stream_specs

    from dmn_bench.harness import stream_fields, time_stream
    from dmn_bench.plan import plan_runs
    from dmn_bench.variants import label as variant_label

    options = plan.options
    with open_live(stream_specs(options.cameras, options.captures), options.sbs, options.realtime,
                   options.timeout or DEFAULT_TIMEOUT) as source:
        width, height = source.size
        check_memory("inference", width, height, hint=LIVE_HINT)
        [run] = plan_runs((f"{width}x{height}",), None, options.model)
        model = load_model(run.model, provider=options.provider, backend=options.backend, precision=options.precision,
                           threads=options.threads)
        say(f"{run.model} at {run.resolution}: {model.variant.line()}")
        frame = np.zeros((height, width, model.metadata.in_channels), np.uint8)
        for _ in range(plan.budget.warmup):
            model.predict(frame, frame)
        with signals_stop(source.stop):
            times = time_stream(model.predict, source.pairs(options.iters, None if options.iters else plan.budget.seconds))
    label, notes = variant_label(model), [f"note: {model.session.choice.note}"] * bool(model.session.choice.note)
    # e2e_hz: disparities out of the live path per second, from the gaps between them
    row = make_row(run.resolution, times.predict_seconds, batch=1, provider=model.provider,
                   threads=options.threads or os.cpu_count(), variant=label, model=model.metadata.name,
                   end_to_end=np.diff(times.done_at) if len(times.done_at) > 1 else None,
                   macs_per_frame=_macs(model, height, width))
    stream = stream_fields(times, source.captured, source.dropped, options.realtime, source.max_skew)
    row.extra["stream"] = {"source": source.label, "sbs": options.sbs, **stream, "end": source.end}
    note = (f"stream{' (realtime)' if options.realtime else ''}: {stream['pairs']} pairs in {stream['seconds']:.1f} s "
            f"({stream['pairs_per_second']:.2f} pairs/s), {source.dropped} frames dropped; latency capture to "
            f"disparity p50 {stream['latency_p50_ms']:.1f}, p90 {stream['latency_p90_ms']:.1f}, p99 "
            f"{stream['latency_p99_ms']:.1f}, max {stream['latency_max_ms']:.1f} ms; {source.end_line()}")
    return {"machine": _machine(plan, not options.no_peak), "results": [row.as_dict()], "notes": [*notes, note]}


def rows_report(plan: BenchPlan, say: Callable[[str], None]) -> dict:
    """Time every run x batch, with the baselines of --compare (and with --files, dmn-infer's pipeline on PNG
    files) in the same rounds; the dmn rows in the variant --backend and --precision choose (``variants``)."""
    rows, notes = [], []
    with Scratch("bench") as scratch:
        for run in plan.runs:
            run_rows, run_notes = _time_run(plan, run, Path(scratch), say)
            rows += run_rows
            notes += run_notes
    machine = _machine(plan, not plan.options.no_peak)
    if machine["numpy_sgemm_gflops"]:
        best = max((row.gflops_achieved or 0) for row in rows)
        notes.append(f"practical CPU peak (numpy SGEMM): {machine['numpy_sgemm_gflops']:.0f} GFLOP/s; best row "
                     f"reaches {best:.1f} GFLOP/s ({100 * best / machine['numpy_sgemm_gflops']:.0f}%)")
    return {"machine": machine, "results": [row.as_dict() for row in rows], "notes": notes}


def _time_run(plan: BenchPlan, run: Run, scratch: Path, say: Callable[[str], None]) -> tuple[list[Row], list[str]]:
    """One run's rows (every batch size, every variant and baseline) and notes."""
    from dmn_runtime import load_model

    from dmn_bench.variants import load_variants

    options = plan.options
    timed, notes = load_variants(options, run.model, run.width, run.height, say, batches=plan.batches)
    default = timed[0].model
    name, channels = default.metadata.name, default.metadata.in_channels
    macs = {"dmn": _macs(default, run.height, run.width)}  # the file it runs
    baselines = {}
    if "naive" in options.compare:
        from dmn_bench.baselines import export_naive

        naive_path = export_naive(name, scratch / f"{name}-naive.onnx")
        baselines["naive"] = load_model(naive_path, provider=options.provider, backend="onnxruntime",
                                        precision="fp32", threads=options.threads)
        macs["naive"] = _macs(baselines["naive"], run.height, run.width)
    files_run = _files_call(plan, run, scratch, name) if options.files else None
    rows = []
    with ThreadPoolExecutor(max(entry.model.streams for entry in timed), thread_name_prefix="dmn-bench") as pool:
        for batch in plan.batches:
            calls, providers = _calls(timed, baselines, options.compare, batch, (channels, run.height, run.width),
                                      options.threads, pool)
            if files_run is not None:
                calls["files"] = files_run
            times = time_alternating(calls, plan.budget)
            batch_rows = _batch_rows(plan, run, batch, times, providers, timed, macs)
            rows += batch_rows.values()
            if files_run is not None:
                files_row, note = _files_row(plan, run, default, times["files"], batch_rows[timed[0].label])
                rows.append(files_row)
                notes.append(note)
            notes += _comparisons(run.resolution, batch, timed[0].label, batch_rows)
    return rows, notes


def _batch_rows(plan: BenchPlan, run: Run, batch: int, times: dict, providers: dict, timed: list,
                macs: dict) -> dict[str, Row]:
    """One batch size's timings -> a row per variant (the default's first, then --compare's order)."""
    threads = plan.options.threads or os.cpu_count()
    rows = {}
    for entry in timed:
        model = entry.model
        row = make_row(run.resolution, times[entry.label], batch=batch, streams=model.streams,
                       provider=providers[entry.label], threads=threads, variant=entry.label,
                       model=model.metadata.name, end_to_end=times["end_to_end"] if entry.default else None,
                       macs_per_frame=macs["dmn"])
        row.backend, row.precision = model.backend, model.precision
        row.extra = {"default": entry.default, "choice": model.variant.line(),
                     **({"accuracy": vars(entry.accuracy)} if entry.accuracy else {})}
        rows[entry.label] = row
    for variant in (v for v in COMPARE if v in times):
        sgbm = variant == "sgbm"  # one pair at a time, OpenCV's own threads
        rows[variant] = make_row(
            run.resolution, times[variant], batch=1 if sgbm else batch, provider=providers[variant],
            threads=cv2_threads() if sgbm else threads, variant=variant, model="StereoSGBM" if sgbm else
            timed[0].model.metadata.name, macs_per_frame=macs.get("naive" if variant == "torch" else variant))
    return rows


def _comparisons(resolution: str, batch: int, label: str, rows: dict[str, Row]) -> list[str]:
    """Notes: how each dmn row's throughput compares with StereoSGBM's, and the default's with the naive export's."""
    notes = []
    if "sgbm" in rows:
        notes += [f"{resolution} batch {batch}: {name}{' (the default)' if name == label else ''} runs at "
                  f"{row.hz / rows['sgbm'].hz:.2f}x StereoSGBM's throughput"
                  for name, row in rows.items() if name.startswith("dmn")]
    if "naive" in rows:
        which = "" if label == "dmn" else f" ({label})"
        notes.append(f"{resolution} batch {batch}: the exported model{which} runs at "
                     f"{rows[label].hz / rows['naive'].hz:.2f}x the naive export's throughput")
    return notes


def _files_call(plan: BenchPlan, run: Run, scratch: Path, name: str):
    """dmn-infer's pipeline over PNG pairs of the run's size, as dmn-infer loads the model for many pairs (idle
    threads sleep, --streams as given)."""
    from dmn_runtime import load_model

    from dmn_bench.files_timing import files_call

    options = plan.options
    folder = Path(tempfile.mkdtemp(prefix=f"files-{name}-{run.resolution}-", dir=scratch))
    piped = load_model(run.model, provider=options.provider, backend=options.backend, precision=options.precision,
                       threads=options.threads, streams=options.streams, busy_wait=False)
    return files_call(piped, width=run.width, height=run.height, folder=folder)


def _files_row(plan: BenchPlan, run: Run, model, seconds, dmn: Row) -> tuple[Row, str]:
    """The files pipeline's row (pairs/s end to end) and the note comparing it with the model alone."""
    from dmn_bench.files_timing import PAIRS_PER_CALL
    from dmn_bench.variants import label

    row = make_row(run.resolution, seconds / PAIRS_PER_CALL, batch=1, provider=model.provider,
                   threads=plan.options.threads or os.cpu_count(), variant=f"{label(model)}-files",
                   model=model.metadata.name)
    row.streams = model.streams  # the pipeline's streams; its hz is pairs/s end to end, over all of them
    row.extra = {"pairs_per_call": PAIRS_PER_CALL, "output": "KITTI 16-bit PNG"}
    return row, (f"{run.resolution}: dmn-infer's pipeline on PNG files ({label(model)}) runs at {row.hz:.2f} pairs/s, "
                 f"{100 * row.hz / dmn.hz:.0f} % of the model alone")


def _calls(timed: list, baselines: dict, compare: tuple[str, ...], batch: int, size: tuple[int, int, int],
           threads: int | None, pool):
    """The callables to time for one batch size (each dmn model on all its streams at once), and the provider each
    really runs on."""
    import numpy as np

    from dmn_bench.variants import timed_call

    channels, height, width = size
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (height, width, channels), np.uint8) for _ in range(2 * batch)]
    lefts, rights = images[:batch], images[batch:]
    arrays = [rng.random((batch, channels, height, width), dtype=np.float32) for _ in range(2)]
    calls, providers = {}, {}
    for entry in timed:
        model = entry.model
        calls[entry.label] = timed_call(model, lambda stream, model=model: model.run_arrays(*arrays, stream), pool)
        providers[entry.label] = model.provider
    default = timed[0].model
    calls["end_to_end"] = timed_call(default, lambda stream: default.predict_batch(lefts, rights, stream=stream), pool)
    if "naive" in baselines:
        naive = baselines["naive"]
        calls["naive"], providers["naive"] = (lambda: naive.run_arrays(*arrays)), naive.provider
    if "torch" in compare:
        from dmn_bench.baselines import torch_eager

        run = torch_eager(default.metadata.name, threads)
        calls["torch"], providers["torch"] = (lambda: run(*arrays)), "torch-cpu"
    if "sgbm" in compare:
        from dmn_runtime.sgbm import SGBM_DISPARITIES, sgbm_disparity, sgbm_matcher, sgbm_range

        matcher = sgbm_matcher(channels, sgbm_range(SGBM_DISPARITIES, width))
        calls["sgbm"], providers["sgbm"] = (lambda: sgbm_disparity(matcher, lefts[0], rights[0])), "opencv"
    return calls, providers


def cv2_threads() -> int:
    import cv2

    return cv2.getNumThreads()
