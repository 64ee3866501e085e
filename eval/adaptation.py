"""``dmn-eval --adapt-minutes M``: the online adaptation protocol. For each scene, ``dmn-adapt`` adapts a model on
that scene's two images alone (never its truth), within M minutes, and the adapted model is scored on the scene; a
scene where dmn-adapt writes nothing (its adapted model did not beat its start on the no-truth score) is scored
with the start, as a user of dmn-adapt would be left with it.

dmn-adapt is the torch side's command, a layer above evaluation: it runs as a child process (the ``dmn_export``
extra must be installed), each scene's model in a scratch folder removed afterwards.
"""
from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from dmn_runtime.errors import NOT_BETTER_EXIT, InputError
from dmn_runtime.extras import require_modules
from dmn_runtime.validation.messages import one_line
from dmn_runtime.io.scratch import Scratch

from dmn_eval.datasets import Sample

ADAPT_MODULE = "dmn_export.adapt"  # run as ``python -m``: the layers stay unbroken (no import of dmn_export)


@dataclass
class Adaptations:
    """Each scene's adapted model (None where dmn-adapt wrote none), and what dmn-adapt said of the scene."""
    models: dict[str, Path | None] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def adapt_scene(sample: Sample, init: str, minutes: float, folder: Path, threads: int | None) -> tuple[Path | None, str]:
    """dmn-adapt on ``sample``'s two images from ``init`` -> (the adapted model, or None where it wrote none, and
    its last line); InputError where it failed."""
    output = folder / f"{sample.name.replace('/', '_')}.onnx"
    command = [sys.executable, "-m", ADAPT_MODULE, str(sample.left), str(sample.right), "-o", str(output),
               "--init", init, "--minutes", f"{minutes:g}", *(["--threads", str(threads)] if threads else [])]
    done = subprocess.run(command, capture_output=True, text=True)
    last = (done.stderr.strip().splitlines() or [""])[-1]
    if done.returncode == 0 and output.is_file():
        return output, last
    if done.returncode == NOT_BETTER_EXIT:
        return None, last
    raise InputError(f"dmn-adapt on {sample.name} failed: {one_line(last.removeprefix('error: '))}")


def adapted_predictor(init: str, minutes: float, threads: int | None, load: Callable,
                      predict_with: Callable) -> tuple[Callable, Callable[[], None], Adaptations]:
    """-> (a Predictor that adapts ``init`` on each sample first, a cleanup, what it did): ``load(name or path)``
    loads a model, ``predict_with(model)`` makes its Predictor."""
    scratch = Scratch("eval-adapt")
    folder = scratch.path
    done = Adaptations()
    start = predict_with(load(init))

    def predict(left: np.ndarray, right: np.ndarray, sample: Sample):
        model, note = adapt_scene(sample, init, minutes, folder, threads)
        done.models[sample.name], _ = model, done.notes.append(f"{sample.name}: {note}")
        return (start if model is None else predict_with(load(model)))(left, right, sample)

    return predict, scratch.remove, done


def check_adapt_available() -> None:
    """InputError unless dmn-adapt can run here (the export extra: torch and onnx)."""
    require_modules("--adapt-minutes runs dmn-adapt, which", "export", "torch", "onnx")

