"""The sha256 of a file, read in chunks: the one digest the project records (a model's source, a training init,
a quantized model's fp32 graph) and checks."""
from __future__ import annotations

import hashlib
from pathlib import Path

CHUNK = 1 << 20  # bytes read at a time


def sha256_of(path: Path) -> str:
    """The file's sha256 as 64 lowercase hex digits."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while chunk := handle.read(CHUNK):
            digest.update(chunk)
    return digest.hexdigest()
