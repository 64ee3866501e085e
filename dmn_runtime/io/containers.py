"""The length a video file's container records for itself, to tell a complete video from one cut short.

OpenCV's VideoWriter reports no write error: a full disk (ENOSPC) or the file size limit (EFBIG) leaves a file
that still reads back every frame when only its index or trailer is lost. The containers ``VideoSink`` writes say
how long they are, once the writer has finished: RIFF (.avi) chunk sizes, ISO base media (.mp4, .mov, .m4v) box
sizes and the Matroska (.mkv) Segment size. ``recorded_length`` reads them.
"""
from __future__ import annotations

from pathlib import Path

_EBML, _SEGMENT = 0x1A45DFA3, 0x18538067


def _riff_length(read, file_size: int) -> int | None:
    """The RIFF chunks (RIFF AVI, then any RIFF AVIX), each 8 bytes of header and an even number of bytes."""
    offset = 0
    while offset + 8 <= file_size and (header := read(offset, 8))[:4] == b"RIFF":
        size = int.from_bytes(header[4:], "little")
        offset += 8 + size + size % 2
    return offset or None


def _box_length(read, file_size: int) -> int | None:
    """The top-level boxes' sizes added up (a size of 0 runs to the end of the file); None without a moov box."""
    offset, moov = 0, False
    while offset + 8 <= file_size:
        header = read(offset, 16)
        size, moov = int.from_bytes(header[:4], "big"), moov or header[4:8] == b"moov"
        if size == 1:
            size = int.from_bytes(header[8:], "big")
        elif size == 0:
            size = file_size - offset
        if size < 8:
            return None
        offset += size
    return offset if moov else None


def _vint(data: bytes, offset: int, keep_marker: bool) -> tuple[int, int]:
    """An EBML variable-length integer at ``offset`` -> (value, the offset after it); (-1, ...) where unreadable."""
    first = data[offset] if offset < len(data) else 0
    length = 9 - first.bit_length()
    if first == 0 or offset + length > len(data):
        return -1, offset
    value = int.from_bytes(data[offset:offset + length], "big")
    return (value if keep_marker else value & ((1 << (7 * length)) - 1)), offset + length


def _matroska_length(read, file_size: int) -> int | None:
    """The EBML header and the Segment after it, by their recorded sizes; None for a Segment of unknown size."""
    data = read(0, 1 << 12)
    ident, offset = _vint(data, 0, keep_marker=True)
    size, offset = _vint(data, offset, keep_marker=False)
    if ident != _EBML or size < 0:
        return None
    ident, offset = _vint(data, offset + size, keep_marker=True)
    size, offset = _vint(data, offset, keep_marker=False)
    return offset + size if ident == _SEGMENT and size >= 0 else None


_LENGTHS = {".avi": _riff_length, ".mkv": _matroska_length}


def recorded_length(path: Path) -> int | None:
    """The bytes a finished .avi, .mp4/.mov/.m4v or .mkv file says it holds; None where its header says nothing
    readable (a file cut short inside its first header)."""
    with open(path, "rb") as file:
        file_size = file.seek(0, 2)

        def read(offset: int, count: int) -> bytes:
            file.seek(offset)
            return file.read(count)

        return _LENGTHS.get(Path(path).suffix.lower(), _box_length)(read, file_size)
