"""Sizes: the one WxH syntax (width first, as the paper writes it) and the network's minimum size."""
from __future__ import annotations

from dmn_runtime.contract import MIN_SIZE
from dmn_runtime.errors import InputError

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


def check_size(width: int, height: int, what: str = "") -> None:
    """InputError (naming ``what`` where given) unless width x height is at least the network's MIN_SIZE x
    MIN_SIZE."""
    if width < MIN_SIZE or height < MIN_SIZE:
        named = f"{what} " if what else ""
        raise InputError(f"{named}{width}x{height} is below the model's minimum of {MIN_SIZE}x{MIN_SIZE}")
