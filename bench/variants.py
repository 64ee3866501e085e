"""The dmn rows' models: the default (--backend, --precision, --streams as given) and, with ``--compare variants``,
every explicit backend and precision that runs here; each but exact ONNX Runtime fp32 is held to the accuracy
budget against it on the bundled sample at the run's size before it is timed (``backends.budget.check_accuracy``),
and each is timed on all its streams at once."""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable

import numpy as np

from dmn_runtime.backends.budget import Accuracy

# --compare variants: the explicit choices, in this order.
EXPLICIT = (("onnxruntime", "fp32"), ("openvino", "fp32"), ("openvino", "bf16"), ("openvino", "int8"))
LABELS = {("onnxruntime", "fp32"): "dmn", ("openvino", "fp32"): "dmn-ov", ("openvino", "bf16"): "dmn-bf16",
          ("openvino", "int8"): "dmn-int8"}


@dataclass
class Timed:
    """A dmn row's model: its label (LABELS), whether it is the default's, and its accuracy against exact fp32 on
    the bundled sample (None: it is exact ONNX Runtime fp32)."""
    label: str
    model: object  # dmn_runtime.model.DisparityModel
    default: bool
    accuracy: Accuracy | None = None


def label(model) -> str:
    """The row label of what ``model`` runs: dmn (ONNX Runtime fp32), dmn-ov (OpenVINO f32), dmn-bf16, dmn-int8."""
    return LABELS[(model.backend, model.precision)]


def sample_at(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """The bundled sample pair resized to width x height: uint8 H x W x 3 RGB each."""
    import cv2

    from dmn_runtime.io.images import read_image
    from dmn_runtime.registry import sample_file

    return tuple(cv2.resize(read_image(sample_file(f"{side}.png")), (width, height), interpolation=cv2.INTER_AREA)
                 for side in ("left", "right"))


def _explicit(options, model, taken: set[tuple[str, str]]) -> tuple[list[tuple[str, str]], list[str]]:
    """The explicit (backend, precision) pairs that run ``model`` (a registry.ResolvedModel) here as asked and are
    not yet ``taken``, and a note for each that does not run here."""
    from dmn_runtime.backends.choice import Request
    from dmn_runtime.errors import DmnError
    from dmn_runtime.model import choose_variant

    runnable, notes = [], []
    for backend, precision in EXPLICIT:
        try:
            variant = choose_variant(model, Request(backend, precision, options.provider))
        except DmnError as error:
            notes.append(f"--backend {backend} --precision {precision}: not timed ({error})")
            continue
        if variant.note:
            notes.append(f"--backend {backend} --precision {precision}: not timed ({variant.note})")
        elif (backend, precision) not in taken:
            runnable.append((backend, precision))
    return runnable, notes


def load_variants(options, model: str, width: int, height: int, say: Callable[[str], None],
                  batches: tuple[int, ...] = (1,)) -> tuple[list[Timed], list[str]]:
    """The default's model (its variant said first), then with --compare variants every explicit one, each checked
    against exact fp32 on the bundled sample at width x height -> (the Timed models, notes). A static model is held
    to its shape at every batch before anything runs."""
    from dmn_runtime import load_model
    from dmn_runtime.backends.budget import check_accuracy
    from dmn_runtime.registry import resolve

    resolved = resolve(model)  # once, for every variant

    def load(backend: str, precision: str, streams: int | None = options.streams):
        loaded = load_model(resolved, provider=options.provider, backend=backend, precision=precision,
                            threads=options.threads, streams=streams)
        for batch in batches:
            loaded.check_shape(batch, width, height, hint="time it at its own --res and --batch")
        return loaded

    default = load(options.backend, options.precision)
    say(f"{model} at {width}x{height}: {default.variant.line()}")
    timed = [Timed(label(default), default, True)]
    notes = [f"note: {default.session.choice.note}"] if default.session.choice.note else []
    if "variants" in options.compare:
        runnable, skipped = _explicit(options, resolved, {(default.backend, default.precision)})
        timed += [Timed(LABELS[pair], load(*pair), False) for pair in runnable]
        notes += skipped
    inexact = [entry for entry in timed if entry.label != "dmn"]
    if inexact and default.provider == "cpu":
        exact = next((entry.model for entry in timed if entry.label == "dmn"), None) or load("onnxruntime", "fp32", 1)
        left, right = sample_at(width, height)
        reference = exact.predict(left, right)
        for entry in inexact:
            entry.accuracy = check_accuracy(entry.model.predict(left, right), reference,
                                            f"{entry.model.variant.line()} ({model}, the sample at {width}x{height})")
            notes.append(f"{width}x{height} {entry.label}: within the accuracy budget of exact fp32 on the bundled "
                         f"sample ({entry.accuracy.words()})")
    return timed, notes


def timed_call(model, call: Callable[[int], object], pool: ThreadPoolExecutor) -> Callable[[], None]:
    """-> a call that runs ``call(stream)`` on every stream of ``model`` at once (on ``pool``) and waits for all."""
    if model.streams == 1:
        return lambda: call(0)

    def all_streams() -> None:
        for future in [pool.submit(call, stream) for stream in range(model.streams)]:
            future.result()
    return all_streams
