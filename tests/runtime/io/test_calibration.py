import pytest

from dmn_runtime.io.calibration import read_calibration
from dmn_runtime.errors import InputError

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


@pytest.mark.parametrize("text, message", [
    ("hello\n", "not a KITTI .* or Middlebury .* calibration file$"),
    ("P2: 1 2 3\nP3: 4 5 6\n", "malformed calibration"),
])
def test_unusable_calibration_is_named(tmp_path, text, message):
    (tmp_path / "c.txt").write_text(text)
    with pytest.raises(InputError, match=message):
        read_calibration(tmp_path / "c.txt")
