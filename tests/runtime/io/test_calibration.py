import os
import re

import numpy as np
import pytest

from dmn_runtime.errors import InputError
from dmn_runtime.io.calibration import StereoCalibration, check_depth_range, read_calibration, read_ndisp
from dmn_runtime.io.formats import disparity_to_depth

KITTI_CAM_TO_CAM = """calib_time: 09-Jan-2012 13:57:47
P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
P_rect_03: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
"""
KITTI_OBJECT = """P2: 7.070493e+02 0.000000e+00 6.040814e+02 4.575831e+01 0.000000e+00 7.070493e+02 1.805066e+02 -3.454157e-01 0.000000e+00 0.000000e+00 1.000000e+00 4.981016e-03
P3: 7.070493e+02 0.000000e+00 6.040814e+02 -3.341081e+02 0.000000e+00 7.070493e+02 1.805066e+02 2.330660e+00 0.000000e+00 0.000000e+00 1.000000e+00 3.201153e-03
"""
MIDDLEBURY = """cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]
cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]
doffs=131.111
baseline=193.001
width=2964
height=1988
ndisp=280
"""


def test_kitti_cam_to_cam(tmp_path):
    (tmp_path / "calib_cam_to_cam.txt").write_text(KITTI_CAM_TO_CAM)
    calibration = read_calibration(tmp_path / "calib_cam_to_cam.txt")
    assert calibration.focal_px == pytest.approx(721.5377)
    assert calibration.baseline_m == pytest.approx((44.85728 + 339.5242) / 721.5377)  # ~0.533 m
    assert calibration.principal_point == pytest.approx((609.5593, 172.854))
    assert calibration.doffs_px == 0


def test_kitti_object_p2_p3(tmp_path):
    (tmp_path / "000000.txt").write_text(KITTI_OBJECT)
    calibration = read_calibration(tmp_path / "000000.txt")
    assert (calibration.focal_px, calibration.baseline_m) == pytest.approx((707.0493, (45.75831 + 334.1081) / 707.0493))


def test_middlebury_calib_txt(tmp_path):
    (tmp_path / "calib.txt").write_text(MIDDLEBURY)
    calibration = read_calibration(tmp_path / "calib.txt")
    assert (calibration.focal_px, calibration.baseline_m, calibration.doffs_px, calibration.ndisp) == pytest.approx(
        (3997.684, 0.193001, 131.111, 280))
    assert calibration.principal_point == pytest.approx((1176.728, 1011.728))


CAM0 = "cam0=[400 0 320; 0 400 180; 0 0 1]\n"


@pytest.mark.parametrize("text, message", [
    ("hello\n", "c.txt: not a KITTI (P_rect_02/P_rect_03 or P2/P3) or Middlebury (cam0, baseline) calibration file"),
    ("P2: 1 2 3\nP3: 4 5 6\n", "c.txt:1: P2 must be 12 numbers (a 3x4 matrix), got 3"),
    ("P2: 700 0 600 -300 0 700 170 0 0 0 1 0\nP3: 700 0 600 45 0 700 170 0 0 0 1 0\n",
     "c.txt:1,2: baseline (P2[0, 3] - P3[0, 3]) / focal length must be > 0, got -0.4928571428571429"),
    ("P2: 0 0 600 0 0 700 170 0 0 0 1 0\nP3: 0 0 600 -45 0 700 170 0 0 0 1 0\n",
     "c.txt:1: focal length (P2[0, 0]) must be > 0, got 0"),
    ("P2: 1e300 0 600 1e300 0 700 170 0 0 0 1 0\nP3: 1e300 0 600 -1e300 0 700 170 0 0 0 1 0\n",
     "c.txt:1: each of P2's numbers must fit float32 (at most 3.40282e+38 in magnitude), got 1e+300"),
    (CAM0 + "baseline=100\ndoffs=1\nbaseline=200\n", "c.txt:4: baseline is given twice (lines 2 and 4)"),
    (KITTI_OBJECT + KITTI_CAM_TO_CAM, "c.txt:1,4: P2 and P_rect_02 are one camera's projection given twice (give "
                                      "one spelling)"),
    (KITTI_CAM_TO_CAM + KITTI_OBJECT.splitlines(keepends=True)[1], "c.txt:3,4: P_rect_03 and P3 are one camera's "
                                                                   "projection given twice (give one spelling)"),
    (KITTI_CAM_TO_CAM + KITTI_CAM_TO_CAM.replace("calib_time", "time").splitlines(keepends=True)[1],
     "c.txt:4: P_rect_02 is given twice (lines 2 and 4)"),
    ("cam0=[0 0 320; 0 400 180; 0 0 1]\nbaseline=100\ndoffs=1\n",
     "c.txt:1: focal length (cam0[0, 0]) must be > 0, got 0"),
    ("cam0=[nan 0 320; 0 400 180; 0 0 1]\nbaseline=100\ndoffs=1\n", "c.txt:1: each of cam0's numbers must be a finite number, got nan"),
    ("cam0=[400 0 x; 0 400 180; 0 0 1]\nbaseline=100\ndoffs=1\n", "c.txt:1: cam0 holds 'x', not a number"),
    ("cam0=[400 0 320; 0 400 180]\nbaseline=100\ndoffs=1\n", "c.txt:1: cam0 must be 9 numbers (a 3x3 matrix), got 6"),
    (CAM0 + "baseline=-100\ndoffs=1\n", "c.txt:2: baseline must be > 0, got -100"),
    (CAM0 + "baseline=1e999\ndoffs=1\n", "c.txt:2: baseline must be a finite number, got inf"),
    (CAM0 + "baseline=100 200\ndoffs=1\n", "c.txt:2: baseline must be one number, got 2"),
    (CAM0 + "baseline=100\ndoffs=inf\n", "c.txt:3: doffs must be a finite number, got inf"),
    (CAM0 + "baseline=100\n", "c.txt: gives neither doffs nor cam1 (whose cx - cam0's cx is doffs)"),
    (CAM0 + "baseline=100\ndoffs=1\nndisp=0\n", "c.txt:4: ndisp must be >= 1 and <= 1e+06, got 0"),
    (CAM0 + "baseline=100\ndoffs=1\nndisp=2.5\n", "c.txt:4: ndisp must be a whole number, got 2.5"),
    (CAM0 + "baseline=100\ndoffs=1e39\n", "c.txt:3: doffs must fit float32 (at most 3.40282e+38 in magnitude), got 1e+39"),
    (CAM0 + "baseline=100\ndoffs=1\nndisp=1e39\n",
     "c.txt:4: ndisp must fit float32 (at most 3.40282e+38 in magnitude), got 1e+39"),
    (CAM0 + "baseline=100\ndoffs=1\nndisp=2e6\n", "c.txt:4: ndisp must be >= 1 and <= 1e+06, got 2e+06"),
    ("cam0=[400 0 -1e39; 0 400 180; 0 0 1]\nbaseline=100\ndoffs=1\n",
     "c.txt:1: each of cam0's numbers must fit float32 (at most 3.40282e+38 in magnitude), got -1e+39"),
    ("cam0=[1e20 0 320; 0 400 180; 0 0 1]\nbaseline=1e23\ndoffs=1\n",
     "c.txt:1,2: focal length x baseline = 1e+20 x 1e+20 overflows (1e+40 is above 3.40282e+38)"),
    ("cam0=[1e-20 0 320; 0 400 180; 0 0 1]\nbaseline=1e-17\ndoffs=1\n",
     "c.txt:1,2: focal length x baseline = 1e-20 x 1e-20 underflows (1e-40 is below 1.17549e-38)"),
])
def test_unusable_calibration_is_named_by_file_and_line(tmp_path, monkeypatch, text, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c.txt").write_text(text)
    with pytest.raises(InputError) as error:
        read_calibration("c.txt")
    assert str(error.value) == message


@pytest.mark.parametrize("text", [KITTI_CAM_TO_CAM, KITTI_OBJECT, MIDDLEBURY])
def test_a_byte_order_mark_is_skipped(tmp_path, text):
    (tmp_path / "plain.txt").write_text(text)
    (tmp_path / "bom.txt").write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert read_calibration(tmp_path / "bom.txt") == read_calibration(tmp_path / "plain.txt")


def test_a_middlebury_calibration_with_doffs_needs_no_cam1(tmp_path):
    (tmp_path / "calib.txt").write_text(CAM0 + "doffs=10\nbaseline=100\n")
    assert read_calibration(tmp_path / "calib.txt") == StereoCalibration(400.0, 0.1, (320.0, 180.0), 10.0)


def test_without_doffs_it_comes_from_cam1(tmp_path):
    (tmp_path / "calib.txt").write_text(CAM0 + "cam1=[400 0 330; 0 400 180; 0 0 1]\nbaseline=100\n")
    assert read_calibration(tmp_path / "calib.txt").doffs_px == 10.0


@pytest.mark.parametrize("reader", [read_calibration, read_ndisp])
def test_a_fifo_is_named_not_opened(tmp_path, reader):
    os.mkfifo(tmp_path / "calib.txt")
    with pytest.raises(InputError, match=f"^{re.escape(str(tmp_path / 'calib.txt'))}: is a FIFO, not a regular file$"):
        reader(tmp_path / "calib.txt")


@pytest.mark.parametrize("reader", [read_calibration, read_ndisp])
def test_a_missing_calibration_file_is_named(tmp_path, reader):
    with pytest.raises(InputError, match="nope.txt: no such calibration file$"):
        reader(tmp_path / "nope.txt")


@pytest.mark.parametrize("text, ndisp", [(CAM0 + "ndisp=280\n", 280), (CAM0, None)])
def test_read_ndisp(tmp_path, text, ndisp):
    (tmp_path / "calib.txt").write_text(text)
    assert read_ndisp(tmp_path / "calib.txt") == ndisp


@pytest.mark.parametrize("focal, baseline, message", [
    (1e20, 1e20, "focal length x baseline = 1e+20 x 1e+20 overflows (1e+40 is above 3.40282e+38)"),
    (1e-30, 1e-30, "focal length x baseline = 1e-30 x 1e-30 underflows (1e-60 is below 1.17549e-38)"),
    (0.0, 0.5, "focal length must be > 0, got 0"),
    (700.0, float("nan"), "baseline must be a finite number, got nan"),
])
def test_focal_and_baseline_are_checked_when_a_calibration_is_made(focal, baseline, message):
    with pytest.raises(InputError) as error:
        StereoCalibration(focal, baseline)
    assert str(error.value) == message


@pytest.mark.parametrize("fields, message", [
    ({"doffs_px": 1e39}, "doffs must fit float32 (at most 3.40282e+38 in magnitude), got 1e+39"),
    ({"principal_point": (320.0, -1e39)}, "principal point must fit float32 (at most 3.40282e+38 in magnitude), "
                                          "got -1e+39"),
    ({"ndisp": 10 ** 7}, "ndisp must be >= 1 and <= 1e+06, got 1e+07"),
    ({"ndisp": 0}, "ndisp must be >= 1 and <= 1e+06, got 0"),
])
def test_every_number_of_a_calibration_fits_float32_and_ndisp_the_disparity_range(fields, message):
    with pytest.raises(InputError) as error:
        StereoCalibration(700.0, 0.5, **fields)
    assert str(error.value) == message


@pytest.mark.parametrize("calibration, max_disparity, message", [
    (StereoCalibration(700.0, 0.5, doffs_px=-200.0), 192.0,
     "doffs -200 leaves no valid depth: disparity + doffs <= 0 for every disparity from 0 to 192 px"),
    (StereoCalibration(700.0, 0.5, doffs_px=-192.0), 192.0,
     "doffs -192 leaves no valid depth: disparity + doffs <= 0 for every disparity from 0 to 192 px"),
    (StereoCalibration(1e-18, 1e-19), 192.0, "the nearest depth, focal length x baseline / (max disparity + doffs) "
                                             "= 1e-37 x 0.00520833 underflows (5.20833e-40 is below 1.17549e-38)"),
    (StereoCalibration(700.0, 0.5), float("inf"), "max disparity must be a finite number, got inf"),
])
def test_check_depth_range_refuses_a_calibration_that_leaves_no_usable_depth(calibration, max_disparity, message):
    with pytest.raises(InputError) as error:
        check_depth_range(calibration, max_disparity)
    assert str(error.value) == message


def test_check_depth_range_names_the_lines_of_a_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "calib.txt").write_text(CAM0 + "baseline=100\ndoffs=-300\n")
    with pytest.raises(InputError) as error:
        check_depth_range(read_calibration("calib.txt"), 192)
    assert str(error.value) == ("calib.txt:3: doffs -300 leaves no valid depth: disparity + doffs <= 0 for every "
                                "disparity from 0 to 192 px")


@pytest.mark.parametrize("doffs", [0.0, -191.5, 131.111])
def test_a_calibration_check_depth_range_accepts_gives_finite_depth_at_the_max_disparity(doffs):
    calibration = StereoCalibration(3997.684, 0.193001, doffs_px=doffs)
    check_depth_range(calibration, 192)
    depth = disparity_to_depth(np.array([[192.0]], np.float32), calibration.focal_px, calibration.baseline_m, doffs)
    assert np.isfinite(depth).all() and (depth > 0).all()
