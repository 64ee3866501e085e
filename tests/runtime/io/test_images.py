import cv2
import numpy as np
import pytest

from dmn_runtime.errors import InputError, OutputError
from dmn_runtime.io.images import read_image, video_frames, write_image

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
