"""One pair's outputs: their form in the path plan, and their files written all or none."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from dmn_runtime.errors import InputError, OutputError
from dmn_runtime.io.calibration import StereoCalibration
from dmn_runtime.io.formats import read_npy, read_pfm
from dmn_runtime.io.images import VIDEO_OUTPUT_SUFFIXES
from dmn_runtime.running.outputs import Outputs, path_plan, write_outputs
from dmn_runtime.validation.paths import Output

DISPARITY = np.array([[1.0, 2.0, 4.0], [8.0, 16.0, 32.0]], np.float32)
LEFT = np.full((2, 3, 3), 7, np.uint8)
ALL = dict(vis_max=32.0, calibration=StereoCalibration(10.0, 0.5), suffix=".pfm")


CONFIDENCE = np.array([[0.9, 0.2, 0.5], [0.49, 1.0, 0.0]], np.float32)
KINDS = {"d": "disparity", "v": "vis", "z": "depth", "p": "ply", "c": "confidence"}


def every(folder, **given):
    return Outputs(disparity=folder / "d", vis=folder / "v", depth=folder / "z", ply=folder / "p", confidence=folder / "c",
                   **ALL, **given)


def test_a_pair_writes_its_five_files_into_their_folders(tmp_path):
    for kind in KINDS:
        (tmp_path / kind).mkdir()
    write_outputs(every(tmp_path).for_pair("a"), DISPARITY, LEFT, confidence=CONFIDENCE)
    assert sorted(str(path.relative_to(tmp_path)) for path in tmp_path.rglob("*") if path.is_file()) == [
        "c/a.pfm", "d/a.pfm", "p/a.ply", "v/a.png", "z/a.pfm"]
    np.testing.assert_array_equal(read_pfm(tmp_path / "d" / "a.pfm"), DISPARITY)
    np.testing.assert_array_equal(read_pfm(tmp_path / "c" / "a.pfm"), CONFIDENCE)


@pytest.mark.parametrize("blocked", list(KINDS))
def test_a_file_that_cannot_be_put_in_place_takes_the_pairs_other_files_with_it(tmp_path, blocked):
    for kind in KINDS:
        (tmp_path / kind).mkdir()
    target = every(tmp_path).for_pair("a").paths[KINDS[blocked]]
    target.mkdir()  # a folder where the file goes: its rename fails
    with pytest.raises(OutputError) as raised:
        write_outputs(every(tmp_path).for_pair("a"), DISPARITY, LEFT, confidence=CONFIDENCE)
    assert str(raised.value) == f"{target}: cannot write (Is a directory)"
    assert [path for path in tmp_path.rglob("*") if path.is_file()] == []


@pytest.mark.parametrize("outputs, folders, vis_video, plan", [
    pytest.param(Outputs(disparity=Path("d.png"), vis=Path("v.png"), confidence=Path("c.npy")), False, False,
                 [Output("-o", Path("d.png"), suffixes=(".png", ".pfm", ".npy")),
                  Output("--vis", Path("v.png"), suffixes=(".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".tif", ".tiff",
                                                           ".webp")),
                  Output("--confidence", Path("c.npy"), suffixes=(".png", ".pfm", ".npy"))], id="one_pair"),
    pytest.param(Outputs(disparity=Path("d"), depth=Path("z"), ply=Path("p"), confidence=Path("c")), True, False,
                 [Output("-o", Path("d"), folder=True), Output("--depth", Path("z"), folder=True),
                  Output("--ply", Path("p"), folder=True), Output("--confidence", Path("c"), folder=True)],
                 id="many_pairs"),
    pytest.param(Outputs(disparity=Path("d"), vis=Path("v.mp4")), True, True,
                 [Output("-o", Path("d"), folder=True), Output("--vis", Path("v.mp4"), suffixes=VIDEO_OUTPUT_SUFFIXES)], id="vis_video"),
])
def test_the_path_plan_gives_each_output_its_form(outputs, folders, vis_video, plan):
    assert path_plan(outputs, folders=folders, vis_video=vis_video) == plan


@pytest.mark.parametrize("outputs, vis_video, message", [
    pytest.param(Outputs(disparity=Path("d.npy")), False, "d.npy: with many pairs, -o names a folder, not a file",
                 id="disparity_file"),
    pytest.param(Outputs(disparity=Path("d"), vis=Path("v.avi")), False, "v.avi: with many pairs, --vis names a folder, not a file",
                 id="vis_video_without_videos"),
    pytest.param(Outputs(vis=Path("v.jpg")), True,
                 "v.jpg: --vis output must end in .mp4, .avi, .mkv, .mov, .m4v",
                 id="vis_image_with_videos"),
    pytest.param(Outputs(ply=Path("p\n.ply")), False, "p\\n.ply: with many pairs, --ply names a folder, not a file",
                 id="a_newline_in_the_name_stays_one_line"),
])
def test_many_pairs_given_a_file_name_is_refused(outputs, vis_video, message):
    with pytest.raises(OutputError) as raised:
        path_plan(outputs, folders=True, vis_video=vis_video)
    assert str(raised.value) == message


def test_a_folder_named_like_a_file_that_exists_is_a_folder(tmp_path):
    (tmp_path / "out.png").mkdir()
    assert path_plan(Outputs(disparity=tmp_path / "out.png"), folders=True) == [Output("-o", tmp_path / "out.png", folder=True)]


def ply_points(path: Path) -> int:
    header = path.read_bytes().split(b"end_header\n")[0].decode()
    return int(header.split("element vertex ")[1].split()[0])


@pytest.mark.parametrize("threshold, invalid", [
    pytest.param(0.5, [[False, True, False], [True, False, True]], id="half"),
    pytest.param(0.0, [[False] * 3] * 2, id="zero_masks_nothing"),
    pytest.param(1.0, [[True, True, True], [True, False, True]], id="one_keeps_the_certain_only"),
])
def test_min_confidence_marks_disparity_depth_and_points_invalid_exactly_below_it(tmp_path, threshold, invalid):
    invalid = np.array(invalid)
    calibration = StereoCalibration(10.0, 0.5)
    names = dict(disparity=tmp_path / "d.png", depth=tmp_path / "z.npy", ply=tmp_path / "p.ply",
                 vis=tmp_path / "v.png")
    write_outputs(Outputs(**names, vis_max=32.0, calibration=calibration, min_confidence=threshold), DISPARITY,
                  LEFT, confidence=CONFIDENCE)
    kitti = cv2.imread(str(names["disparity"]), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(kitti == 0, invalid)
    np.testing.assert_array_equal(kitti[~invalid], np.rint(DISPARITY[~invalid] * 256))
    depth = read_npy(names["depth"])
    np.testing.assert_array_equal(np.isinf(depth), invalid)
    np.testing.assert_array_equal(depth[~invalid], np.float32(5.0) / DISPARITY[~invalid])
    assert ply_points(names["ply"]) == int((~invalid).sum())
    write_outputs(Outputs(vis=tmp_path / "all.png", vis_max=32.0), DISPARITY, LEFT)
    assert names["vis"].read_bytes() == (tmp_path / "all.png").read_bytes()  # the colour map shows every pixel


def test_min_confidence_in_a_pfm_is_inf(tmp_path):
    write_outputs(Outputs(disparity=tmp_path / "d.pfm", min_confidence=0.5), DISPARITY, LEFT, confidence=CONFIDENCE)
    np.testing.assert_array_equal(read_pfm(tmp_path / "d.pfm"),
                                  np.where(CONFIDENCE < 0.5, np.float32(np.inf), DISPARITY))


@pytest.mark.parametrize("given", [dict(confidence="c.png"), dict(disparity="d.png", min_confidence=0.5)])
def test_outputs_that_need_the_confidence_are_refused_without_it(tmp_path, given):
    outputs = Outputs(**{key: tmp_path / value if isinstance(value, str) else value for key, value in given.items()})
    with pytest.raises(InputError) as raised:
        write_outputs(outputs, DISPARITY, LEFT)
    assert str(raised.value) == "--confidence and --min-confidence need the pair's confidence"
    assert list(tmp_path.iterdir()) == []
