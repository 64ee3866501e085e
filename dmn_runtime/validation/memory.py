"""Memory: the one estimate of what a job needs per network pixel, checked against what the machine has before
any work (inference, benchmarks, evaluation, training, and an image's header before it is decoded)."""
from __future__ import annotations

import math
from pathlib import Path

try:
    import resource  # POSIX: the address-space limit
except ImportError:
    resource = None

from dmn_runtime.errors import InputError
from dmn_runtime.validation.messages import option

_SOFT_LIMIT = resource.getrlimit(resource.RLIMIT_AS)[0] if resource is not None else None
# The process's address-space limit in bytes (RLIMIT_AS, ``ulimit -v``; None where none is set): a fact of the
# process, read once at import (no command changes it).
ADDRESS_SPACE_LIMIT = None if _SOFT_LIMIT is None or _SOFT_LIMIT == resource.RLIM_INFINITY else _SOFT_LIMIT

# Host bytes per network-input pixel and pair. Inference: ONNX Runtime's activations of the shipped graph on the
# CPU, measured at 315 bytes per pixel (960x540: 205 MiB, 1920x1080: 672 MiB), with a margin. Training: forward
# activations kept for the backward pass, their gradients and the losses' intermediates, about 12x inference.
# Held scenes: procedural pairs kept for a whole run (two uint8 RGB views, float32 disparity, bool occlusion: 11
# bytes), with a margin.
BYTES_PER_PIXEL = {"inference": 400, "training": 4800, "held scenes": 16}
# A decoded image: up to 4 channels of 16 bits, and the float32 copy preprocessing makes of 3 of them.
IMAGE_BYTES_PER_PIXEL = 4 * 2 + 3 * 4


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation: Linux's MemAvailable, or less where the process's
    address-space limit (RLIMIT_AS, ``ulimit -v``) leaves less beside what it has mapped (VmSize); None where
    unknown."""
    try:
        with open("/proc/meminfo") as handle:
            available = next((int(line.split()[1]) * 1024 for line in handle if line.startswith("MemAvailable:")),
                             None)
    except OSError:
        available = None
    if ADDRESS_SPACE_LIMIT is None:  # the usual case: no address-space limit, /proc/self/status unread
        return available
    left = address_space_left()
    return left if available is None else min(available, left)


def address_space_left() -> int | None:
    """Bytes the address-space limit (RLIMIT_AS, ``ulimit -v``) leaves beside what the process has mapped
    (VmSize); None without such a limit."""
    if ADDRESS_SPACE_LIMIT is None:
        return None
    try:
        with open("/proc/self/status") as handle:
            mapped = next((int(line.split()[1]) * 1024 for line in handle if line.startswith("VmSize:")), 0)
    except OSError:
        mapped = 0
    return max(ADDRESS_SPACE_LIMIT - mapped, 0)


# The address space a command needs to load its native libraries (OpenCV, ONNX Runtime, OpenVINO, torch): below
# 1 GiB of ``ulimit -v`` they crashed as they loaded or ran on the AMD EPYC development VM (a segmentation fault in
# OpenCV's import at 440 MiB, std::bad_alloc aborts in OpenVINO at 590 MiB, dmn-eval at 680 MiB); dmn-infer ran
# the sample at 980 MiB.
MIN_ADDRESS_SPACE = 2 ** 30


def address_space_refusal(limit: int | None) -> str | None:
    """What every command says, refusing to start before it imports its native libraries, under an address-space
    limit (RLIMIT_AS, ``ulimit -v``) of ``limit`` bytes below MIN_ADDRESS_SPACE, in which they crash instead of
    failing; None where the limit is enough, or none is set (this process's: ``ADDRESS_SPACE_REFUSAL``)."""
    if limit is None or limit >= MIN_ADDRESS_SPACE:
        return None
    return (f"the address-space limit (ulimit -v) is {size_text(limit)}; the commands need at least "
            f"{size_text(MIN_ADDRESS_SPACE)} to load their native libraries (OpenCV, ONNX Runtime, OpenVINO, torch), "
            "which crash below it")


def limit_note() -> str:
    """Where the process has an address-space limit: 'the address-space limit (ulimit -v) is 1.0 GiB'; else ''."""
    limit = ADDRESS_SPACE_LIMIT
    return "" if limit is None else f"the address-space limit (ulimit -v) is {size_text(limit)}"


# How native libraries say that memory ran out: the loader (a shared object's segment not mapped), glibc's ENOMEM
# text, C++'s std::bad_alloc, OpenVINO's "can't alloc" and torch's allocator.
SHORTAGE_TEXTS = ("failed to map segment", "cannot allocate memory", "bad_alloc", "can't alloc",
                  "can't allocate memory")


def memory_shortage(error: BaseException) -> str | None:
    """An error whose cause is memory (a MemoryError, or a native library's ImportError or RuntimeError in one of
    SHORTAGE_TEXTS) -> one line naming it: 'not enough memory to load onnxruntime (failed to map segment from
    shared object)', 'out of memory (can't alloc)', with the address-space limit where there is one; None where
    memory is not the cause."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    reason = " ".join(lines) if isinstance(error, MemoryError) else lines[-1].rsplit(": ", 1)[-1] if lines else ""
    last = lines[-1].lower() if lines else ""
    found = any(text in last for text in SHORTAGE_TEXTS) and "static tls" not in last
    if not (found or isinstance(error, MemoryError)):  # glibc's 'static TLS block' is no shortage of memory
        return None
    what = f"not enough memory to load {_package(error)}" if isinstance(error, ImportError) else "out of memory"
    details = "; ".join(filter(None, (reason, limit_note())))
    return f"{what} ({details})" if details else what


def _package(error: ImportError) -> str:
    """The installed package whose module failed to import: 'onnxruntime' for its capi/...so."""
    parts = Path(error.path or "").parts
    found = [after for before, after in zip(parts, parts[1:]) if before in ("site-packages", "dist-packages")]
    return found[-1] if found else error.name or "a native library"


def size_text(count: float) -> str:
    """Bytes -> '1.5 GiB' or '12 MiB'."""
    return f"{count / 2 ** 30:.1f} GiB" if count >= 2 ** 30 else f"{count / 2 ** 20:.0f} MiB"


ADDRESS_SPACE_REFUSAL = address_space_refusal(ADDRESS_SPACE_LIMIT)  # this process's, once


def check_memory(job: str, width: int, height: int, *, batch: int = 1, scale: float = 1.0,
                 available: int | None = None, hint: str | None = None, reserve: tuple[str, int] | None = None) -> None:
    """InputError unless ``batch`` network inputs of width x height (already at ``scale``) fit in ``available``
    bytes (default: what the machine has now) for ``job`` ("inference", "training", "held scenes"); names the
    --scale that fits, or gives ``hint`` where the command has no --scale. ``reserve``: (a backend's name, the
    address space it maps of its own at a new input size: its threads' stacks and heaps, its compiled kernels),
    counted where the address-space limit (``ulimit -v``) is what bounds the memory available, in the refusal and
    in the --scale it advises."""
    available = available_memory() if available is None else available
    needed = BYTES_PER_PIXEL[job] * batch * width * height
    left = address_space_left() if reserve and ADDRESS_SPACE_LIMIT is not None else None
    own = reserve[1] if left is not None and available is not None and left <= available else 0
    if available is None or needed + own <= available:
        return
    fits = math.floor(scale * math.sqrt(max(available - own, 0) / needed) * 100) / 100
    hint = hint or (f"try {option('scale', fits)}" if fits > 0 else "raise the address-space limit (ulimit -v)"
                    if own else "the input is far too large")
    beside = f" and about {size_text(own)} of {reserve[0]}'s own address space" if own else ""
    raise InputError(f"{width}x{height}{'' if batch == 1 else f' x {batch}'} needs about {size_text(needed)} for "
                     f"{job}{beside}, more than the {size_text(available)} available{_limit_in_brackets()}; {hint}")


def _limit_in_brackets() -> str:
    note = limit_note()
    return f" ({note})" if note else ""


def check_image_memory(width: int, height: int, origin: str, available: int | None = None) -> None:
    """InputError naming ``origin`` unless an image of width x height (from its header) can be decoded."""
    available = available_memory() if available is None else available
    needed = IMAGE_BYTES_PER_PIXEL * width * height
    if available is not None and needed > available:
        raise InputError(f"{origin}: its header says {width}x{height}, which needs about {size_text(needed)} to "
                         f"decode, more than the {size_text(available)} available{_limit_in_brackets()}")
