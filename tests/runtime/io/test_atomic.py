"""Atomic output: one group of files renamed into place together, all or none."""
import os

import pytest

from dmn_runtime.errors import OutputError
from dmn_runtime.io.atomic import AtomicFiles, atomic_files, atomic_output


def names(folder):
    return sorted(path.name for path in folder.iterdir())


def test_a_group_renames_every_file_at_its_end_with_normal_permissions(tmp_path):
    with atomic_files() as files:
        for name in ("a.png", "b.pfm"):
            files.stage(tmp_path / name).write_text(name)
        assert [name.startswith((".a.", ".b.")) for name in names(tmp_path)] == [True, True]
    assert names(tmp_path) == ["a.png", "b.pfm"]
    assert (tmp_path / "b.pfm").read_text() == "b.pfm"
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "a.png").stat().st_mode & 0o777 == 0o666 & ~umask


def test_an_error_in_the_group_leaves_no_file_at_all(tmp_path):
    (tmp_path / "a.png").write_text("old")
    with pytest.raises(RuntimeError), atomic_files() as files:
        files.stage(tmp_path / "a.png").write_text("new")
        files.stage(tmp_path / "b.png").write_text("new")
        raise RuntimeError
    assert names(tmp_path) == ["a.png"] and (tmp_path / "a.png").read_text() == "old"


def test_a_rename_that_fails_takes_back_the_files_renamed_before_it(tmp_path):
    (tmp_path / "b.png").mkdir()  # a folder where the second file goes: its rename fails
    with pytest.raises(OutputError) as raised, atomic_files() as files:
        files.stage(tmp_path / "a.png").write_text("a")
        files.stage(tmp_path / "b.png").write_text("b")
    assert str(raised.value) == f"{tmp_path / 'b.png'}: cannot write (Is a directory)"
    assert names(tmp_path) == ["b.png"] and list((tmp_path / "b.png").iterdir()) == []


def test_a_file_staged_in_a_folder_that_is_not_there_names_its_target(tmp_path):
    with pytest.raises(OutputError) as raised:
        AtomicFiles().stage(tmp_path / "no" / "d.png")
    assert str(raised.value) == f"{tmp_path / 'no' / 'd.png'}: cannot write (No such file or directory)"


@pytest.mark.parametrize("in_a_group", [False, True], ids=["alone", "in_a_group"])
def test_atomic_output_is_one_file_alone_or_in_the_callers_group(tmp_path, in_a_group):
    with atomic_files() as files:
        with atomic_output(tmp_path / "d.npy", files if in_a_group else None) as temporary:
            temporary.write_text("d")
        assert names(tmp_path) == ([temporary.name] if in_a_group else ["d.npy"])
    assert names(tmp_path) == ["d.npy"]


def test_an_oserror_while_writing_names_the_target_and_leaves_nothing(tmp_path):
    with pytest.raises(OutputError) as raised, atomic_output(tmp_path / "d.png"):
        raise OSError(28, "No space left on device")
    assert str(raised.value) == f"{tmp_path / 'd.png'}: cannot write (No space left on device)"
    assert names(tmp_path) == []


def test_discard_removes_what_is_staged_and_a_later_commit_renames_nothing(tmp_path):
    files = AtomicFiles()
    files.stage(tmp_path / "a.png").write_text("a")
    files.discard()
    files.commit()
    assert names(tmp_path) == []
