import cv2
import numpy as np
import pytest

from dmn_runtime.errors import InputError
from dmn_runtime.inputs.pairs import argument_kind, image_pairs, list_pairs, sampled_video_pairs
from dmn_runtime.inputs.sources import recorded

from ...helpers import write_video


@pytest.fixture
def images(tmp_path):
    for name in ("a_l.png", "a_r.png", "b_l.png", "b_r.png"):
        cv2.imwrite(str(tmp_path / name), np.full((8, 8, 3), 7, np.uint8))
    return tmp_path


def test_a_list_gives_pairs_relative_to_its_folder_and_names_every_bad_line(images):
    listed = images / "pairs.txt"
    listed.write_text("# left right\na_l.png a_r.png\n\nb_l.png b_r.png truth.pfm  # a third field is not read\n"
                      "only_one.png\nc_l.png c_r.png\n")
    pairs, problems = list_pairs(listed)
    assert [(pair.name, pair.label) for pair in pairs] == [("a_l", f"{listed}:2"), ("b_l", f"{listed}:4")]
    assert [pair.files for pair in pairs] == [(images / "a_l.png", images / "a_r.png"),
                                              (images / "b_l.png", images / "b_r.png", images / "truth.pfm")]
    left, right = pairs[0].load()
    assert left.shape == right.shape == (8, 8, 3) and left[0, 0, 0] == 7
    assert problems == [f"{listed}:5: expected 'left right [truth(.pfm|.png|.npy)]', got 'only_one.png'",
                        f"{listed}:6: missing {images / 'c_l.png'}, {images / 'c_r.png'}"]


@pytest.mark.parametrize("content, message", [
    (None, "{path}: no such list file"),
    (b"# nothing here\n\n", "{path}: the list names no pairs"),
    (b"\xff\xfe\x00binary", "{path}: not a readable text list file (not UTF-8)"),
])
def test_unusable_lists_are_one_typed_error(tmp_path, content, message):
    path = tmp_path / "pairs.txt"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError) as raised:
        list_pairs(path)
    assert str(raised.value) == message.format(path=path)


@pytest.mark.parametrize("name, exists, pattern", [
    ("a[1].png", True, False),
    ("a[1].png", False, True),
    ("d[x]", True, False),
    ("*.png", False, True),
    ("a.png", False, False),
])
def test_an_argument_that_names_an_existing_path_is_never_a_pattern(tmp_path, name, exists, pattern):
    if exists:
        (tmp_path / name).mkdir() if "." not in name else (tmp_path / name).write_bytes(b"")
    assert (argument_kind(str(tmp_path / name)) == "pattern") is pattern


def test_two_existing_files_with_glob_characters_are_one_pair(tmp_path):
    for name in ("a[1].png", "b?.png"):
        (tmp_path / name).write_bytes(b"")
    assert recorded(str(tmp_path / "a[1].png"), str(tmp_path / "b?.png"), None, False).source == "pair"


def test_a_pattern_matching_one_file_name_in_two_folders_is_refused_not_dropped(tmp_path):
    for side in ("L", "R"):
        for scene in ("s1", "s2"):
            (tmp_path / side / scene).mkdir(parents=True)
            (tmp_path / side / scene / "a.png").write_bytes(b"")
    left, right = str(tmp_path / "L" / "*" / "a.png"), str(tmp_path / "R" / "*" / "a.png")
    with pytest.raises(InputError) as raised:
        image_pairs(left, right)
    assert str(raised.value) == (f"{tmp_path}/L/s1/a.png, {tmp_path}/L/s2/a.png ({left}): one file name in two "
                                 "folders; pairs are matched and outputs named by file name (rename one, or run "
                                 "each folder alone)")


def frames_numbered(count: int, width: int = 16) -> list[np.ndarray]:
    """``count`` uint8 8 x width x 3 frames whose value is 20 x their index (MJPG keeps flat frames close)."""
    return [np.full((8, width, 3), 20 * index, np.uint8) for index in range(count)]


@pytest.mark.parametrize(("count", "wanted", "kept"), [(10, 4, [0, 3, 6, 9]), (3, 5, [0, 1, 2]), (5, 1, [0])])
def test_frames_are_sampled_evenly_over_the_whole_video(tmp_path, count, wanted, kept):
    left = write_video(tmp_path / "l.avi", frames_numbered(count))
    right = write_video(tmp_path / "r.avi", frames_numbered(count))
    pairs = sampled_video_pairs(left, right, wanted)
    assert [pair.name for pair in pairs] == [f"frame_{index:06d}" for index in kept]
    assert [round(float(pair.load()[0].mean()) / 20) for pair in pairs] == kept


def test_a_side_by_side_video_is_split_into_its_halves(tmp_path):
    frames = [np.concatenate([np.full((8, 8, 3), 40, np.uint8), np.full((8, 8, 3), 200, np.uint8)], 1)] * 3
    pairs = sampled_video_pairs(write_video(tmp_path / "sbs.avi", frames), None, 2)
    left, right = pairs[0].load()
    assert len(pairs) == 2 and left.shape == right.shape == (8, 8, 3)
    assert abs(float(left.mean()) - 40) < 5 and abs(float(right.mean()) - 200) < 5


def test_two_videos_of_different_lengths_are_refused(tmp_path):
    left = write_video(tmp_path / "l.avi", frames_numbered(4))
    right = write_video(tmp_path / "r.avi", frames_numbered(3))
    with pytest.raises(InputError, match=r"l\.avi has 4 frames but .*r\.avi has 3"):
        sampled_video_pairs(left, right, 2)


@pytest.mark.parametrize("side, message", [
    ("a.png", "{t}/a.png: is a file, not a folder or a pattern (pairs are matched by file name between two folders "
              "or patterns)"),
    ("nothing", "{t}/nothing: no such file or folder"),
    ("shot[1].png", "{t}/shot[1].png: no such file, and no file matches it as a pattern"),
])
def test_a_side_that_is_no_folder_and_no_matching_pattern_is_named_for_what_it_is(tmp_path, side, message):
    (tmp_path / "a.png").write_bytes(b"")
    (tmp_path / "L").mkdir()
    with pytest.raises(InputError) as raised:
        image_pairs(str(tmp_path / "L"), str(tmp_path / side))
    assert str(raised.value) == message.format(t=tmp_path)
