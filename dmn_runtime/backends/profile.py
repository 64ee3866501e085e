"""Per-layer profiles of both backends: the one reader of ONNX Runtime's profile (its JSON trace, ``read_trace``),
the multiply-accumulates of a node from the shapes a profile records (``node_macs``), and a profile of either
backend as layers (``Profile``), the table ``dmn-bench --profile`` prints."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

COUNTED = ("Conv", "ConvTranspose", "MatMul", "Gemm")
KERNEL_SUFFIX = "_kernel_time"


@dataclass(frozen=True)
class NodeEvent:
    """One node's run in an ONNX Runtime trace: its name, op type, duration and the shapes it read and wrote."""
    name: str
    op: str
    microseconds: float
    inputs: tuple[tuple[int, ...], ...]
    outputs: tuple[tuple[int, ...], ...]


def _shapes(entries: list[dict]) -> tuple[tuple[int, ...], ...]:
    """ORT's [{"float": [1, 3, 8, 8]}, ...] -> ((1, 3, 8, 8), ...)."""
    return tuple(tuple(next(iter(entry.values()))) for entry in entries)


def read_trace(path: Path) -> list[list[NodeEvent]]:
    """An ONNX Runtime profile (the JSON trace of ``enable_profiling``) -> its node events, one list per model run
    in the order they ran."""
    with open(path) as handle:
        events = json.load(handle)
    runs = sorted((event["ts"], event["ts"] + event["dur"]) for event in events
                  if event.get("cat") == "Session" and event.get("name") == "model_run")
    nodes: list[list[NodeEvent]] = [[] for _ in runs]
    for event in events:
        if event.get("cat") != "Node" or not event["name"].endswith(KERNEL_SUFFIX):
            continue
        args = event.get("args", {})
        at = next((index for index, (start, end) in enumerate(runs) if start <= event["ts"] <= end), None)
        if at is not None:
            nodes[at].append(NodeEvent(event["name"].removesuffix(KERNEL_SUFFIX), args.get("op_name", "?"),
                                       float(event["dur"]), _shapes(args.get("input_type_shape", [])),
                                       _shapes(args.get("output_type_shape", []))))
    return nodes


def node_macs(op: str, inputs: tuple[tuple[int, ...], ...], outputs: tuple[tuple[int, ...], ...]) -> int:
    """Multiply-accumulates of one node of COUNTED from its shapes as ONNX Runtime records them (inputs = [data,
    weight, ...]; MatMul's constant operand may be left out); 0 for every other op. A blocked-layout (NCHWc) node
    records its padded channels: its count is what the kernel computes."""
    if op not in COUNTED or not inputs or not outputs:
        return 0
    data, output = inputs[0], outputs[0]
    if op in ("MatMul", "Gemm"):
        return int(np.prod(output)) * int(data[-1])  # K = last dim of A
    weight = inputs[1]
    if op == "Conv":
        return int(np.prod(output)) * int(np.prod(weight[1:]))  # weight [O, I/group, kh, kw]
    return int(np.prod(data)) * int(np.prod(weight[1:]))  # ConvTranspose: weight [I, O/group, kh, kw]


@dataclass
class Layer:
    """One layer of a profile: its name (the backend's), op, the kernel that ran it, ms over all ``Profile.runs``
    and its multiply-accumulates per run."""
    name: str
    op: str
    kernel: str
    milliseconds: float
    macs: int


@dataclass
class Profile:
    """A backend's per-layer profile of ``runs`` runs at one frame shape [N, C, H, W]; ``trace``: the backend's own
    file, where it writes one (ONNX Runtime's JSON)."""
    backend: str
    shape: tuple[int, ...]
    runs: int
    layers: list[Layer] = field(default_factory=list)
    trace: Path | None = None

    @property
    def batch(self) -> int:
        return self.shape[0] if self.shape else 1

    @property
    def frame_ms(self) -> float:
        """The layers' time per frame, ms."""
        return sum(layer.milliseconds for layer in self.layers) / max(1, self.runs * self.batch)

    def rows(self, top: int | None = None) -> list[dict]:
        """The layers by time, slowest first (the first ``top``, then one row for the rest), each: layer, op,
        kernel, ms per frame, GMAC per frame, GFLOP/s (None for a layer without multiply-accumulates) and its share
        of the frame (%)."""
        ranked = sorted(self.layers, key=lambda layer: -layer.milliseconds)
        if top is not None and len(ranked) > top:
            rest = ranked[top:]
            ranked = ranked[:top] + [Layer(f"({len(rest)} more)", "-", "-", sum(layer.milliseconds for layer in rest),
                                           sum(layer.macs for layer in rest))]
        total = sum(layer.milliseconds for layer in self.layers) or 1.0
        frames = max(1, self.runs * self.batch)
        return [{"layer": layer.name, "op": layer.op, "kernel": layer.kernel, "ms": layer.milliseconds / frames,
                 "gmac": layer.macs / self.batch / 1e9,
                 "gflops": (2 * layer.macs * self.runs / (layer.milliseconds / 1000) / 1e9
                            if layer.macs and layer.milliseconds else None),
                 "share": 100 * layer.milliseconds / total} for layer in ranked]


def aggregate(backend: str, shape: tuple[int, ...], runs: list[list[Layer]], trace: Path | None = None) -> Profile:
    """Each run's layers (at ``shape``) -> their Profile: every layer's time summed over the runs, the first run left
    out where there are more (it holds one-time costs: allocations, a first inference's set-up)."""
    kept = runs[1:] if len(runs) > 1 else runs
    layers: dict[str, Layer] = {}
    for run in kept:
        for layer in run:
            if layer.name not in layers:
                layers[layer.name] = Layer(layer.name, layer.op, layer.kernel, 0.0, layer.macs)
            layers[layer.name].milliseconds += layer.milliseconds
    return Profile(backend, tuple(shape), len(kept), [layer for layer in layers.values() if layer.milliseconds > 0],
                   trace)
