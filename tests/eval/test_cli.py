import json
import re

import numpy as np
import pytest
from click.testing import CliRunner

from dmn_eval.cli import main
from dmn_runtime import load_model
from dmn_runtime.io.formats import encode_kitti_png, write_pfm
from dmn_runtime.io.images import write_image
from ..synthetic import render_stereo_pair

# The first lines of a run: each model's variant ("kitti2015: fp32 on ONNX Runtime: AVX2, ...")
CHOICE = re.compile(r"[^:\n]+: (fp32|bf16|int8) on (ONNX Runtime|OpenVINO): [^\n]+\n")


def said(result) -> str:
    """A run's stderr after the variant lines that lead it (one per model)."""
    text = result.stderr
    while (found := CHOICE.match(text)) is not None:
        text = text[found.end():]
    return text


@pytest.fixture(scope="module")
def middlebury(tmp_path_factory):
    """A Middlebury-2014-layout scene: the project's rendered pair, disp0.pfm with unknown (inf) pixels."""
    root = tmp_path_factory.mktemp("middlebury")
    scene = root / "Synthetic-perfect"
    scene.mkdir()
    left, right, truth = render_stereo_pair(320, 192, seed=5)
    truth[:10, :20] = np.inf
    write_image(scene / "im0.png", left), write_image(scene / "im1.png", right)
    write_pfm(scene / "disp0.pfm", truth)
    (scene / "calib.txt").write_text("cam0=[300 0 160; 0 300 96; 0 0 1]\ncam1=[300 0 160; 0 300 96; 0 0 1]\n"
                                     "doffs=0\nbaseline=100\nwidth=320\nheight=192\nndisp=70\n")
    return root, left, right, truth


def test_middlebury_metrics_equal_an_independent_computation_and_sgbm_has_a_row(tmp_path, middlebury):
    root, left, right, truth = middlebury
    result = CliRunner().invoke(main, ["--format", "middlebury", "--root", str(root), "--model", "driving",
                                       "--baseline", "sgbm", "--json", str(tmp_path / "e.json")])
    assert result.exit_code == 0, result.output
    rows = json.loads((tmp_path / "e.json").read_text())["results"]
    assert [(row["model"], row["dataset"], row["images"]) for row in rows] == [
        ("driving", "middlebury", 1), ("sgbm", "middlebury", 1)]
    # Independently: the same prediction, numpy only.
    prediction = load_model("driving").predict(left, right)
    valid = np.isfinite(truth)
    error = np.abs(prediction - truth)[valid]
    expected = {"epe": error.mean(), "d1": 100 * ((error > 3) & (error > 0.05 * truth[valid])).mean(),
                **{f"bad{n}": 100 * (error > n).mean() for n in (1, 2, 3)}}
    for key, value in expected.items():
        assert rows[0][key] == pytest.approx(value, rel=0.01), key
    sgbm = sgbm_reference(left, right, truth, 70)
    assert (rows[1]["epe"], rows[1]["bad3"]) == (pytest.approx(sgbm["epe"], rel=1e-6), pytest.approx(sgbm["bad3"]))
    assert "driving" in result.stdout and "sgbm" in result.stdout
    assert "paper (Table II): no column for this dataset" in result.stdout


def test_max_images_scores_the_first_scenes_only(tmp_path):
    root = tmp_path / "data"
    for name in ("A", "B", "C"):
        scene(root, name)
    result = CliRunner().invoke(main, ["--format", "middlebury", "--root", str(root), "--max-images", "2",
                                       "--model", "kitti2015", "--json", str(tmp_path / "e.json")])
    assert result.exit_code == 0, result.output
    row = strict_json(tmp_path / "e.json")["results"][0]
    assert (row["images"], [image["name"] for image in row["per_image"]]) == (2, ["A", "B"])


def strict_json(path):
    """Parse as strict JSON: NaN or Infinity in the file is an error."""
    def refuse(constant):
        raise ValueError(f"{constant} is not JSON")
    return json.loads(path.read_text(), parse_constant=refuse)


def scene(root, name, truth=None, calib=None):
    folder = root / name
    folder.mkdir(parents=True)
    left, right, disparity = render_stereo_pair(64, 32, seed=1)
    write_image(folder / "im0.png", left), write_image(folder / "im1.png", right)
    if truth is None:
        write_pfm(folder / "disp0.pfm", disparity)
    else:
        (folder / "disp0.pfm").write_bytes(truth)
    if calib is not None:
        (folder / "calib.txt").write_text(calib)
    return folder


def test_every_failure_is_named_on_stderr_with_its_reason_and_the_json_is_strict(tmp_path):
    root = tmp_path / "data"
    scene(root, "A-good")
    broken = scene(root, "B-header", truth=b"Pf\nfoo\n-1.0\n")
    truncated = scene(root, "C-truncated", truth=b"Pf\n64 32\n-1.0\n" + b"\0" * 100)
    small = scene(root, "D-small", truth=b"Pf\n16 8\n-1.0\n" + b"\0" * 16 * 8 * 4)
    huge = scene(root, "E-huge", truth=b"Pf\n100000 100000\n-1.0\n" + b"\0" * 64)
    unreadable = scene(root, "F-im1")
    (unreadable / "im1.png").write_bytes(b"not a png")
    result = CliRunner().invoke(main, ["--format", "middlebury", "--root", str(root), "--model", "kitti2015",
                                       "--json", str(tmp_path / "e.json")])
    assert result.exit_code == 1
    assert result.stderr.splitlines()[0].startswith("kitti2015: fp32 on ")
    assert said(result).splitlines() == [
        f"failed: kitti2015: B-header: {broken / 'disp0.pfm'}: bad PFM size line",
        f"failed: kitti2015: C-truncated: {truncated / 'disp0.pfm'}: truncated PFM (25 of 2048 values for 64x32)",
        f"failed: kitti2015: D-small: {small / 'disp0.pfm'}: ground truth is 16x8 but {small / 'im0.png'} is 64x32",
        f"failed: kitti2015: E-huge: {huge / 'disp0.pfm'}: truncated PFM (16 of 10000000000 values for 100000x100000)",
        f"failed: kitti2015: F-im1: {unreadable / 'im1.png'}: not a readable image (unknown format or truncated)"]
    report = strict_json(tmp_path / "e.json")
    assert report["results"][0]["images"] == 1 and len(report["results"][0]["failures"]) == 5


def test_a_row_without_any_scored_image_prints_dashes_and_writes_null(tmp_path):
    root = tmp_path / "data"
    scene(root, "B-header", truth=b"Pf\nfoo\n-1.0\n")
    result = CliRunner().invoke(main, ["--format", "middlebury", "--root", str(root), "--model", "kitti2015",
                                       "--json", str(tmp_path / "e.json")])
    assert result.exit_code == 1
    assert result.stdout.splitlines()[1].split() == ["kitti2015", "middlebury", "0", "-", "-", "-", "-", "-", "-",
                                                     "-"]
    row = strict_json(tmp_path / "e.json")["results"][0]
    assert (row["epe"], row["d1"], row["hz"], row["image_averaged"]["epe"]) == (None, None, None, None)


def truth_npy(values):
    def write(path):
        np.save(path, values)
    return write


def truth_bytes(content):
    def write(path):
        path.write_bytes(content)
    return write


def big_endian_pfm(path):
    """Big-endian data under a negative (little-endian) scale: every value read with its bytes reversed."""
    disparity = render_stereo_pair(64, 32, seed=1)[2]
    path.write_bytes(b"Pf\n64 32\n-1.0\n" + np.flipud(disparity).astype(">f4").tobytes())


def tiny_pfm(path):
    """Whole disparities written little-endian under a positive (big-endian) scale: each read as a subnormal."""
    disparity = np.round(render_stereo_pair(64, 32, seed=1)[2])
    path.write_bytes(b"Pf\n64 32\n1.0\n" + np.flipud(disparity).astype("<f4").tobytes())


def with_one(value, dtype=np.float32):
    truth = render_stereo_pair(64, 32, seed=1)[2].astype(dtype)
    truth[3, 5] = value
    return truth


@pytest.mark.parametrize("suffix, write, reason", [
    (".npy", truth_bytes(b""), "not a readable .npy file (EOF: reading magic string, expected 8 bytes got 0)"),
    (".npy", truth_npy(np.array([["a", "b"], ["c", "d"]])), "expected numbers, got <U1 values"),
    (".npy", truth_npy(np.zeros(5, np.float32)), "expected an H x W array, got shape (5,)"),
    (".npy", truth_npy(with_one(np.nan)), "ground truth holds 1 of 2048 values that are no disparity (e.g. nan; each "
                                         "must be 0, within 1.17549e-38 and 1e+06 px, or inf where unknown)"),
    (".npy", truth_npy(with_one(-np.inf)), "ground truth holds 1 of 2048 values that are no disparity (e.g. -inf; "
                                          "each must be 0, within 1.17549e-38 and 1e+06 px, or inf where unknown)"),
    (".npy", truth_npy(with_one(-0.5)), "ground truth holds 1 of 2048 values that are no disparity (e.g. -0.5; each "
                                       "must be 0, within 1.17549e-38 and 1e+06 px, or inf where unknown)"),
    (".npy", truth_npy(with_one(2e6)), "ground truth holds 1 of 2048 values that are no disparity (e.g. 2e+06; each "
                                      "must be 0, within 1.17549e-38 and 1e+06 px, or inf where unknown)"),
    (".pfm", big_endian_pfm, "ground truth holds 1570 of 2048 values that are no disparity (e.g. 5.74869e-41; each "
                             "must be 0, within 1.17549e-38 and 1e+06 px, or inf where unknown)"),
    (".npy", truth_npy(with_one(1e300, np.float64)),
     "the array holds 1 value beyond float32's range (+-3.40282e+38)"),
    (".pfm", tiny_pfm, "ground truth holds 2048 of 2048 values that are no disparity (e.g. 5.74869e-41; each "
                       "must be 0, within 1.17549e-38 and 1e+06 px, or inf where unknown)"),
    (".pfm", lambda path: write_pfm(path, np.zeros((32, 64, 3), np.float32)),
     "ground truth has 3 channels, a disparity map has one"),
])
def test_a_bad_truth_file_fails_its_image_in_one_line_and_the_others_are_scored(tmp_path, suffix, write, reason):
    left, right, disparity = render_stereo_pair(64, 32, seed=1)
    for name in ("good", "bad"):
        write_image(tmp_path / f"{name}_l.png", left), write_image(tmp_path / f"{name}_r.png", right)
    np.save(tmp_path / "good.npy", disparity)
    write(tmp_path / f"bad{suffix}")
    (tmp_path / "pairs.txt").write_text(f"good_l.png good_r.png good.npy\nbad_l.png bad_r.png bad{suffix}\n")
    result = CliRunner().invoke(main, ["--format", "list", "--root", str(tmp_path / "pairs.txt"),
                                       "--model", "kitti2015"])
    bad = tmp_path / f"bad{suffix}"
    assert (result.exit_code, said(result)) == (1, f"failed: kitti2015: bad_l: {bad}: {reason}\n")
    assert result.stdout.splitlines()[1].split()[:3] == ["kitti2015", "list", "1"]


def test_a_list_is_read_as_every_command_reads_it(tmp_path):
    """A BOM, comments, a '#' inside a name and a line that is no pair: one scored image, the bad line named."""
    left, right, disparity = render_stereo_pair(64, 32, seed=1)
    write_image(tmp_path / "a#1.png", left), write_image(tmp_path / "r.png", right)
    np.save(tmp_path / "t.npy", disparity)
    (tmp_path / "pairs.txt").write_text("\ufeff# left right truth\na#1.png r.png t.npy  # scene 1\n"
                                        "r.png\x1b t.npy\n", encoding="utf-8")
    result = CliRunner().invoke(main, ["--format", "list", "--root", str(tmp_path / "pairs.txt"),
                                       "--model", "kitti2015"])
    expected = "expected 'left right truth(.pfm|.png|.npy)', got 'r.png\\x1b t.npy'"
    assert (result.exit_code, said(result)) == (1, f"skipped: {tmp_path / 'pairs.txt'}:3: {expected}\n")
    assert result.stdout.splitlines()[1].split()[:3] == ["kitti2015", "list", "1"]


@pytest.fixture
def listed(tmp_path):
    """A list file of one 64x32 pair with .npy truth, a Middlebury scene and a copy of a bundled model -> the
    folder."""
    import shutil

    from dmn_runtime.registry import bundled_file

    left, right, disparity = render_stereo_pair(64, 32, seed=1)
    write_image(tmp_path / "l.png", left), write_image(tmp_path / "r.png", right)
    np.save(tmp_path / "t.npy", disparity)
    scene(tmp_path, "scene")
    (tmp_path / "pairs.txt").write_text("l.png r.png t.npy\n")
    shutil.copy(bundled_file("kitti2015"), tmp_path / "m.onnx")
    return tmp_path


@pytest.mark.parametrize("args, message", [
    (["--format", "list", "--root", "{t}/pairs.txt", "--json", "{t}/pairs.txt"],
     "{t}/pairs.txt: --json output must end in .json"),  # a report ends in .json: never over an input of another kind
    (["--format", "list", "--root", "{t}/pairs.txt", "--json", "{t}/t.npy"],
     "{t}/t.npy: --json output must end in .json"),
    (["--format", "list", "--root", "{t}/pairs.txt", "--model", "{t}/m.onnx", "--json", "{t}/m.onnx"],
     "{t}/m.onnx: --json output must end in .json"),
    (["--format", "middlebury", "--root", "{t}", "--json", "{t}/scene/e.json"],
     "{t}/scene/e.json (--json): lies inside the input folder {t} (--root)"),
    (["--format", "list", "--root", "{t}/pairs.txt", "--json", "{t}/no/e.json"],
     "{t}/no/e.json: cannot write (No such file or directory)"),
    (["--format", "list", "--root", "{t}/binary.txt"], "{t}/binary.txt: not a readable text list file (not UTF-8)"),
    (["--format", "list", "--root", "{t}/twice.txt"],
     "{t}/twice.txt:2: the left image {t}/l.png is already on line 1 (a pair is listed once)"),
    (["--format", "list", "--root", "{t}/empty.txt"], "{t}/empty.txt: the list names no pairs"),
    (["--format", "list", "--root", "{t}/nope.txt"], "{t}/nope.txt: no such list file"),
    (["--format", "kitti2015", "--root", "{t}/nope"], "{t}/nope: no such dataset folder"),
    (["--format", "sceneflow", "--root", "{t}/pairs.txt"],
     "{t}/pairs.txt: is a file, not a sceneflow dataset folder (a list of pairs is the format 'list')"),
])
def test_a_run_that_cannot_be_made_is_one_line_and_touches_nothing(listed, args, message):
    (listed / "binary.txt").write_bytes(b"\x00\xff\xfe binary")
    (listed / "twice.txt").write_text("l.png r.png t.npy\nl.png r.png t.npy\n")
    (listed / "empty.txt").write_text("# no pairs\n")
    before = {path: path.read_bytes() for path in listed.rglob("*") if path.is_file()}
    result = CliRunner().invoke(main, [arg.format(t=listed) for arg in args])
    assert (result.exit_code, result.stderr, result.stdout) == (1, f"error: {message.format(t=listed)}\n", "")
    assert {path: path.read_bytes() for path in listed.rglob("*") if path.is_file()} == before


@pytest.mark.parametrize("args, line", [
    (["--backend", "tvm"], "error: Invalid value for '--backend': 'tvm' is not one of 'auto', 'onnxruntime', "
                           "'openvino'."),
    (["--precision", "fp16"], "error: Invalid value for '--precision': 'fp16' is not one of 'auto', 'fp32', 'bf16', "
                              "'int8'."),
])
def test_a_bad_variant_is_a_usage_error(listed, args, line):
    result = CliRunner().invoke(main, ["--format", "list", "--root", str(listed / "pairs.txt"), *args])
    assert (result.exit_code, result.stderr) == (2, f"{line}\n")


def test_each_model_says_its_variant_first_and_an_override_is_taken(listed):
    result = CliRunner().invoke(main, ["--format", "list", "--root", str(listed / "pairs.txt"), "--model",
                                       str(listed / "m.onnx"), "--backend", "onnxruntime", "--precision", "fp32"])
    assert result.exit_code == 0, result.output
    assert result.stderr.splitlines()[0] == f"{listed / 'm.onnx'}: fp32 on ONNX Runtime: --backend onnxruntime"


def test_a_list_with_json_beside_it_is_scored(listed):
    result = CliRunner().invoke(main, ["--format", "list", "--root", str(listed / "pairs.txt"), "--model",
                                       str(listed / "m.onnx"), "--json", str(listed / "e.json")])
    assert result.exit_code == 0, result.output
    assert strict_json(listed / "e.json")["results"][0]["images"] == 1


def test_kitti_crop_on_a_small_image_names_each_image(middlebury):
    result = CliRunner().invoke(main, ["--format", "middlebury", "--root", str(middlebury[0]), "--kitti-crop",
                                       "--model", "kitti2015"])
    assert result.exit_code == 1
    assert said(result) == "failed: kitti2015: Synthetic-perfect: 320x192 is smaller than the 1224x200 KITTI crop\n"


def sgbm_reference(left, right, truth, ndisp):
    from dmn_runtime.sgbm import sgbm_disparity, sgbm_matcher, sgbm_range

    prediction = sgbm_disparity(sgbm_matcher(3, sgbm_range(ndisp, left.shape[1])), left, right)
    valid = np.isfinite(truth)
    error = np.abs(np.nan_to_num(prediction, nan=0.0) - truth)[valid]
    return {"epe": error.mean(), "bad3": 100 * ((error > 3) | np.isnan(prediction[valid])).mean()}


@pytest.mark.parametrize("calib", ["cam0=[300 0 160; 0 300 96; 0 0 1]\ncam1=[300 0 160; 0 300 96; 0 0 1]\n"
                                   "baseline=100\nndisp=70\n", "ndisp=70\n"])
def test_the_sgbm_row_equals_an_independent_run_with_the_calibrations_ndisp(tmp_path, middlebury, calib):
    _, left, right, truth = middlebury
    root = tmp_path / "data"
    folder = root / "Synthetic-perfect"
    folder.mkdir(parents=True)
    write_image(folder / "im0.png", left), write_image(folder / "im1.png", right)
    write_pfm(folder / "disp0.pfm", truth)
    (folder / "calib.txt").write_text(calib)
    result = CliRunner().invoke(main, ["--format", "middlebury", "--root", str(root), "--model", "kitti2015",
                                       "--baseline", "sgbm", "--json", str(tmp_path / "e.json")])
    assert result.exit_code == 0, result.output
    row = strict_json(tmp_path / "e.json")["results"][1]
    expected = sgbm_reference(left, right, truth, 70)
    assert (row["model"], row["images"]) == ("sgbm", 1)
    assert row["epe"] == pytest.approx(expected["epe"], rel=1e-6)
    assert row["bad3"] == pytest.approx(expected["bad3"], rel=1e-6)


def test_a_bad_ndisp_fails_the_sgbm_row_only_and_says_why(tmp_path, middlebury):
    _, left, right, truth = middlebury
    folder = tmp_path / "data" / "S"
    folder.mkdir(parents=True)
    write_image(folder / "im0.png", left), write_image(folder / "im1.png", right)
    write_pfm(folder / "disp0.pfm", truth)
    (folder / "calib.txt").write_text("ndisp=lots\n")
    result = CliRunner().invoke(main, ["--format", "middlebury", "--root", str(tmp_path / "data"),
                                       "--model", "kitti2015", "--baseline", "sgbm"])
    assert result.exit_code == 1
    assert said(result) == f"failed: sgbm: S: {folder / 'calib.txt'}:1: ndisp holds 'lots', not a number\n"


def one_kitti_frame(root):
    """A KITTI 2015 layout holding one rendered 64x32 frame with its truth -> root."""
    left, right, disparity = render_stereo_pair(64, 32, seed=1)
    for side, image in (("image_2", left), ("image_3", right)):
        (root / "training" / side).mkdir(parents=True)
        write_image(root / "training" / side / "000000_10.png", image)
    for kind in ("disp_occ_0", "disp_noc_0"):
        (root / "training" / kind).mkdir(parents=True)
        write_image(root / "training" / kind / "000000_10.png", encode_kitti_png(disparity))
    return root


def test_the_papers_table_ii_rows_are_printed_beside_the_measured_ones(tmp_path):
    root = one_kitti_frame(tmp_path / "data")
    result = CliRunner().invoke(main, ["--format", "kitti2015", "--root", str(root), "--model", "kitti2015"])
    assert result.exit_code == 0, result.output
    lines = [line.split() for line in result.stdout.splitlines()]
    assert lines[2:6] == [["paper", "DenseMapNet", "kitti2015", "-", "2.520", "-", "-", "-", "-", "-", "-"],
                          ["paper", "DispNet", "kitti2015", "-", "2.190", "-", "-", "-", "-", "-", "-"],
                          ["paper", "SGM", "kitti2015", "-", "7.210", "-", "-", "-", "-", "-", "-"],
                          ["paper", "MC-CNN-fast", "kitti2015", "-", "-", "-", "-", "-", "-", "-", "-"]]


def test_a_truncated_truth_png_gives_its_reason_and_no_libpng_line(tmp_path):
    """libpng prints on file descriptor 2 itself, which CliRunner does not see: a real process."""
    import subprocess
    import sys

    root = one_kitti_frame(tmp_path / "data")
    truth = root / "training" / "disp_occ_0" / "000000_10.png"
    truth.write_bytes(truth.read_bytes()[:200])
    result = subprocess.run([sys.executable, "-c", "from dmn_eval.cli import main; main()", "--format", "kitti2015",
                             "--root", str(root), "--model", "kitti2015"], capture_output=True, text=True)
    assert result.returncode == 1
    assert said(result) == (f"failed: kitti2015: 000000_10: {truth}: not a readable image (unknown format or "
                            "truncated); expected a KITTI disparity PNG (16-bit, 1 channel)\n")


def sgbm_rows_reference(left, right, truth, ndisp):
    """The three SGBM rows' EPE, bad3 and density, computed here with numpy alone from SGBM's disparity."""
    from dmn_runtime.sgbm import fill_holes, sgbm_disparity, sgbm_matcher, sgbm_range

    raw = sgbm_disparity(sgbm_matcher(3, sgbm_range(ndisp, left.shape[1])), left, right)
    valid = np.isfinite(truth)
    rows = {}
    for name, prediction, scored in (("sgbm", raw, valid), ("sgbm-filled", fill_holes(raw), valid),
                                     ("sgbm-valid", raw, valid & np.isfinite(raw))):
        hole = ~np.isfinite(prediction[scored])
        error = np.abs(np.nan_to_num(prediction[scored].astype(np.float64), nan=0.0) - truth[scored])
        rows[name] = {"epe": error.mean(), "bad3": 100 * ((error > 3) | hole).mean(),
                      "density": np.isfinite(prediction[valid]).mean(), "pixels": int(scored.sum())}
    return rows


def test_the_three_sgbm_rows_equal_an_independent_computation(tmp_path, middlebury):
    root, left, right, truth = middlebury
    result = CliRunner().invoke(main, ["--format", "middlebury", "--root", str(root), "--model", "kitti2015",
                                       "--baseline", "sgbm", "--baseline", "sgbm-filled", "--baseline", "sgbm-valid",
                                       "--json", str(tmp_path / "e.json")])
    assert result.exit_code == 0, result.output
    rows = strict_json(tmp_path / "e.json")["results"]
    assert [row["model"] for row in rows] == ["kitti2015", "sgbm", "sgbm-filled", "sgbm-valid"]
    expected = sgbm_rows_reference(left, right, truth, 70)
    assert 0 < expected["sgbm"]["density"] < 1 and expected["sgbm-filled"]["density"] == 1.0
    for row in rows[1:]:
        reference = expected[row["model"]]
        assert row["epe"] == pytest.approx(reference["epe"], rel=1e-9), row["model"]
        assert row["bad3"] == pytest.approx(reference["bad3"], rel=1e-12), row["model"]
        assert row["density"] == pytest.approx(reference["density"], rel=1e-12), row["model"]
        assert row["per_image"][0]["pixels"] == reference["pixels"], row["model"]
    assert (rows[0]["density"], "sparsification" in rows[0]) == (1.0, False)
    table = {line.split()[0]: line.split() for line in result.stdout.splitlines()[1:5]}
    assert table["sgbm-valid"][8] == f"{expected['sgbm-valid']['density']:.3f}"


def test_confidence_rows_hold_the_librarys_sparsification_of_the_pooled_pixels(tmp_path, middlebury):
    from dmn_runtime.confidence import predict_with_confidence

    from dmn_eval.sparsification import DENSITIES, auc, optimal_sparsification, sparsification

    root, left, right, truth = middlebury
    result = CliRunner().invoke(main, ["--format", "middlebury", "--root", str(root), "--model", "driving",
                                       "--baseline", "sgbm", "--confidence", "--json", str(tmp_path / "e.json")])
    assert result.exit_code == 0, result.output
    model, sgbm = strict_json(tmp_path / "e.json")["results"]
    disparity, confidence = predict_with_confidence(load_model("driving"), left, right)
    valid = np.isfinite(truth)
    errors = np.abs(disparity[valid].astype(np.float64) - truth[valid]).astype(np.float32)
    curve, optimal = sparsification(errors, confidence[valid]), optimal_sparsification(errors)
    assert model["sparsification"] == [[density, epe] for density, epe in curve]
    assert [density for density, _ in model["sparsification"]] == list(DENSITIES)
    assert (model["auc"], model["auc_optimal"]) == (auc(curve), auc(optimal))
    assert model["sparsification_optimal"] == [[density, epe] for density, epe in optimal]
    assert model["sparsification"][0][1] == pytest.approx(model["epe"], rel=1e-6)  # density 1: every pixel
    assert model["auc_optimal"] < model["auc"]
    assert "sparsification" not in sgbm and "auc" not in sgbm
    header, *lines = result.stdout.splitlines()
    assert header.split()[-5:] == ["density", "AUC", "px", "AUCopt", "Hz"]
    assert lines[0].split()[9:11] == [f"{model['auc']:.3f}", f"{model['auc_optimal']:.3f}"]
    assert lines[1].split()[9:11] == ["-", "-"]


def test_plot_without_matplotlib_is_one_line_naming_the_extra(tmp_path, middlebury, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "matplotlib", None)
    result = CliRunner().invoke(main, ["--format", "middlebury", "--root", str(middlebury[0]), "--confidence",
                                       "--plot", str(tmp_path / "s.png")])
    assert (result.exit_code, result.stderr, result.stdout) == (
        1, "error: --plot needs matplotlib, from the plot extra (pip install 'densemapnet-runtime[plot]')\n", "")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("json_name, name, message", [
    ("{t}/e.json", "{t}/s.jpg", "{t}/s.jpg: --plot output must end in .png"),
    ("{t}/s.png", "{t}/s.png", "{t}/s.png: --json output must end in .json"),
    ("{t}/e.json", "{r}/s.png", "{r}/s.png (--plot): lies inside the input folder {r} (--root)"),
])
def test_the_plot_path_goes_through_the_path_plan(tmp_path, middlebury, monkeypatch, json_name, name, message):
    import sys
    import types

    monkeypatch.setitem(sys.modules, "matplotlib", types.ModuleType("matplotlib"))  # the plot extra, installed
    names = dict(t=tmp_path, r=middlebury[0])
    result = CliRunner().invoke(main, ["--format", "middlebury", "--root", str(middlebury[0]), "--confidence",
                                       "--json", json_name.format(**names), "--plot", name.format(**names)])
    assert (result.exit_code, result.stderr) == (1, f"error: {message.format(**names)}\n")
    assert list(tmp_path.iterdir()) == [] and not (middlebury[0] / "s.png").exists()


def test_plot_draws_the_curves_into_a_png(tmp_path, middlebury):
    pytest.importorskip("matplotlib")
    import cv2

    result = CliRunner().invoke(main, ["--format", "middlebury", "--root", str(middlebury[0]), "--model", "driving",
                                       "--model", "kitti2015", "--confidence", "--plot", str(tmp_path / "s.png")])
    assert result.exit_code == 0, result.output
    image = cv2.imread(str(tmp_path / "s.png"))
    assert image.shape == (440, 640, 3)
    assert [path.name for path in tmp_path.iterdir()] == ["s.png"]


def test_a_model_name_in_the_table_is_one_line():
    from dmn_eval.cli import format_rows

    table = format_rows([{"model": "a\nb.onnx", "dataset": "list", "images": 1}])
    assert len(table.splitlines()) == 2 and table.splitlines()[1].split()[:3] == ["a\\nb.onnx", "list", "1"]


@pytest.mark.parametrize("name, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_run_stopped_by_a_signal_says_how_far_it_got_and_writes_no_table(listed, monkeypatch, name, code):
    import contextlib

    from dmn_eval import cli

    def stop_on_enter(stop):  # as a signal before the first image would
        stop(name)
        return contextlib.nullcontext()

    monkeypatch.setattr(cli, "signals_stop", stop_on_enter)
    result = CliRunner().invoke(main, ["--format", "list", "--root", str(listed / "pairs.txt"), "--model",
                                       "kitti2015", "--baseline", "sgbm", "--json", str(listed / "e.json")])
    assert (result.exit_code, result.stdout) == (code, "")
    assert said(result).splitlines()[-1] == (f"interrupted by {name}: images scored of 1: kitti2015 0, sgbm 0; "
                                             "no table, nothing written")
    assert not (listed / "e.json").exists()
