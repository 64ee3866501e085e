"""dmn-bench --profile: each run's per-layer profile on both backends (ONNX Runtime fp32, and OpenVINO in the
default's precision where the default runs there, else f32), as the tables dmn-bench prints and files in the
--profile folder (ONNX Runtime's trace; every profile's layers as JSON)."""
from __future__ import annotations

from dmn_runtime.io.reports import Column, format_table
from dmn_runtime.validation.messages import one_line

from dmn_bench.plan import BenchPlan

TOP = 15  # layers per printed table; the rest are summed in one row
NAME_WIDTH = 36  # a layer's name is cut to this
COLUMNS = (Column("layer", width=NAME_WIDTH), Column("op", width=16), Column("kernel", width=24),
           Column("ms", "{:.2f}", 8, "ms/frame"), Column("gmac", "{:.3f}", 7, "GMAC"),
           Column("gflops", "{:.1f}", 7, "GFLOP/s"), Column("share", "{:.1f}", 6, "share %"))


def _profiled(default) -> list[tuple[str, str]]:
    """The (backend, precision) pairs to profile: ONNX Runtime fp32, and OpenVINO in the default's precision (f32
    where the default runs on ONNX Runtime)."""
    return [("onnxruntime", "fp32"), ("openvino", default.precision if default.backend == "openvino" else "fp32")]


def _profile_one(plan: BenchPlan, run, backend: str, precision: str, iterations: int):
    """One model's per-layer Profile at the run's size, batch 1: ``iterations`` runs after one left out."""
    import numpy as np

    from dmn_runtime import load_model

    options = plan.options
    model = load_model(run.model, provider=options.provider, backend=backend, precision=precision,
                       threads=options.threads, profile=True)
    frame = np.random.default_rng(0).random((1, model.metadata.in_channels, run.height, run.width), dtype=np.float32)
    for _ in range(iterations + 1):
        model.run_arrays(frame, frame)
    return model, model.session.end_profiling()


def profile_all(plan: BenchPlan, iterations: int = 5) -> tuple[list[dict], list[str]]:
    """Profile each run on both backends into --profile -> (the profiles: model, resolution, backend, precision,
    default, ms per frame and the layers' rows, slowest first; a note naming each file written)."""
    import importlib.util
    import shutil

    from dmn_runtime.backends.choice import Request
    from dmn_runtime.io.atomic import create_folder
    from dmn_runtime.io.reports import write_json
    from dmn_runtime.model import choose_variant

    options = plan.options
    create_folder(options.profile_dir)
    profiles, notes = [], []
    for run in plan.runs:
        default = choose_variant(run.model, Request(options.backend, options.precision, options.provider))
        for backend, precision in _profiled(default):
            if backend == "openvino" and (importlib.util.find_spec("openvino") is None or options.provider
                                          not in ("auto", "cpu")):
                notes.append(f"profile {run.resolution}: no OpenVINO profile (needs the openvino extra and the CPU)")
                continue
            model, profile = _profile_one(plan, run, backend, precision, iterations)
            stem = options.profile_dir / f"{model.metadata.name}-{run.resolution}-{backend}-{precision}"
            entry = {"model": model.metadata.name, "resolution": run.resolution, "backend": backend,
                     "precision": precision, "default": (backend, precision) == (default.backend, default.precision),
                     "runs": profile.runs, "frame_ms": profile.frame_ms, "layers": profile.rows()}
            write_json(stem.with_name(stem.name + ".layers.json"), entry)
            written = [f"{stem}.layers.json"]
            if profile.trace is not None:
                shutil.move(profile.trace, f"{stem}.trace.json")
                written.append(f"{stem}.trace.json")
            profiles.append(entry)
            notes.append(f"profile {run.resolution} ({backend} {precision}) -> {', '.join(written)}")
    return profiles, notes


def format_profile(entry: dict, top: int = TOP) -> str:
    """A profile of ``profile_all`` -> its title line and table: the ``top`` slowest layers, then the rest in one
    row; missing values print as '-'."""
    from dmn_runtime.backends.choice import BACKEND_NAMES

    layers = entry["layers"]
    if len(layers) > top:
        rest = layers[top:]
        gmac = sum(row["gmac"] for row in rest)
        ms = sum(row["ms"] for row in rest)
        layers = layers[:top] + [{"layer": f"({len(rest)} more)", "op": "-", "kernel": "-", "ms": ms, "gmac": gmac,
                                  "gflops": 2 * gmac / (ms / 1000) if gmac and ms else None,
                                  "share": sum(row["share"] for row in rest)}]
    title = (f"per-layer profile: {entry['model']} {entry['resolution']}, {entry['precision']} on "
             f"{BACKEND_NAMES[entry['backend']]}{' (the default)' if entry['default'] else ''}: "
             f"{entry['frame_ms']:.1f} ms a frame (layers summed, mean of {entry['runs']} runs)")
    layers = [{**row, "layer": one_line(row["layer"])[:NAME_WIDTH]} for row in layers]
    return f"{title}\n{format_table(layers, COLUMNS)}"
