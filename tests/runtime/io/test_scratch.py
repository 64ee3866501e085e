"""Scratch folders: one a process left behind when it died natively is swept by the next one made; a live
process's folder, and anything not named as ours, is never touched."""
import fcntl
import os
import signal
import subprocess
import sys
import tempfile

import pytest

from dmn_runtime.io.scratch import OWNER, Scratch, sweep_stale

CHILD = ("import sys; from dmn_runtime.io.scratch import Scratch; s = Scratch('bench'); print(s.path, flush=True); "
         "sys.stdin.read(); s.remove()")


@pytest.fixture
def tmpdir_here(tmp_path, monkeypatch):
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    return tmp_path


def child(tmpdir_here):
    """A process holding a scratch folder until its stdin closes -> (the process, its folder)."""
    process = subprocess.Popen([sys.executable, "-c", CHILD], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               text=True, env={**os.environ, "TMPDIR": str(tmpdir_here)})
    folder = process.stdout.readline().strip()  # the child's folder is made: the event to go on
    return process, folder


def test_the_folder_of_a_process_that_died_natively_is_swept_by_the_next_scratch(tmpdir_here):
    process, folder = child(tmpdir_here)
    assert os.path.basename(folder).startswith(f"dmn-bench-p{process.pid}-")
    process.send_signal(signal.SIGKILL)  # no clean-up runs, as in a native abort
    assert process.wait() == -signal.SIGKILL and os.path.isdir(folder)
    with Scratch("bench") as mine:
        assert not os.path.exists(folder) and sorted(os.listdir(tmpdir_here)) == [mine.name]
    assert os.listdir(tmpdir_here) == []


def test_a_live_processs_folder_is_never_touched(tmpdir_here):
    process, folder = child(tmpdir_here)
    try:
        with Scratch("bench"):
            assert sweep_stale() == [] and os.path.isfile(os.path.join(folder, OWNER))
    finally:
        process.communicate("")  # its stdin closed: it removes its own folder and ends
    assert process.returncode == 0 and os.listdir(tmpdir_here) == []


def test_a_folder_whose_lock_is_held_is_kept_though_its_pid_names_no_process(tmpdir_here):
    """As a live process in another pid namespace sharing TMPDIR looks: its pid is none here, its lock is held."""
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    folder = tmpdir_here / f"dmn-bench-p{int(gone.stdout)}-x1"
    folder.mkdir()
    with open(folder / OWNER, "w") as owner:
        fcntl.flock(owner, fcntl.LOCK_EX)
        assert sweep_stale() == [] and folder.is_dir()
    assert sweep_stale() == [folder] and not folder.exists()  # its lock freed: its process is gone


@pytest.mark.parametrize("name", ["dmn-bench-x1", "other-p1-x1", "dmn-bench-p1x-x1"])
def test_anything_not_named_as_a_scratch_folder_is_never_touched(tmpdir_here, name):
    (tmpdir_here / name).mkdir()
    (tmpdir_here / name / OWNER).write_text("")
    assert sweep_stale() == [] and (tmpdir_here / name).is_dir()
