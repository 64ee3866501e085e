import os

import pytest

from dmn_runtime.errors import InputError
from dmn_runtime.validation.paths import check_readable_file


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
