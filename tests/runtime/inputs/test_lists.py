import os

import pytest

from dmn_runtime.errors import InputError
from dmn_runtime.inputs.lists import ListedPair, read_list

TRUTH = (".pfm", ".png", ".npy")


@pytest.fixture
def folder(tmp_path):
    for name in ("a_l.png", "a_r.png", "b_l.png", "b_r.png", "a.pfm", "x#1.png", "sub/c_l.png", "sub/c_r.png"):
        (tmp_path / name).parent.mkdir(exist_ok=True)
        (tmp_path / name).write_bytes(b"")
    os.mkfifo(tmp_path / "fifo.pfm")
    (tmp_path / "dir.png").mkdir()
    return tmp_path


@pytest.mark.parametrize("text, truth_suffixes, pairs", [
    ("a_l.png a_r.png\n", None, [(1, "a_l.png", "a_r.png", None)]),
    ("\ufeffa_l.png a_r.png\n", None, [(1, "a_l.png", "a_r.png", None)]),
    ("# left right\n\n  # indented comment\na_l.png a_r.png # a comment\n", None, [(4, "a_l.png", "a_r.png", None)]),
    ("x#1.png a_r.png\n", None, [(1, "x#1.png", "a_r.png", None)]),
    ("a_l.png a_r.png\tmissing.pfm\n", None, [(1, "a_l.png", "a_r.png", "missing.pfm")]),
    ("a_l.png a_r.png a.pfm\r\nb_l.png b_r.png a.pfm\r\n", TRUTH,
     [(1, "a_l.png", "a_r.png", "a.pfm"), (2, "b_l.png", "b_r.png", "a.pfm")]),
    ("sub/c_l.png sub/c_r.png\n", None, [(1, "sub/c_l.png", "sub/c_r.png", None)]),
])
def test_a_list_gives_its_pairs_relative_to_its_folder(folder, text, truth_suffixes, pairs):
    listed = folder / "pairs.txt"
    listed.write_text(text, encoding="utf-8")
    assert read_list(listed, truth_suffixes=truth_suffixes) == ([
        ListedPair(f"{listed}:{line}", folder / left, folder / right, truth and folder / truth)
        for line, left, right, truth in pairs], [])


@pytest.mark.parametrize("line, truth_suffixes, problem", [
    ("only_one.png", None, "expected 'left right [truth(.pfm|.png|.npy)]', got 'only_one.png'"),
    ("a b c d", None, "expected 'left right [truth(.pfm|.png|.npy)]', got 'a b c d'"),
    ("a_l.png a_r.png garbage", None, "expected 'left right [truth(.pfm|.png|.npy)]', got 'a_l.png a_r.png garbage'"),
    ("a_l.png a_r.png a.txt", None, "expected 'left right [truth(.pfm|.png|.npy)]', got 'a_l.png a_r.png a.txt'"),
    ("a_l.png#x a_r.png", None, "missing {folder}/a_l.png#x"),
    ("a_l.png a_r.png", TRUTH, "expected 'left right truth(.pfm|.png|.npy)', got 'a_l.png a_r.png'"),
    ("a_l.png a_r.png a.txt", TRUTH, "expected 'left right truth(.pfm|.png|.npy)', got 'a_l.png a_r.png a.txt'"),
    ("one\x1b[31mred", None, "expected 'left right [truth(.pfm|.png|.npy)]', got 'one\\x1b[31mred'"),
    ("c_l.png c_r.png", None, "missing {folder}/c_l.png, {folder}/c_r.png"),
    ("a_l.png a_r.png nope.pfm", TRUTH, "missing {folder}/nope.pfm"),
    ("a_l.png a_r.png fifo.pfm", TRUTH, "{folder}/fifo.pfm: is a FIFO, not a regular file"),
    ("a_l.png a_r.png dir.png", TRUTH, "{folder}/dir.png: is a folder, not a regular file"),
    ("fifo.pfm a_r.png", None, "{folder}/fifo.pfm: is a FIFO, not a regular file"),
    ("a_l.png a_r.png /dev/null", None,
     "expected 'left right [truth(.pfm|.png|.npy)]', got 'a_l.png a_r.png /dev/null'"),
    # a line of megabytes is quoted by its start and end (it was echoed whole: 50 MB on stderr)
    ("a" * 100_000, None, "expected 'left right [truth(.pfm|.png|.npy)]', got '" + "a" * 3072
     + "...(95904 characters left out)..." + "a" * 1024 + "'"),
])
def test_a_bad_line_is_a_problem_named_file_and_line_and_the_rest_is_read(folder, line, truth_suffixes, problem):
    listed = folder / "pairs.txt"
    listed.write_text(f"b_l.png b_r.png a.pfm\n{line}\n")
    pairs, problems = read_list(listed, truth_suffixes=truth_suffixes)
    assert [pair.where for pair in pairs] == [f"{listed}:1"]
    assert problems == [f"{listed}:2: {problem.format(folder=folder)}"]


def test_a_listed_name_of_megabytes_is_quoted_by_its_start_and_end(folder):
    listed = folder / "pairs.txt"
    listed.write_text("a_l.png a_r.png " + "n" * 100_000 + ".pfm\n")
    _, problems = read_list(listed, truth_suffixes=TRUTH)
    name = f"{folder}/" + "n" * 100_000 + ".pfm"
    assert problems == [f"{listed}:1: missing {name[:3072]}...({len(name) - 4096} characters left out)...{name[-1024:]}"]


@pytest.mark.parametrize("content, truth_suffixes, message", [
    (None, None, "{path}: no such list file"),
    ("fifo", None, "{path}: is a FIFO, not a regular file"),
    (b"# nothing here\n\n", None, "{path}: the list names no pairs"),
    (b"# nothing here\n", TRUTH, "{path}: the list names no pairs"),
    (b"\xff\xfe\x00binary", None, "{path}: not a readable text list file (not UTF-8)"),
    (b"a_l.png a_r.png\x00\n", None, "{path}: not a readable text list file (NUL bytes)"),
    (b"a_l.png a_r.png\nb_l.png b_r.png\nsub/../a_l.png b_r.png\n", None,
     "{path}:3: the left image {folder}/sub/../a_l.png is already on line 1 (a pair is listed once)"),
    (b"missing.png a_r.png\nmissing.png b_r.png\n", None,
     "{path}:2: the left image {folder}/missing.png is already on line 1 (a pair is listed once)"),
    (b"a_l.png a_r.png a.pfm\na_l.png a_r.png a.pfm\n", TRUTH,
     "{path}:2: the left image {folder}/a_l.png is already on line 1 (a pair is listed once)"),
])
def test_an_unusable_list_is_one_typed_error(folder, content, truth_suffixes, message):
    path = folder / "pairs.txt"
    if content == "fifo":
        os.mkfifo(path)
    elif content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError) as raised:
        read_list(path, truth_suffixes=truth_suffixes)
    assert str(raised.value) == message.format(path=path, folder=folder)
