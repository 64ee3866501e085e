"""dmn-export's plan: the options that fix the exported graph's shape, checked before any work."""
from __future__ import annotations

from dmn_runtime.contract import MAX_STATIC_BATCH
from dmn_runtime.errors import InputError
from dmn_runtime.validation.memory import check_memory
from dmn_runtime.validation.numbers import check_number
from dmn_runtime.validation.sizes import parse_size

MEMORY_HINT = "the export runs the network at its static size; choose a smaller --static or --batch"


def plan_static(size: str | None, batch: object = None) -> tuple[int, int, int] | None:
    """--static WxH and --batch N -> the (N, H, W) a static export fixes (batch 1 unless given), or None for symbolic
    N, H, W; InputError for a bad size or batch, a --batch without --static, or a size that does not fit in memory."""
    if size is None:
        if batch is not None:
            raise InputError("--batch fixes a static model's batch: it goes with --static WxH")
        return None
    width, height = parse_size(size, "--static")
    batch = check_number(1 if batch is None else batch, "--batch", minimum=1, maximum=MAX_STATIC_BATCH, whole=True)
    check_memory("inference", width, height, batch=batch, hint=MEMORY_HINT)
    return batch, height, width
