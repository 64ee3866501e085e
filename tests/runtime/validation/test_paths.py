import os
import stat
from pathlib import Path

import pytest

from dmn_runtime.errors import InputError, OutputError
from dmn_runtime.validation.paths import Input, Output, check_paths, check_readable_file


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


def aliases(tmp_path):
    """An input folder ``in`` with l.png, and other names for its files and for itself: a hard link, a symbolic
    link to the folder, a spelling through '..'."""
    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "l.png").write_bytes(b"left")
    os.link(tmp_path / "in" / "l.png", tmp_path / "hard.png")
    (tmp_path / "alias").symlink_to(tmp_path / "in")
    return tmp_path


@pytest.mark.parametrize("read, written, folder, message", [
    ("in/l.png", "hard.png", False, "{t}/hard.png (-o): is the input {t}/in/l.png (LEFT); it would be overwritten"),
    ("hard.png", "in/l.png", False, "{t}/in/l.png (-o): is the input {t}/hard.png (LEFT); it would be overwritten"),
    ("in/l.png", "alias/l.png", False,
     "{t}/alias/l.png (-o): is the input {t}/in/l.png (LEFT); it would be overwritten"),
    ("in", "alias/../in/new/d.png", False,
     "{t}/alias/../in/new/d.png (-o): lies inside the input folder {t}/in (LEFT)"),
    ("alias", "in/new", True, "{t}/in/new (-o): lies inside the input folder {t}/alias (LEFT)"),
    ("alias/l.png", "in", True, "{t}/in (-o): the output folder holds the input {t}/alias/l.png (LEFT)"),
], ids=["hard_link_of_the_input", "input_through_a_hard_link", "through_a_folder_link", "dot_dot",
        "new_folder_inside_a_linked_input", "output_folder_holding_a_linked_input"])
def test_an_output_that_is_an_input_by_another_name_is_refused_and_the_input_kept(tmp_path, read, written, folder,
                                                                                  message):
    places = aliases(tmp_path)
    with pytest.raises(OutputError) as raised:
        check_paths([Input("LEFT", places / read)], [Output("-o", places / written, folder=folder)])
    assert str(raised.value) == message.format(t=places)
    assert (places / "in" / "l.png").read_bytes() == b"left"


def test_two_outputs_that_are_one_file_by_two_names_are_refused(tmp_path):
    places = aliases(tmp_path)
    with pytest.raises(OutputError) as raised:
        check_paths([], [Output("-o", places / "alias" / "new.pfm"), Output("--depth", places / "in" / "new.pfm")])
    assert str(raised.value) == f"{places}/alias/new.pfm: given to both -o and --depth"


def test_outputs_beside_their_inputs_pass(tmp_path):
    places = aliases(tmp_path)
    assert check_paths([Input("LEFT", places / "in" / "l.png")],
                       [Output("-o", places / "alias" / "d.png"), Output("--vis", places / "v.png")]) is None


UNDECODABLE = os.fsdecode(b"\xff.png")  # how Python holds a name whose bytes are no UTF-8


@pytest.mark.parametrize("inputs, outputs, error, message", [
    ([Input("LEFT", Path(UNDECODABLE))], [Output("-o", Path("d.png"))], InputError,
     "\\xff.png (LEFT): the name is not valid UTF-8 (OpenCV and ONNX Runtime take names as UTF-8); rename it"),
    ([], [Output("-o", Path(UNDECODABLE))], OutputError,
     "\\xff.png (-o): the name is not valid UTF-8 (OpenCV and ONNX Runtime take names as UTF-8); rename it"),
    ([], [Output("-o", Path(os.fsdecode(b"out\xfe")) / "d", folder=True)], OutputError,
     "out\\xfe/d (-o): the name is not valid UTF-8 (OpenCV and ONNX Runtime take names as UTF-8); rename it"),
], ids=["input", "output", "output_folder"])
def test_a_name_that_is_not_utf8_is_refused_before_anything_opens_it(tmp_path, monkeypatch, inputs, outputs, error,
                                                                    message):
    monkeypatch.chdir(tmp_path)
    Path(UNDECODABLE).write_bytes(b"")
    with pytest.raises(error) as raised:
        check_paths(inputs, outputs)
    assert str(raised.value) == message
    assert [path.name for path in tmp_path.iterdir()] == [UNDECODABLE]


def test_reading_a_file_whose_name_is_not_utf8_is_refused_in_one_line(tmp_path):
    (tmp_path / UNDECODABLE).write_bytes(b"")
    with pytest.raises(InputError) as raised:
        check_readable_file(tmp_path / UNDECODABLE)
    assert str(raised.value) == (f"{tmp_path}/\\xff.png: the name is not valid UTF-8 (OpenCV and ONNX Runtime take "
                                 "names as UTF-8); rename it")
