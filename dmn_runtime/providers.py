"""Execution provider names and the thread limit, without importing onnxruntime (the CLIs' choices)."""
from __future__ import annotations

from .errors import InputError

PROVIDERS = {
    "cpu": "CPUExecutionProvider",
    "cuda": "CUDAExecutionProvider",
    "tensorrt": "TensorrtExecutionProvider",
}
PROVIDER_CHOICES = ("auto", *PROVIDERS)
MAX_THREADS = 256


def check_threads(threads: int | None) -> None:
    """None (onnxruntime's default) or a whole number from 1 to MAX_THREADS; raises InputError otherwise."""
    if threads is None:
        return
    if isinstance(threads, bool) or not isinstance(threads, int) or not 1 <= threads <= MAX_THREADS:
        raise InputError(f"threads must be a whole number from 1 to {MAX_THREADS}, got {threads!r}")
