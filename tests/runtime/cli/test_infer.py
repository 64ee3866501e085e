import re
import shutil

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from dmn_runtime import load_model
from dmn_runtime.cli.infer import main
from dmn_runtime.io.formats import colorize, read_disparity, read_pfm
from dmn_runtime.io.images import read_image, video_frames

from dmn_runtime.registry import bundled_file
from dmn_runtime.backends.onnxruntime_session import available_providers

from ...helpers import SAMPLES, marked, onnx

LEFT, RIGHT = str(SAMPLES / "left.png"), str(SAMPLES / "right.png")


def infer(*args):
    return CliRunner().invoke(main, [str(arg) for arg in args])


@pytest.fixture(scope="module")
def expected(sample_pair):
    return load_model("driving").predict(*sample_pair)


def test_png_holds_the_disparity_within_a_256th_below_saturation(tmp_path, expected):
    result = infer(LEFT, RIGHT, "-o", tmp_path / "d.png")
    assert result.exit_code == 0, result.output
    assert "model driving (SceneFlow Driving), max disparity 355 px, provider cpu" in result.stderr
    decoded, valid = read_disparity(tmp_path / "d.png")
    below = expected < 255.99
    np.testing.assert_array_equal(valid, expected > 0)  # KITTI: 0 means no disparity
    # round(d * 256), and at least 1 for a valid pixel: within 1/256 px
    assert np.abs(decoded - expected)[below & valid].max() <= 1 / 256
    np.testing.assert_array_equal(decoded[~below], 65535 / 256)
    assert ("saturated in the 16-bit PNG" in result.stderr) == bool((~below).any())


@pytest.mark.skipif("cuda" in available_providers(), reason="this onnxruntime has CUDA")
@pytest.mark.parametrize("provider", ["auto", "cpu"])
def test_the_provider_that_runs_is_reported_without_a_note_on_a_cpu_build(tmp_path, provider):
    result = infer(LEFT, RIGHT, "-o", tmp_path / "d.pfm", "--provider", provider, "--model", "sintel")
    assert result.exit_code == 0, result.output
    assert result.stderr.splitlines()[:2] == [
        "model sintel (MPI Sintel), max disparity 255 px, provider cpu",
        "note: the stored max disparity is uncertain (assumed: the paper does not state it; the training "
        "disparities were stored as 8-bit grayscale, so 255 is the largest value the normalisation can have "
        "used); --max-disparity overrides it"]


def test_pfm_is_exact_to_float32(tmp_path, expected):
    assert infer(LEFT, RIGHT, "-o", tmp_path / "d.pfm").exit_code == 0
    np.testing.assert_array_equal(read_pfm(tmp_path / "d.pfm"), expected)


def test_npy_vis_depth_and_ply_in_one_run(tmp_path, expected):
    result = infer(LEFT, RIGHT, "-o", tmp_path / "d.npy", "--vis", tmp_path / "v.png", "--vis-max", 64,
                   "--depth", tmp_path / "z.pfm", "--ply", tmp_path / "p.ply", "--focal", 500, "--baseline", 0.1)
    assert result.exit_code == 0, result.output
    np.testing.assert_array_equal(np.load(tmp_path / "d.npy"), expected)
    assert cv2.imread(str(tmp_path / "v.png")).shape == (360, 640, 3)
    np.testing.assert_allclose(read_pfm(tmp_path / "z.pfm"), 50 / expected, rtol=1e-6)
    assert b"element vertex %d\n" % (expected > 0).sum() in (tmp_path / "p.ply").read_bytes()[:200]


def test_a_middlebury_calibration_supplies_focal_baseline_and_doffs(tmp_path, expected):
    (tmp_path / "calib.txt").write_text("cam0=[400 0 320; 0 400 180; 0 0 1]\ncam1=[400 0 330; 0 400 180; 0 0 1]\n"
                                        "doffs=10\nbaseline=100\n")
    assert infer(LEFT, RIGHT, "--depth", tmp_path / "z.npy", "--calib", tmp_path / "calib.txt").exit_code == 0
    np.testing.assert_allclose(np.load(tmp_path / "z.npy"), 400 * 0.1 / (expected + 10), rtol=1e-6)


def write_copy(tmp_path, name, data):
    path = tmp_path / name
    path.write_bytes(data)
    return path


def model_with(tmp_path, change=None, drop=None):
    """The bundled kitti2015 model with its metadata changed: {key: value} set, ``drop`` removed."""
    proto = onnx.load(bundled_file("kitti2015"))
    properties = {p.key: p.value for p in proto.metadata_props if p.key != drop}
    del proto.metadata_props[:]
    onnx.helper.set_model_props(proto, {**properties, **(change or {})})
    onnx.save(proto, tmp_path / "changed.onnx")
    return tmp_path / "changed.onnx"


def nan_model(tmp_path):
    """A graph with the right names, shapes and metadata whose output is NaN: 0 / 0."""
    value = lambda name, shape: onnx.helper.make_tensor_value_info(name, onnx.TensorProto.FLOAT, shape)  # noqa: E731
    axes = onnx.helper.make_tensor("axes", onnx.TensorProto.INT64, [1], [1])
    nodes = [onnx.helper.make_node("Sub", ["left", "right"], ["zero"]),
             onnx.helper.make_node("ReduceSum", ["zero", "axes"], ["sum"], keepdims=1),
             onnx.helper.make_node("Div", ["sum", "sum"], ["disparity"])]
    graph = onnx.helper.make_graph(nodes, "nan", [value("left", ["n", 3, "h", "w"]), value("right", ["n", 3, "h", "w"])],
                                   [value("disparity", ["n", 1, "h", "w"])], [axes])
    proto = onnx.helper.make_model(graph, opset_imports=[onnx.helper.make_opsetid("", 13)])
    proto.ir_version = 8
    onnx.helper.set_model_props(proto, {p.key: p.value for p in onnx.load(bundled_file("driving")).metadata_props})
    onnx.save(proto, tmp_path / "nan.onnx")
    return tmp_path / "nan.onnx"


def calib_file(tmp_path, focal, baseline):
    (tmp_path / "calib.txt").write_text(f"cam0=[{focal} 0 320; 0 {focal} 180; 0 0 1]\n"
                                        f"cam1=[{focal} 0 320; 0 {focal} 180; 0 0 1]\nbaseline={baseline}\n")
    return tmp_path / "calib.txt"


def bad_case(case, tmp_path, model_without_metadata):
    """-> (left, right, extra arguments, the error line that must be printed)."""
    out = tmp_path / "d.png"
    png = (SAMPLES / "left.png").read_bytes()
    if case == "missing":
        return tmp_path / "nope.png", RIGHT, ["-o", out], f"{tmp_path / 'nope.png'}: no such file"
    if case == "missing_right":
        return LEFT, tmp_path / "nope.png", ["-o", out], f"{LEFT}: {tmp_path / 'nope.png'}: no such file"
    if case == "not_image":
        left = write_copy(tmp_path, "text.png", b"hello")
        return left, RIGHT, ["-o", out], f"{left}: not a readable image (unknown format or truncated)"
    if case == "truncated":
        left = write_copy(tmp_path, "cut.png", png[: len(png) // 3])
        return left, RIGHT, ["-o", out], f"{left}: not a readable image (unknown format or truncated)"
    if case == "empty_file":
        left = write_copy(tmp_path, "empty.png", b"")
        return left, RIGHT, ["-o", out], f"{left}: not a readable image (unknown format or truncated)"
    if case == "size_mismatch":
        cv2.imwrite(str(tmp_path / "small.png"), np.zeros((100, 200, 3), np.uint8))
        return LEFT, tmp_path / "small.png", ["-o", out], f"{LEFT}: left is 640x360 but right is 200x100"
    if case == "too_small":
        for name in ("a.png", "b.png"):
            cv2.imwrite(str(tmp_path / name), np.zeros((6, 50, 3), np.uint8))
        return (tmp_path / "a.png", tmp_path / "b.png", ["-o", out],
                f"{tmp_path / 'a.png'}: 50x6 is below the model's minimum of 8x8")
    if case == "scaled_too_small":
        return LEFT, RIGHT, ["-o", out, "--scale", "0.01"], (
            f"{LEFT}: 640x360 at scale 0.01 is 6x4, below the model's minimum of 8x8")
    if case == "corrupt_model":
        model = write_copy(tmp_path, "m.onnx", b"\x08\x07garbage")
        return LEFT, RIGHT, ["-o", out, "--model", model], f"{model}: cannot be loaded by ONNX Runtime"
    if case == "wrong_model":
        return LEFT, RIGHT, ["-o", out, "--model", model_without_metadata], (
            f"{model_without_metadata}: not a DenseMapNet model: metadata lacks format_version")
    if case == "model_max_disparity_inf":
        model = model_with(tmp_path, {"max_disparity": "inf"})
        return LEFT, RIGHT, ["-o", out, "--model", model], (
            f"{model}: metadata: max_disparity must be a finite number > 0, got inf")
    if case == "model_without_certainty":
        model = model_with(tmp_path, drop="max_disparity_certain")
        return LEFT, RIGHT, ["-o", out, "--model", model], (
            f"{model}: not a DenseMapNet model: metadata lacks max_disparity_certain")
    if case == "model_output_nan":
        model = nan_model(tmp_path)
        return LEFT, RIGHT, ["-o", out, "--model", model], (
            f"{model}: the network's output holds NaN or inf (broken weights?)")
    if case == "unwritable":
        out = tmp_path / "no" / "such" / "d.png"
        return LEFT, RIGHT, ["-o", out], f"{out}: cannot write (No such file or directory)"
    if case == "output_is_a_folder":
        (tmp_path / "d.png").mkdir()
        return LEFT, RIGHT, ["-o", tmp_path / "d.png"], f"{tmp_path / 'd.png'}: is a folder, expected a file name"
    if case == "bad_suffix":
        return LEFT, RIGHT, ["-o", tmp_path / "d.jpg"], (
            f"{tmp_path / 'd.jpg'}: -o output must end in .png, .pfm, .npy")
    if case == "bad_vis_suffix":
        return LEFT, RIGHT, ["-o", out, "--vis", tmp_path / "v.xyz"], (
            f"{tmp_path / 'v.xyz'}: --vis output must end in .png, .jpg, .jpeg, .bmp, .ppm, .tif, .tiff, .webp")
    if case == "bad_depth_suffix":
        return LEFT, RIGHT, ["-o", out, "--depth", tmp_path / "z.jpg", "--focal", 500, "--baseline", 0.1], (
            f"{tmp_path / 'z.jpg'}: --depth output must end in .png, .pfm, .npy")
    if case == "bad_ply_suffix":
        return LEFT, RIGHT, ["-o", out, "--ply", tmp_path / "p.txt", "--focal", 500, "--baseline", 0.1], (
            f"{tmp_path / 'p.txt'}: --ply output must end in .ply")
    if case == "unwritable_ply":
        return LEFT, RIGHT, ["-o", out, "--ply", "/proc/p.ply", "--focal", 500, "--baseline", 0.1], (
            "/proc/p.ply: cannot write (")
    if case == "same_path_twice":
        return LEFT, RIGHT, ["-o", out, "--vis", out], f"{out}: given to both -o and --vis"
    if case in ("calib_zero_focal", "calib_negative_baseline", "calib_nan_focal"):
        focal, baseline = {"calib_zero_focal": (0, 100), "calib_negative_baseline": (400, -100),
                           "calib_nan_focal": ("nan", 100)}[case]
        calib = calib_file(tmp_path, focal, baseline)
        what, shown = ("baseline", "-0.1") if case == "calib_negative_baseline" else ("focal length", {
            "calib_zero_focal": "0", "calib_nan_focal": "nan"}[case])
        return LEFT, RIGHT, ["--depth", tmp_path / "z.pfm", "--calib", calib], (
            f"{calib}: {what} must be a finite number > 0, got {shown}")
    if case == "calib_binary":
        calib = write_copy(tmp_path, "calib.txt", b"\xff\xfe\x00binary")
        return LEFT, RIGHT, ["--depth", tmp_path / "z.pfm", "--calib", calib], f"{calib}: not a text calibration file"
    if case == "sbs_on_an_image":
        return LEFT, None, ["--sbs", "-o", out], f"{LEFT}: --sbs needs a side-by-side video"
    if case == "video_and_image":
        video = write_copy(tmp_path, "l.avi", b"")
        return video, RIGHT, ["-o", tmp_path / "out"], (
            f"{video}, {RIGHT}: give two videos or two images (or folders), not one of each")
    raise AssertionError(case)


BAD_CASES = ["missing", "missing_right", "not_image", "truncated", "empty_file", "size_mismatch", "too_small",
             "scaled_too_small", "corrupt_model", "wrong_model", "model_max_disparity_inf", "model_without_certainty",
             "model_output_nan", "unwritable", "output_is_a_folder", "bad_suffix", "bad_vis_suffix",
             "bad_depth_suffix", "bad_ply_suffix", "unwritable_ply", "same_path_twice", "calib_zero_focal",
             "calib_negative_baseline", "calib_nan_focal", "calib_binary", "sbs_on_an_image", "video_and_image"]


@pytest.mark.parametrize("case", marked(BAD_CASES, "onnx", "model_max_disparity_inf", "model_without_certainty",
                                          "model_output_nan"))
def test_bad_input_is_one_line_a_nonzero_exit_and_no_output(tmp_path, case, model_without_metadata):
    left, right, extra, message = bad_case(case, tmp_path, model_without_metadata)
    before = sorted(tmp_path.rglob("*"))
    result = infer(left, *([] if right is None else [right]), *extra)
    assert result.exit_code == 1, result.output
    errors = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and errors[0].startswith(f"error: {message}"), result.stderr
    assert "Traceback" not in result.output
    assert sorted(tmp_path.rglob("*")) == before


@pytest.mark.parametrize("option, value, message", [
    ("--scale", "inf", "inf is not a finite number"),
    ("--scale", "nan", "nan is not a finite number"),
    ("--scale", "1e6", "1e6 must be <= 8"),
    ("--scale", "0", "0 must be > 0"),
    ("--max-disparity", "inf", "inf is not a finite number"),
    ("--max-disparity", "nan", "nan is not a finite number"),
    ("--vis-max", "nan", "nan is not a finite number"),
    ("--vis-max", "-1", "-1 must be > 0"),
    ("--threads", "5000", "5000 is not in the range 1<=x<=256"),
    ("--threads", "0", "0 is not in the range 1<=x<=256"),
    ("--provider", "rocm", "'rocm' is not one of 'auto', 'cpu', 'cuda', 'tensorrt'"),
])
def test_a_bad_number_or_choice_is_a_usage_error_before_any_work(tmp_path, option, value, message):
    result = infer(LEFT, RIGHT, "-o", tmp_path / "d.png", option, value)
    assert result.exit_code == 2
    assert result.stderr.splitlines()[-1] == f"Error: Invalid value for '{option}': {message}."
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("option", ["--focal", "--baseline"])
@pytest.mark.parametrize("value", ["nan", "inf", "0", "-2"])
def test_focal_and_baseline_must_be_finite_and_positive(tmp_path, option, value):
    other = {"--focal": ["--baseline", "0.1"], "--baseline": ["--focal", "500"]}[option]
    result = infer(LEFT, RIGHT, "--depth", tmp_path / "z.pfm", option, value, *other)
    assert result.exit_code == 2 and f"Error: Invalid value for '{option}': " in result.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_size_that_does_not_fit_in_memory_is_refused_with_a_scale_to_try(tmp_path, monkeypatch):
    from dmn_runtime import model

    monkeypatch.setattr(model, "available_memory", lambda: model.CPU_BYTES_PER_PIXEL * 640 * 360 // 4)
    result = infer(LEFT, RIGHT, "-o", tmp_path / "d.png")
    assert result.exit_code == 1
    assert result.stderr.splitlines()[-1] == (f"error: {LEFT}: 640x360 needs about 88 MiB to run, more than the "
                                              "22 MiB available; try --scale 0.5")
    assert list(tmp_path.iterdir()) == []


def test_a_truncated_png_gives_no_libpng_line_on_the_terminal(tmp_path):
    """libpng prints on file descriptor 2 itself, which CliRunner does not see: a real process."""
    import subprocess
    import sys

    left = write_copy(tmp_path, "cut.png", (SAMPLES / "left.png").read_bytes()[:5000])
    result = subprocess.run([sys.executable, "-c", "from dmn_runtime.cli.infer import main; main()", str(left), RIGHT,
                             "-o", str(tmp_path / "d.png")], capture_output=True, text=True)
    assert result.returncode == 1
    assert result.stderr.splitlines() == ["model driving (SceneFlow Driving), max disparity 355 px, provider cpu",
                                          f"error: {left}: not a readable image (unknown format or truncated)"]


@pytest.mark.parametrize("args, message", [
    ([LEFT], "give LEFT and RIGHT, or one side-by-side video with --sbs (see --help)"),
    ([LEFT, RIGHT], "nothing to write: give -o, --vis, --depth or --ply"),
    ([LEFT, RIGHT, "--depth", "z.pfm"], "--depth and --ply need --focal and --baseline, or --calib"),
    ([LEFT, RIGHT, "-o", "d.png", "--focal", "3"], "--focal and --baseline go together"),
    ([LEFT, RIGHT, "-o", "d.png", "--focal", "3", "--baseline", "1", "--calib", "c.txt"],
     "give --calib or --focal/--baseline, not both"),
])
def test_usage_mistakes_are_one_line(tmp_path, args, message):
    result = infer(*args)
    assert (result.exit_code, result.stderr) == (1, f"error: {message}\n")


def test_folders_are_paired_by_name_and_a_bad_pair_is_reported_and_skipped(tmp_path, expected):
    for side, source in (("left", LEFT), ("right", RIGHT)):
        (tmp_path / side).mkdir()
        for name in ("a.png", "b.png"):
            shutil.copy(source, tmp_path / side / name)
    (tmp_path / "left" / "c.png").write_bytes(b"broken")
    shutil.copy(RIGHT, tmp_path / "right" / "c.png")
    shutil.copy(LEFT, tmp_path / "left" / "only_left.png")
    result = infer(tmp_path / "left", tmp_path / "right", "-o", tmp_path / "out", "--format", "pfm",
                   "--vis", tmp_path / "vis")
    assert result.exit_code == 1
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["a.pfm", "b.pfm"]
    assert sorted(p.name for p in (tmp_path / "vis").iterdir()) == ["a.png", "b.png"]
    np.testing.assert_array_equal(read_pfm(tmp_path / "out" / "b.pfm"), expected)
    assert f"failed: {tmp_path / 'left' / 'c.png'}: not a readable image" in result.stderr
    assert "failed: only_left.png: no partner on the other side" in result.stderr
    assert "2 pairs done, 2 failed, " in result.stderr and result.stderr.rstrip().endswith(" pairs/s on cpu")
    assert not [line for line in result.stderr.splitlines() if line.strip() == "pairs"]  # no bar off a terminal


@pytest.mark.parametrize("many, busy_wait", [(False, True), (True, False)])
def test_many_pairs_load_the_model_with_sleeping_idle_threads(tmp_path, monkeypatch, many, busy_wait):
    import dmn_runtime.model

    asked = []
    load = dmn_runtime.model.load_model

    def recording_load(*args, **kwargs):
        asked.append(kwargs["busy_wait"])
        return load(*args, **kwargs)

    monkeypatch.setattr(dmn_runtime.model, "load_model", recording_load)
    if many:
        for side, source in (("left", LEFT), ("right", RIGHT)):
            (tmp_path / side).mkdir()
            shutil.copy(source, tmp_path / side / "a.png")
        result = infer(tmp_path / "left", tmp_path / "right", "-o", tmp_path / "out")
    else:
        result = infer(LEFT, RIGHT, "-o", tmp_path / "d.png")
    assert (result.exit_code, asked) == (0, [busy_wait])


def test_a_folder_paired_with_a_missing_folder_is_one_line(tmp_path):
    (tmp_path / "left").mkdir()
    result = infer(tmp_path / "left", tmp_path / "nope", "-o", tmp_path / "out")
    assert result.exit_code == 1
    assert result.stderr.splitlines()[-1] == (f"error: {tmp_path / 'nope'}: no such folder (the other side is a "
                                              "folder or a pattern)")
    assert not (tmp_path / "out").exists()


def test_glob_patterns_select_pairs(tmp_path):
    for side, source in (("l", LEFT), ("r", RIGHT)):
        shutil.copy(source, tmp_path / f"x_{side}_0.png")
    (tmp_path / "left").mkdir(), (tmp_path / "right").mkdir()
    shutil.copy(LEFT, tmp_path / "left" / "0.png"), shutil.copy(RIGHT, tmp_path / "right" / "0.png")
    shutil.copy(LEFT, tmp_path / "left" / "0.jpg")
    result = infer(f"{tmp_path}/left/*.png", f"{tmp_path}/right/*.png", "-o", tmp_path / "out")
    assert result.exit_code == 0, result.output
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["0.png"]


def write_video(path, frames):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 5, frames[0].shape[1::-1])
    for frame in frames:
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    writer.release()


@pytest.fixture(scope="module")
def small_pair(sample_pair):
    """A 160x96 crop of the sample, so that videos stay quick."""
    return tuple(np.ascontiguousarray(image[100:196, 200:360]) for image in sample_pair)


def test_two_videos_give_each_frames_disparity_and_a_visualisation_video(tmp_path, small_pair):
    left, right = small_pair
    write_video(tmp_path / "l.avi", [left, left[::-1].copy()])
    write_video(tmp_path / "r.avi", [right, right[::-1].copy()])
    result = infer(tmp_path / "l.avi", tmp_path / "r.avi", "-o", tmp_path / "out", "--format", "pfm",
                   "--vis", tmp_path / "vis.avi", "--vis-max", 300)
    assert result.exit_code == 0, result.output
    assert "2 pairs done, 0 failed" in result.stderr
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["frame_000000.pfm", "frame_000001.pfm"]
    model = load_model("driving")
    frames = zip(video_frames(tmp_path / "l.avi"), video_frames(tmp_path / "r.avi"))
    expected = [model.predict(l_frame, r_frame) for l_frame, r_frame in frames]
    for index, disparity in enumerate(expected):
        np.testing.assert_array_equal(read_pfm(tmp_path / "out" / f"frame_{index:06d}.pfm"), disparity)
    vis = list(video_frames(tmp_path / "vis.avi"))
    assert len(vis) == 2
    # MJPG is lossy: each frame is close to its own colour map, much further from the other frame's.
    distance = [[np.abs(frame.astype(int) - colorize(disparity, 300)).mean() for disparity in expected]
                for frame in vis]
    assert max(distance[0][0], distance[1][1]) < 12, distance
    assert min(distance[0][1], distance[1][0]) > 2 * max(distance[0][0], distance[1][1]), distance
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_side_by_side_video_is_split_in_halves_left_first(tmp_path, small_pair):
    write_video(tmp_path / "sbs.avi", [np.concatenate(small_pair, axis=1)])
    result = infer(tmp_path / "sbs.avi", "--sbs", "-o", tmp_path / "out", "--format", "npy")
    assert result.exit_code == 0, result.output
    frame = next(video_frames(tmp_path / "sbs.avi"))
    model = load_model("driving")
    got = np.load(tmp_path / "out" / "frame_000000.npy")
    np.testing.assert_array_equal(got, model.predict(frame[:, :160], frame[:, 160:]))
    assert np.abs(got - model.predict(frame[:, 160:], frame[:, :160])).mean() > 1  # swapped halves differ


def test_vis_max_sets_the_top_of_the_colour_range(tmp_path, expected):
    assert infer(LEFT, RIGHT, "--vis", tmp_path / "v.png", "--vis-max", 40).exit_code == 0
    np.testing.assert_array_equal(read_image(tmp_path / "v.png"), colorize(expected, 40))
    assert infer(LEFT, RIGHT, "--vis", tmp_path / "w.png").exit_code == 0
    np.testing.assert_array_equal(read_image(tmp_path / "w.png"), colorize(expected, 355))


def folders(tmp_path, names, broken=()):
    for side, source in (("left", LEFT), ("right", RIGHT)):
        (tmp_path / side).mkdir()
        for name in names:
            if side == "left" and name in broken:
                (tmp_path / side / name).write_bytes(b"broken")
            else:
                shutil.copy(source, tmp_path / side / name)
    return tmp_path / "left", tmp_path / "right"


@pytest.mark.parametrize("case", ["file_name_for_folder", "name_collision", "vis_video_for_images",
                                  "output_is_a_file", "unequal_videos", "vis_image_for_video", "bad_vis_video_suffix",
                                  "missing_video"])
def test_bad_many_pair_runs_are_one_line_before_any_work(tmp_path, case, small_pair):
    left, right = folders(tmp_path, ["a.png"])
    extra = ["-o", tmp_path / "out"]
    if case == "file_name_for_folder":
        extra, message = ["-o", tmp_path / "d.png"], f"{tmp_path / 'd.png'}: with many pairs, -o names a folder, not a file"
    elif case == "name_collision":
        shutil.copy(LEFT, left / "a.jpg"), shutil.copy(RIGHT, right / "a.jpg")
        message = f"a.jpg, a.png in {left}: both would be written as a.* (outputs are named by file stem; rename one)"
    elif case == "vis_video_for_images":
        extra, message = ["--vis", tmp_path / "v.mp4"], f"{tmp_path / 'v.mp4'}: with many pairs, --vis names a folder, not a file"
    elif case == "output_is_a_file":
        (tmp_path / "out").write_text("x")
        message = f"{tmp_path / 'out'}: exists and is not a folder"
    else:
        write_video(tmp_path / "l.avi", [small_pair[0]] * 3)
        write_video(tmp_path / "r.avi", [small_pair[1]] * (2 if case == "unequal_videos" else 3))
        left, right = tmp_path / "l.avi", tmp_path / "r.avi"
        if case == "unequal_videos":
            message = f"{left} has 3 frames but {right} has 2"
        elif case == "vis_image_for_video":
            extra, message = ["--vis", tmp_path / "v.png"], (
                f"{tmp_path / 'v.png'}: with videos, --vis is a folder or a video file (.mp4, .avi, .mkv, .mov, .m4v)")
        elif case == "bad_vis_video_suffix":
            extra, message = ["--vis", tmp_path / "v.webm"], (
                f"{tmp_path / 'v.webm'}: with videos, --vis is a folder or a video file (.mp4, .avi, .mkv, .mov, .m4v)")
        else:
            left, message = tmp_path / "nope.avi", f"{tmp_path / 'nope.avi'}: no such file"
    before = sorted(tmp_path.rglob("*"))
    result = infer(left, right, *extra)
    assert result.exit_code == 1
    assert result.stderr.splitlines()[-1] == f"error: {message}", result.stderr
    assert sorted(tmp_path.rglob("*")) == before


def test_a_run_where_every_pair_fails_leaves_no_folders_and_no_video(tmp_path, small_pair):
    left, right = folders(tmp_path, ["a.png", "b.png"], broken=("a.png", "b.png"))
    result = infer(left, right, "-o", tmp_path / "out" / "disparity", "--vis", tmp_path / "vis")
    assert result.exit_code == 1
    assert "0 pairs done, 2 failed, " in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["left", "right"]
    write_video(tmp_path / "l.avi", [np.zeros((6, 64, 3), np.uint8)])  # below the minimum: the frame fails
    write_video(tmp_path / "r.avi", [np.zeros((6, 64, 3), np.uint8)])
    result = infer(tmp_path / "l.avi", tmp_path / "r.avi", "--vis", tmp_path / "vis.mp4")
    assert result.exit_code == 1
    assert f"failed: {tmp_path / 'l.avi'} frame 0: 64x6 is below the model's minimum of 8x8" in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l.avi", "left", "r.avi", "right"]


def test_a_video_writer_that_does_not_open_is_an_error_and_leaves_nothing(tmp_path, small_pair, monkeypatch):
    from dmn_runtime.io import images as imageio

    write_video(tmp_path / "l.avi", [small_pair[0]])
    write_video(tmp_path / "r.avi", [small_pair[1]])

    class ClosedWriter:
        def __init__(self, *args):
            pass

        def isOpened(self):
            return False

        def release(self):
            pass

    monkeypatch.setattr(imageio.cv2, "VideoWriter", ClosedWriter)
    result = infer(tmp_path / "l.avi", tmp_path / "r.avi", "--vis", tmp_path / "vis.mp4", "-o", tmp_path / "out")
    assert result.exit_code == 1
    assert result.stderr.splitlines()[-1] == f"error: {tmp_path / 'vis.mp4'}: OpenCV cannot write .mp4 video (mp4v)"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l.avi", "r.avi"]


def test_a_video_that_does_not_read_back_is_an_error_and_leaves_nothing(tmp_path, small_pair, monkeypatch):
    """A full disk: VideoWriter opens and takes every frame without a word, and the file holds nothing."""
    from dmn_runtime.io import images as imageio

    write_video(tmp_path / "l.avi", [small_pair[0]] * 2)
    write_video(tmp_path / "r.avi", [small_pair[1]] * 2)

    class SilentWriter:
        def __init__(self, *args):
            pass

        def isOpened(self):
            return True

        def write(self, frame):
            pass

        def release(self):
            pass

    monkeypatch.setattr(imageio.cv2, "VideoWriter", SilentWriter)
    result = infer(tmp_path / "l.avi", tmp_path / "r.avi", "--vis", tmp_path / "vis.mp4")
    assert result.exit_code == 1
    assert result.stderr.splitlines()[-1] == (f"error: {tmp_path / 'vis.mp4'}: the video did not write (2 frames given, "
                                              "none readable; disk full?)")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l.avi", "r.avi"]


def test_sigterm_during_a_video_run_leaves_no_temporary_file(tmp_path, small_pair):
    import signal
    import subprocess
    import sys
    import time

    write_video(tmp_path / "l.avi", [small_pair[0]] * 400)
    write_video(tmp_path / "r.avi", [small_pair[1]] * 400)
    process = subprocess.Popen([sys.executable, "-c", "from dmn_runtime.cli.infer import main; main()", "l.avi", "r.avi",
                                "--vis", "vis.mp4"], cwd=tmp_path, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not any(p.name.startswith(".vis.") for p in tmp_path.iterdir()) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)  # some frames in
    process.send_signal(signal.SIGTERM)
    assert process.wait(timeout=60) == 128 + signal.SIGTERM
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l.avi", "r.avi"]


def test_a_real_pair_written_as_png_and_pfm_holds_the_networks_disparity(tmp_path, golden):
    """A Sintel pair from the reference set (real data the project never trained or tuned on)."""
    for side in ("left", "right"):
        cv2.imwrite(str(tmp_path / f"{side}.png"), cv2.cvtColor(golden[f"mpi_{side}"], cv2.COLOR_RGB2BGR))
    expected = load_model("sintel").predict(golden["mpi_left"], golden["mpi_right"])
    result = infer(tmp_path / "left.png", tmp_path / "right.png", "--model", "sintel",
                   "-o", tmp_path / "d.png", "--depth", tmp_path / "z.npy", "--focal", 100, "--baseline", 1)
    assert result.exit_code == 0, result.output
    assert infer(tmp_path / "left.png", tmp_path / "right.png", "--model", "sintel", "-o", tmp_path / "d.pfm").exit_code == 0
    decoded, valid = read_disparity(tmp_path / "d.png")
    assert valid.all() and np.abs(decoded - expected).max() <= 1 / 256
    np.testing.assert_array_equal(read_pfm(tmp_path / "d.pfm"), expected)
    np.testing.assert_allclose(golden["mpi_output"] * 255, expected, rtol=0, atol=255e-4)


@pytest.mark.parametrize("args, message", [
    ([LEFT, RIGHT, "-o", "out", "--actors", "2"], "--ray-address, --actors and --batch go with --engine ray"),
    ([LEFT, RIGHT, "-o", "out", "--ray-address", "auto"], "--ray-address, --actors and --batch go with --engine ray"),
    ([LEFT, RIGHT, "-o", "d.png", "--engine", "ray"],
     "--engine ray runs many image pairs (folders, patterns or --list), not videos or one pair"),
    ([LEFT, RIGHT, "-o", "d.png", "--skip-existing"], "--skip-existing goes with many pairs written into folders "
     "(not one pair, not a --vis video, which is written whole)"),
    ([LEFT, RIGHT, "--list", "pairs.txt", "-o", "out"], "give LEFT and RIGHT, or --list, not both"),
    (["--list", "nope.txt", "-o", "out"], "nope.txt: no such list file"),
])
def test_engine_list_and_skip_mistakes_are_one_line(tmp_path, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    result = infer(*args)
    assert (result.exit_code, result.stderr) == (1, f"error: {message}\n")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("option, value, message", [
    ("--actors", "0", "0 is not in the range 1<=x<=1000000"),
    ("--actors", "1.5", "'1.5' is not a valid integer range"),
    ("--batch", "0", "0 is not in the range 1<=x<=4096"),
    ("--batch", "nan", "'nan' is not a valid integer range"),
    ("--engine", "spark", "'spark' is not one of 'local', 'ray'"),
])
def test_a_bad_engine_option_is_a_usage_error(tmp_path, option, value, message):
    result = infer(tmp_path, tmp_path, "-o", tmp_path / "out", "--engine", "ray", option, value)
    assert result.exit_code == 2
    assert result.stderr.splitlines()[-1] == f"Error: Invalid value for '{option}': {message}."
    assert list(tmp_path.iterdir()) == []


def test_a_list_file_runs_its_pairs_and_reports_its_bad_lines(tmp_path, expected):
    for name in ("a", "b"):
        shutil.copy(LEFT, tmp_path / f"{name}_l.png"), shutil.copy(RIGHT, tmp_path / f"{name}_r.png")
    (tmp_path / "pairs.txt").write_text("# left right\na_l.png a_r.png\nb_l.png b_r.png truth.pfm\n"
                                        "c_l.png c_r.png\nonly_one.png\n")
    result = infer("--list", tmp_path / "pairs.txt", "-o", tmp_path / "out", "--format", "pfm")
    assert result.exit_code == 1
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["a_l.pfm", "b_l.pfm"]
    np.testing.assert_array_equal(read_pfm(tmp_path / "out" / "b_l.pfm"), expected)
    assert result.stderr.splitlines()[-3:-1] == [
        f"failed: {tmp_path / 'pairs.txt'}:4: missing {tmp_path / 'c_l.png'}, {tmp_path / 'c_r.png'}",
        f"failed: {tmp_path / 'pairs.txt'}:5: expected 'left right', got 'only_one.png'"]
    assert result.stderr.splitlines()[-1].startswith("2 pairs done, 2 failed, ")


def test_a_list_whose_pairs_would_write_the_same_files_is_refused(tmp_path):
    for folder in ("x", "y"):
        (tmp_path / folder).mkdir()
        shutil.copy(LEFT, tmp_path / folder / "0.png"), shutil.copy(RIGHT, tmp_path / folder / "r.png")
    (tmp_path / "pairs.txt").write_text("x/0.png x/r.png\ny/0.png y/r.png\n")
    result = infer("--list", tmp_path / "pairs.txt", "-o", tmp_path / "out")
    assert result.exit_code == 1
    assert result.stderr == (f"error: {tmp_path / 'pairs.txt'}:1, {tmp_path / 'pairs.txt'}:2: both would be written "
                             "as 0.* (outputs are named by the left file's stem; rename one)\n")
    assert not (tmp_path / "out").exists()


@pytest.fixture
def sbs_video(tmp_path, small_pair):
    """3 side-by-side frames (the small pair, then shifted copies) in tmp_path/sbs.avi."""
    frames = [np.roll(np.concatenate(small_pair, axis=1), shift, axis=0) for shift in (0, 4, 8)]
    write_video(tmp_path / "sbs.avi", frames)
    return tmp_path / "sbs.avi"


def test_live_capture_writes_each_frame_like_a_video_and_reports_latency(tmp_path, sbs_video):
    result = infer("--capture", sbs_video, "--sbs", "--frames", 2, "-o", tmp_path / "out", "--format", "npy",
                   "--vis", tmp_path / "vis.avi")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["frame_000000.npy", "frame_000001.npy"]
    model = load_model("driving")
    for index, frame in zip(range(2), video_frames(sbs_video)):
        np.testing.assert_array_equal(np.load(tmp_path / "out" / f"frame_{index:06d}.npy"),
                                      model.predict(frame[:, :160], frame[:, 160:]))
    assert len(list(video_frames(tmp_path / "vis.avi"))) == 2
    end, summary = result.stderr.splitlines()[-2:]
    captured, unread = re.fullmatch(rf"{re.escape(str(sbs_video))}: (\d+) frames captured(?:, (\d+) read ahead and "
                                    r"not run)?, stopped after 2 pairs", end).groups()
    assert int(captured) == 2 + int(unread or 0)
    assert summary.startswith("2 pairs done, 0 failed, ") and " on cpu; latency p50 " in summary
    assert summary.endswith(" ms (capture to output), 0 frames dropped")


def test_two_live_streams_that_end_apart_keep_the_pairs_before_and_fail(tmp_path, small_pair):
    write_video(tmp_path / "l.avi", [small_pair[0]] * 3)
    write_video(tmp_path / "r.avi", [small_pair[1]] * 2)
    result = infer("--capture", tmp_path / "l.avi", "--capture", tmp_path / "r.avi", "-o", tmp_path / "out")
    assert result.exit_code == 1
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["frame_000000.png", "frame_000001.png"]
    assert f"failed: {tmp_path / 'r.avi'} ended after 2 frames, {tmp_path / 'l.avi'} goes on" in result.stderr
    assert "2 pairs done, 1 failed" in result.stderr.splitlines()[-1]


@pytest.mark.parametrize("args, message", [
    ([LEFT, RIGHT, "--capture", "sbs.avi", "-o", "out"],
     "give LEFT and RIGHT, --list, or live input (--camera, --capture), not two of them"),
    (["--camera", "0", "--sbs", "-o", "out", "--engine", "ray"],
     "live input runs here, each frame once: no --engine ray, no --skip-existing"),
    (["--camera", "0", "--sbs", "-o", "out", "--skip-existing"],
     "live input runs here, each frame once: no --engine ray, no --skip-existing"),
    ([LEFT, RIGHT, "-o", "d.png", "--realtime"],
     "--realtime, --timeout, --frames and --seconds go with live input (--camera, --capture)"),
    ([LEFT, RIGHT, "-o", "d.png", "--frames", "3"],
     "--realtime, --timeout, --frames and --seconds go with live input (--camera, --capture)"),
    (["--camera", "0", "--sbs"], "nothing to write: give -o, --vis, --depth or --ply"),
    (["--camera", "99", "--sbs", "-o", "out"], "camera 99: does not open (no such camera, or it is busy)"),
    (["--camera", "0", "-o", "out"],
     "one live stream is side-by-side: give it with --sbs; two streams are left and right, without --sbs"),
    (["--camera", "0", "--capture", "x.avi", "-o", "out"],
     "give --camera twice or --capture twice (left, right), not one of each"),
    (["--capture", "nothing.avi", "--sbs", "-o", "out"],
     "nothing.avi: no such file (a --capture that is no URL, pipeline or pattern is a path)"),
    (["--camera", "0", "--sbs", "--vis", "v.png"],
     "v.png: with videos, --vis is a folder or a video file (.mp4, .avi, .mkv, .mov, .m4v)"),
])
def test_live_input_mistakes_are_one_line_before_any_work(tmp_path, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    result = infer(*args)
    assert (result.exit_code, result.stderr) == (1, f"error: {message}\n")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("option, value, message", [
    ("--camera", "-1", "-1 is not in the range 0<=x<=9999"),
    ("--frames", "0", "0 is not in the range 1<=x<=1000000000"),
    ("--seconds", "nan", "nan is not a finite number"),
    ("--timeout", "0", "0 must be > 0"),
])
def test_a_bad_live_number_is_a_usage_error(tmp_path, option, value, message):
    result = infer("--camera", "0", "--sbs", "-o", tmp_path / "out", option, value)
    assert result.exit_code == 2
    assert result.stderr.splitlines()[-1] == f"Error: Invalid value for '{option}': {message}."


def test_ctrl_c_ends_a_live_run_after_the_pair_in_flight_and_still_reports(tmp_path, small_pair):
    import signal
    import subprocess
    import sys
    import time

    write_video(tmp_path / "sbs.avi", [np.concatenate(small_pair, axis=1)] * 400)  # 80 s at 5 fps in realtime
    process = subprocess.Popen([sys.executable, "-c", "from dmn_runtime.cli.infer import main; main()", "--capture",
                                "sbs.avi", "--sbs", "--realtime", "-o", "out"], cwd=tmp_path, stderr=subprocess.PIPE,
                               text=True)
    deadline = time.monotonic() + 60
    while not (tmp_path / "out" / "frame_000000.png").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    assert process.wait(timeout=60) == 0
    lines = process.stderr.read().splitlines()
    assert lines[-2].endswith(" frames captured, stopped by SIGINT")
    done = int(lines[-1].split()[0])
    assert lines[-1].startswith(f"{done} pairs done, 0 failed") and done >= 1
    assert len(list((tmp_path / "out").iterdir())) == done
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]
