"""Tiny datasets in each benchmark's real layout, written here with known ground truth."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from dmn_eval.datasets import kitti_crop_box, load_truth, read_dataset
from dmn_eval.evaluate import evaluate
from dmn_runtime.errors import InputError
from dmn_runtime.io.formats import encode_kitti_png, read_sintel_disparity, write_pfm

H, W = 24, 32
TRUTH = np.fromfunction(lambda y, x: 4 + (x + y) % 7, (H, W)).astype(np.float32)


def image(path: Path, value: int = 100) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((H, W, 3), value, np.uint8))


def kitti_png(path: Path, disparity: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), encode_kitti_png(disparity))


def pfm(path: Path, disparity: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_pfm(path, disparity)


def sintel_png(path: Path, disparity: np.ndarray) -> None:
    """The dataset's own encoding: R = floor(d / 4), G, B the next 6 and 8 fractional bits."""
    path.parent.mkdir(parents=True, exist_ok=True)
    red = np.floor(disparity / 4)
    green = np.floor((disparity - red * 4) * 2 ** 6)
    blue = np.floor(((disparity - red * 4) * 2 ** 6 - green) * 2 ** 8)
    cv2.imwrite(str(path), np.stack([blue, green, red], 2).astype(np.uint8))


def build(layout: str, root: Path) -> None:
    occluded = np.zeros((H, W), bool)
    occluded[:, :4] = True
    if layout == "kitti2015":
        sparse = TRUTH.copy()
        sparse[::2] = 0  # KITTI's ground truth is sparse
        for frame in ("000000_10", "000001_10"):
            image(root / "training/image_2" / f"{frame}.png"), image(root / "training/image_3" / f"{frame}.png")
            kitti_png(root / "training/disp_occ_0" / f"{frame}.png", sparse)
            kitti_png(root / "training/disp_noc_0" / f"{frame}.png", np.where(occluded, 0, sparse))
        image(root / "training/image_2/000002_10.png")  # no partner: reported
    elif layout == "sceneflow":
        for scene in ("35mm_focallength/scene_forwards/fast", "15mm_focallength/scene_backwards/slow"):
            image(root / "frames_cleanpass" / scene / "left/0001.png")
            image(root / "frames_cleanpass" / scene / "right/0001.png")
            pfm(root / "disparity" / scene / "left/0001.pfm", TRUTH)
    elif layout == "sintel":
        for scene in ("alley_1", "market_2"):
            for side in ("clean_left", "clean_right"):
                image(root / "training" / side / scene / "frame_0001.png")
            sintel_png(root / "training/disparities" / scene / "frame_0001.png", TRUTH)
            (root / "training/occlusions" / scene).mkdir(parents=True)
            cv2.imwrite(str(root / "training/occlusions" / scene / "frame_0001.png"), occluded.astype(np.uint8) * 255)
    elif layout == "middlebury":
        for scene in ("Adirondack-perfect", "Motorcycle-perfect"):
            image(root / scene / "im0.png"), image(root / scene / "im1.png")
            unknown = TRUTH.copy()
            unknown[0] = np.inf
            pfm(root / scene / "disp0.pfm", unknown)
            (root / scene / "calib.txt").write_text("cam0=[100 0 16; 0 100 12; 0 0 1]\ncam1=[100 0 16; 0 100 12; "
                                                    "0 0 1]\ndoffs=0\nbaseline=100\nndisp=40\n")
    elif layout == "middeval3":
        for scene in ("Adirondack", "Jadeplant"):
            folder = root / "trainingQ" / scene
            image(folder / "im0.png"), image(folder / "im1.png")
            pfm(folder / "disp0GT.pfm", TRUTH)
            mask = np.full((H, W), 255, np.uint8)
            mask[occluded] = 128
            cv2.imwrite(str(folder / "mask0nocc.png"), mask)
    elif layout == "list":
        image(root / "l0.png"), image(root / "r0.png"), pfm(root / "d0.pfm", TRUTH)
        image(root / "l1.png"), image(root / "r1.png"), kitti_png(root / "d1.png", TRUTH)
        (root / "pairs.txt").write_text("# left right truth\nl0.png r0.png d0.pfm\nl1.png r1.png d1.png\n"
                                        "l2.png r2.png d2.pfm\nbroken line\n")


@pytest.mark.parametrize("layout, names, problems", [
    ("kitti2015", ["000000_10", "000001_10"], 1),
    ("sceneflow", ["15mm_focallength/scene_backwards/slow/left/0001", "35mm_focallength/scene_forwards/fast/left/0001"], 0),
    ("sintel", ["alley_1/frame_0001", "market_2/frame_0001"], 0),
    ("middlebury", ["Adirondack-perfect", "Motorcycle-perfect"], 0),
    ("middeval3", ["trainingQ/Adirondack", "trainingQ/Jadeplant"], 0),
    ("list", ["l0", "l1"], 2),
])
def test_each_layout_is_read_with_its_ground_truth(tmp_path, layout, names, problems):
    build(layout, tmp_path)
    samples, found = read_dataset(layout, tmp_path / "pairs.txt" if layout == "list" else tmp_path)
    assert [s.name for s in samples] == names
    assert len(found) == problems
    truth = load_truth(samples[0])
    rows = np.arange(H)[:, None].repeat(W, 1)
    valid = {"kitti2015": rows % 2 == 1, "middlebury": rows > 0}.get(layout, np.ones((H, W), bool))
    np.testing.assert_array_equal(truth.valid, valid)
    np.testing.assert_allclose(truth.disparity[truth.valid], TRUTH[truth.valid], atol=1 / 256)
    if layout in ("kitti2015", "sintel", "middeval3"):
        nonoccluded = np.ones((H, W), bool)
        nonoccluded[:, :4] = False
        np.testing.assert_array_equal(truth.nonoccluded, nonoccluded & (valid if layout == "kitti2015" else True))
    else:
        assert truth.nonoccluded is None


def test_sintel_disparity_decoding_is_exact_to_its_fractional_bits(tmp_path):
    values = np.array([[0.0, 1.25, 37.015625, 511.9]], np.float32)
    sintel_png(tmp_path / "d.png", values)
    np.testing.assert_allclose(read_sintel_disparity(tmp_path / "d.png"), values, atol=2 ** -14)


KITTI_PNG = "a KITTI disparity PNG (16-bit, 1 channel)"
SINTEL_PNG = "a Sintel disparity PNG (8-bit RGB, d = R * 4 + G / 64 + B / 16384)"


@pytest.mark.parametrize("layout, file, pixels, message", [
    ("sintel", "training/disparities/alley_1/frame_0001.png", np.full((H, W), 20, np.uint8),
     f"holds 8-bit 1-channel pixels, not {SINTEL_PNG}"),
    ("sintel", "training/disparities/alley_1/frame_0001.png", np.full((H, W, 3), 20, np.uint16),
     f"holds 16-bit 3-channel pixels, not {SINTEL_PNG}"),
    ("sintel", "training/disparities/alley_1/frame_0001.png", np.full((H, W, 4), 20, np.uint8),
     f"holds 8-bit 4-channel pixels, not {SINTEL_PNG}"),
    ("sintel", "training/disparities/alley_1/frame_0001.png", b"\x89PNG\r\n\x1a\n",
     f"not a readable image (unknown format or truncated); expected {SINTEL_PNG}"),
    ("sintel", "training/occlusions/alley_1/frame_0001.png", np.zeros((H, W), np.uint16),
     "holds 16-bit 1-channel pixels, not a Sintel occlusion PNG (8-bit)"),
    ("kitti2015", "training/disp_occ_0/000000_10.png", np.full((H, W), 20, np.uint8),
     f"holds 8-bit 1-channel pixels, not {KITTI_PNG}"),
    ("kitti2015", "training/disp_noc_0/000000_10.png", np.full((H, W, 3), 20, np.uint16),
     f"holds 16-bit 3-channel pixels, not {KITTI_PNG}"),
    ("middeval3", "trainingQ/Adirondack/mask0nocc.png", np.full((H, W), 255, np.uint16),
     "holds 16-bit 1-channel pixels, not a MiddEval3 mask PNG (8-bit)"),
])
def test_a_truth_or_mask_file_of_another_encoding_is_refused_by_name(tmp_path, layout, file, pixels, message):
    """Decoded as if it were the layout's encoding it would be scored as wrong values (an 8-bit gray Sintel truth
    read as RGB: 4x its disparity and more), so it is named with the encoding expected."""
    build(layout, tmp_path)
    path = tmp_path / file
    if isinstance(pixels, bytes):
        path.write_bytes(pixels)
    else:
        cv2.imwrite(str(path), pixels)
    samples, _ = read_dataset(layout, tmp_path)
    sample = next(sample for sample in samples if path in (sample.truth, sample.nonoccluded))
    with pytest.raises(InputError) as caught:
        load_truth(sample)
    assert str(caught.value) == f"{path}: {message}"


def test_problems_are_named(tmp_path):
    build("list", tmp_path)
    _, problems = read_dataset("list", tmp_path / "pairs.txt")
    assert problems == [
        f"{tmp_path / 'pairs.txt'}:4: missing {tmp_path / 'l2.png'}, {tmp_path / 'r2.png'}, {tmp_path / 'd2.pfm'}",
        f"{tmp_path / 'pairs.txt'}:5: expected 'left right truth(.pfm|.png|.npy)', got 'broken line'"]


def test_an_empty_folder_is_an_error(tmp_path):
    with pytest.raises(InputError, match="no middlebury samples found"):
        read_dataset("middlebury", tmp_path)


def offset_predictor(offset):
    return lambda left, right, sample: load_truth(sample).disparity + np.float32(offset)


@pytest.mark.parametrize("layout", ["kitti2015", "sintel", "middeval3"])
def test_evaluate_with_a_known_prediction_and_the_nonoccluded_mask(tmp_path, layout):
    build(layout, tmp_path)
    samples, _ = read_dataset(layout, tmp_path)
    truth = load_truth(samples[0])
    prediction = np.nan_to_num(truth.disparity, posinf=0) + 2.0
    prediction[:, :4] += 10.0  # the occluded columns are far off
    result = evaluate("fake", layout, samples, lambda left, right, sample: prediction, nonoccluded=True).row()
    assert (result["images"], result["epe"], result["bad1"], result["bad2"], result["bad3"]) == (2, 2.0, 100.0, 0.0, 0.0)
    everything = evaluate("fake", layout, samples, lambda left, right, sample: prediction).row()
    assert everything["epe"] == pytest.approx((28 * 2 + 4 * 12) / 32)
    assert everything["bad3"] == pytest.approx(100 * 4 / 32)


def test_a_layout_without_masks_reports_each_image_with_noc(tmp_path):
    build("middlebury", tmp_path)
    samples, _ = read_dataset("middlebury", tmp_path)
    result = evaluate("fake", "middlebury", samples, offset_predictor(0), nonoccluded=True)
    assert result.failures == ["Adirondack-perfect: this layout has no non-occluded mask",
                               "Motorcycle-perfect: this layout has no non-occluded mask"]


def test_kitti_crop_is_the_bottom_rows_centred():
    rows, cols = kitti_crop_box(375, 1242)
    assert (rows.start, rows.stop, cols.start, cols.stop) == (175, 375, 9, 1233)
    with pytest.raises(InputError, match="smaller than the 1224x200 KITTI crop"):
        kitti_crop_box(100, 1242)


@pytest.mark.parametrize("case, message", [
    ("small_truth", "{root}/d0.pfm: ground truth is 16x12 but {root}/l0.png is 32x24"),
    ("unknown_truth", "{root}/d0.pfm: no pixel with valid ground truth"),
    ("narrow_right", "{root}/l0.png is 32x24 but {root}/r0.png is 31x24"),
])
def test_a_sample_whose_sizes_differ_or_whose_truth_is_all_unknown_is_one_error(tmp_path, case, message):
    from dmn_eval.datasets import load_sample

    build("list", tmp_path)
    if case == "small_truth":
        pfm(tmp_path / "d0.pfm", TRUTH[::2, ::2].copy())
    elif case == "unknown_truth":
        pfm(tmp_path / "d0.pfm", np.full((H, W), np.inf, np.float32))  # Middlebury's mark of an unknown value
    else:
        cv2.imwrite(str(tmp_path / "r0.png"), np.zeros((H, W - 1, 3), np.uint8))
    samples, _ = read_dataset("list", tmp_path / "pairs.txt")
    with pytest.raises(InputError) as error:
        load_sample(samples[0])
    assert str(error.value) == message.format(root=tmp_path)
    result = evaluate("fake", "list", samples, offset_predictor(0))  # the sample fails alone, named
    assert result.failures == [f"l0: {message.format(root=tmp_path)}"] and len(result.per_image) == 1


def test_a_sample_loads_its_views_and_truth_of_one_size(tmp_path):
    from dmn_eval.datasets import load_sample

    build("list", tmp_path)
    samples, _ = read_dataset("list", tmp_path / "pairs.txt")
    left, right, truth = load_sample(samples[0])
    assert (left.shape, right.shape, truth.disparity.shape) == ((H, W, 3), (H, W, 3), (H, W))
    assert load_sample(samples[0], truth=False)[2] is None
