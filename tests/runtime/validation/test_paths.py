import os
import stat

import pytest

from dmn_runtime.errors import InputError, OutputError
from dmn_runtime.validation.paths import Output, check_paths, check_readable_file


@pytest.fixture
def places(tmp_path):
    """A regular file, a FIFO and a folder; /dev/null is the device."""
    (tmp_path / "file.png").write_bytes(b"")
    os.mkfifo(tmp_path / "fifo.png")
    (tmp_path / "folder.png").mkdir()
    return tmp_path


@pytest.mark.parametrize("name, devices, message", [
    ("missing.png", False, "{folder}/missing.png: no such model file"),
    ("fifo.png", False, "{folder}/fifo.png: is a FIFO, not a regular file"),
    ("fifo.png", True, "{folder}/fifo.png: is a FIFO, not a regular file"),
    ("folder.png", True, "{folder}/folder.png: is a folder, not a regular file"),
    ("/dev/null", False, "/dev/null: is a device, not a regular file"),
])
def test_a_path_that_is_no_readable_regular_file_is_named_before_it_is_opened(places, name, devices, message):
    with pytest.raises(InputError) as raised:
        check_readable_file(places / name, "model file", devices=devices)
    assert str(raised.value) == message.format(folder=places)


@pytest.mark.parametrize("path, devices", [("file.png", False), ("file.png", True), ("/dev/null", True)])
def test_a_regular_file_and_with_devices_a_device_pass(places, path, devices):
    assert check_readable_file(places / path, devices=devices) is None


@pytest.mark.parametrize("name, folder, message", [
    ("fifo.png", False, "{folder}/fifo.png (-o): is a FIFO, not a regular file; it is not replaced"),
    ("fifo.png", True, "{folder}/fifo.png (-o): is a FIFO, not a folder; it is not replaced"),
    ("/dev/null", False, "/dev/null (-o): is a device, not a regular file; it is not replaced"),
])
def test_an_output_that_is_a_fifo_or_device_is_refused_and_left_as_it_is(places, name, folder, message):
    with pytest.raises(OutputError) as raised:
        check_paths([], [Output("-o", places / name, folder=folder)])
    assert str(raised.value) == message.format(folder=places)
    assert (places / "fifo.png").is_fifo()


def test_an_output_that_is_a_private_device_node_is_refused(tmp_path):
    try:
        os.mknod(tmp_path / "null.png", stat.S_IFCHR | 0o600, os.makedev(1, 3))
    except PermissionError:
        pytest.skip("creating a device node is not permitted here")
    with pytest.raises(OutputError) as raised:
        check_paths([], [Output("--vis", tmp_path / "null.png")])
    assert str(raised.value) == f"{tmp_path}/null.png (--vis): is a device, not a regular file; it is not replaced"
    assert (tmp_path / "null.png").is_char_device()


def test_an_output_that_is_a_symlink_to_a_fifo_is_refused(places):
    (places / "link.png").symlink_to(places / "fifo.png")
    with pytest.raises(OutputError, match="link.png \\(-o\\): is a FIFO, not a regular file; it is not replaced$"):
        check_paths([], [Output("-o", places / "link.png")])
