"""Memory: the one estimate of what a job needs per network pixel, checked against what the machine has before
any work (inference, benchmarks, evaluation, training, and an image's header before it is decoded)."""
from __future__ import annotations

import math

from dmn_runtime.errors import InputError

# Host bytes per network-input pixel and pair. Inference: ONNX Runtime's activations of the shipped graph on the
# CPU, measured at 315 bytes per pixel (960x540: 205 MiB, 1920x1080: 672 MiB), with a margin. Training: forward
# activations kept for the backward pass, their gradients and the losses' intermediates, about 12x inference.
# Held scenes: procedural pairs kept for a whole run (two uint8 RGB views, float32 disparity, bool occlusion: 11
# bytes), with a margin.
BYTES_PER_PIXEL = {"inference": 400, "training": 4800, "held scenes": 16}
# A decoded image: up to 4 channels of 16 bits, and the float32 copy preprocessing makes of 3 of them.
IMAGE_BYTES_PER_PIXEL = 4 * 2 + 3 * 4


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux MemAvailable); None where unknown."""
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def size_text(count: float) -> str:
    """Bytes -> '1.5 GiB' or '12 MiB'."""
    return f"{count / 2 ** 30:.1f} GiB" if count >= 2 ** 30 else f"{count / 2 ** 20:.0f} MiB"


def check_memory(job: str, width: int, height: int, *, batch: int = 1, scale: float = 1.0,
                 available: int | None = None, hint: str | None = None) -> None:
    """InputError unless ``batch`` network inputs of width x height (already at ``scale``) fit in ``available``
    bytes (default: what the machine has now) for ``job`` ("inference", "training", "held scenes"); names the --scale that fits,
    or gives ``hint`` where the command has no --scale."""
    available = available_memory() if available is None else available
    needed = BYTES_PER_PIXEL[job] * batch * width * height
    if available is None or needed <= available:
        return
    fits = math.floor(scale * math.sqrt(available / needed) * 100) / 100
    hint = hint or (f"try --scale {fits:g}" if fits > 0 else "the input is far too large")
    raise InputError(f"{width}x{height}{'' if batch == 1 else f' x {batch}'} needs about {size_text(needed)} for "
                     f"{job}, more than the {size_text(available)} available; {hint}")


def check_image_memory(width: int, height: int, origin: str, available: int | None = None) -> None:
    """InputError naming ``origin`` unless an image of width x height (from its header) can be decoded."""
    available = available_memory() if available is None else available
    needed = IMAGE_BYTES_PER_PIXEL * width * height
    if available is not None and needed > available:
        raise InputError(f"{origin}: its header says {width}x{height}, which needs about {size_text(needed)} to "
                         f"decode, more than the {size_text(available)} available")
