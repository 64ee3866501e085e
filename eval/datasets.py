"""Readers for the on-disk layouts of the standard stereo benchmarks, and for a plain list file.

Each reader returns (samples, problems): a problem is a file the layout promises but that is missing,
reported instead of crashed on. Ground truth is read by ``load_truth``: disparity in px, where it is
valid, and where it is non-occluded when the layout says.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dmn_runtime.errors import InputError
from dmn_runtime.inputs.lists import read_list as read_pair_list
from dmn_runtime.io.formats import (KITTI_PNG_ENCODING, read_disparity, read_png_samples,
                                    read_sintel_disparity)
from dmn_runtime.io.images import read_image
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.arrays import check_disparity_map

FORMATS = ("kitti2015", "sceneflow", "sintel", "middlebury", "middeval3", "list")
NONOCCLUDED_FORMATS = ("kitti2015", "sintel", "middeval3")  # the layouts that ship non-occluded masks
KITTI_CROP = (1224, 200)  # the paper's KITTI 2015 crop, W x H


@dataclass(frozen=True)
class Sample:
    name: str
    left: Path
    right: Path
    truth: Path
    truth_kind: str                  # "kitti_png", "pfm", "sintel_png" or "npy"
    nonoccluded: Path | None = None  # a mask or a non-occluded ground truth, by ``mask_kind``
    mask_kind: str | None = None     # "kitti_noc", "sintel_occlusions" or "middeval3_nocc"
    calib: Path | None = None


@dataclass(frozen=True)
class Truth:
    disparity: np.ndarray           # float32 H x W, px
    valid: np.ndarray               # bool H x W
    nonoccluded: np.ndarray | None  # bool H x W, or None where the layout has no such mask


def _read_mask(path: Path, encoding: str) -> np.ndarray:
    """A layout's 8-bit mask PNG -> uint8 H x W (its first channel); InputError naming the file for any other."""
    mask = read_png_samples(path, np.uint8, (1, 3, 4), encoding)
    return mask if mask.ndim == 2 else mask[:, :, 0]


def load_truth(sample: Sample) -> Truth:
    """A sample's ground truth; raises InputError for a missing or broken file, and for one without a single valid
    pixel (nothing to score or to train on)."""
    if sample.truth_kind == "sintel_png":
        disparity = read_sintel_disparity(sample.truth)
        valid = np.ones(disparity.shape, bool)  # Sintel's ground truth is dense
    elif sample.truth_kind in ("kitti_png", "pfm", "npy"):  # the runtime's one reader of disparity files
        disparity, valid = read_disparity(sample.truth)  # Middlebury marks unknown disparity with inf, KITTI with 0
    else:
        raise ValueError(f"unknown ground-truth kind {sample.truth_kind!r}")
    check_disparity_map(disparity, f"{one_line(sample.truth)}: ground truth")
    nonoccluded = None
    if sample.nonoccluded is not None:
        if sample.mask_kind == "kitti_noc":
            nonoccluded = read_png_samples(sample.nonoccluded, np.uint16, (1,), KITTI_PNG_ENCODING) > 0
        elif sample.mask_kind == "sintel_occlusions":
            nonoccluded = _read_mask(sample.nonoccluded, "a Sintel occlusion PNG (8-bit)") == 0  # white = occluded
        elif sample.mask_kind == "middeval3_nocc":
            nonoccluded = _read_mask(sample.nonoccluded, "a MiddEval3 mask PNG (8-bit)") == 255  # 255 non-occluded, 128 occluded, 0 unknown
        if nonoccluded.shape != disparity.shape:
            raise InputError(f"{one_line(sample.nonoccluded)}: mask size differs from the ground truth")
    if not valid.any():
        raise InputError(f"{one_line(sample.truth)}: no pixel with valid ground truth")
    return Truth(disparity, valid, nonoccluded)


def load_sample(sample: Sample, *, truth: bool = True) -> tuple[np.ndarray, np.ndarray, Truth | None]:
    """A sample -> (left, right: uint8/uint16 H x W[, C] RGB as ``read_image`` reads them, its Truth of H x W, or
    None without ``truth``); InputError where the views differ in size or the ground truth is of another size
    than they are (it would be scored or trained on off-register, or cut)."""
    left, right = read_image(sample.left), read_image(sample.right)
    (height, width), (right_height, right_width) = left.shape[:2], right.shape[:2]
    if (height, width) != (right_height, right_width):
        raise InputError(f"{one_line(sample.left)} is {width}x{height} but {one_line(sample.right)} is "
                         f"{right_width}x{right_height}")
    if not truth:
        return left, right, None
    loaded = load_truth(sample)
    if loaded.disparity.shape != (height, width):
        truth_height, truth_width = loaded.disparity.shape
        raise InputError(f"{one_line(sample.truth)}: ground truth is {truth_width}x{truth_height} but "
                         f"{one_line(sample.left)} is {width}x{height}")
    return left, right, loaded


def _pairs(candidates: list[Sample]) -> tuple[list[Sample], list[str]]:
    """Keep the samples whose files all exist; name each missing file as a problem."""
    samples, problems = [], []
    for sample in candidates:
        files = [sample.left, sample.right, sample.truth] + ([sample.nonoccluded] if sample.nonoccluded else [])
        missing = [str(path) for path in files if not path.is_file()]
        if missing:
            problems.append(f"{sample.name}: missing {', '.join(missing)}")
        else:
            samples.append(sample)
    return samples, problems


def _training(root: Path) -> Path:
    return root / "training" if (root / "training").is_dir() else root


def read_kitti2015(root: Path) -> tuple[list[Sample], list[str]]:
    """training/image_2|image_3/*_10.png, ground truth disp_occ_0, non-occluded disp_noc_0."""
    base = _training(root)
    lefts = sorted((base / "image_2").glob("*_10.png"))
    return _pairs([Sample(left.stem, left, base / "image_3" / left.name, base / "disp_occ_0" / left.name,
                          "kitti_png", base / "disp_noc_0" / left.name, "kitti_noc") for left in lefts])


def read_sceneflow(root: Path, render_pass: str = "clean") -> tuple[list[Sample], list[str]]:
    """frames_<pass>pass/.../left/*.png with .../right/ and disparity/.../left/*.pfm (Driving, Monkaa, Things)."""
    frames = root / f"frames_{render_pass}pass"
    candidates = []
    for left in sorted(frames.rglob("left/*.png")):
        relative = left.relative_to(frames)
        right = frames / relative.parent.parent / "right" / left.name
        candidates.append(Sample(str(relative.with_suffix("")), left, right,
                                 root / "disparity" / relative.with_suffix(".pfm"), "pfm"))
    return _pairs(candidates)


def read_sintel(root: Path, render_pass: str = "clean") -> tuple[list[Sample], list[str]]:
    """training/<pass>_left|<pass>_right/<scene>/frame_*.png, disparities/ (RGB-encoded) and occlusions/."""
    base = _training(root)
    lefts = sorted((base / f"{render_pass}_left").glob("*/frame_*.png"))
    return _pairs([Sample(f"{left.parent.name}/{left.stem}", left,
                          base / f"{render_pass}_right" / left.parent.name / left.name,
                          base / "disparities" / left.parent.name / left.name, "sintel_png",
                          base / "occlusions" / left.parent.name / left.name, "sintel_occlusions")
                   for left in lefts])


def _scene_dirs(root: Path, marker: str) -> list[Path]:
    return sorted({path.parent for path in root.rglob(marker)})


def read_middlebury(root: Path) -> tuple[list[Sample], list[str]]:
    """Middlebury 2014: <Scene>/im0.png, im1.png, disp0.pfm (inf = unknown), calib.txt."""
    return _pairs([Sample(scene.name, scene / "im0.png", scene / "im1.png", scene / "disp0.pfm", "pfm",
                          calib=scene / "calib.txt" if (scene / "calib.txt").is_file() else None)
                   for scene in _scene_dirs(root, "im0.png") if not (scene / "disp0GT.pfm").exists()])


def read_middeval3(root: Path) -> tuple[list[Sample], list[str]]:
    """MiddEval3: training?/<Scene>/im0.png, im1.png, disp0GT.pfm, mask0nocc.png, calib.txt."""
    return _pairs([Sample(f"{scene.parent.name}/{scene.name}", scene / "im0.png", scene / "im1.png",
                          scene / "disp0GT.pfm", "pfm", scene / "mask0nocc.png", "middeval3_nocc",
                          scene / "calib.txt" if (scene / "calib.txt").is_file() else None)
                   for scene in _scene_dirs(root, "disp0GT.pfm")])


TRUTH_KINDS = {".pfm": "pfm", ".png": "kitti_png", ".npy": "npy"}  # a list file's ground truth, by suffix


def read_list(path: Path) -> tuple[list[Sample], list[str]]:
    """A list file of 'left right truth' lines (``dmn_runtime.inputs.lists``), each sample named by its left stem."""
    listed, problems = read_pair_list(path, truth_suffixes=tuple(TRUTH_KINDS))
    return [Sample(entry.left.stem, entry.left, entry.right, entry.truth, TRUTH_KINDS[entry.truth.suffix.lower()])
            for entry in listed], problems


def read_dataset(format_name: str, root: Path, render_pass: str = "clean") -> tuple[list[Sample], list[str]]:
    """--format and --root -> (samples, problems)."""
    if format_name == "list":
        return read_list(root)
    if not root.is_dir():
        raise InputError(f"{root}: is a file, not a {format_name} dataset folder (a list of pairs is the format "
                         "'list')" if root.exists() else f"{root}: no such dataset folder")
    readers = {"kitti2015": read_kitti2015, "middlebury": read_middlebury, "middeval3": read_middeval3,
               "sceneflow": lambda r: read_sceneflow(r, render_pass), "sintel": lambda r: read_sintel(r, render_pass)}
    samples, problems = readers[format_name](root)
    if not samples and not problems:
        raise InputError(f"{root}: no {format_name} samples found (see dmn-eval --help for the layout)")
    return samples, problems


def kitti_crop_box(height: int, width: int) -> tuple[slice, slice]:
    """The paper's 1224x200 KITTI crop: the bottom rows (where the ground truth is), centred horizontally."""
    crop_w, crop_h = KITTI_CROP
    if height < crop_h or width < crop_w:
        raise InputError(f"{width}x{height} is smaller than the {crop_w}x{crop_h} KITTI crop")
    left = (width - crop_w) // 2
    return slice(height - crop_h, height), slice(left, left + crop_w)
