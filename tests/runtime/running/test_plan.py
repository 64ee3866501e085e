"""plan_infer: every rule between dmn-infer's options, and every output against every input, before any work."""
import shutil
import sys
from pathlib import Path

import pytest

from dmn_runtime.errors import DmnError, InputError
from dmn_runtime.registry import DEFAULT_MODEL, bundled_file
from dmn_runtime.running.plan import InferOptions, plan_infer

from ...helpers import SAMPLES

VIS_VIDEO = "--vis output must end in .mp4, .avi, .mkv, .mov, .m4v"


@pytest.fixture(autouse=True)
def scene(tmp_path, monkeypatch):
    """The working folder: a.png, b.png pairs in left/ and right/, x/a_l.png + x/a_r.png (and x/frame_000000.png), a pair file
    (l.png, r.png), two (empty) videos, a list of the folders' pairs, a calibration and a model file."""
    monkeypatch.chdir(tmp_path)
    for folder, source in (("left", "left.png"), ("right", "right.png")):
        Path(folder).mkdir()
        for name in ("a.png", "b.png"):
            shutil.copy(SAMPLES / source, Path(folder) / name)
    Path("x").mkdir()
    shutil.copy(SAMPLES / "left.png", "x/a_l.png"), shutil.copy(SAMPLES / "right.png", "x/a_r.png")
    shutil.copy(SAMPLES / "left.png", "x/frame_000000.png")  # what x/frame_%06d.png, a numbered pattern, reads
    shutil.copy(SAMPLES / "left.png", "l.png"), shutil.copy(SAMPLES / "right.png", "r.png")
    for name in ("l.avi", "r.avi", "sbs.avi", "calib.txt", "m.onnx"):
        Path(name).write_bytes(b"")
    Path("pairs.txt").write_text("left/a.png right/a.png\nleft/b.png right/b.png\n")
    Path("twice.txt").write_text("left/a.png right/a.png\nx/../left/a.png right/b.png\n")
    Path("stems.txt").write_text("left/a.png right/a.png\nclash_l/a.png right/b.png\n")
    Path("file").write_text("x")
    Path("gt").mkdir()
    shutil.copy(SAMPLES / "disparity.pfm", "gt/a.pfm")
    Path("truth.txt").write_text("left/a.png right/a.png gt/a.pfm\n")  # a dmn-eval list: its truth third
    for folder in ("clash_l", "clash_r"):
        Path(folder).mkdir()
        for name in ("a.png", "a.jpg"):
            shutil.copy(SAMPLES / "left.png", Path(folder) / name)
    return tmp_path


PAIR = dict(left="l.png", right="r.png")
FOLDERS = dict(left="left", right="right")
VIDEOS = dict(left="l.avi", right="r.avi")
LIVE = dict(captures=("sbs.avi",), sbs=True)
RAY_OPTIONS = "--ray-address, --actors and --batch go with --engine ray"
TWO_SOURCES = "give LEFT and RIGHT, --list, or live input (--camera, --capture), not two of them"
LIVE_HERE = "live input runs here, each frame once: no --engine ray, no --skip-existing"
LIVE_ONLY = "--realtime, --timeout, --frames and --seconds go with live input (--camera, --capture)"
RAY_MANY = "--engine ray runs many image pairs (folders, patterns or --list), not videos or one pair"
NOTHING = "nothing to write: give -o, --vis, --depth, --ply or --confidence"
MASKS = "--min-confidence marks pixels invalid in -o, --depth and --ply: give one of them"
SKIP = ("--skip-existing goes with many pairs written into folders (not one pair, not a --vis video, which is "
        "written whole)")


def options(source=PAIR, **given):
    return InferOptions(**{**source, **given})


CONFLICTS = [
    # options that go with other options
    pytest.param(options(output="d.png", actors=2), RAY_OPTIONS, id="actors_without_ray"),
    pytest.param(options(output="d.png", ray_address="auto"), RAY_OPTIONS, id="address_without_ray"),
    # the variant and its streams
    pytest.param(options(output="d.png", backend="tensorflow"),
                 "--backend tensorflow: one of auto, onnxruntime, openvino", id="unknown_backend"),
    pytest.param(options(output="d.png", precision="fp16"), "--precision fp16: one of auto, fp32, bf16, int8",
                 id="unknown_precision"),
    pytest.param(options(output="d.png", backend="openvino", provider="cuda"),
                 "--backend openvino runs on the CPU, not on provider cuda", id="openvino_on_cuda"),
    pytest.param(options(output="d.png", precision="bf16", backend="onnxruntime"),
                 "--precision bf16 runs on OpenVINO, not on --backend onnxruntime", id="bf16_on_onnxruntime"),
    pytest.param(options(output="d.png", precision="int8", provider="tensorrt"),
                 "--precision int8 runs on the CPU (OpenVINO), not on provider tensorrt", id="int8_on_tensorrt"),
    pytest.param(options(output="d.png", precision="int8"), "kitti2015: no bundled int8 model (bundled int8: sintel; "
                 "the others leave the accuracy budget); quantize one with dmn-quantize and pass its path",
                 id="int8_of_a_model_without_an_int8_artifact"),
    pytest.param(options(FOLDERS, output="out", streams=0), "--streams must be >= 1 and <= 64, got 0",
                 id="no_streams"),
    pytest.param(options(FOLDERS, output="out", streams=1.5), "--streams must be a whole number, got 1.5",
                 id="half_a_stream"),
    pytest.param(options(FOLDERS, output="out", streams=4, threads=2),
                 "--streams 4 with --threads 2: each stream needs a thread of its own", id="streams_above_threads"),
    pytest.param(options(output="d.png", streams=2),
                 "--streams 2 goes with many pairs (folders, patterns, --list, videos, live input): one pair runs on "
                 "one stream", id="streams_for_one_pair"),
    pytest.param(options(FOLDERS, output="out", engine="ray", streams=2),
                 "--streams 2 goes with --engine local, read ahead: --engine ray runs --actors", id="ray_streams"),
    pytest.param(options(LIVE, output="out", realtime=True, streams=2),
                 "--streams 2 goes with --engine local, read ahead: --realtime runs the newest frame, one at a time",
                 id="realtime_streams"),
    pytest.param(options(LIVE, left="l.png", output="out"), TWO_SOURCES, id="live_and_left"),
    pytest.param(options(LIVE, list_file="pairs.txt", output="out"), TWO_SOURCES, id="live_and_list"),
    pytest.param(options(LIVE, output="out", engine="ray"), LIVE_HERE, id="live_on_ray"),
    pytest.param(options(LIVE, output="out", skip_existing=True), LIVE_HERE, id="live_skip_existing"),
    pytest.param(options(output="d.png", realtime=True), LIVE_ONLY, id="realtime_without_live"),
    pytest.param(options(output="d.png", frames=3), LIVE_ONLY, id="frames_without_live"),
    pytest.param(options(output="d.png", timeout=1.0), LIVE_ONLY, id="timeout_without_live"),
    pytest.param(options(list_file="pairs.txt", output="out"), "give LEFT and RIGHT, or --list, not both",
                 id="list_and_left"),
    pytest.param(options({}, list_file="pairs.txt", sbs=True, output="out"), "give LEFT and RIGHT, or --list, not both",
                 id="list_and_sbs"),
    pytest.param(options({}, left="l.png", output="d.png"),
                 "give LEFT and RIGHT, or one side-by-side video with --sbs (see --help)", id="left_only"),
    pytest.param(options({}, output="d.png"),
                 "give LEFT and RIGHT, or one side-by-side video with --sbs (see --help)", id="no_input"),
    pytest.param(options({}, left="l.png", sbs=True, output="d.png"), "l.png: --sbs needs a side-by-side video",
                 id="sbs_on_an_image"),
    pytest.param(options(left="l.avi", right="r.png", output="out"),
                 "l.avi, r.png: give two videos or two images (or folders), not one of each", id="video_and_image"),
    pytest.param(options(), NOTHING, id="nothing_to_write"),
    pytest.param(options(LIVE), NOTHING, id="live_nothing_to_write"),
    pytest.param(options(output="d.png", focal=3.0), "--focal and --baseline go together", id="focal_alone"),
    pytest.param(options(output="d.png", focal=3.0, baseline=1.0, calib="calib.txt"),
                 "give --calib or --focal/--baseline, not both", id="calib_and_focal"),
    pytest.param(options(depth="z.pfm"), "--depth and --ply need --focal and --baseline, or --calib",
                 id="depth_without_calibration"),
    pytest.param(options(ply="p.ply"), "--depth and --ply need --focal and --baseline, or --calib",
                 id="ply_without_calibration"),
    pytest.param(options(output="d.png", engine="ray"), RAY_MANY, id="ray_one_pair"),
    pytest.param(options(VIDEOS, output="out", engine="ray"), RAY_MANY, id="ray_videos"),
    pytest.param(options(output="d.png", skip_existing=True), SKIP, id="skip_one_pair"),
    pytest.param(options(VIDEOS, vis="v.mp4", skip_existing=True), SKIP, id="skip_vis_video"),
    pytest.param(options(output="d.png", min_confidence=1.5), "--min-confidence must be >= 0 and <= 1, got 1.5",
                 id="min_confidence_above_one"),
    pytest.param(options(output="d.png", min_confidence=-0.1), "--min-confidence must be >= 0 and <= 1, got -0.1",
                 id="min_confidence_below_zero"),
    pytest.param(options(output="d.png", vis_max=1e-300), "--vis-max must be >= 0.00390625 and <= 1e+06, got 1e-300",
                 id="vis_max_below_a_disparity_scale"),
    pytest.param(options(output="d.png", min_confidence=float("nan")),
                 "--min-confidence must be a finite number, got nan", id="min_confidence_nan"),
    pytest.param(options(output="d.png", scale=0.0), "--scale must be > 0 and <= 8, got 0", id="scale_zero"),
    pytest.param(options(output="d.png", scale=float("inf")), "--scale must be a finite number, got inf",
                 id="scale_inf"),
    pytest.param(options(output="d.png", threads=0), "--threads must be >= 1 and <= 256, got 0", id="threads_zero"),
    pytest.param(options(output="d.png", threads=1.5), "--threads must be a whole number, got 1.5", id="threads_half"),
    pytest.param(options(output="d.png", max_disparity=float("nan")), "--max-disparity must be a finite number, "
                 "got nan", id="max_disparity_nan"),
    pytest.param(options(output="d.png", focal=-1.0, baseline=1.0), "--focal must be > 0, got -1",
                 id="focal_negative"),
    pytest.param(options(output="d.png", focal=1.0, baseline=float("inf")), "--baseline must be a finite number, "
                 "got inf", id="baseline_inf"),
    pytest.param(options(FOLDERS, output="out", engine="ray", actors=0),
                 "--actors must be >= 1 and <= 1e+06, got 0", id="actors_zero"),
    pytest.param(options(FOLDERS, output="out", engine="ray", batch=5000),
                 "--batch must be >= 1 and <= 4096, got 5000", id="batch_above_its_bound"),
    pytest.param(options(LIVE, output="out", seconds=float("nan")), "--seconds must be a finite number, got nan",
                 id="seconds_nan"),
    pytest.param(options(LIVE, output="out", seconds=0.0), "--seconds must be > 0 and <= 604800, got 0",
                 id="seconds_zero"),
    pytest.param(options(LIVE, output="out", frames=2.5), "--frames must be a whole number, got 2.5",
                 id="frames_half"),
    pytest.param(options(LIVE, output="out", frames=0), "--frames must be >= 1 and <= 1e+09, got 0",
                 id="frames_zero"),
    pytest.param(options(LIVE, output="out", timeout=float("inf")), "--timeout must be a finite number, got inf",
                 id="timeout_inf"),
    pytest.param(options(LIVE, output="out", timeout=-1.0), "--timeout must be > 0 and <= 3600, got -1",
                 id="timeout_negative"),
    pytest.param(options(output="d.png", engine="spark"), "--engine spark: one of local, ray", id="unknown_engine"),
    pytest.param(options(output="d.png", file_format="jpg"), "--format jpg: one of png, pfm, npy",
                 id="unknown_format"),
    pytest.param(options(LIVE, cameras=(-1,), captures=(), output="out"),
                 "--camera must be >= 0 and <= 9999, got -1", id="camera_negative"),
    pytest.param(options(LIVE, cameras=(0, 1.5), captures=(), output="out"),
                 "--camera must be a whole number, got 1.5", id="camera_half"),
    pytest.param(options(LIVE, cameras=(0, float("nan")), captures=(), output="out"),
                 "--camera must be a finite number, got nan", id="camera_nan"),
    pytest.param(options(vis="v.png", min_confidence=0.5), MASKS, id="min_confidence_without_a_masked_output"),
    pytest.param(options(confidence="c.png", min_confidence=0.5), MASKS, id="min_confidence_with_confidence_only"),
    pytest.param(options(LIVE, vis="v.avi", min_confidence=0.5), MASKS, id="live_min_confidence_on_vis_only"),
    # the form of an output: files for one pair, folders for many (a --vis video with videos)
    pytest.param(options(FOLDERS, output="d.png"), "d.png: with many pairs, -o names a folder, not a file",
                 id="file_name_for_folder"),
    pytest.param(options(FOLDERS, vis="v.mp4"), "v.mp4: with many pairs, --vis names a folder, not a file",
                 id="vis_video_for_images"),
    pytest.param(options(VIDEOS, vis="v.png"), f"v.png: {VIS_VIDEO}", id="vis_image_for_video"),
    pytest.param(options(VIDEOS, vis="v.webm"), f"v.webm: {VIS_VIDEO}", id="bad_vis_video_suffix"),
    pytest.param(options(LIVE, vis="v.png"), f"v.png: {VIS_VIDEO}", id="live_vis_image"),
    pytest.param(options(output="d.jpg"), "d.jpg: -o output must end in .png, .pfm, .npy", id="bad_suffix"),
    pytest.param(options(output="d.png", vis="v.xyz"),
                 "v.xyz: --vis output must end in .png, .jpg, .jpeg, .bmp, .ppm, .tif, .tiff, .webp",
                 id="bad_vis_suffix"),
    pytest.param(options(depth="z.jpg", focal=5.0, baseline=1.0), "z.jpg: --depth output must end in .png, .pfm, .npy",
                 id="bad_depth_suffix"),
    pytest.param(options(ply="p.txt", focal=5.0, baseline=1.0), "p.txt: --ply output must end in .ply",
                 id="bad_ply_suffix"),
    pytest.param(options(output="d.png", confidence="c.jpg"), "c.jpg: --confidence output must end in .png, .pfm, "
                 ".npy", id="bad_confidence_suffix"),
    pytest.param(options(FOLDERS, output="out", confidence="c.png"),
                 "c.png: with many pairs, --confidence names a folder, not a file", id="confidence_file_for_folders"),
    pytest.param(options(output="d.png", confidence="l.png"),
                 "l.png (--confidence): is the input l.png (LEFT); it would be overwritten",
                 id="confidence_onto_the_left_image"),
    pytest.param(options(output="d.png", confidence="d.png"), "d.png: given to both -o and --confidence",
                 id="confidence_and_disparity_one_file"),
    pytest.param(options(output="left"), "left: -o output must end in .png, .pfm, .npy", id="folder_for_one_pair"),
    pytest.param(options(output="no/such/d.png"), "no/such/d.png: cannot write (No such file or directory)",
                 id="unwritable"),
    pytest.param(options(FOLDERS, output="file"), "file: exists and is not a folder", id="output_is_a_file"),
    # the pairs named
    pytest.param(options({}, list_file="nope.txt", output="out"), "nope.txt: no such list file", id="missing_list"),
    pytest.param(options({}, list_file="twice.txt", output="out"),
                 "twice.txt:2: the left image x/../left/a.png is already on line 1 (a pair is listed once)",
                 id="list_pair_twice"),
    pytest.param(options({}, list_file="stems.txt", output="out"),
                 "stems.txt:1, stems.txt:2: both would be written as a.* (outputs are named by the left file's "
                 "stem; rename one)", id="list_names_clash"),
    pytest.param(options(left="clash_l", right="clash_r", output="out"),
                 "a.jpg, a.png in clash_l: both would be written as a.* (outputs are named by file stem; rename one)",
                 id="folder_names_clash"),
    pytest.param(options(left="left", right="nope", output="out"),
                 "nope: no such file or folder", id="missing_folder"),
    pytest.param(options(left="left", right="r.png", output="out"),
                 "r.png: is a file, not a folder or a pattern (pairs are matched by file name between two folders or "
                 "patterns)", id="a_file_beside_a_folder"),
    pytest.param(options(left="shot[1].png", right="r.png", output="d.pfm"),
                 "shot[1].png: no such file, and no file matches it as a pattern", id="missing_file_with_glob_characters"),
    pytest.param(options(LIVE, cameras=(0,), output="out"),
                 "give --camera twice or --capture twice (left, right), not one of each", id="camera_and_capture"),
    pytest.param(options({}, captures=("nothing.avi",), sbs=True, output="out"),
                 "nothing.avi: no such file (a --capture that is no URL, pipeline or pattern is a path)",
                 id="missing_capture"),
    # an output never is, or lies inside, an input; outputs never share a path
    pytest.param(options(output="l.png"), "l.png (-o): is the input l.png (LEFT); it would be overwritten",
                 id="output_onto_the_left_image"),
    pytest.param(options(output="d.png", vis="r.png"), "r.png (--vis): is the input r.png (RIGHT); it would be "
                 "overwritten", id="vis_onto_the_right_image"),
    pytest.param(options(FOLDERS, output="left"), "left (-o): is the input left (LEFT); it would be overwritten",
                 id="output_onto_the_left_folder"),
    pytest.param(options(left="x*/a_l.png", right="x*/a_r.png", output="xo"),  # xo/a_l.png would match
                 "xo (-o): lies inside the input folder . (LEFT)", id="output_folder_a_folder_pattern_would_read"),
    pytest.param(options(FOLDERS, output="."), ". (-o): the output folder holds the input left (LEFT)",
                 id="output_folder_holding_the_inputs"),
    pytest.param(options(left="x/*_l.png", right="x/*_r.png", output="x"),
                 "x (-o): the output folder holds the input x/a_l.png (LEFT)", id="output_folder_holding_a_pattern"),
    pytest.param(options(VIDEOS, vis="l.avi"), "l.avi (--vis): is the input l.avi (LEFT); it would be overwritten",
                 id="vis_onto_the_left_video"),
    pytest.param(options(LIVE, vis="sbs.avi"),
                 "sbs.avi (--vis): is the input sbs.avi (--capture); it would be overwritten",
                 id="vis_onto_the_capture_file"),
    pytest.param(options({}, captures=("x/frame_%06d.png",), sbs=True, output="x"),
                 "x (-o): is the input x (--capture); it would be overwritten", id="output_onto_a_numbered_pattern"),
    pytest.param(options({}, captures=("x/frame_%06d.png",), sbs=True, vis="x/v.avi"),
                 "x/v.avi (--vis): lies inside the input folder x (--capture)", id="vis_video_into_a_numbered_pattern"),
    pytest.param(options({}, captures=("x/f_%04d.png",), sbs=True, output="x/out"),
                 "x/f_%04d.png: no file matches the numbered pattern (looked for x/f_[0-9]*.png)",
                 id="a_numbered_pattern_that_matches_nothing_is_named_first"),
    pytest.param(options({}, list_file="pairs.txt", output="pairs.txt"),
                 "pairs.txt (-o): is the input pairs.txt (--list); it would be overwritten", id="output_onto_the_list"),
    pytest.param(options({}, list_file="pairs.txt", vis="left"),
                 "left (--vis): the output folder holds the input left/a.png (--list)", id="vis_holding_listed_files"),
    pytest.param(options({}, list_file="truth.txt", output="gt", file_format="pfm"),
                 "gt (-o): the output folder holds the input gt/a.pfm (--list)", id="output_folder_holding_a_truth"),
    *(pytest.param(options({}, list_file="truth.txt", output="out", **{kind: "gt"}, focal=5.0, baseline=1.0),
                   f"gt (--{kind}): the output folder holds the input gt/a.pfm (--list)", id=f"{kind}_holding_a_truth")
      for kind in ("depth", "confidence", "vis")),
    pytest.param(options(FOLDERS, depth="calib.txt", calib="calib.txt"),
                 "calib.txt (--depth): is the input calib.txt (--calib); it would be overwritten",
                 id="depth_onto_the_calibration"),
    pytest.param(options(FOLDERS, output="m.onnx", model="m.onnx"),
                 "m.onnx (-o): is the input m.onnx (--model); it would be overwritten", id="output_onto_the_model"),
    pytest.param(options(FOLDERS, output=str(bundled_file("kitti2015")), model="kitti2015"),
                 f"{bundled_file('kitti2015')} (-o): is the input {bundled_file('kitti2015')} (--model); it would be "
                 "overwritten", id="output_onto_a_model_named_by_name"),
    pytest.param(options(FOLDERS, output=str(bundled_file(DEFAULT_MODEL).parent)),
                 f"{bundled_file(DEFAULT_MODEL).parent} (-o): the output folder holds the input "
                 f"{bundled_file(DEFAULT_MODEL)} (--model)", id="output_folder_holding_the_default_model"),
    pytest.param(options(output="d.png", vis="d.png"), "d.png: given to both -o and --vis", id="same_file_twice"),
    pytest.param(options(FOLDERS, output="out", vis="out"), "out: given to both -o and --vis",
                 id="disparity_and_vis_in_one_folder"),
    pytest.param(options(FOLDERS, output="out", depth="./out", focal=5.0, baseline=1.0),
                 "out: given to both -o and --depth", id="disparity_and_depth_in_one_folder"),
    pytest.param(options(FOLDERS, output="out", ply="out/p", focal=5.0, baseline=1.0),
                 "out/p (--ply): lies inside the -o output folder out", id="ply_folder_inside_the_disparity_folder"),
    pytest.param(options(VIDEOS, output="out", vis="out/v.mp4"), "out/v.mp4 (--vis): lies inside the -o output "
                 "folder out", id="vis_video_inside_the_disparity_folder"),
]


@pytest.mark.parametrize("given, message", CONFLICTS)
def test_a_conflict_is_refused_with_one_exact_line_before_any_work(scene, given, message):
    from dmn_runtime.validation.messages import to_commands

    before = sorted(scene.rglob("*"))
    with pytest.raises(DmnError) as raised, to_commands():  # dmn-infer's plan, as its command line runs it
        plan_infer(given)
    assert str(raised.value) == message
    assert sorted(scene.rglob("*")) == before


@pytest.mark.parametrize("given, source, vis_video", [
    pytest.param(options(output="d.png"), "pair", False, id="pair"),
    pytest.param(options(FOLDERS, output="out", vis="vis"), "images", False, id="folders"),
    pytest.param(options(left="x/*_l.png", right="x/*_r.png", output="out"), "images", False, id="patterns"),
    pytest.param(options({}, list_file="pairs.txt", output="out"), "list", False, id="list"),
    pytest.param(options(VIDEOS, vis="v.mp4"), "videos", True, id="videos"),
    pytest.param(options({}, left="sbs.avi", sbs=True, vis="vis"), "videos", False, id="side_by_side"),
    pytest.param(options(LIVE, vis="v.avi", frames=2), "live", True, id="live"),
    pytest.param(options(LIVE, confidence="c", frames=2), "live", False, id="live_confidence"),
    pytest.param(options(FOLDERS, output="out", confidence="c", engine="ray"), "images", False,
                 id="ray_confidence", marks=pytest.mark.ray),
])
def test_the_plan_names_the_source_and_the_output_form(given, source, vis_video):
    plan = plan_infer(given)
    assert (plan.source, plan.vis_video) == (source, vis_video)


@pytest.mark.parametrize("given", [
    pytest.param(options(FOLDERS, output="right/out", confidence="left/c"), id="folders"),
    pytest.param(options(left="left/*.png", right="right/*.png", output="left/out"), id="patterns"),
    pytest.param(options({}, captures=("x/frame_%06d.png",), sbs=True, output="x/out", frames=1),
                 id="numbered_pattern"),
])
def test_an_output_folder_inside_a_folder_whose_own_files_are_read_is_accepted_for_every_input_kind(scene, given):
    """It is never read back as an input (the folder's own files are), nor does it overwrite one."""
    assert plan_infer(given).outputs.disparity == Path(given.output)


def test_folders_are_paired_by_name_before_any_work(scene):
    Path("left/only.png").write_bytes(b"")
    plan = plan_infer(options(FOLDERS, output="out", file_format="pfm"))
    assert [pair.name for pair in plan.pairs] == ["a", "b"]
    assert plan.unmatched == ("only.png: no partner on the other side",)
    assert plan.outputs.for_pair("a").disparity == Path("out/a.pfm")


@pytest.mark.parametrize("given, confidence, needs", [
    pytest.param(options(output="d.png"), None, False, id="off"),
    pytest.param(options(output="d.png", confidence="c.png"), Path("c.png"), True, id="written"),
    pytest.param(options(output="d.png", min_confidence=0.25), None, True, id="masking_only"),
])
def test_the_plan_computes_the_confidence_where_it_is_written_or_masks(given, confidence, needs):
    outputs = plan_infer(given).outputs
    assert (outputs.confidence, outputs.min_confidence, outputs.needs_confidence) == (
        confidence, given.min_confidence, needs)


def test_a_confidence_folder_holds_one_file_per_pair_in_the_folder_format(scene):
    plan = plan_infer(options(FOLDERS, confidence="c", file_format="npy"))
    assert plan.outputs.for_pair("a").confidence == Path("c/a.npy")


@pytest.mark.parametrize("given, streams", [
    (options(output="d.png"), 1),                                   # one pair: one stream
    (options(FOLDERS, output="out"), None),                         # many pairs: auto
    (options(FOLDERS, output="out", streams=3), 3),
    (options(LIVE, output="out"), None),                            # live, in order: read ahead
    (options(LIVE, output="out", realtime=True), 1),                # realtime: the newest frame, one at a time
    pytest.param(options(FOLDERS, output="out", engine="ray"), 1, marks=pytest.mark.ray),  # actors load their own
])
def test_the_model_is_loaded_with_the_streams_the_run_can_use(given, streams):
    assert plan_infer(given).model_streams == streams


def test_camera_indices_given_as_whole_floats_numpy_numbers_or_text_are_planned_as_ints():
    import numpy as np

    plan = plan_infer(options({}, cameras=(np.float64(0.0), "1"), output=Path("out")))
    assert [spec.camera for spec in plan.streams] == [0, 1]
    assert [type(spec.camera) for spec in plan.streams] == [int, int]


def test_a_plans_options_are_typed_and_planned_again_unchanged():
    from dmn_runtime.registry import RESOLVED

    plan = plan_infer(options(output="d.png", scale="0.5", model="sintel"))
    assert (plan.model, plan.options.model, plan.options.scale, plan.options.output) == (
        RESOLVED["sintel"], RESOLVED["sintel"], 0.5, Path("d.png"))
    assert plan_infer(plan.options).options == plan.options


@pytest.mark.ray  # its second plan needs ray installed
def test_a_ray_client_address_without_ray_client_is_named_for_the_missing_package(scene, monkeypatch):
    """Ray's message came out as 'cannot reach the Ray cluster at ray://...' where no connection was tried (D19)."""
    monkeypatch.setitem(sys.modules, "grpc", None)  # Ray Client's dependency, as a plain `pip install ray` lacks it
    with pytest.raises(InputError) as raised:
        plan_infer(options(FOLDERS, output="out", engine="ray", ray_address="ray://127.0.0.1:1"))
    assert str(raised.value) == ("--ray-address ray://127.0.0.1:1: a ray:// address is Ray Client's, which needs the "
                                 "ray[client] package (pip install 'ray[client]'); not installed here")
    plan_infer(options(FOLDERS, output="out", engine="ray", ray_address="auto"))  # a cluster's address needs no client
