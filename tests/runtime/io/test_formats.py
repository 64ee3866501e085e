import errno
import io
import os
import re
import warnings

import cv2
import numpy as np
import pytest

from dmn_runtime.errors import InputError, OutputError
from dmn_runtime.io import atomic
from dmn_runtime.io.images import write_image
from dmn_runtime.io.reports import write_csv, write_json
from dmn_runtime.io.formats import (SaturationWarning, _kitti_map, colorize, decode_kitti_png, disparity_to_depth,
                                 encode_kitti_png, read_disparity, read_npy, read_pfm, write_confidence, write_depth,
                                 write_disparity, write_pfm, write_ply)

DISPARITY = np.array([[0.5, 1.0 / 256, 100.123], [255.99, 3.3, 17.0]], np.float32)


def test_kitti_png_round_trips_within_half_a_step(tmp_path):
    write_disparity(tmp_path / "d.png", DISPARITY)
    encoded = cv2.imread(str(tmp_path / "d.png"), cv2.IMREAD_UNCHANGED)
    assert encoded.dtype == np.uint16
    decoded, valid = read_disparity(tmp_path / "d.png")
    assert valid.all()
    np.testing.assert_allclose(decoded, DISPARITY, rtol=0, atol=0.5 / 256)


def test_kitti_png_marks_invalid_as_zero_and_keeps_tiny_disparities_valid():
    encoded = encode_kitti_png(np.array([[0.0, -1.0, np.nan, 1e-4]], np.float32))
    np.testing.assert_array_equal(encoded, [[0, 0, 0, 1]])
    assert decode_kitti_png(encoded)[1].tolist() == [[False, False, False, True]]


def test_kitti_png_saturates_with_a_warning():
    with pytest.warns(SaturationWarning, match="^2 disparity values above 255.996 px saturated in the 16-bit PNG$"):
        encoded = encode_kitti_png(np.array([[300.0, 256.5, 10.0]], np.float32))
    np.testing.assert_array_equal(encoded, [[65535, 65535, 2560]])


def test_no_warning_below_saturation():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        encode_kitti_png(DISPARITY)


@pytest.mark.parametrize("shape", [(2, 3), (4, 5, 3)])
def test_pfm_round_trips_exactly(tmp_path, shape):
    image = np.random.default_rng(0).normal(size=shape).astype(np.float32)
    image.flat[0] = np.inf
    write_pfm(tmp_path / "d.pfm", image)
    np.testing.assert_array_equal(read_pfm(tmp_path / "d.pfm"), image)


def test_pfm_is_written_as_the_format_says(tmp_path):
    write_pfm(tmp_path / "d.pfm", np.array([[1, 2], [3, 4]], np.float32))
    data = (tmp_path / "d.pfm").read_bytes()
    assert data[:12] == b"Pf\n2 2\n-1.0\n"
    # bottom row first, little-endian
    np.testing.assert_array_equal(np.frombuffer(data[12:], "<f4"), [3, 4, 1, 2])


def test_a_big_endian_pfm_written_by_someone_else_is_read(tmp_path):
    (tmp_path / "b.pfm").write_bytes(b"Pf\n2 1\n1.0\n" + np.array([1.5, -2.0], ">f4").tobytes())
    np.testing.assert_array_equal(read_pfm(tmp_path / "b.pfm"), [[1.5, -2.0]])


@pytest.mark.parametrize("content, message", [
    (b"P6\n1 1\n255\n\x00\x00\x00", "not a PFM file$"),
    (b"Pf\n2 2\n-1.0\n" + b"\x00" * 8, r"truncated PFM \(2 of 4 values for 2x2\)$"),
    (b"Pf\nfoo\n-1.0\n", "bad PFM size line$"),
    (b"Pf\n2 2\n-1.0\n" + b"\x00" * 20, r"x.pfm: 4 bytes after the 4 values a 2x2 PFM holds$"),
])
def test_bad_pfm_files_are_named(tmp_path, content, message):
    (tmp_path / "x.pfm").write_bytes(content)
    with pytest.raises(InputError, match=message):
        read_pfm(tmp_path / "x.pfm")


@pytest.mark.parametrize("order", ["C", "F"])
def test_npy_holds_the_bytes_np_save_writes_for_the_array_in_c_order(tmp_path, order):
    array = np.asarray(np.arange(12, dtype=np.float32).reshape(3, 4), order=order)
    write_disparity(tmp_path / "d.npy", array)
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(array))
    assert (tmp_path / "d.npy").read_bytes() == buffer.getvalue()
    np.testing.assert_array_equal(np.load(tmp_path / "d.npy"), array)


WRITERS = {
    "disparity.png": lambda path: write_disparity(path, DISPARITY),
    "disparity.pfm": lambda path: write_disparity(path, DISPARITY),
    "disparity.npy": lambda path: write_disparity(path, DISPARITY),
    "depth.png": lambda path: write_depth(path, DISPARITY / 10),
    "confidence.pfm": lambda path: write_confidence(path, np.zeros((2, 3), np.float32)),
    "cloud.ply": lambda path: write_ply(path, DISPARITY, np.zeros((2, 3), np.uint8), 1.0, (1.0, 1.0)),
    "vis.png": lambda path: write_image(path, colorize(DISPARITY, 256)),
    "report.json": lambda path: write_json(path, {"a": 1}),
    "rows.csv": lambda path: write_csv(path, [{"a": 1}]),
}


@pytest.mark.parametrize("name", list(WRITERS))
def test_a_full_disk_is_one_line_naming_the_file_and_the_old_file_stays(tmp_path, monkeypatch, name):
    (tmp_path / name).write_bytes(b"an earlier run's file")

    def full(descriptor, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(atomic.os, "write", full)
    with pytest.raises(OutputError) as raised:
        WRITERS[name](tmp_path / name)
    assert str(raised.value) == f"{tmp_path / name}: cannot write (No space left on device)"
    assert {path.name: path.read_bytes() for path in tmp_path.iterdir()} == {name: b"an earlier run's file"}


@pytest.mark.parametrize("name", list(WRITERS))
def test_a_file_name_that_is_not_utf8_is_written_by_the_python_api(tmp_path, name):
    path = tmp_path / os.fsdecode(b"\xff" + name.encode())  # OpenCV never sees the name
    WRITERS[name](path)
    assert [entry.name for entry in tmp_path.iterdir()] == [path.name] and path.stat().st_size > 0


@pytest.mark.parametrize("content, message", [(b"junk", "not a readable .npy file"),
                                              (None, r"expected an H x W array, got shape \(3,\)")])
def test_bad_npy_files_are_named(tmp_path, content, message):
    if content is None:
        np.save(tmp_path / "d.npy", np.zeros(3, np.float32))
    else:
        (tmp_path / "d.npy").write_bytes(content)
    with pytest.raises(InputError, match=message):
        read_disparity(tmp_path / "d.npy")


def test_an_unknown_suffix_is_refused_before_anything_is_written(tmp_path):
    with pytest.raises(OutputError, match="d.jpg: disparity output must end in .png, .pfm, .npy$"):
        write_disparity(tmp_path / "d.jpg", DISPARITY)
    assert list(tmp_path.iterdir()) == []


def test_depth_is_focal_times_baseline_over_disparity_plus_doffs():
    depth = disparity_to_depth(np.array([[10.0, 0.0, -1.0, 5.0, np.inf, np.nan]], np.float32), focal_px=700,
                               baseline_m=0.5, doffs_px=0.0)
    np.testing.assert_array_equal(depth, np.array([[35.0, np.inf, np.inf, 70.0, np.inf, np.inf]], np.float32))
    np.testing.assert_allclose(disparity_to_depth(np.array([[10.0]]), 1000, 0.2, doffs_px=10), [[10.0]])


def test_depth_png_is_millimetres_with_zero_invalid(tmp_path):
    with pytest.warns(SaturationWarning, match="z.png: 1 depth values above 65.535 m saturated"):
        write_depth(tmp_path / "z.png", np.array([[1.2345, np.inf], [0.001, 70.0]], np.float32))
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / "z.png"), cv2.IMREAD_UNCHANGED),
                                  [[1234, 0], [1, 65535]])


CONFIDENCE = np.array([[0.0, 1.0, 0.5], [1 / 65535, 0.25, 0.999999]], np.float32)


def test_a_confidence_png_is_round_c_times_65535_in_16_bits(tmp_path):
    write_confidence(tmp_path / "c.png", CONFIDENCE)
    encoded = cv2.imread(str(tmp_path / "c.png"), cv2.IMREAD_UNCHANGED)
    assert encoded.dtype == np.uint16
    np.testing.assert_array_equal(encoded, [[0, 65535, 32768], [1, 16384, 65535]])
    np.testing.assert_array_equal(encoded, np.rint(CONFIDENCE.astype(np.float64) * 65535))
    assert np.abs(encoded / 65535 - CONFIDENCE).max() <= 0.5 / 65535


@pytest.mark.parametrize("suffix, read", [(".pfm", read_pfm), (".npy", read_npy)])
def test_a_float_confidence_round_trips_exactly(tmp_path, suffix, read):
    write_confidence(tmp_path / f"c{suffix}", CONFIDENCE)
    np.testing.assert_array_equal(read(tmp_path / f"c{suffix}"), CONFIDENCE)


@pytest.mark.parametrize("name, values, message", [
    ("c.png", np.array([[0.5, 1.5]], np.float32), "confidence must lie in [0, 1], got values from 0.5 to 1.5"),
    ("c.pfm", np.array([[-0.25, 0.5]], np.float32), "confidence must lie in [0, 1], got values from -0.25 to 0.5"),
    ("c.npy", np.array([[np.nan, 0.5]], np.float32), "confidence holds NaN or inf at 1 of 2 elements"),
    ("c.jpg", CONFIDENCE, "c.jpg: confidence output must end in .png, .pfm, .npy"),
])
def test_a_bad_confidence_is_refused_before_anything_is_written(tmp_path, name, values, message):
    with pytest.raises((InputError, OutputError)) as raised:
        write_confidence(tmp_path / name, values)
    assert str(raised.value).replace(f"{tmp_path}/", "") == message
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("fraction, rgb", [(0.0, (0, 0, 0)), (1.0, (255, 255, 255)), (2.0, (255, 255, 255)),
                                           (114 / 1000 / 2, (0, 0, 128)), (114 / 1000, (0, 0, 255)),
                                           ((114 + 185 / 2) / 1000, (128, 0, 128))])
def test_colorize_follows_the_kitti_devkit_map(fraction, rgb):
    got = colorize(np.array([[fraction * 50]], np.float32), 50)[0, 0].astype(int)
    np.testing.assert_allclose(got, rgb, atol=1)  # half-way points may round either way


def test_the_colour_table_is_within_one_level_of_the_exact_map_everywhere():
    ramp = np.linspace(-1, 51, 200_001, dtype=np.float32)[None]
    exact = _kitti_map(np.clip(ramp / 50, 0, 1))
    assert np.abs(colorize(ramp, 50).astype(int) - exact).max() <= 1


@pytest.mark.parametrize("value, rgb", [(np.nan, (0, 0, 0)), (-np.inf, (0, 0, 0)), (np.inf, (255, 255, 255)),
                                        (1e30, (255, 255, 255))])
def test_colorize_maps_non_finite_and_huge_values_to_the_ends(value, rgb):
    assert tuple(colorize(np.array([[value]], np.float32), 50)[0, 0]) == rgb


def test_ply_holds_the_finite_points_with_their_colours(tmp_path):
    depth = np.array([[2.0, np.inf], [4.0, 1.0]], np.float32)
    colors = np.array([[[1, 2, 3], [4, 5, 6]], [[7, 8, 9], [10, 11, 12]]], np.uint8)
    assert write_ply(tmp_path / "p.ply", depth, colors, focal_px=2.0, principal_point=(0.0, 0.0)) == 3
    data = (tmp_path / "p.ply").read_bytes()
    header, body = data.split(b"end_header\n")
    assert b"element vertex 3" in header
    points = np.frombuffer(body, [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1")])
    assert points.tolist() == [(0.0, 0.0, 2.0, 1, 2, 3), (0.0, 2.0, 4.0, 7, 8, 9), (0.5, 0.5, 1.0, 10, 11, 12)]


@pytest.mark.parametrize("depth, colors, focal, message", [
    (np.ones((2, 2), np.float32), np.zeros((2, 3, 3), np.uint8), 2.0,
     "depth has shape (2, 2) but colours has shape (2, 3, 3)"),
    (np.ones((2, 2), np.float32), np.zeros((2, 2, 3), np.uint8), 0.0, "focal length must be > 0, got 0"),
    (np.ones((2, 2), np.float32), np.zeros((2, 2, 3), np.uint8), np.inf, "focal length must be a finite number, got inf"),
    (np.ones((2, 2, 1), np.float32), np.zeros((2, 2, 3), np.uint8), 2.0,
     "depth must have 2 dimensions, got shape (2, 2, 1)"),
    (np.ones((2, 2), np.float32), np.full((2, 2, 3), 0.5, np.float32), 2.0, "colours must be uint8, got float32"),
    (np.ones((2, 2), np.float32), np.ma.zeros((2, 2, 3), np.uint8), 2.0, "colours is a masked array: its masked "
     "samples would be used as the values stored under the mask; give array.filled(value)"),
    (np.ma.ones((2, 2), np.float32), np.zeros((2, 2, 3), np.uint8), 2.0, "depth is a masked array: its masked "
     "samples would be used as the values stored under the mask; give array.filled(value)"),
])
def test_ply_refuses_a_depth_colours_or_focal_that_do_not_fit(tmp_path, depth, colors, focal, message):
    with pytest.raises(InputError) as caught:
        write_ply(tmp_path / "p.ply", depth, colors, focal_px=focal, principal_point=(0.0, 0.0))
    assert str(caught.value) == message
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("suffix", [".png", ".pfm", ".npy"])
def test_a_disparity_file_that_is_a_fifo_is_named_not_opened(tmp_path, suffix):
    os.mkfifo(tmp_path / f"d{suffix}")
    with pytest.raises(InputError, match=f"^{re.escape(str(tmp_path / f'd{suffix}'))}: is a FIFO, not a regular "
                                         "file$"):
        read_disparity(tmp_path / f"d{suffix}")


@pytest.mark.parametrize("suffix", [".png", ".pfm", ".npy"])
def test_a_missing_disparity_file_is_named(tmp_path, suffix):
    with pytest.raises(InputError, match=f"d{suffix}: no such file$"):
        read_disparity(tmp_path / f"d{suffix}")


@pytest.mark.parametrize("content, message", [
    (b"Pf\n2 1\nnan\n" + b"\0" * 8, "bad PFM scale line$"),
    (b"Pf\n2 1\nhello\n" + b"\0" * 8, "bad PFM scale line$"),
    (b"Pf\n0 1\n-1.0\n", r"empty PFM \(0x1\)$"),
])
def test_bad_pfm_scale_and_size_are_named(tmp_path, content, message):
    (tmp_path / "x.pfm").write_bytes(content)
    with pytest.raises(InputError, match=message):
        read_pfm(tmp_path / "x.pfm")


def test_an_empty_npy_file_is_named(tmp_path):
    (tmp_path / "d.npy").write_bytes(b"")
    with pytest.raises(InputError, match=r"d.npy: not a readable .npy file \(EOF: reading magic string, expected 8 "
                                         r"bytes got 0\)$"):
        read_disparity(tmp_path / "d.npy")


def _npy_header(shape: tuple[int, ...], descr: str = "<f4", version: bytes = b"\x01\x00") -> bytes:
    header = repr({"descr": descr, "fortran_order": False, "shape": shape}).encode()
    header += b" " * (117 - len(header)) + b"\n"
    return b"\x93NUMPY" + version + len(header).to_bytes(2, "little") + header


@pytest.mark.parametrize("content, message", [
    (_npy_header((100000, 100000)) + b"\0" * 16,
     "truncated .npy (16 of 40000000000 bytes for shape (100000, 100000))"),
    (_npy_header((2, 3)) + b"\0" * 20, "truncated .npy (20 of 24 bytes for shape (2, 3))"),
    (_npy_header((2, 3), "|O"), "expected numbers, got object values"),
    (_npy_header((2, 3, 1)), "expected an H x W array, got shape (2, 3, 1)"),
    (_npy_header((2, 3), version=b"\x03\x00"), "not a readable .npy file (format version 3.0)"),
])
def test_a_npy_header_is_checked_before_its_data_is_read(tmp_path, content, message):
    (tmp_path / "d.npy").write_bytes(content)
    with pytest.raises(InputError) as raised:
        read_npy(tmp_path / "d.npy")
    assert str(raised.value) == f"{tmp_path}/d.npy: {message}"


def test_a_npy_too_large_for_memory_is_refused_from_its_header(tmp_path, monkeypatch):
    np.save(tmp_path / "d.npy", np.zeros((1024, 2048), np.float32))
    monkeypatch.setattr("dmn_runtime.validation.memory.available_memory", lambda: 2 ** 20)
    with pytest.raises(InputError) as raised:
        read_npy(tmp_path / "d.npy")
    assert str(raised.value) == (f"{tmp_path}/d.npy: its header says 2048x1024, which needs about 40 MiB to decode, "
                                 "more than the 1 MiB available")


@pytest.mark.parametrize("write, name, values, message", [
    (write_pfm, "d.pfm", np.full((4, 4), np.nan, np.float32),
     "d.pfm: image holds NaN or -inf at 16 of 16 elements (inf marks an unknown value)"),
    (write_disparity, "d.npy", np.full((4, 4), np.nan, np.float32),
     "d.npy: disparity holds NaN or -inf at 16 of 16 elements (inf marks an unknown value)"),
    (write_disparity, "d.png", np.array([[-np.inf, 1.0]], np.float32),
     "d.png: disparity holds NaN or -inf at 1 of 2 elements (inf marks an unknown value)"),
    (write_disparity, "d.pfm", np.array([[1e300, 1.0]]), "d.pfm: disparity holds 1 value beyond float32's range "
                                                           "(+-3.40282e+38)"),
    (write_depth, "z.pfm", np.zeros((2, 4, 4), np.float32), "z.pfm: depth must be H x W, got shape (2, 4, 4)"),
    (write_depth, "z.npy", np.array([[np.nan]], np.float32),
     "z.npy: depth holds NaN or -inf at 1 of 1 elements (inf marks an unknown value)"),
    (write_pfm, "d.pfm", np.zeros((2, 4, 4), np.float32), "d.pfm: image must be H x W or H x W x 3, got shape "
                                                          "(2, 4, 4)"),
])
def test_a_map_that_no_file_can_hold_is_refused_before_anything_is_written(tmp_path, write, name, values, message):
    with pytest.raises(InputError) as raised:
        write(tmp_path / name, values)
    assert str(raised.value) == f"{tmp_path}/{message}"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("suffix, read", [(".pfm", read_pfm), (".npy", read_npy)])
def test_inf_is_kept_as_unknown_in_float_files(tmp_path, suffix, read):
    disparity = np.array([[np.inf, 2.5]], np.float32)
    write_disparity(tmp_path / f"d{suffix}", disparity)
    np.testing.assert_array_equal(read(tmp_path / f"d{suffix}"), disparity)


@pytest.mark.parametrize("focal, baseline, doffs, message", [
    (1e20, 1e20, 0.0, "focal length x baseline = 1e+20 x 1e+20 overflows (1e+40 is above 3.40282e+38)"),
    (float("nan"), 1.0, 0.0, "focal length must be a finite number, got nan"),
    (700.0, 0.0, 0.0, "baseline must be > 0, got 0"),
    (700.0, 0.5, float("inf"), "doffs must be a finite number, got inf"),
])
def test_depth_needs_finite_positive_focal_and_baseline_within_float32(focal, baseline, doffs, message):
    with pytest.raises(InputError) as raised:
        disparity_to_depth(DISPARITY, focal, baseline, doffs)
    assert str(raised.value) == message


@pytest.mark.parametrize("max_value, message", [
    (0.0, "colormap range must be >= 0.00390625 and <= 1e+06, got 0"),
    (1e-300, "colormap range must be >= 0.00390625 and <= 1e+06, got 1e-300"),
    (float("nan"), "colormap range must be a finite number, got nan"),
])
def test_colorize_takes_a_disparity_scale_as_its_range(max_value, message):
    with pytest.raises(InputError) as raised:
        colorize(DISPARITY, max_value)
    assert str(raised.value) == message


@pytest.mark.parametrize("value, message", [(1e300, "holds 1 value beyond float32's range (+-3.40282e+38)"),
                                            (-1e39, "holds 1 value beyond float32's range (+-3.40282e+38)")])
def test_a_npy_value_beyond_float32_is_refused_not_cast_to_inf(tmp_path, value, message):
    array = np.ones((4, 4))
    array[1, 2] = value
    np.save(tmp_path / "t.npy", array)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InputError) as raised:
            read_npy(tmp_path / "t.npy")
    assert str(raised.value) == f"{tmp_path / 't.npy'}: the array {message}"


def test_a_depth_beyond_float32_once_in_mm_saturates_the_png_without_an_overflow_warning(tmp_path):
    depth = disparity_to_depth(np.array([[0.5, 10.0]], np.float32), 1e19, 1e19)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        write_depth(tmp_path / "z.png", depth)
    assert [str(warning.message) for warning in caught] == [
        f"{tmp_path / 'z.png'}: 2 depth values above 65.535 m saturated in the 16-bit PNG"]
    assert cv2.imread(str(tmp_path / "z.png"), cv2.IMREAD_UNCHANGED).tolist() == [[65535, 65535]]


@pytest.mark.parametrize("convert", [lambda d: colorize(d, 64.0), lambda d: disparity_to_depth(d, 100.0, 0.5)])
def test_a_masked_disparity_is_refused_where_it_becomes_colours_or_depth(convert):
    disparity = np.ma.masked_array(np.ones((2, 2), np.float32), mask=[[True, False], [False, False]])
    with pytest.raises(InputError) as caught:
        convert(disparity)
    assert str(caught.value) == ("disparity is a masked array: its masked samples would be used as the values stored "
                                 "under the mask; give array.filled(value)")


def _whole_outputs(folder):
    """One file of each kind dmn-infer writes: disparity .png/.pfm/.npy, a colour map and a point cloud."""
    from dmn_runtime.io.formats import write_disparity, write_ply

    disparity = np.linspace(1, 30, 48 * 64, dtype=np.float32).reshape(48, 64)
    for suffix in (".png", ".pfm", ".npy"):
        write_disparity(folder / f"d{suffix}", disparity)
    write_image(folder / "v.png", colorize(disparity, 30.0))
    write_ply(folder / "p.ply", disparity, np.zeros((48, 64), np.uint8), 50.0, (32.0, 24.0))
    return sorted(folder.iterdir())


@pytest.mark.parametrize("cut, reason", [
    (lambda data: b"", "0 bytes"),
    (lambda data: data[:-1], "{size} bytes where its header declares {whole}"),
    (lambda data: data + b"\0", "{size} bytes where its header declares {whole}"),
])
def test_a_cut_or_longer_output_is_no_whole_file_and_each_writers_file_is(tmp_path, cut, reason):
    from dmn_runtime.io.formats import incomplete

    for path in _whole_outputs(tmp_path):
        assert incomplete(path) is None, path
        whole = path.stat().st_size
        path.write_bytes(cut(path.read_bytes()))
        size = path.stat().st_size
        expected = reason.format(size=size, whole=whole)
        if path.suffix == ".png" and size:  # a PNG says no size: its end is what is missing (or follows)
            expected = "no PNG signature or no PNG end"
        assert incomplete(path) == expected, path


def test_a_file_of_another_format_under_an_output_name_is_no_whole_file(tmp_path):
    from dmn_runtime.io.formats import incomplete

    for suffix, reason in ((".pfm", "no PFM header"), (".npy", "no NPY header"), (".ply", "no PLY header"),
                           (".png", "no PNG signature or no PNG end")):
        (tmp_path / f"x{suffix}").write_text("hello\n")
        assert incomplete(tmp_path / f"x{suffix}") == reason
