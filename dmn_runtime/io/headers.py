"""Image headers: the size, the number of frames and (PNM) the largest sample value a file declares, read from its
first bytes before anything is decoded, so that a header claiming a huge size or holding many frames is refused
before the decoder allocates for it.

Known: PNG (and APNG), JPEG, PNM (P1-P7), BMP, TIFF and BigTIFF (the first page's size, the full-resolution pages
counted), WebP (lossy, lossless, extended and animated) and GIF. Any other format, or a header cut short, is None:
the decoder then decides.
"""
from __future__ import annotations

import re
import struct
from dataclasses import dataclass


@dataclass(frozen=True)
class Header:
    format: str
    width: int
    height: int
    frames: int = 1
    maxval: int | None = None  # PNM: the largest sample value the header allows (P1/P4 bitmaps: None)


def read_header(data: bytes) -> Header | None:
    """A file's bytes -> the Header its format declares; None for an unknown format or a truncated header."""
    for magic, parse in _PARSERS:
        if data.startswith(magic):
            try:
                return parse(data)
            except (struct.error, ValueError, LookupError):  # the header ends before its fields do
                return None
    return None


def _png(data: bytes) -> Header | None:
    if data[12:16] != b"IHDR":
        return None
    width, height = struct.unpack_from(">II", data, 16)
    frames, position = 1, 8
    while position + 8 <= len(data):  # acTL, when there is one, comes before the first IDAT
        length, kind = struct.unpack_from(">I4s", data, position)
        if kind == b"acTL":
            frames = struct.unpack_from(">I", data, position + 8)[0]
        if kind in (b"acTL", b"IDAT", b"IEND"):
            break
        position += 12 + length
    return Header("PNG", width, height, frames)


_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def _jpeg(data: bytes) -> Header | None:
    position = 2
    while True:
        while data[position] != 0xFF:  # bytes between segments are not allowed, but decoders skip them
            position += 1
        while data[position] == 0xFF:  # fill bytes
            position += 1
        marker = data[position]
        position += 1
        if 0xD0 <= marker <= 0xD8 or marker == 0x01:  # no length field
            continue
        if marker in (0xD9, 0xDA):  # end of image or start of scan before any frame header
            return None
        length = struct.unpack_from(">H", data, position)[0]
        if marker in _JPEG_SOF:
            height, width = struct.unpack_from(">HH", data, position + 3)
            return Header("JPEG", width, height)
        position += length


_PNM_TOKEN = re.compile(rb"(?:\s|#[^\n\r]*[\n\r])*(\d+)")


def _pnm(data: bytes) -> Header | None:
    kind = data[1:2]
    if kind == b"7":
        return _pam(data)
    if kind not in b"123456" or len(kind) != 1:
        return None
    bitmap = kind in b"14"
    position, values = 2, []
    for _ in range(2 if bitmap else 3):
        match = _PNM_TOKEN.match(data, position)
        if match is None:
            return None
        values.append(int(match.group(1)))
        position = match.end()
    return Header("PNM", values[0], values[1], maxval=None if bitmap else values[2])


def _pam(data: bytes) -> Header | None:
    end = data.find(b"ENDHDR")
    if end < 0:
        return None
    fields = dict(re.findall(rb"^\s*(WIDTH|HEIGHT|MAXVAL)\s+(\d+)", data[:end], re.MULTILINE))
    if {b"WIDTH", b"HEIGHT", b"MAXVAL"} - fields.keys():
        return None
    return Header("PNM", int(fields[b"WIDTH"]), int(fields[b"HEIGHT"]), maxval=int(fields[b"MAXVAL"]))


def _bmp(data: bytes) -> Header | None:
    if struct.unpack_from("<I", data, 14)[0] == 12:  # OS/2 BITMAPCOREHEADER: 16-bit sizes
        width, height = struct.unpack_from("<HH", data, 18)
    else:
        width, height = struct.unpack_from("<ii", data, 18)  # a negative height: rows stored top-down
    return Header("BMP", abs(width), abs(height))


def _tiff(data: bytes) -> Header | None:
    order = "<" if data[:2] == b"II" else ">"
    big = struct.unpack_from(order + "H", data, 2)[0] == 43
    # Classic TIFF: 2-byte entry counts, 12-byte entries, 4-byte offsets; BigTIFF: 8, 20 and 8.
    count_format, entry_size, offset_format = ("Q", 20, "Q") if big else ("H", 12, "I")
    offset = struct.unpack_from(order + offset_format, data, 8 if big else 4)[0]
    pages, size, seen = 0, None, set()
    while offset and offset not in seen:
        seen.add(offset)
        count = struct.unpack_from(order + count_format, data, offset)[0]
        entries = offset + struct.calcsize(count_format)
        tags = dict(_tiff_entry(data, order, big, entries + index * entry_size) for index in range(count))
        if size is None:
            size = (tags[256], tags[257])  # ImageWidth, ImageLength
        pages += not tags.get(254, 0) & 1  # NewSubfileType bit 0: a reduced-resolution copy (a thumbnail)
        offset = struct.unpack_from(order + offset_format, data, entries + count * entry_size)[0]
    return None if size is None else Header("TIFF", size[0], size[1], max(pages, 1))


def _tiff_entry(data: bytes, order: str, big: bool, position: int) -> tuple[int, int]:
    """(tag, its first value as an unsigned number) of the IFD entry at ``position``; 0 for non-integer types."""
    tag, kind = struct.unpack_from(order + "HH", data, position)
    value_at = position + (12 if big else 8)
    value_format = {3: "H", 4: "I", 16: "Q"}.get(kind)  # SHORT, LONG, LONG8
    return tag, struct.unpack_from(order + value_format, data, value_at)[0] if value_format else 0


def _webp(data: bytes) -> Header | None:
    if data[8:12] != b"WEBP":
        return None
    kind, chunk = data[12:16], data[20:]
    if kind == b"VP8 " and chunk[3:6] == b"\x9d\x01\x2a":
        width, height = struct.unpack_from("<HH", chunk, 6)
        return Header("WebP", width & 0x3FFF, height & 0x3FFF)
    if kind == b"VP8L" and chunk[0] == 0x2F:
        bits = struct.unpack_from("<I", chunk, 1)[0]
        return Header("WebP", (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1)
    if kind == b"VP8X":
        width = int.from_bytes(chunk[4:7], "little") + 1
        height = int.from_bytes(chunk[7:10], "little") + 1
        animated = chunk[0] & 0x02
        return Header("WebP", width, height, _webp_frames(data) if animated else 1)
    return None


def _webp_frames(data: bytes) -> int:
    """The ANMF (animation frame) chunks of an extended WebP file."""
    frames, position = 0, 12
    while position + 8 <= len(data):
        kind, length = struct.unpack_from("<4sI", data, position)
        frames += kind == b"ANMF"
        position += 8 + length + (length & 1)  # chunks are padded to an even length
    return frames


def _gif(data: bytes) -> Header | None:
    width, height, flags = struct.unpack_from("<HHB", data, 6)
    position = 13 + _gif_table(flags)
    frames = 0
    while data[position] != 0x3B:  # trailer
        if data[position] == 0x2C:  # image descriptor, its local colour table, the LZW code size, then data
            frames += 1
            position += 10 + _gif_table(data[position + 9]) + 1
        elif data[position] == 0x21:  # extension: its label, then data
            position += 2
        else:
            break
        while data[position]:  # data sub-blocks, each led by its length, ended by a 0
            position += data[position] + 1
        position += 1
    return Header("GIF", width, height, max(frames, 1))


def _gif_table(flags: int) -> int:
    """Bytes of the colour table a GIF screen or image descriptor's flags announce."""
    return 3 * 2 ** ((flags & 0x07) + 1) if flags & 0x80 else 0


_PARSERS = ((b"\x89PNG\r\n\x1a\n", _png), (b"\xff\xd8", _jpeg), (b"P", _pnm), (b"BM", _bmp),
            (b"II*\x00", _tiff), (b"MM\x00*", _tiff), (b"II+\x00", _tiff), (b"MM\x00+", _tiff),
            (b"RIFF", _webp), (b"GIF87a", _gif), (b"GIF89a", _gif))
