"""Timing loops and the rows ``dmn-bench`` reports; no printing here."""
from __future__ import annotations

import os
import platform
import time
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Callable, Iterable

import numpy as np

from dmn_runtime.errors import InputError
from dmn_runtime.io.reports import Column

from dmn_bench.presets import claim_for

# The table dmn-bench prints: one line per row of ``make_row`` (``io.reports.format_table``).
ROW_COLUMNS = (Column("resolution", width=10), Column("variant", width=8), Column("model", width=9),
               Column("provider", width=8), Column("batch", width=5), Column("streams", width=7),
               Column("threads", width=7), Column("hz", "{:.2f}", 8), Column("hz_end_to_end", "{:.2f}", 8, "e2e_hz"),
               Column("p50_ms", "{:.1f}", 8), Column("p90_ms", "{:.1f}", 8), Column("p99_ms", "{:.1f}", 8),
               Column("gflop_per_frame", "{:.2f}", 7, "GFLOP"), Column("gflops_achieved", "{:.1f}", 7, "GFLOP/s"),
               Column("claim_hz", "{:g}", 5, "paper"), Column("ratio_to_claim", "{:.3f}", 6, "ratio"))


if TYPE_CHECKING:
    from dmn_runtime.inputs.pairs import StereoPair


@dataclass(frozen=True)
class Budget:
    """How long to time: a fixed number of iterations, or as many as fit in ``seconds``."""
    warmup: int = 3
    iterations: int | None = None
    seconds: float = 5.0


@dataclass
class Row:
    resolution: str
    batch: int
    provider: str
    threads: int | None
    variant: str            # "dmn", "dmn-ov", "dmn-bf16", "dmn-int8" (the model dmn-export makes, in the variant that
    #                         runs: bench.variants.LABELS), "naive", "torch" or "sgbm"
    model: str
    iterations: int
    hz: float               # frames/s, the session (or the baseline's compute) alone, over all its streams
    hz_end_to_end: float | None  # uint8 arrays -> preprocess -> session -> disparity in px
    p50_ms: float           # latency of one call (one batch)
    p90_ms: float
    p99_ms: float
    claim_hz: float | None = None
    ratio_to_claim: float | None = None
    gflop_per_frame: float | None = None
    gflops_achieved: float | None = None
    streams: int = 1        # calls run at once, one per stream; a timed call is one batch on each
    backend: str | None = None    # the dmn rows': onnxruntime or openvino
    precision: str | None = None  # the dmn rows': fp32, bf16 or int8
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return asdict(self)


def time_calls(call: Callable[[], object], budget: Budget) -> np.ndarray:
    """Seconds of each timed call, after ``budget.warmup`` untimed ones."""
    for _ in range(budget.warmup):
        call()
    times = []
    deadline = time.perf_counter() + budget.seconds
    while (len(times) < budget.iterations) if budget.iterations else (time.perf_counter() < deadline or not times):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return np.asarray(times)


def time_alternating(calls: dict[str, Callable[[], object]], budget: Budget,
                     rounds: int = 4) -> dict[str, np.ndarray]:
    """Seconds of each timed call per name, the names taking turns in ``rounds`` blocks.

    Variants compared in one run share the machine's slow and fast moments this way (a VM's
    neighbours make both), instead of one variant getting all of a bad minute.
    """
    share = Budget(budget.warmup, None if budget.iterations is None else max(1, budget.iterations // rounds),
                   budget.seconds / (rounds * len(calls)))
    times: dict[str, list[np.ndarray]] = {name: [] for name in calls}
    for _ in range(rounds):
        for name, call in calls.items():
            times[name].append(time_calls(call, share))
    return {name: np.concatenate(parts) for name, parts in times.items()}


def make_row(resolution: str, seconds: np.ndarray, *, batch: int, provider: str, threads: int | None,
             variant: str, model: str, end_to_end: np.ndarray | None = None, macs_per_frame: int | None = None,
             streams: int = 1) -> Row:
    """Seconds per timed call (of ``batch`` frames on each of ``streams`` streams at once) -> a Row with throughput,
    latency percentiles (``dmn_runtime.running.pipeline.latency_ms``), the paper's claim and achieved GFLOP/s."""
    from dmn_runtime.running.pipeline import latency_ms

    frames = batch * streams
    hz = frames * len(seconds) / float(seconds.sum())
    preset = claim_for(resolution)
    claim = preset.claim_hz if preset else None
    gflop = 2 * macs_per_frame / 1e9 if macs_per_frame else None
    latency = latency_ms(seconds)
    return Row(resolution=resolution, batch=batch, provider=provider, threads=threads, variant=variant, model=model,
               iterations=len(seconds), hz=hz,
               hz_end_to_end=frames * len(end_to_end) / float(end_to_end.sum()) if end_to_end is not None else None,
               p50_ms=latency["p50"], p90_ms=latency["p90"], p99_ms=latency["p99"], claim_hz=claim,
               ratio_to_claim=hz / claim if claim else None, gflop_per_frame=gflop,
               gflops_achieved=gflop * hz if gflop else None, streams=streams)


@dataclass(frozen=True)
class StreamTimes:
    """One live run, per pair: the predict call's seconds, capture to disparity (s), when the disparity was out."""
    predict_seconds: np.ndarray
    latencies: np.ndarray
    done_at: np.ndarray  # time.perf_counter()
    seconds: float  # from the first pull to the last disparity


def time_stream(predict: Callable[[np.ndarray, np.ndarray], np.ndarray], pairs: Iterable[StereoPair]) -> StreamTimes:
    """Run ``predict`` on every live pair (captured_at set) as it comes -> its timings; InputError without a pair."""
    predict_seconds, latencies, done_at = [], [], []
    start = time.perf_counter()
    for pair in pairs:
        left, right = pair.load()
        called = time.perf_counter()
        predict(left, right)
        done = time.perf_counter()
        predict_seconds.append(done - called)
        latencies.append(done - pair.captured_at)
        done_at.append(done)
    if not done_at:
        raise InputError("the stream gave no pair to time")
    return StreamTimes(np.asarray(predict_seconds), np.asarray(latencies), np.asarray(done_at), done_at[-1] - start)


def stream_fields(times: StreamTimes, captured: int, dropped: int, realtime: bool, max_skew: float | None) -> dict:
    """A live run's figures for a row's ``extra``: pairs/s over the run, latency capture to disparity (ms),
    frames captured and dropped, the largest left-right capture skew (ms; None for one side-by-side stream)."""
    from dmn_runtime.running.pipeline import latency_ms

    latency = {f"latency_{key}_ms": value for key, value in latency_ms(times.latencies).items()}
    return {"realtime": realtime, "pairs": len(times.latencies), "seconds": times.seconds,
            "pairs_per_second": len(times.latencies) / times.seconds, "frames_captured": captured,
            "frames_dropped": dropped, **latency, "skew_max_ms": None if max_skew is None else max_skew * 1000}


def gpu_names() -> list[str]:
    """NVIDIA GPUs as nvidia-smi lists them; empty where there is none (or no driver)."""
    import shutil
    import subprocess

    if shutil.which("nvidia-smi") is None:
        return []
    result = subprocess.run(["nvidia-smi", "--query-gpu=name", "--format=csv,noheader"], capture_output=True,
                            text=True, timeout=20)
    return [line.strip() for line in result.stdout.splitlines() if line.strip()] if result.returncode == 0 else []


def sgemm_gflops(size: int = 2048, repeats: int = 5) -> float:
    """Measured float32 matrix-multiply rate of numpy's BLAS: a practical peak for this CPU."""
    a = np.random.default_rng(0).random((size, size), dtype=np.float32)
    a @ a
    start = time.perf_counter()
    for _ in range(repeats):
        a @ a
    return 2 * size ** 3 * repeats / (time.perf_counter() - start) / 1e9


def machine_info(runtime_version: str, providers: list[str], measure_peak: bool) -> dict:
    """The machine a report was measured on: its CPU (``dmn_runtime.cpu``: name, kind and the flags that decide it),
    GPUs, platform, runtime versions and, with ``measure_peak``, numpy's SGEMM rate."""
    from dmn_runtime.cpu import this_cpu

    cpu = this_cpu()
    return {"cpu": cpu.model, "cpu_kind": cpu.kind, "cpu_flags": cpu.deciding_flags(), "cores": os.cpu_count(),
            "gpus": gpu_names(), "platform": platform.platform(),
            "python": platform.python_version(), "onnxruntime": runtime_version, "providers": providers,
            "numpy_sgemm_gflops": sgemm_gflops() if measure_peak else None}
