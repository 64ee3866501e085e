import struct
import zlib

import cv2
import numpy as np
import pytest

from dmn_runtime.io.headers import Header, read_header


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png_header(width: int, height: int, frames: int = 1) -> bytes:
    animation = _chunk(b"acTL", struct.pack(">II", frames, 0)) if frames > 1 else b""
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
            + animation + _chunk(b"IDAT", zlib.compress(b"\0" * 16)) + _chunk(b"IEND", b""))


def jpeg_header(width: int, height: int) -> bytes:
    app0 = b"\xff\xe0\x00\x10JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00"
    return b"\xff\xd8" + app0 + b"\xff\xc0\x00\x11\x08" + struct.pack(">HH", height, width) + b"\x03" + b"\0" * 9


def tiff_header(width: int, height: int, pages: int = 1, order: str = "<") -> bytes:
    """A classic TIFF of ``pages`` IFDs (each 2 entries: width as LONG, height as SHORT where it fits), no pixels."""
    data = (b"II*\x00" if order == "<" else b"MM\x00*") + struct.pack(order + "I", 8)
    height_entry = struct.pack(order + "HHIHH", 257, 3, 1, height, 0) if height <= 65535 else struct.pack(
        order + "HHII", 257, 4, 1, height)
    for page in range(pages):
        following = 0 if page == pages - 1 else 8 + (page + 1) * 30
        data += (struct.pack(order + "HHHII", 2, 256, 4, 1, width) + height_entry
                 + struct.pack(order + "I", following))
    return data


def webp_header(width: int, height: int, frames: int = 0) -> bytes:
    flags = 0x02 if frames else 0
    chunks = (b"VP8X" + struct.pack("<I", 10) + bytes([flags, 0, 0, 0]) + (width - 1).to_bytes(3, "little")
              + (height - 1).to_bytes(3, "little") + b"".join(b"ANMF" + struct.pack("<I", 3) + b"abc\0"
                                                              for _ in range(frames)))
    return b"RIFF" + struct.pack("<I", 4 + len(chunks)) + b"WEBP" + chunks


def gif_header(width: int, height: int, frames: int = 1) -> bytes:
    control = b"\x21\xf9\x04\x00\x00\x00\x00\x00"  # a graphic control extension
    frame = control + b"\x2c" + struct.pack("<HHHHB", 0, 0, 1, 1, 0) + b"\x02\x02\x44\x01\x00"
    return b"GIF89a" + struct.pack("<HHBBB", width, height, 0x80, 0, 0) + b"\0" * 6 + frame * frames + b"\x3b"


HEADERS = {
    "png": png_header, "jpeg": jpeg_header, "tiff": tiff_header, "webp": webp_header, "gif": gif_header,
    "pnm": lambda width, height: b"P5\n# a comment\n%d %d\n255\n" % (width, height),
    "bmp": lambda width, height: b"BM" + b"\0" * 12 + struct.pack("<Iii", 40, width, -height) + b"\0" * 28,
}


@pytest.mark.parametrize("kind", sorted(HEADERS))
def test_read_header_reads_the_size(kind):
    header = read_header(HEADERS[kind](300, 200))
    assert (header.width, header.height, header.frames) == (300, 200, 1)


@pytest.mark.parametrize("suffix, kind, params", [
    (".png", "PNG", []), (".jpg", "JPEG", []), (".ppm", "PNM", []), (".bmp", "BMP", []), (".tif", "TIFF", []),
    (".webp", "WebP", [cv2.IMWRITE_WEBP_QUALITY, 90]), (".webp", "WebP", [cv2.IMWRITE_WEBP_QUALITY, 101]),
])
def test_read_header_reads_what_opencv_writes(tmp_path, suffix, kind, params):
    cv2.imwrite(str(tmp_path / f"i{suffix}"), np.zeros((21, 35, 3), np.uint8), params)
    assert read_header((tmp_path / f"i{suffix}").read_bytes()) == Header(kind, 35, 21, 1,
                                                                           255 if kind == "PNM" else None)


@pytest.mark.parametrize("data, expected", [
    (b"P5\n2 3\n1023\n", Header("PNM", 2, 3, maxval=1023)),
    (b"P2 2 3 # comment\n 100 ", Header("PNM", 2, 3, maxval=100)),
    (b"P4\n16 2\n", Header("PNM", 16, 2)),
    (b"P7\nWIDTH 4\nHEIGHT 5\nDEPTH 1\nMAXVAL 4095\nTUPLTYPE GRAYSCALE\nENDHDR\n", Header("PNM", 4, 5, maxval=4095)),
    (tiff_header(7, 9, order=">"), Header("TIFF", 7, 9)),
    (b"\x89PNG\r\n\x1a\n\x00\x00", None), (b"P5\n2", None), (b"GIF89a\x01", None), (b"hello", None), (b"", None),
])
def test_read_header_reads_pnm_maxval_and_gives_none_for_what_it_cannot_read(data, expected):
    assert read_header(data) == expected


def test_a_tiff_thumbnail_page_is_no_frame():
    data = bytearray(tiff_header(16, 16, pages=2))
    data[8 + 30:8 + 32] = struct.pack("<H", 3)  # the second IFD: 3 entries, the third NewSubfileType = 1
    data[8 + 30 + 2 + 24:] = struct.pack("<HHII", 254, 4, 1, 1) + struct.pack("<I", 0)
    assert read_header(bytes(data)).frames == 1
