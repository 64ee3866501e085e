"""Sizes: the one WxH syntax (width first, as the paper writes it) and the network's minimum size."""
from __future__ import annotations

from dmn_runtime.errors import InputError

MIN_SIZE = 8  # the network's smallest input side: MaxPool(8) needs at least one 8x8 block
MAX_SIDE = 1 << 20  # px a side: OpenCV's own limit on an image's width and height


def parse_size(text: str, what: str = "size") -> tuple[int, int]:
    """"1024x436" -> (1024, 436), width first; InputError naming ``what`` unless both are whole numbers from
    MIN_SIZE to MAX_SIDE."""
    parts = str(text).lower().split("x")
    shown = repr(text) if len(str(text)) <= 40 else repr(f"{str(text)[:30]}...")
    if len(parts) != 2 or not all(part.strip().isdigit() for part in parts):
        raise InputError(f"{what} must be WIDTHxHEIGHT (e.g. 1024x436), got {shown}")
    if any(len(part.strip()) > 7 or int(part) > MAX_SIDE for part in parts):
        raise InputError(f"{what} must be at most {MAX_SIDE} px a side, got {shown}")
    width, height = (int(part) for part in parts)
    check_size(width, height, what)
    return width, height


def scaled_size(width: int, height: int, scale: float) -> tuple[int, int]:
    """(round(width * scale), round(height * scale)), at least 1 each."""
    return max(1, round(width * scale)), max(1, round(height * scale))


def check_size(width: int, height: int, what: str = "", *, scale: float = 1.0) -> tuple[int, int]:
    """The (width, height) the network runs at for an input of width x height at ``scale`` (``scaled_size``);
    InputError (naming ``what`` where given) where the input, or at ``scale`` its scaled size, is below the
    network's MIN_SIZE x MIN_SIZE."""
    if width < MIN_SIZE or height < MIN_SIZE:
        named = f"{what} " if what else ""
        raise InputError(f"{named}{width}x{height} is below the model's minimum of {MIN_SIZE}x{MIN_SIZE}")
    if scale == 1.0:
        return width, height
    scaled_width, scaled_height = scaled_size(width, height, scale)
    if scaled_width < MIN_SIZE or scaled_height < MIN_SIZE:
        raise InputError(f"{width}x{height} at scale {scale:g}: {scaled_width}x{scaled_height} is below the model's "
                         f"minimum of {MIN_SIZE}x{MIN_SIZE}")
    return scaled_width, scaled_height


def check_static_shape(static: tuple[int, int, int] | None, batch: int, width: int, height: int, origin: str, *,
                       hint: str | None = None) -> None:
    """InputError naming the model file ``origin`` unless a network input of ``batch`` x width x height is the one
    shape (N, H, W) a static model (``static``; None: any shape) is fixed at; ``hint`` replaces the default advice."""
    if static is None or static == (batch, height, width):
        return
    fixed_batch, fixed_height, fixed_width = static

    def shown(count: int, across: int, down: int) -> str:
        return f"{across}x{down}" + ("" if count == 1 else f" x {count}")
    hint = hint or (f"run a model exported without --static, or export one with --static {width}x{height}"
                    f"{'' if batch == 1 else f' --batch {batch}'}")
    raise InputError(f"{origin}: a static model takes {shown(fixed_batch, fixed_width, fixed_height)} only, got "
                     f"{shown(batch, width, height)} ({hint})")
