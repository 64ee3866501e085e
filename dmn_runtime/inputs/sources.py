"""Which stereo input a command's LEFT, RIGHT, --list and --sbs name, the pairs it lists before any work, and the
paths it reads: the one reading of those arguments for every command that takes recorded pairs (dmn-infer's
recorded inputs, dmn-adapt)."""
from __future__ import annotations

from pathlib import Path

from dmn_runtime.errors import InputError
from dmn_runtime.inputs.pairs import (StereoPair, check_unique_names, file_pair, image_pairs, images_in, is_many,
                                      is_pattern, is_video, list_pairs)
from dmn_runtime.validation.paths import Input

RECORDED = ("pair", "images", "list", "videos")  # one pair, folders or patterns, a --list, two videos or one --sbs


def recorded_source(left: str | None, right: str | None, list_file: Path | None, sbs: bool) -> str:
    """Which of RECORDED the arguments name; InputError where they name none, or two."""
    if list_file is not None:
        if left is not None or sbs:
            raise InputError("give LEFT and RIGHT, or --list, not both")
        return "list"
    if left is None or (right is None) != sbs:
        raise InputError("give LEFT and RIGHT, or one side-by-side video with --sbs (see --help)")
    if sbs and not is_video(left):
        raise InputError(f"{left}: --sbs needs a side-by-side video")
    if not sbs and is_video(left) != is_video(right):
        raise InputError(f"{left}, {right}: give two videos or two images (or folders), not one of each")
    if sbs or is_video(left):
        return "videos"
    return "images" if is_many(left, right) else "pair"


def listed_pairs(source: str, left: str | None, right: str | None,
                 list_file: Path | None) -> tuple[list[StereoPair], list[str]]:
    """The pairs a source lists before any work (videos give theirs as they are read), and the lines of the ones
    that cannot run (no partner, bad list lines)."""
    if source == "pair":
        return [file_pair(left, right)], []
    if source == "list":
        pairs, problems = list_pairs(list_file)
        check_unique_names(pairs)
        return pairs, problems
    if source == "images":
        pairs, unmatched = image_pairs(left, right)
        return pairs, [f"{name}: no partner on the other side" for name in unmatched]
    return [], []


def _side_inputs(option: str, argument: str | None, source: str) -> list[Input]:
    """LEFT or RIGHT as inputs: a file, a folder, or each file a pattern matches."""
    if argument is None:
        return []
    if source == "images" and is_pattern(argument):
        return [Input(option, path) for path in images_in(argument).values()]
    return [Input(option, Path(argument))]


def source_inputs(source: str, left: str | None, right: str | None, list_file: Path | None,
                  pairs: list[StereoPair]) -> list[Input]:
    """Every path a recorded source reads: LEFT and RIGHT (a pattern's files), the list and the files it names."""
    inputs = [*_side_inputs("LEFT", left, source), *_side_inputs("RIGHT", right, source)]
    if source == "list":
        inputs.append(Input("--list", Path(list_file)))
        inputs += [Input("--list", path) for pair in pairs for path in pair.paths]
    return inputs
