import pytest

from dmn_runtime.io import digest
from dmn_runtime.io.digest import sha256_of


@pytest.mark.parametrize("content, expected", [
    (b"", "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"),
    (b"abc", "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"),
])
def test_the_digest_is_the_files_sha256(tmp_path, content, expected):
    (tmp_path / "f").write_bytes(content)
    assert sha256_of(tmp_path / "f") == expected


def test_a_file_longer_than_a_chunk_is_read_whole(tmp_path, monkeypatch):
    monkeypatch.setattr(digest, "CHUNK", 2)
    (tmp_path / "f").write_bytes(b"abc")
    assert sha256_of(tmp_path / "f") == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
