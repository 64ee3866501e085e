"""One pair's outputs: their form in the path plan, and their files written all or none."""
from pathlib import Path

import numpy as np
import pytest

from dmn_runtime.errors import OutputError
from dmn_runtime.io.calibration import StereoCalibration
from dmn_runtime.io.formats import read_pfm
from dmn_runtime.running.outputs import Outputs, path_plan, write_outputs
from dmn_runtime.validation.paths import Output

DISPARITY = np.array([[1.0, 2.0, 4.0], [8.0, 16.0, 32.0]], np.float32)
LEFT = np.full((2, 3, 3), 7, np.uint8)
ALL = dict(vis_max=32.0, calibration=StereoCalibration(10.0, 0.5), suffix=".pfm")


def every(folder):
    return Outputs(folder / "d", folder / "v", depth=folder / "z", ply=folder / "p", **ALL)


def test_a_pair_writes_its_four_files_into_their_folders(tmp_path):
    for kind in "dvzp":
        (tmp_path / kind).mkdir()
    write_outputs(every(tmp_path).for_pair("a"), DISPARITY, LEFT)
    assert sorted(str(path.relative_to(tmp_path)) for path in tmp_path.rglob("*") if path.is_file()) == [
        "d/a.pfm", "p/a.ply", "v/a.png", "z/a.pfm"]
    np.testing.assert_array_equal(read_pfm(tmp_path / "d" / "a.pfm"), DISPARITY)


@pytest.mark.parametrize("blocked", ["d", "v", "z", "p"])
def test_a_file_that_cannot_be_put_in_place_takes_the_pairs_other_files_with_it(tmp_path, blocked):
    for kind in "dvzp":
        (tmp_path / kind).mkdir()
    target = every(tmp_path).for_pair("a").paths()[{"d": "disparity", "v": "vis", "z": "depth", "p": "ply"}[blocked]]
    target.mkdir()  # a folder where the file goes: its rename fails
    with pytest.raises(OutputError) as raised:
        write_outputs(every(tmp_path).for_pair("a"), DISPARITY, LEFT)
    assert str(raised.value) == f"{target}: cannot write (Is a directory)"
    assert [path for path in tmp_path.rglob("*") if path.is_file()] == []


@pytest.mark.parametrize("outputs, folders, vis_video, plan", [
    pytest.param(Outputs(Path("d.png"), Path("v.png")), False, False,
                 [Output("-o", Path("d.png"), suffixes=(".png", ".pfm", ".npy")),
                  Output("--vis", Path("v.png"), suffixes=(".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".tif", ".tiff",
                                                           ".webp"))], id="one_pair"),
    pytest.param(Outputs(Path("d"), depth=Path("z"), ply=Path("p")), True, False,
                 [Output("-o", Path("d"), folder=True), Output("--depth", Path("z"), folder=True),
                  Output("--ply", Path("p"), folder=True)], id="many_pairs"),
    pytest.param(Outputs(Path("d"), Path("v.mp4")), True, True,
                 [Output("-o", Path("d"), folder=True), Output("--vis", Path("v.mp4"))], id="vis_video"),
])
def test_the_path_plan_gives_each_output_its_form(outputs, folders, vis_video, plan):
    assert path_plan(outputs, folders=folders, vis_video=vis_video) == plan


@pytest.mark.parametrize("outputs, vis_video, message", [
    pytest.param(Outputs(Path("d.npy")), False, "d.npy: with many pairs, -o names a folder, not a file",
                 id="disparity_file"),
    pytest.param(Outputs(Path("d"), Path("v.avi")), False, "v.avi: with many pairs, --vis names a folder, not a file",
                 id="vis_video_without_videos"),
    pytest.param(Outputs(vis=Path("v.jpg")), True,
                 "v.jpg: with videos, --vis is a folder or a video file (.mp4, .avi, .mkv, .mov, .m4v)",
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
    assert path_plan(Outputs(tmp_path / "out.png"), folders=True) == [Output("-o", tmp_path / "out.png", folder=True)]
