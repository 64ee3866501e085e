"""Which stereo input a command's LEFT, RIGHT, --list and --sbs name, the pairs it lists before any work, and the
paths it reads: the one reading of those arguments for every command that takes recorded pairs (dmn-infer's
recorded inputs, dmn-adapt)."""
from __future__ import annotations

import glob
from dataclasses import dataclass
from pathlib import Path

from dmn_runtime.errors import InputError
from dmn_runtime.inputs.pairs import (StereoPair, argument_kind, check_unique_names, file_pair, image_pairs, images_in,
                                      list_pairs, not_images)
from dmn_runtime.validation.paths import Input

RECORDED = ("pair", "images", "list", "videos")  # one pair, folders or patterns, a --list, two videos or one --sbs


@dataclass(frozen=True, kw_only=True)
class Recorded:
    """What a command's recorded-input arguments name: the ``source`` (one of RECORDED), the pairs it lists before
    any work (videos give theirs as they are read), the lines of those that cannot run (no partner, bad list lines)
    and every path it reads (LEFT and RIGHT, each file a pattern matches, the list and the files it names)."""
    source: str
    pairs: tuple[StereoPair, ...] = ()
    problems: tuple[str, ...] = ()
    inputs: tuple[Input, ...] = ()


def recorded(left: str | None, right: str | None, list_file: Path | None, sbs: bool) -> Recorded:
    """LEFT, RIGHT, --list and --sbs as given -> the recorded input they name, its pairs listed; InputError where
    they name none, or two, or a side names no folder and no pattern that matches (a missing file among many pairs:
    before the outputs are checked as folders, 'shot[1].png' is no many pairs; a name that matches nothing first,
    the likelier slip), or for what the listing refuses."""
    if list_file is not None:
        if left is not None or sbs:
            raise InputError("give LEFT and RIGHT, or --list, not both")
        pairs, problems = list_pairs(list_file)
        check_unique_names(pairs)
        return Recorded(source="list", pairs=tuple(pairs), problems=tuple(problems), inputs=(
            Input("--list", Path(list_file)), *(Input("--list", path) for pair in pairs for path in pair.files)))
    if left is None or (right is None) != sbs:
        raise InputError("give LEFT and RIGHT, or one side-by-side video with --sbs (see --help)")
    kinds = [argument_kind(side) for side in (left, right) if side is not None]
    if sbs and kinds[0] != "video":
        raise InputError(f"{left}: --sbs needs a side-by-side video")
    if not sbs and (kinds[0] == "video") != (kinds[1] == "video"):
        raise InputError(f"{left}, {right}: give two videos or two images (or folders), not one of each")
    sides = [("LEFT", left), ("RIGHT", right)]
    if "video" in kinds or kinds == ["file", "file"]:
        inputs = tuple(Input(option, Path(side)) for option, side in sides if side is not None)
        if "video" in kinds:
            return Recorded(source="videos", inputs=inputs)
        return Recorded(source="pair", pairs=(file_pair(left, right),), inputs=inputs)
    named = dict(zip((left, right), kinds))
    for side in sorted(named, key=lambda side: named[side] != "pattern"):
        if named[side] == "file" or (named[side] == "pattern" and not glob.glob(side)):
            raise not_images(side)
    pairs, unmatched = image_pairs(left, right)
    inputs = tuple(entry for option, side in sides for entry in side_inputs(option, side))
    return Recorded(source="images", pairs=tuple(pairs), inputs=inputs,
                    problems=tuple(f"{name}: no partner on the other side" for name in unmatched))


def side_inputs(option: str, side: str) -> list[Input]:
    """A folder or a glob pattern of images (``images_in``) given as ``option`` -> what it reads, as inputs no
    output may be or be read back as: the folder, by its own files; a pattern's files, and the folder its
    matching starts from, by its own files or (a folder part with glob characters, 'L/*/a.png', which an output
    folder L/out's a.png would match) whole."""
    if argument_kind(side) != "pattern":
        return [Input(option, Path(side), whole=False)]
    parts = Path(side).parts
    magic = next(index for index, part in enumerate(parts) if any(character in part for character in "*?["))
    start = Path(*parts[:magic]) if magic else Path(".")
    return [*(Input(option, path) for path in images_in(side).values()),
            Input(option, start, whole=magic < len(parts) - 1)]
