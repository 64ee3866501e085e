import os
import re
import socket
from pathlib import Path

import cv2
import numpy as np
import pytest

from dmn_runtime.errors import InputError, OutputError
from dmn_runtime.io import images
from dmn_runtime.io.images import decode_file, open_video, read_image, read_images, video_frames, write_image
from dmn_runtime.model import load_model
from dmn_runtime.registry import sample_file
from dmn_runtime.validation import memory, paths
from tests.runtime.io.test_headers import HEADERS, gif_header, png_header, tiff_header, webp_header

RGB = np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [10, 20, 30]]], np.uint8)


@pytest.mark.parametrize("suffix", [".png", ".ppm", ".bmp", ".tif", ".tiff"])
def test_colour_images_come_back_in_rgb_order(tmp_path, suffix):
    cv2.imwrite(str(tmp_path / f"i{suffix}"), cv2.cvtColor(RGB, cv2.COLOR_RGB2BGR))
    np.testing.assert_array_equal(read_image(tmp_path / f"i{suffix}"), RGB)


def test_jpeg_is_read_in_rgb_order(tmp_path):
    red = np.zeros((16, 16, 3), np.uint8)
    red[..., 0] = 250
    cv2.imwrite(str(tmp_path / "i.jpg"), cv2.cvtColor(red, cv2.COLOR_RGB2BGR))
    image = read_image(tmp_path / "i.jpg")
    assert image.shape == (16, 16, 3) and image[..., 0].mean() > 240 and image[..., 2].mean() < 10


@pytest.mark.parametrize("suffix, dtype", [(".png", np.uint16), (".pgm", np.uint8), (".pgm", np.uint16),
                                           (".tif", np.uint16), (".png", np.uint8)])
def test_gray_images_keep_their_bit_depth(tmp_path, suffix, dtype):
    gray = (np.arange(12).reshape(3, 4) * (1000 if dtype == np.uint16 else 20)).astype(dtype)
    cv2.imwrite(str(tmp_path / f"g{suffix}"), gray)
    image = read_image(tmp_path / f"g{suffix}")
    assert image.dtype == dtype
    np.testing.assert_array_equal(image, gray)


def test_rgba_and_16_bit_colour_are_read_in_rgba_order(tmp_path):
    rgba = np.zeros((2, 2, 4), np.uint16)
    rgba[..., 0], rgba[..., 3] = 60000, 1000
    cv2.imwrite(str(tmp_path / "a.png"), cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGRA))
    np.testing.assert_array_equal(read_image(tmp_path / "a.png"), rgba)


@pytest.mark.parametrize("content, message", [
    (None, "x.png: no such file$"),
    (b"", "x.png: not a readable image \\(unknown format or truncated\\)$"),
    (b"hello, not an image", "x.png: not a readable image \\(unknown format or truncated\\)$"),
])
def test_unreadable_files_are_named(tmp_path, content, message):
    if content is not None:
        (tmp_path / "x.png").write_bytes(content)
    with pytest.raises(InputError, match=message):
        read_image(tmp_path / "x.png")


def test_a_truncated_png_is_refused(tmp_path):
    cv2.imwrite(str(tmp_path / "full.png"), np.random.default_rng(0).integers(0, 255, (64, 64, 3), np.uint8))
    data = (tmp_path / "full.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="cut.png: not a readable image"):
        read_image(tmp_path / "cut.png")


def test_write_image_refuses_an_unknown_suffix_and_leaves_nothing(tmp_path):
    with pytest.raises(OutputError, match="cannot write images with suffix '.xyz'"):
        write_image(tmp_path / "v.xyz", RGB)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("image, message", [
    (np.zeros((2, 2, 1), np.uint8), "must be H x W or H x W x 3, got shape (2, 2, 1)"),
    (np.zeros((2, 2, 4), np.uint8), "must be H x W or H x W x 3, got shape (2, 2, 4)"),
    (np.zeros((2, 2, 3), np.float32), "must be uint8 or uint16, got float32"),
    (np.zeros((0, 2), np.uint8), "is empty (shape (0, 2))"),
    ([[0, 1]], "must be a numpy array, got list"),
])
def test_write_image_refuses_what_is_no_image_and_leaves_nothing(tmp_path, image, message):
    with pytest.raises(InputError) as caught:
        write_image(tmp_path / "v.png", image)
    assert str(caught.value) == f"{tmp_path / 'v.png'}: the image {message}"
    assert list(tmp_path.iterdir()) == []


def test_a_read_error_without_a_reason_is_named_by_its_type(tmp_path, monkeypatch):
    (tmp_path / "i.png").write_bytes(b"x")
    def fail(self):
        raise OSError()
    monkeypatch.setattr(Path, "read_bytes", fail)
    with pytest.raises(InputError) as caught:
        decode_file(tmp_path / "i.png")
    assert str(caught.value) == f"{tmp_path / 'i.png'}: cannot be read (oserror)"


def test_video_frames_come_back_in_rgb_order(tmp_path):
    writer = cv2.VideoWriter(str(tmp_path / "v.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10, (32, 16))
    for value in (50, 200):
        frame = np.zeros((16, 32, 3), np.uint8)
        frame[..., 0] = value  # red in RGB
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    writer.release()
    frames = list(video_frames(tmp_path / "v.avi"))
    assert [f.shape for f in frames] == [(16, 32, 3)] * 2
    assert [int(round(f[..., 0].mean() / 10)) for f in frames] == [5, 20]


@pytest.mark.parametrize("kind, width, height", [
    ("png", 100000, 100000), ("jpeg", 65535, 65535), ("pnm", 100000, 100000), ("bmp", 100000, 100000),
    ("tiff", 100000, 100000), ("webp", 100000, 100000), ("gif", 65535, 65535),
])
def test_a_header_too_large_for_memory_is_refused_before_decoding(tmp_path, monkeypatch, kind, width, height):
    monkeypatch.setattr(memory, "available_memory", lambda: 8 * 2 ** 30)
    (tmp_path / "x.img").write_bytes(HEADERS[kind](width, height))
    needed = memory.size_text(memory.IMAGE_BYTES_PER_PIXEL * width * height)
    with pytest.raises(InputError, match=f"^{re.escape(str(tmp_path / 'x.img'))}: its header says {width}x{height}, "
                                         f"which needs about {needed} to decode, more than the 8.0 GiB available$"):
        read_image(tmp_path / "x.img")


def test_a_header_beyond_opencvs_limits_is_refused(tmp_path):
    (tmp_path / "x.png").write_bytes(png_header(2_000_000, 8))
    with pytest.raises(InputError, match="x.png: its header says 2000000x8, beyond what OpenCV decodes "
                                         r"\(at most 1048576 px a side and 1073741824 pixels\)$"):
        read_image(tmp_path / "x.png")


@pytest.mark.parametrize("data", [png_header(16, 16, frames=3), tiff_header(16, 16, pages=3),
                                  webp_header(16, 16, frames=3), gif_header(16, 16, frames=3)],
                         ids=["apng", "tiff", "webp", "gif"])
def test_files_of_several_frames_are_refused(tmp_path, data):
    (tmp_path / "x.img").write_bytes(data)
    with pytest.raises(InputError, match="x.img: holds 3 frames; give one image per file$"):
        read_image(tmp_path / "x.img")


AVIF = cv2.haveImageWriter(".avif")


@pytest.mark.skipif(not AVIF, reason="this OpenCV has no AVIF codec")
def test_several_frames_of_a_format_without_a_known_header_are_counted_by_opencv(tmp_path):
    cv2.imwritemulti(str(tmp_path / "m.avif"), [np.full((16, 16, 3), value, np.uint8) for value in (0, 100, 200)])
    with pytest.raises(InputError, match="m.avif: holds 3 frames; give one image per file$"):
        read_image(tmp_path / "m.avif")


@pytest.mark.skipif(not AVIF, reason="this OpenCV has no AVIF codec")
def test_one_frame_of_a_format_without_a_known_header_is_read(tmp_path):
    cv2.imwrite(str(tmp_path / "s.avif"), np.full((16, 16, 3), 100, np.uint8))
    assert read_image(tmp_path / "s.avif").shape == (16, 16, 3)


def test_a_multi_page_tiff_opencv_writes_is_refused(tmp_path):
    cv2.imwritemulti(str(tmp_path / "m.tif"), [np.full((8, 8), value, np.uint8) for value in (0, 100)])
    with pytest.raises(InputError, match="m.tif: holds 2 frames; give one image per file$"):
        read_image(tmp_path / "m.tif")


def _special(tmp_path: Path, kind: str) -> Path:
    if kind == "device":
        return Path("/dev/null")
    path = tmp_path / "x.png"
    if kind == "a FIFO":
        os.mkfifo(path)
    elif kind == "a folder":
        path.mkdir()
    else:
        server = socket.socket(socket.AF_UNIX)
        server.bind(str(path))
        server.close()
    return path


@pytest.mark.parametrize("kind", ["a FIFO", "a folder", "a socket", "device"])
@pytest.mark.parametrize("reader", [read_image, decode_file, open_video])
def test_what_is_no_regular_file_is_named_and_never_opened(tmp_path, kind, reader):
    path = _special(tmp_path, kind)
    shown = "a device" if kind == "device" else kind
    with pytest.raises(InputError, match=f"^{re.escape(str(path))}: is {shown}, not a regular file$"):
        reader(path)


def test_a_file_that_may_not_be_read_says_so(tmp_path, monkeypatch):
    (tmp_path / "x.png").write_bytes(png_header(8, 8))
    monkeypatch.setattr(paths.os, "access", lambda path, mode: False)
    with pytest.raises(InputError, match="x.png: cannot be read \\(permission denied\\)$"):
        read_image(tmp_path / "x.png")


def test_an_opencv_error_while_decoding_is_an_input_error_naming_the_file(tmp_path, monkeypatch):
    def failing_decode(data, flags):
        return cv2.cvtColor(np.zeros((2, 2, 2), np.uint8), cv2.COLOR_BGR2RGB)
    cv2.imwrite(str(tmp_path / "x.png"), RGB)
    monkeypatch.setattr(images.cv2, "imdecode", failing_decode)
    with pytest.raises(InputError, match="x.png: OpenCV cannot decode it \\(Invalid number of channels in input "
                                         "image:\\)$"):
        read_image(tmp_path / "x.png")


def test_file_names_in_messages_are_one_line(tmp_path):
    with pytest.raises(InputError, match=re.escape("a\\nb\\x1b[2J.png: no such file")):
        read_image(tmp_path / "a\nb\x1b[2J.png")


def pnm(magic: bytes, maxval: int, samples: np.ndarray) -> bytes:
    height, width = samples.shape[:2]
    body = samples.astype(">u2" if maxval > 255 else "u1").tobytes()  # the format's 16-bit samples: big-endian
    return b"%s\n%d %d\n%d\n" % (magic, width, height, maxval) + body


@pytest.mark.parametrize("maxval", [1, 3, 100, 254, 256, 1023, 4095, 65534])
def test_pnm_samples_are_scaled_by_the_headers_maxval_to_the_full_16_bit_range(tmp_path, maxval):
    samples = np.unique(np.linspace(0, maxval, 7).astype(np.int64)).reshape(1, -1)
    (tmp_path / "g.pgm").write_bytes(pnm(b"P5", maxval, samples))
    image = read_image(tmp_path / "g.pgm")
    assert image.dtype == np.uint16
    np.testing.assert_array_equal(image, (samples * 65535 + maxval // 2) // maxval)  # rounded, exactly
    assert (image[0, 0], image[0, -1]) == (0, 65535)


@pytest.mark.parametrize("maxval, dtype", [(255, np.uint8), (65535, np.uint16)])
def test_pnm_at_the_dtypes_maximum_is_kept_as_it_is(tmp_path, maxval, dtype):
    samples = np.array([[0, 1, 2, maxval]])
    (tmp_path / "g.pgm").write_bytes(pnm(b"P5", maxval, samples))
    image = read_image(tmp_path / "g.pgm")
    assert image.dtype == dtype
    np.testing.assert_array_equal(image, samples)


def test_a_10_bit_colour_ppm_keeps_rgb_order(tmp_path):
    samples = np.array([[[1023, 0, 512]]])
    (tmp_path / "c.ppm").write_bytes(pnm(b"P6", 1023, samples))
    np.testing.assert_array_equal(read_image(tmp_path / "c.ppm"), [[[65535, 0, 32800]]])


def test_a_pnm_sample_above_its_maxval_is_refused(tmp_path):
    (tmp_path / "g.pgm").write_bytes(pnm(b"P5", 1023, np.array([[0, 1100]])))
    with pytest.raises(InputError, match="g.pgm: holds samples up to 1100, above its header's maxval 1023$"):
        read_image(tmp_path / "g.pgm")


def test_a_10_bit_pair_gives_the_disparity_of_its_8_bit_version(tmp_path):
    model = load_model(provider="cpu")
    eight, ten = [], []
    for side in ("left", "right"):
        rgb = read_image(sample_file(f"{side}.png"))
        (tmp_path / f"{side}.ppm").write_bytes(pnm(b"P6", 1023, (rgb.astype(np.int64) * 1023 + 127) // 255))
        eight.append(rgb)
        ten.append(read_image(tmp_path / f"{side}.ppm"))
    assert np.abs(model.predict(*eight) - model.predict(*ten)).mean() < 0.5


def test_a_pair_is_read_as_two_images_with_one_look_at_the_memory(tmp_path, monkeypatch):
    looks = []
    monkeypatch.setattr(memory, "available_memory", lambda: looks.append(1) or 8 * 2 ** 30)
    write_image(tmp_path / "l.png", RGB)
    write_image(tmp_path / "r.png", RGB[::-1])
    left, right = read_images(tmp_path / "l.png", tmp_path / "r.png")
    np.testing.assert_array_equal(left, RGB)
    np.testing.assert_array_equal(right, RGB[::-1])
    assert looks == [1]


def test_a_pair_with_a_missing_side_is_refused_before_any_file_is_read(tmp_path, monkeypatch):
    write_image(tmp_path / "l.png", RGB)
    monkeypatch.setattr(images, "_decode", None)  # nothing is decoded
    with pytest.raises(InputError, match=f"^{re.escape(str(tmp_path / 'r.png'))}: no such file$"):
        read_images(tmp_path / "l.png", tmp_path / "r.png")


# Run in a fresh interpreter: OpenCV reads FFmpeg's log level once, when FFmpeg is first used in the process.
FFMPEG_SCRIPT = """
import sys
import numpy as np
from dmn_runtime.errors import InputError
from dmn_runtime.io.images import open_video, video_frames
try:
    open_video(sys.argv[1])
except InputError as error:
    print(error)
print(len(list(video_frames(sys.argv[2]))))
"""


def test_ffmpeg_prints_nothing_of_its_own_on_a_broken_or_damaged_video(tmp_path):
    import subprocess
    import sys

    from tests.helpers import write_video

    (tmp_path / "text.mp4").write_text("no video\n")
    write_video(tmp_path / "v.avi", [np.full((48, 64, 3), value, np.uint8) for value in (0, 90, 180)])
    data = bytearray((tmp_path / "v.avi").read_bytes())
    for index in range(2000, len(data) - 100, 37):  # the frames' JPEG data damaged, the container's index kept
        data[index] ^= 0xFF
    (tmp_path / "damaged.avi").write_bytes(bytes(data))
    env = {key: value for key, value in os.environ.items() if key != "OPENCV_FFMPEG_LOGLEVEL"}
    done = subprocess.run([sys.executable, "-c", FFMPEG_SCRIPT, str(tmp_path / "text.mp4"),
                           str(tmp_path / "damaged.avi")], capture_output=True, text=True, env=env, timeout=120)
    assert (done.returncode, done.stderr) == (0, "")  # FFmpeg said "moov atom not found", "huffman table ..."
    assert done.stdout.splitlines()[0] == f"{tmp_path / 'text.mp4'}: not a readable video"


def test_a_video_writer_that_does_not_open_is_one_error_and_nothing_on_stderr(tmp_path, capfd):
    sink = images.VideoSink(tmp_path / "v.mp4", fps=1e9)  # beyond MPEG-4's time base: the codec does not open
    with pytest.raises(OutputError) as raised:
        sink.write(np.zeros((48, 64, 3), np.uint8))
    sink.discard()
    assert str(raised.value) == f"{tmp_path / 'v.mp4'}: OpenCV cannot write .mp4 video (mp4v)"
    assert capfd.readouterr().err == ""  # OpenCV's '[ERROR:0@...] ... Could not open codec mpeg4'
    assert sorted(tmp_path.iterdir()) == []


# A --vis video under the file size limit: OpenCV's writer reports nothing, and its index or trailer is lost while
# every frame still reads back. Python ignores SIGXFSZ, so the write fails with EFBIG.
SIZE_LIMIT_SCRIPT = """
import resource, sys
import numpy as np
from dmn_runtime.errors import OutputError
from dmn_runtime.io.images import VideoSink
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[2]), int(sys.argv[2])))
sink = VideoSink(sys.argv[1], fps=10)
rng = np.random.default_rng(0)
for _ in range(6):
    sink.write(rng.integers(0, 255, (80, 96, 3), np.uint8))
try:
    sink.commit()
except OutputError as error:
    print(error)
"""


@pytest.mark.parametrize("suffix, limit", [(".avi", 20000), (".avi", 30000), (".mkv", 20000)])
def test_a_video_cut_by_the_file_size_limit_is_one_error_and_the_earlier_video_is_kept(tmp_path, suffix, limit):
    import subprocess
    import sys

    from tests.runtime.io.test_containers import write_sink

    earlier = write_sink(tmp_path / f"v{suffix}", count=2).read_bytes()  # under the limit
    assert len(earlier) < limit
    done = subprocess.run([sys.executable, "-c", SIZE_LIMIT_SCRIPT, str(tmp_path / f"v{suffix}"), str(limit)],
                          capture_output=True, text=True, timeout=120)
    assert (done.returncode, done.stderr) == (0, "")
    assert done.stdout == f"{tmp_path / f'v{suffix}'}: cannot write (File too large)\n"
    assert (tmp_path / f"v{suffix}").read_bytes() == earlier
    assert sorted(path.name for path in tmp_path.iterdir()) == [f"v{suffix}"]
