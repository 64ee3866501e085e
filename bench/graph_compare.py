"""Two exports of one model side by side, in both CPU backends (docs/PERFORMANCE.md, "Graph work").

    python -m dmn_bench.graph_compare OLD.onnx NEW.onnx --res 1024x436 --seconds 120 --profile

times each file in ONNX Runtime (its CPU provider, as ``--backend onnxruntime --precision fp32`` runs it) and in
OpenVINO f32 (compiled at the frame's shape with the identity MaxPool bypassed, as the runtime's OpenVINO session
runs it), the four in alternating rounds (``harness.time_alternating``: a shared machine's slow minutes fall on all
of them), on one random pair; it prints the median Hz of each and NEW's rate over OLD's per backend. ``--profile``
adds the ten costliest layers of each file in each backend: ms per frame (the mean over ``--runs`` profiled runs;
OpenVINO's after one left out), the share of the frame (of the layers' sum) and, for ONNX Runtime's convolutions,
the multiply-accumulates its trace's shapes give (a blocked-layout node counts its padded channels).
"""
from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import click
import numpy as np

from dmn_runtime.backends.openvino_session import _bypass_identity_pools, compile_on_cpu
from dmn_runtime.backends.profile import node_macs, read_trace
from dmn_runtime.cli.common import COMMAND_SETTINGS, options_of, reports_errors
from dmn_runtime.extras import require_modules
from dmn_runtime.contract import ModelMetadata
from dmn_runtime.errors import InputError
from dmn_runtime.model import load_model
from dmn_runtime.options import THREADS, Option, checked, flag, number, path
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.sizes import parse_size
from dmn_runtime.io.scratch import Scratch

from dmn_bench.harness import Budget, time_alternating
from dmn_bench.plan import seconds_option

BACKENDS = ("ONNX Runtime", "OpenVINO f32")
MAX_ROUNDS, MAX_RUNS = 1000, 100  # --rounds, --runs
Layer = tuple[str, str, float, float | None]  # name, op, ms per frame, GMAC per frame (None: not known)


def onnxruntime_session(path: Path, threads: int | None, profile_dir: str | None = None):
    """The ONNX Runtime CPU session of ``path`` (``profile_dir``: tracing into it)."""
    import onnxruntime

    options = onnxruntime.SessionOptions()
    if threads:
        options.intra_op_num_threads = threads
    if profile_dir is not None:
        options.enable_profiling = True
        options.profile_file_prefix = str(Path(profile_dir) / "profile")
    return onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def openvino_request(path: Path, shape: tuple[int, ...], threads: int | None, profile: bool = False):
    """An infer request of ``path`` compiled in f32 at ``shape`` [N, C, H, W], identity MaxPool bypassed."""
    import openvino

    core = openvino.Core()
    model = core.read_model(str(path))
    _bypass_identity_pools(model)
    model.reshape({"left": list(shape), "right": list(shape)})
    config = {"PERFORMANCE_HINT": "LATENCY", "INFERENCE_PRECISION_HINT": "f32"}
    if threads:
        config["INFERENCE_NUM_THREADS"] = threads
    if profile:
        config["PERF_COUNT"] = "YES"
    return compile_on_cpu(core, model, config).create_infer_request()


def runners(path: Path, inputs: dict[str, np.ndarray], threads: int | None) -> list[Callable[[], np.ndarray]]:
    """``path`` -> its call in each of BACKENDS: () -> disparity float32 [N, 1, H, W] px."""
    session = onnxruntime_session(path, threads)
    request = openvino_request(path, inputs["left"].shape, threads)
    return [lambda: session.run(None, inputs)[0], lambda: request.infer(inputs)[0]]


def onnxruntime_layers(path: Path, inputs: dict[str, np.ndarray], threads: int | None, runs: int) -> list[Layer]:
    """Every node's mean time over ``runs`` profiled runs of ``path`` (ONNX Runtime's trace, read by the runtime's
    one reader: ``profile.read_trace``), costliest first; a convolution's GMAC from its shapes (``node_macs``)."""
    with Scratch("graph") as scratch:
        session = onnxruntime_session(path, threads, scratch)
        for _ in range(runs):
            session.run(None, inputs)
        traced = read_trace(Path(session.end_profiling()))
    totals, kinds = defaultdict(float), {}
    for event in (event for run in traced for event in run):
        totals[event.name] += event.microseconds / 1000 / runs
        kinds[event.name] = (event.op, node_macs(event.op, event.inputs, event.outputs) / 1e9
                             if event.op == "Conv" else None)
    return sorted(((name, kinds[name][0], ms, kinds[name][1]) for name, ms in totals.items()), key=lambda x: -x[2])


def openvino_layers(path: Path, inputs: dict[str, np.ndarray], threads: int | None, runs: int) -> list[Layer]:
    """Every executed layer's mean time over ``runs`` runs of ``path`` after one left out (PERF_COUNT)."""
    request = openvino_request(path, inputs["left"].shape, threads, profile=True)
    request.infer(inputs)
    totals, kinds = defaultdict(float), {}
    for _ in range(runs):
        request.infer(inputs)
        for info in request.profiling_info:
            if info.status == info.Status.EXECUTED:
                totals[info.node_name] += info.real_time.total_seconds() * 1000 / runs
                kinds[info.node_name] = f"{info.node_type} ({info.exec_type})"
    return sorted(((name, kinds[name], ms, None) for name, ms in totals.items()), key=lambda x: -x[2])


def layer_table(title: str, layers: list[Layer], top: int = 10) -> list[str]:
    """Markdown lines: the ``top`` layers (ms, GMAC, GFLOP/s, share) and the rest in one row."""
    total = sum(ms for _, _, ms, _ in layers)
    lines = [f"{title}: {len(layers)} layers, {total:.1f} ms summed", "",
             "| layer | op | ms / frame | GMAC | GFLOP/s | share % |", "| --- | --- | ---: | ---: | ---: | ---: |"]
    for name, op, ms, gmac in layers[:top]:
        rate = f"{2 * gmac / ms * 1000:.1f}" if gmac else "-"
        lines.append(f"| `{name}` | {op} | {ms:.1f} | {f'{gmac:.3f}' if gmac else '-'} | {rate} | "
                     f"{100 * ms / total:.1f} |")
    rest = sum(ms for _, _, ms, _ in layers[top:])
    return lines + [f"| {len(layers) - top} more | | {rest:.1f} | | | {100 * rest / total:.1f} |", ""]


def random_pair(metadata: ModelMetadata, width: int, height: int) -> dict[str, np.ndarray]:
    """A random left image and its copy shifted 7 px, float32 [1, C, H, W] in [0, 1]."""
    left = np.random.default_rng(0).random((1, metadata.in_channels, height, width), dtype=np.float32)
    return {"left": left, "right": np.ascontiguousarray(np.roll(left, -7, axis=3))}


def check_one_model(old: tuple[Path, ModelMetadata], new: tuple[Path, ModelMetadata],
                    names: tuple[str, str] = ("OLD", "NEW")) -> ModelMetadata:
    """(OLD, its metadata) and (NEW, its) -> OLD's metadata; InputError naming the two arguments (``names``), before
    any timing, unless both are exports of one model: its weights (their source's sha256) and so its input
    channels (graph_compare's OLD and NEW, portability's DYNAMIC and STATIC)."""
    (_, old_meta), (_, new_meta) = old, new
    if (old_meta.source_sha256, old_meta.in_channels) != (new_meta.source_sha256, new_meta.in_channels):
        shown = [f"{one_line(path)} is {one_line(meta.name)} ({meta.in_channels} input channel"
                 f"{'s' * (meta.in_channels > 1)}, weights {meta.source_sha256[:12]})"
                 for path, meta in (old, new)]
        raise InputError(f"{names[0]} and {names[1]} are not exports of one model: {shown[0]}, {shown[1]}")
    return old_meta


@dataclass(frozen=True, kw_only=True)
class CompareOptions:
    """The command line, each option declared once (``dmn_runtime.options``): the click command is built from this
    record and ``main`` checks it once (``options.checked``)."""
    old: Path = path("OLD", "", required=True).field()
    new: Path = path("NEW", "", required=True).field()
    res: str = Option(flag="--res", default="1024x436", show_default=True, metavar="WxH").field()
    seconds: float = seconds_option("Time the four runners for this long in all.", default=60.0).field()
    rounds: int = number("--rounds", minimum=1, maximum=MAX_ROUNDS, whole=True, default=10, show_default=True).field()
    threads: int | None = replace(THREADS, help="Intra-op threads. [each backend's default]").field()
    profile: bool = flag("--profile", "Also print each file's ten costliest layers in each backend.").field()
    runs: int = number("--runs", minimum=1, maximum=MAX_RUNS, whole=True, default=8, show_default=True,
                       help="Profiled runs.").field()


@click.command(**COMMAND_SETTINGS)
@options_of(CompareOptions)
@reports_errors
def main(**given) -> None:
    """OLD.onnx and NEW.onnx (two exports of one model) timed side by side in ONNX Runtime and OpenVINO f32."""
    # The inputs first, with or without the openvino extra: every value, --res, then both files through the
    # runtime's load check (a file that is not a model is one line, not a traceback).
    options = checked(CompareOptions(**given))
    old, new, seconds, rounds, threads = options.old, options.new, options.seconds, options.rounds, options.threads
    width, height = parse_size(options.res, "--res")
    metadata = check_one_model(*((path, load_model(path, provider="cpu").metadata) for path in (old, new)))
    require_modules("dmn_bench.graph_compare", "openvino", "openvino")
    inputs = random_pair(metadata, width, height)
    calls = dict(zip([f"{backend}, {kind}" for kind in ("old", "new") for backend in BACKENDS],
                     runners(old, inputs, threads) + runners(new, inputs, threads)))
    difference = max(float(np.abs(calls[f"{backend}, new"]() - calls[f"{backend}, old"]()).max())
                     for backend in BACKENDS)
    times = time_alternating(calls, Budget(warmup=1, seconds=seconds), rounds=rounds)
    hz = {name: 1 / float(np.median(values)) for name, values in times.items()}
    click.echo(f"{one_line(metadata.name)} at {width}x{height}, {rounds} alternating rounds of {seconds:g} s in all; "
               f"new differs from old by at most {difference:.2g} px")
    click.echo("| backend | old Hz | new Hz | new / old | frames old, new |\n| --- | ---: | ---: | ---: | ---: |")
    for backend in BACKENDS:
        old_hz, new_hz = hz[f"{backend}, old"], hz[f"{backend}, new"]
        click.echo(f"| {backend} | {old_hz:.2f} | {new_hz:.2f} | {new_hz / old_hz:.3f} | "
                   f"{len(times[f'{backend}, old'])}, {len(times[f'{backend}, new'])} |")
    if options.profile:
        for kind, file in (("old", old), ("new", new)):
            for backend, layers in zip(BACKENDS, (onnxruntime_layers, openvino_layers)):
                click.echo("\n".join(layer_table(f"{backend}, {kind} ({file.name})",
                                                 layers(file, inputs, threads, options.runs))))


if __name__ == "__main__":
    main()
