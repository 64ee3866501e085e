import os

import pytest

from dmn_runtime.errors import InputError
from dmn_runtime.io.text import read_text


@pytest.mark.parametrize("content, text", [
    (b"a b\n", "a b\n"),
    (b"\xef\xbb\xbfa b\r\n", "a b\r\n"),
    ("caf\u00e9 \u00e9t\u00e9\n".encode(), "caf\u00e9 \u00e9t\u00e9\n"),
    (b"", ""),
])
def test_a_text_input_is_utf8_with_its_byte_order_mark_skipped(tmp_path, content, text):
    (tmp_path / "t.txt").write_bytes(content)
    assert read_text(tmp_path / "t.txt", "list file") == text


@pytest.mark.parametrize("make, what, message", [
    (None, "list file", "t.txt: no such list file"),
    (lambda path: path.mkdir(), "calibration file", "t.txt: is a folder, not a regular file"),
    (lambda path: os.mkfifo(path), "list file", "t.txt: is a FIFO, not a regular file"),
    (lambda path: path.write_bytes(b"\xff\xfe\x00binary"), "calibration file",
     "t.txt: not a readable text calibration file (not UTF-8)"),
    (lambda path: path.write_bytes(b"a b\x00\n"), "list file", "t.txt: not a readable text list file (NUL bytes)"),
])
def test_an_unreadable_text_input_is_one_typed_error(tmp_path, monkeypatch, make, what, message):
    monkeypatch.chdir(tmp_path)
    if make is not None:
        make(tmp_path / "t.txt")
    with pytest.raises(InputError) as raised:
        read_text("t.txt", what)
    assert str(raised.value) == message
