"""Atomic output: one group of files renamed into place together, all or none, and a group that fails keeps every
file that was there before it, byte for byte."""
import errno
import os

import pytest

from dmn_runtime.errors import OutputError
from dmn_runtime.io import atomic
from dmn_runtime.io.atomic import AtomicFiles, atomic_files, atomic_output, write_bytes

NO_SPACE = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def names(folder):
    return sorted(path.name for path in folder.iterdir())


def contents(folder):
    """{name: bytes} of every file in ``folder`` (temporaries and kept old files included)."""
    return {path.name: path.read_bytes() for path in folder.iterdir() if path.is_file()}


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_a_group_renames_every_file_at_its_end_with_the_permissions_of_the_umask(tmp_path, monkeypatch, umask):
    previous = os.umask(umask)
    try:
        monkeypatch.setattr(os, "umask", None)  # the writer never reads or changes the process's umask
        with atomic_files() as files:
            for name in ("a.png", "b.pfm"):
                files.stage(tmp_path / name).write_text(name)
            assert [name.startswith((".a.", ".b.")) for name in names(tmp_path)] == [True, True]
    finally:
        monkeypatch.undo()
        os.umask(previous)
    assert names(tmp_path) == ["a.png", "b.pfm"]
    assert (tmp_path / "b.pfm").read_text() == "b.pfm"
    assert [(tmp_path / name).stat().st_mode & 0o777 for name in names(tmp_path)] == [0o666 & ~umask] * 2


def test_an_error_in_the_group_leaves_no_file_at_all(tmp_path):
    (tmp_path / "a.png").write_text("old")
    with pytest.raises(RuntimeError), atomic_files() as files:
        files.stage(tmp_path / "a.png").write_text("new")
        files.stage(tmp_path / "b.png").write_text("new")
        raise RuntimeError
    assert names(tmp_path) == ["a.png"] and (tmp_path / "a.png").read_text() == "old"


def test_a_rename_onto_a_folder_fails_and_the_files_renamed_before_it_are_the_old_ones_again(tmp_path):
    (tmp_path / "a.png").write_bytes(b"old a")
    (tmp_path / "b.png").mkdir()  # a folder where the second file goes: its rename fails
    (tmp_path / "b.png" / "k").write_bytes(b"")
    with pytest.raises(OutputError) as raised, atomic_files() as files:
        files.stage(tmp_path / "a.png").write_bytes(b"new a")
        files.stage(tmp_path / "b.png").write_bytes(b"new b")
    assert str(raised.value) == f"{tmp_path / 'b.png'}: cannot write (Is a directory)"
    assert names(tmp_path) == ["a.png", "b.png"] and (tmp_path / "a.png").read_bytes() == b"old a"
    assert names(tmp_path / "b.png") == ["k"]


class FailingReplace:
    """os.replace that raises ``error`` at its ``at``-th call (0 first) and renames otherwise."""

    def __init__(self, at: int, error: BaseException):
        self.at, self.error, self.calls, self.real = at, error, 0, os.replace

    def __call__(self, source, target):
        self.calls += 1
        if self.calls - 1 == self.at:
            raise self.error
        self.real(source, target)


# Each group: its files' old contents (None: not there before the run).
GROUPS = {
    "two_old": {"a.png": b"old a", "b.pfm": b"old b"},
    "old_new": {"a.png": b"old a", "b.pfm": None},
    "new_old": {"a.png": None, "b.pfm": b"old b"},
    "three_old_new_old": {"a.png": b"old a", "b.pfm": None, "c.ply": b"old c"},
    "three_new": {"a.png": None, "b.pfm": None, "c.ply": None},
}
CASES = [(group, at) for group, files in GROUPS.items() for at in range(len(files))]


@pytest.mark.parametrize("group, at", CASES, ids=[f"{group}-rename{at}" for group, at in CASES])
@pytest.mark.parametrize("error, raised", [(OSError(errno.EIO, "Input/output error"), OutputError),
                                           (KeyboardInterrupt(), KeyboardInterrupt)], ids=["EIO", "Ctrl-C"])
def test_a_failure_at_any_rename_keeps_every_old_file_byte_for_byte_and_leaves_no_temporary(
        tmp_path, monkeypatch, group, at, error, raised):
    old = GROUPS[group]
    for name, data in old.items():
        if data is not None:
            (tmp_path / name).write_bytes(data)
    before = contents(tmp_path)
    monkeypatch.setattr(atomic.os, "replace", FailingReplace(at, error))
    with pytest.raises(raised) as failed, atomic_files() as files:
        for name in old:
            write_bytes(tmp_path / name, b"new " + name.encode(), files=files)
    if raised is OutputError:
        assert str(failed.value) == f"{tmp_path / list(old)[at]}: cannot write (Input/output error)"
    assert contents(tmp_path) == before


@pytest.mark.parametrize("group", list(GROUPS))
@pytest.mark.parametrize("full_at", [0, 1])
def test_a_full_disk_while_writing_keeps_every_old_file_and_says_so_in_one_line(tmp_path, monkeypatch, group,
                                                                                full_at):
    old = GROUPS[group]
    for name, data in old.items():
        if data is not None:
            (tmp_path / name).write_bytes(data)
    before = contents(tmp_path)
    calls, real_write = [], os.write

    def write(descriptor, data):  # each file is two parts; the ``full_at``-th file's second finds the disk full
        calls.append(descriptor)
        if len(calls) - 1 == 2 * full_at + 1:
            return real_write(descriptor, bytes(data)[:1])  # one byte of it fits
        if len(calls) - 1 == 2 * full_at + 2:
            raise NO_SPACE
        return real_write(descriptor, data)

    monkeypatch.setattr(atomic.os, "write", write)
    with pytest.raises(OutputError) as raised, atomic_files() as files:
        for name in old:
            write_bytes(tmp_path / name, b"new ", name.encode(), files=files)
    assert str(raised.value) == f"{tmp_path / list(old)[full_at]}: cannot write (No space left on device)"
    assert contents(tmp_path) == before


def test_a_group_commits_whole_where_the_file_system_makes_no_hard_links(tmp_path, monkeypatch):
    (tmp_path / "a.png").write_bytes(b"old a")
    (tmp_path / "b.png").mkdir()

    def no_link(*args, **kwargs):
        raise OSError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(atomic.os, "link", no_link)  # the old file is kept as a copy instead
    with pytest.raises(OutputError), atomic_files() as files:
        write_bytes(tmp_path / "a.png", b"new a", files=files)
        write_bytes(tmp_path / "b.png", b"new b", files=files)
    assert names(tmp_path) == ["a.png", "b.png"] and (tmp_path / "a.png").read_bytes() == b"old a"
    with atomic_files() as files:
        write_bytes(tmp_path / "a.png", b"new a", files=files)
    assert names(tmp_path) == ["a.png", "b.png"] and (tmp_path / "a.png").read_bytes() == b"new a"


def test_a_symbolic_link_replaced_by_a_group_that_fails_is_the_same_link_again(tmp_path, monkeypatch):
    (tmp_path / "real.png").write_bytes(b"old")
    (tmp_path / "a.png").symlink_to("real.png")
    monkeypatch.setattr(atomic.os, "replace", FailingReplace(1, OSError(errno.EIO, "Input/output error")))
    with pytest.raises(OutputError), atomic_files() as files:
        write_bytes(tmp_path / "a.png", b"new a", files=files)
        write_bytes(tmp_path / "b.png", b"new b", files=files)
    assert names(tmp_path) == ["a.png", "real.png"]
    assert os.readlink(tmp_path / "a.png") == "real.png" and (tmp_path / "real.png").read_bytes() == b"old"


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
        raise NO_SPACE
    assert str(raised.value) == f"{tmp_path / 'd.png'}: cannot write (No space left on device)"
    assert names(tmp_path) == []


def test_write_bytes_writes_its_parts_in_order_whatever_the_write_takes_at_a_time(tmp_path, monkeypatch):
    real_write = os.write
    monkeypatch.setattr(atomic.os, "write", lambda descriptor, data: real_write(descriptor, bytes(data)[:3]))
    write_bytes(tmp_path / "d.bin", b"header\n", memoryview(b"0123456789"), bytearray(b"end"))
    assert (tmp_path / "d.bin").read_bytes() == b"header\n0123456789end"


def test_discard_removes_what_is_staged_and_a_later_commit_renames_nothing(tmp_path):
    files = AtomicFiles()
    files.stage(tmp_path / "a.png").write_text("a")
    files.discard()
    files.commit()
    assert names(tmp_path) == []


@pytest.mark.parametrize("count, links", [(1, 0), (2, 1), (3, 2)])
def test_only_the_old_files_of_renames_before_the_last_get_a_second_name(tmp_path, monkeypatch, count, links):
    made, real_link = [], os.link

    def link(*args, **kwargs):
        made.append(args[0])
        return real_link(*args, **kwargs)

    monkeypatch.setattr(atomic.os, "link", link)
    targets = [tmp_path / f"{index}.png" for index in range(count)]
    for target in targets:
        target.write_bytes(b"old")
    with atomic_files() as files:
        for target in targets:
            write_bytes(target, b"new", files=files)
    assert made == targets[:-1]  # the last rename fails without touching its target: nothing to put back
    assert contents(tmp_path) == {target.name: b"new" for target in targets}
