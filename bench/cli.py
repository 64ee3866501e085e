"""``dmn-bench``: throughput and latency per resolution, against the paper's claims, with optional baselines."""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import click

from dmn_export.training.config import PRECISIONS  # plain data: no torch at import
from dmn_runtime.cli.common import DEFAULT_TIMEOUT, FiniteFloat, live_options, reports_errors, require_modules
from dmn_runtime.backends.providers import PROVIDER_CHOICES
from dmn_runtime.validation.numbers import MAX_THREADS
from dmn_runtime.backends.providers import PRECISIONS as INFER_PRECISIONS  # PRECISIONS above: training's

from dmn_runtime.registry import PRESETS

COMPARE = ("naive", "torch", "sgbm")
MAX_SECONDS = 3600.0


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--res", "resolutions", multiple=True, metavar="WxH", help="Resolution, repeatable (e.g. 1024x436).")
@click.option("--preset", type=click.Choice([*PRESETS, "all"]), default=None,
              help="The paper's resolutions with their models.")
@click.option("--model", default=None, metavar="NAME|PATH", help="Model for every resolution.")
@click.option("--provider", type=click.Choice(PROVIDER_CHOICES), default="auto", show_default=True)
@click.option("--precision", type=click.Choice(INFER_PRECISIONS), default="fp32", show_default=True,
              help="The dmn rows' precision: fp32 (ONNX Runtime, exact), bf16 or int8 (a dmn-quantize model; both "
                   "OpenVINO, the openvino extra; fp32 with a note where the CPU lacks the instructions).")
@click.option("--batch", "batches", type=click.IntRange(1, 256), multiple=True, help="Batch size, repeatable. [1]")
@click.option("--threads", type=click.IntRange(1, MAX_THREADS), default=None, help="Intra-op threads. [ORT default]")
@click.option("--warmup", type=click.IntRange(0, 10_000), default=3, show_default=True)
@click.option("--iters", type=click.IntRange(1, 1_000_000), default=None, help="Timed calls (instead of --seconds).")
@click.option("--seconds", type=FiniteFloat(0, MAX_SECONDS, min_open=True), default=5.0, show_default=True,
              help="Time each row (or the live input) for this long.")
@click.option("--compare", multiple=True, type=click.Choice(COMPARE),
              help="Extra rows: naive (legacy export of the plain port), torch (eager), sgbm (OpenCV).")
@click.option("--files", is_flag=True,
              help="Also time dmn-infer's pipeline on PNG pairs in a temporary folder (read, run, KITTI PNGs written): "
                   "the dmn-files rows, pairs/s end to end.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None)
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False, path_type=Path), default=None)
@click.option("--no-peak", is_flag=True, help="Skip the numpy SGEMM measurement of the CPU's practical peak.")
@click.option("--profile", "profile_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Also write ONNX Runtime's per-node profile of each resolution here, and print its top nodes.")
@click.option("--train", "train", is_flag=True,
              help="Time training steps instead: samples/s at each --res as the crop WxH (needs the export extra).")
@click.option("--train-precision", "train_precisions", multiple=True,
              type=click.Choice([p for p in PRECISIONS if p != "auto"]),
              help="With --train, repeatable. [fp32 and bf16]")
@live_options
@click.option("--sbs", is_flag=True, help="The one live stream is side-by-side (left half, right half).")
@reports_errors
def main(resolutions, preset, model, provider, precision, batches, threads, warmup, iters, seconds, compare, files,
         json_path, csv_path, no_peak, profile_dir, train, train_precisions, cameras, captures, realtime, timeout,
         sbs) -> None:
    """Measure DenseMapNet's speed per resolution, beside the paper's claims; or on live input (--camera,
    --capture) end to end, capture to disparity, for --seconds or --iters pairs."""
    from dmn_runtime.errors import InputError
    from dmn_runtime.io.atomic import check_writable_file, check_writable_folder

    from dmn_runtime.io.reports import format_table, write_csv, write_json
    from dmn_bench.harness import plan

    live = bool(cameras or captures)
    if live and (resolutions or preset or compare or batches or profile_dir or train or files):
        raise InputError("live input is timed alone: no --res, --preset, --compare, --batch, --profile, --train or "
                         "--files")
    if not live and (realtime or sbs or timeout is not None):
        raise InputError("--realtime, --sbs and --timeout go with live input (--camera, --capture)")
    runs = [] if train or live else plan(resolutions, preset, model)
    for path in (json_path, csv_path):
        if path is not None:
            check_writable_file(path)
    if profile_dir is not None:
        check_writable_folder(profile_dir)
    if train and (compare or preset or profile_dir or model or files):
        raise InputError("--train times training steps alone: no --compare, --preset, --profile, --model or --files")
    if files and set(batches) - {1}:
        raise InputError("--files runs dmn-infer's pipeline, one pair at a time: not with --batch above 1")
    if precision != "fp32" and (train or profile_dir):
        raise InputError(f"--precision {precision} times inference with OpenVINO: not with --train or --profile")
    if train or {"naive", "torch"} & set(compare):
        require_modules("--train" if train else "--compare naive/torch", "export", "onnx", "torch")
    if live:
        report = stream_report(cameras, captures, sbs, realtime, timeout or DEFAULT_TIMEOUT, model, provider,
                               precision, threads, warmup, iters, seconds, not no_peak)
    elif train:
        report = train_report(resolutions or ("512x256",), batches or (4,), train_precisions or ("fp32", "bf16"),
                              provider, threads, warmup, iters, seconds)
    else:
        report = run_all(runs, provider, batches or (1,), threads, warmup, iters, seconds, compare, not no_peak,
                         precision, files)
    if profile_dir:
        report["notes"] += profile_all(runs, provider, threads, profile_dir)
    report["command"] = ["dmn-bench", *sys.argv[1:]]
    click.echo(format_table(report["results"]))
    for note in report["notes"]:
        click.echo(note)
    if json_path:
        write_json(json_path, report)
    if csv_path:
        write_csv(csv_path, report["results"])


def train_report(resolutions, batches, precisions, provider, threads, warmup, iters, seconds) -> dict:
    """dmn-bench --train: training samples/s per crop x batch x precision."""
    from dmn_runtime.errors import InputError
    from dmn_runtime.backends.onnxruntime_session import available_providers, runtime_version

    from dmn_runtime.validation.sizes import parse_size
    from dmn_bench.harness import Budget, machine_info
    from dmn_bench.train_timing import train_rows

    if provider not in ("auto", "cpu", "cuda"):
        raise InputError(f"--train runs in torch: --provider auto, cpu or cuda, not {provider}")
    budget = Budget(warmup=min(warmup, 2), iterations=iters, seconds=seconds)
    crops = [parse_size(resolution, "resolution")[::-1] for resolution in resolutions]
    rows = [row for batch in batches for row in train_rows(crops, batch, precisions, provider, threads, budget)]
    return {"machine": machine_info(runtime_version(), available_providers(), False), "results": rows,
            "notes": ["--train: hz is training samples/s (forward, loss, backward, update) at the crop WxH"]}


def stream_report(cameras, captures, sbs, realtime, timeout, model_name, provider, precision, threads, warmup,
                  iters, seconds, measure_peak) -> dict:
    """dmn-bench on live input: capture -> model -> disparity in memory, for ``seconds`` or ``iters`` pairs; one row,
    its ``extra["stream"]`` the latency capture to disparity and the frames captured and dropped."""
    import numpy as np

    from dmn_runtime import load_model
    from dmn_runtime.inputs.live import open_live, stream_specs
    from dmn_runtime.cli.common import signals_stop
    from dmn_runtime.model import resolve_model
    from dmn_runtime.backends.onnxruntime_session import available_providers, runtime_version

    from dmn_runtime.backends.flops import graph_macs
    from dmn_bench.harness import machine_info, make_row, stream_fields, time_stream
    from dmn_bench.harness import plan

    with open_live(stream_specs(cameras, captures), sbs, realtime, timeout) as source:
        width, height = source.size
        resolution = f"{width}x{height}"
        [(_, name)] = plan((resolution,), None, model_name)
        model = load_model(name, provider=provider, threads=threads, precision=precision)
        frame = np.zeros((height, width, model.metadata.in_channels), np.uint8)
        for _ in range(warmup):
            model.predict(frame, frame)
        with signals_stop(source.stop):
            times = time_stream(model.predict, source.pairs(iters, None if iters else seconds))
    label, notes = _variant(model)
    # e2e_hz: disparities out of the live path per second, from the gaps between them
    row = make_row(resolution, 1, model.provider, threads or os.cpu_count(), label, model.metadata.name,
                   times.predict_seconds, np.diff(times.done_at) if len(times.done_at) > 1 else None,
                   graph_macs(resolve_model(name), 1, model.metadata.in_channels, height, width))
    stream = stream_fields(times, source.captured, source.dropped, realtime, source.max_skew)
    row.extra["stream"] = {"source": source.label, "sbs": sbs, **stream, "end": source.end}
    note = (f"stream{' (realtime)' if realtime else ''}: {stream['pairs']} pairs in {stream['seconds']:.1f} s "
            f"({stream['pairs_per_second']:.2f} pairs/s), {source.dropped} frames dropped; latency capture to "
            f"disparity p50 {stream['latency_p50_ms']:.1f}, p90 {stream['latency_p90_ms']:.1f}, p99 "
            f"{stream['latency_p99_ms']:.1f}, max {stream['latency_max_ms']:.1f} ms; {source.end_line()}")
    return {"machine": machine_info(runtime_version(), available_providers(), measure_peak),
            "results": [row.as_dict()], "notes": [*notes, note]}


def run_all(runs, provider, batches, threads, warmup, iters, seconds, compare, measure_peak,
            precision="fp32", files=False) -> dict:
    """Time every (resolution, model) x batch, with the baselines of ``compare`` (and with ``files``, dmn-infer's
    pipeline on PNG files) in the same rounds; the dmn rows in ``precision`` (variant ``dmn`` for fp32,
    ``dmn-<precision>`` otherwise)."""
    from dmn_runtime import load_model
    from dmn_runtime.model import resolve_model
    from dmn_runtime.backends.onnxruntime_session import available_providers, runtime_version

    from dmn_runtime.backends.flops import graph_macs
    from dmn_bench.harness import Budget, machine_info, make_row, time_alternating

    budget = Budget(warmup=warmup, iterations=iters, seconds=seconds)
    rows, notes = [], []
    reported_threads = threads or os.cpu_count()
    with tempfile.TemporaryDirectory(prefix="dmn-bench-") as scratch:
        for resolution, model_name in runs:
            width, height = (int(part) for part in resolution.split("x"))
            model = load_model(model_name, provider=provider, threads=threads, precision=precision)
            label, model_notes = _variant(model)
            notes += model_notes
            name, channels = model.metadata.name, model.metadata.in_channels
            macs = {"dmn": graph_macs(resolve_model(model_name), 1, channels, height, width)}
            baselines = {}
            if "naive" in compare:
                from dmn_bench.baselines import export_naive

                naive_path = export_naive(name, Path(scratch) / f"{name}-naive.onnx")
                baselines["naive"] = load_model(naive_path, provider=provider, threads=threads)
                macs["naive"] = graph_macs(naive_path, 1, channels, height, width)
            files_run = None
            if files:
                from dmn_bench.files_timing import PAIRS_PER_CALL, files_call

                folder = Path(tempfile.mkdtemp(prefix=f"files-{name}-{resolution}-", dir=scratch))
                # As dmn-infer loads it for many pairs (idle threads sleep), beside the fastest model alone.
                piped = load_model(model_name, provider=provider, threads=threads, precision=precision,
                                   busy_wait=False)
                files_run = files_call(piped, width, height, folder)
            for batch in batches:
                calls, providers = _calls(model, baselines, compare, batch, channels, height, width, threads)
                if files_run is not None:
                    calls["files"] = files_run
                times = time_alternating(calls, budget)
                batch_rows = {}
                for variant in (v for v in ("dmn", *COMPARE) if v in times):
                    sgbm = variant == "sgbm"  # one pair at a time, OpenCV's own threads
                    batch_rows[variant] = make_row(
                        resolution, 1 if sgbm else batch, providers[variant],
                        cv2_threads() if sgbm else reported_threads,
                        label if variant == "dmn" else variant, "StereoSGBM" if sgbm else name, times[variant],
                        times["dmn_end_to_end"] if variant == "dmn" else None,
                        macs.get("naive" if variant == "torch" else variant))
                rows += batch_rows.values()
                if files_run is not None:
                    files_row = make_row(resolution, 1, model.provider, reported_threads, f"{label}-files", name,
                                         times["files"] / PAIRS_PER_CALL, None, None)
                    files_row.extra = {"pairs_per_call": PAIRS_PER_CALL, "output": "KITTI 16-bit PNG"}
                    rows.append(files_row)
                    notes.append(f"{resolution}: dmn-infer's pipeline on PNG files ({label}) runs at "
                                 f"{files_row.hz:.2f} pairs/s, {100 * files_row.hz / batch_rows['dmn'].hz:.0f} % of "
                                 "the model alone")
                if "sgbm" in batch_rows:
                    notes.append(f"{resolution} batch {batch}: {label} runs at "
                                 f"{batch_rows['dmn'].hz / batch_rows['sgbm'].hz:.2f}x StereoSGBM's throughput")
                if "naive" in batch_rows:
                    which = "" if label == "dmn" else f" ({label})"
                    notes.append(f"{resolution} batch {batch}: the exported model{which} runs at "
                                 f"{batch_rows['dmn'].hz / batch_rows['naive'].hz:.2f}x the naive export's throughput")
    machine = machine_info(runtime_version(), available_providers(), measure_peak)
    if machine["numpy_sgemm_gflops"]:
        best = max((row.gflops_achieved or 0) for row in rows)
        notes.append(f"practical CPU peak (numpy SGEMM): {machine['numpy_sgemm_gflops']:.0f} GFLOP/s; best row "
                     f"reaches {best:.1f} GFLOP/s ({100 * best / machine['numpy_sgemm_gflops']:.0f}%)")
    return {"machine": machine, "results": [row.as_dict() for row in rows], "notes": notes}


def profile_all(runs, provider, threads, folder: Path, iterations: int = 5) -> list[str]:
    """Profile each (resolution, model) at batch 1 into ``folder``; -> notes naming the slowest nodes."""
    import shutil

    import numpy as np

    from dmn_runtime import load_model
    from dmn_runtime.io.atomic import create_folder

    from dmn_bench.harness import profile_summary

    create_folder(folder)
    notes = []
    for resolution, model_name in runs:
        width, height = (int(part) for part in resolution.split("x"))
        model = load_model(model_name, provider=provider, threads=threads, profile=True)
        frame = np.random.default_rng(0).random((1, model.metadata.in_channels, height, width), dtype=np.float32)
        for _ in range(iterations):
            model.run_arrays(frame, frame)
        target = folder / f"{model.metadata.name}-{resolution}.json"
        shutil.move(model.session.end_profiling(), target)
        top = ", ".join(f"{node} ({op}) {ms:.1f} ms" for node, op, ms in profile_summary(str(target), iterations))
        notes.append(f"profile {resolution} -> {target}; slowest nodes per run: {top}")
    return notes


def _calls(model, baselines, compare, batch, channels, height, width, threads):
    """The callables to time for one batch size, and the provider each really runs on."""
    import numpy as np

    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (height, width, channels), np.uint8) for _ in range(2 * batch)]
    lefts, rights = images[:batch], images[batch:]
    arrays = [rng.random((batch, channels, height, width), dtype=np.float32) for _ in range(2)]
    calls = {"dmn": lambda: model.run_arrays(*arrays), "dmn_end_to_end": lambda: model.predict_batch(lefts, rights)}
    providers = {"dmn": model.provider}
    if "naive" in baselines:
        naive = baselines["naive"]
        calls["naive"], providers["naive"] = (lambda: naive.run_arrays(*arrays)), naive.provider
    if "torch" in compare:
        from dmn_bench.baselines import torch_eager

        run = torch_eager(model.metadata.name, threads)
        calls["torch"], providers["torch"] = (lambda: run(*arrays)), "torch-cpu"
    if "sgbm" in compare:
        from dmn_runtime.sgbm import SGBM_DISPARITIES, sgbm_disparity, sgbm_matcher, sgbm_range

        matcher = sgbm_matcher(channels, sgbm_range(SGBM_DISPARITIES, width))
        calls["sgbm"], providers["sgbm"] = (lambda: sgbm_disparity(matcher, lefts[0], rights[0])), "opencv"
    return calls, providers


def _variant(model) -> tuple[str, list[str]]:
    """The dmn rows' variant, by the precision that runs (fp32 where the CPU lacks the instructions of the one
    asked for), and the session's note that says so."""
    label = "dmn" if model.precision == "fp32" else f"dmn-{model.precision}"
    return label, [f"note: {model.session.choice.note}"] if model.session.choice.note else []


def cv2_threads() -> int:
    import cv2

    return cv2.getNumThreads()
