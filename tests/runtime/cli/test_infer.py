import shutil

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from dmn_runtime import load_model
from dmn_runtime.cli.infer import main
from dmn_runtime.io.formats import colorize, read_disparity, read_pfm
from dmn_runtime.io.images import read_image

from dmn_runtime.registry import DEFAULT_MODEL, bundled_file, card
from dmn_runtime.backends.onnxruntime_session import AVAILABLE_PROVIDERS

from ...helpers import DEFAULT_LINE, SAMPLES, onnx, wait_for, write_video

LEFT, RIGHT = str(SAMPLES / "left.png"), str(SAMPLES / "right.png")


def infer(*args):
    return CliRunner().invoke(main, [str(arg) for arg in args])


@pytest.fixture(scope="module")
def expected(sample_pair):
    return load_model(DEFAULT_MODEL).predict(*sample_pair)


def test_png_holds_the_disparity_within_a_256th_below_saturation(tmp_path, expected):
    result = infer(LEFT, RIGHT, "-o", tmp_path / "d.png")
    assert result.exit_code == 0, result.output
    assert DEFAULT_LINE in result.stderr
    decoded, valid = read_disparity(tmp_path / "d.png")
    below = expected < 255.99
    np.testing.assert_array_equal(valid, expected > 0)  # KITTI: 0 means no disparity
    # round(d * 256), and at least 1 for a valid pixel: within 1/256 px
    assert np.abs(decoded - expected)[below & valid].max() <= 1 / 256
    np.testing.assert_array_equal(decoded[~below], 65535 / 256)
    assert ("saturated in the 16-bit PNG" in result.stderr) == bool((~below).any())


def test_with_warnings_as_errors_a_saturating_png_is_one_error_line_and_no_file(tmp_path):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # as PYTHONWARNINGS=error sets it
        result = infer(LEFT, RIGHT, "-o", tmp_path / "d.png", "--vis", tmp_path / "v.png", "--model", "driving")
    assert (result.exit_code, result.stderr.splitlines()[-1]) == (
        1, f"error: {tmp_path / 'd.png'}: 13843 disparity values above 255.996 px saturated in the 16-bit PNG")
    assert sorted(tmp_path.iterdir()) == []


def test_with_warnings_as_errors_a_saturating_pair_fails_alone(tmp_path):
    import warnings

    for side, image in (("left", LEFT), ("right", RIGHT)):
        (tmp_path / side).mkdir()
        shutil.copy(image, tmp_path / side / "a.png")  # saturates the PNG with driving (its 355 px range)
        cv2.imwrite(str(tmp_path / side / "b.png"), np.zeros((16, 16), np.uint8))  # does not
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = infer(tmp_path / "left", tmp_path / "right", "-o", tmp_path / "out", "--model", "driving")
    assert result.exit_code == 1
    assert result.stderr.splitlines()[-2:-1] == [
        f"failed: {tmp_path / 'out' / 'a.png'}: 13843 disparity values above 255.996 px saturated in the 16-bit PNG"]
    assert result.stderr.splitlines()[-1].startswith("1 pairs done, 1 failed, ")
    assert sorted(path.name for path in (tmp_path / "out").iterdir()) == ["b.png"]


@pytest.mark.skipif("cuda" in AVAILABLE_PROVIDERS, reason="this onnxruntime has CUDA")
@pytest.mark.parametrize("provider", ["auto", "cpu"])
def test_the_provider_that_runs_is_reported_without_a_note_on_a_cpu_build(tmp_path, provider):
    result = infer(LEFT, RIGHT, "-o", tmp_path / "d.pfm", "--provider", provider, "--model", "sintel")
    assert result.exit_code == 0, result.output
    assert result.stderr.splitlines()[1:3] == [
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
    assert cv2.imread(str(tmp_path / "v.png")).shape == (200, 1224, 3)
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


def written(name, data):
    """-> a setup that writes ``data`` (bytes, or an H x W x 3 uint8 image) at tmp_path / name."""
    def setup(tmp_path):
        if isinstance(data, bytes):
            (tmp_path / name).write_bytes(data)
        else:
            cv2.imwrite(str(tmp_path / name), data)
    return setup


def changed_model(change=None, drop=None):
    return lambda tmp_path: model_with(tmp_path, change, drop)


def calibration(focal, baseline):
    return lambda tmp_path: calib_file(tmp_path, focal, baseline)


PNG = (SAMPLES / "left.png").read_bytes()
UNREADABLE = "not a readable image (unknown format or truncated)"
OUT = ["-o", "{tmp}/d.png"]
DEPTH = ["--depth", "{tmp}/z.pfm", "--calib", "{tmp}/calib.txt"]

# (setup(tmp_path) or None, arguments, the error line or, where the model's loader adds its details, how it
# starts; "{tmp}" stands for tmp_path, "{bare}" for a model file without metadata)
BAD_INPUTS = [
    pytest.param(None, ["{tmp}/nope.png", RIGHT, *OUT], "{tmp}/nope.png: no such file", id="missing"),
    pytest.param(None, [LEFT, "{tmp}/nope.png", *OUT], f"{LEFT}: {{tmp}}/nope.png: no such file", id="missing_right"),
    pytest.param(written("text.png", b"hello"), ["{tmp}/text.png", RIGHT, *OUT],
                 f"{{tmp}}/text.png: {UNREADABLE}", id="not_image"),
    pytest.param(written("cut.png", PNG[: len(PNG) // 3]), ["{tmp}/cut.png", RIGHT, *OUT],
                 f"{{tmp}}/cut.png: {UNREADABLE}", id="truncated"),
    pytest.param(written("empty.png", b""), ["{tmp}/empty.png", RIGHT, *OUT], f"{{tmp}}/empty.png: {UNREADABLE}",
                 id="empty_file"),
    pytest.param(written("small.png", np.zeros((100, 200, 3), np.uint8)), [LEFT, "{tmp}/small.png", *OUT],
                 f"{LEFT}: left is 1224x200 but right is 200x100", id="size_mismatch"),
    pytest.param(written("a.png", np.zeros((6, 50, 3), np.uint8)), ["{tmp}/a.png", "{tmp}/a.png", *OUT],
                 "{tmp}/a.png: 50x6 is below the model's minimum of 8x8", id="too_small"),
    pytest.param(None, [LEFT, RIGHT, *OUT, "--scale", "0.01"],
                 f"{LEFT}: 1224x200 at scale 0.01: 12x2 is below the model's minimum of 8x8", id="scaled_too_small"),
    pytest.param(written("m.onnx", b"\x08\x07garbage"), [LEFT, RIGHT, *OUT, "--model", "{tmp}/m.onnx"],
                 "{tmp}/m.onnx: cannot be loaded by ONNX Runtime", id="corrupt_model"),
    pytest.param(None, [LEFT, RIGHT, *OUT, "--model", "{bare}"],
                 "{bare}: not a DenseMapNet model: metadata lacks format_version", id="wrong_model"),
    pytest.param(changed_model({"max_disparity": "inf"}), [LEFT, RIGHT, *OUT, "--model", "{tmp}/changed.onnx"],
                 "{tmp}/changed.onnx: metadata: max_disparity must be a finite number, got inf",
                 id="model_max_disparity_inf", marks=pytest.mark.onnx),
    pytest.param(changed_model(drop="max_disparity_certain"), [LEFT, RIGHT, *OUT, "--model", "{tmp}/changed.onnx"],
                 "{tmp}/changed.onnx: not a DenseMapNet model: metadata lacks max_disparity_certain",
                 id="model_without_certainty", marks=pytest.mark.onnx),
    pytest.param(lambda tmp_path: nan_model(tmp_path), [LEFT, RIGHT, *OUT, "--model", "{tmp}/nan.onnx"],
                 "{tmp}/nan.onnx: disparity holds NaN or inf for a 1x3x8x8 input (broken weights?)", id="model_output_nan", marks=pytest.mark.onnx),
    pytest.param(None, [LEFT, RIGHT, "-o", "{tmp}/no/such/d.png"],
                 "{tmp}/no/such/d.png: cannot write (No such file or directory)", id="unwritable"),
    pytest.param(written("d.png", b"x"), [LEFT, RIGHT, "-o", "{tmp}/d.png", "--vis", "{tmp}/d.png"],
                 "{tmp}/d.png: given to both -o and --vis", id="same_path_twice"),
    pytest.param(calibration(0, 100), [LEFT, RIGHT, *DEPTH],
                 "{tmp}/calib.txt:1: focal length (cam0[0, 0]) must be > 0, got 0", id="calib_zero_focal"),
    pytest.param(calibration(400, -100), [LEFT, RIGHT, *DEPTH],
                 "{tmp}/calib.txt:3: baseline must be > 0, got -100", id="calib_negative_baseline"),
    pytest.param(calibration("nan", 100), [LEFT, RIGHT, *DEPTH],
                 "{tmp}/calib.txt:1: each of cam0's numbers must be a finite number, got nan", id="calib_nan_focal"),
    pytest.param(written("calib.txt", b"\xff\xfe\x00binary"), [LEFT, RIGHT, *DEPTH],
                 "{tmp}/calib.txt: not a readable text calibration file (not UTF-8)", id="calib_binary"),
    pytest.param(None, [LEFT, RIGHT, "-o", LEFT], f"{LEFT} (-o): is the input {LEFT} (LEFT); it would be overwritten",
                 id="output_onto_the_left_image"),
]


@pytest.mark.parametrize("setup, args, message", BAD_INPUTS)
def test_bad_input_is_one_line_a_nonzero_exit_and_no_output(tmp_path, setup, args, message, model_without_metadata):
    if setup is not None:
        setup(tmp_path)
    fill = {"tmp": tmp_path, "bare": model_without_metadata}
    before = {path: path.read_bytes() for path in tmp_path.rglob("*") if path.is_file()}
    result = infer(*(str(arg).format(**fill) for arg in args))
    assert result.exit_code == 1, result.output
    errors = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and errors[0].startswith(f"error: {message.format(**fill)}"), result.stderr
    assert "Traceback" not in result.output
    assert {path: path.read_bytes() for path in tmp_path.rglob("*") if path.is_file()} == before


@pytest.mark.parametrize("option, value, message", [
    ("--scale", "inf", "--scale must be a finite number, got inf"),
    ("--scale", "nan", "--scale must be a finite number, got nan"),
    ("--scale", "1e6", "--scale must be > 0 and <= 8, got 1e+06"),
    ("--scale", "0", "--scale must be > 0 and <= 8, got 0"),
    ("--scale", "half", "--scale must be a number, got 'half'"),
    ("--max-disparity", "inf", "--max-disparity must be a finite number, got inf"),
    ("--max-disparity", "nan", "--max-disparity must be a finite number, got nan"),
    ("--vis-max", "nan", "--vis-max must be a finite number, got nan"),
    ("--scale", "8.0000001", "--scale must be > 0 and <= 8, got 8.0000001"),
    ("--max-disparity", "1e-30", "--max-disparity must be >= 0.00390625 and <= 1e+06, got 1e-30"),
    ("--max-disparity", "2e6", "--max-disparity must be >= 0.00390625 and <= 1e+06, got 2e+06"),
    ("--vis-max", "-1", "--vis-max must be >= 0.00390625 and <= 1e+06, got -1"),
    ("--vis-max", "1e-300", "--vis-max must be >= 0.00390625 and <= 1e+06, got 1e-300"),
    ("--threads", "5000", "--threads must be >= 1 and <= 256, got 5000"),
    ("--threads", "0", "--threads must be >= 1 and <= 256, got 0"),
    ("--threads", "1.5", "--threads must be a whole number, got 1.5"),
    ("--provider", "rocm", "'rocm' is not one of 'auto', 'cpu', 'cuda', 'tensorrt'"),
    ("--min-confidence", "1.5", "--min-confidence must be >= 0 and <= 1, got 1.5"),
    ("--min-confidence", "-0.5", "--min-confidence must be >= 0 and <= 1, got -0.5"),
    ("--min-confidence", "nan", "--min-confidence must be a finite number, got nan"),
    ("--min-confidence", "high", "--min-confidence must be a number, got 'high'"),
    ("--backend", "tvm", "'tvm' is not one of 'auto', 'onnxruntime', 'openvino'"),
    ("--precision", "fp16", "'fp16' is not one of 'auto', 'fp32', 'bf16', 'int8'"),
    ("--streams", "0", "--streams must be >= 1 and <= 64, got 0"),
    ("--streams", "65", "--streams must be >= 1 and <= 64, got 65"),
    ("--streams", "1.5", "--streams must be a whole number, got 1.5"),
    ("--streams", "many", "--streams must be auto or a whole number, got 'many'"),
])
def test_a_bad_number_or_choice_is_a_usage_error_before_any_work(tmp_path, option, value, message):
    result = infer(LEFT, RIGHT, "-o", tmp_path / "d.png", option, value)
    assert result.exit_code == 2
    assert result.stderr == f"error: Invalid value for '{option}': {message}.\n"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("option", ["--focal", "--baseline"])
@pytest.mark.parametrize("value", ["nan", "inf", "0", "-2"])
def test_focal_and_baseline_must_be_finite_and_positive(tmp_path, option, value):
    other = {"--focal": ["--baseline", "0.1"], "--baseline": ["--focal", "500"]}[option]
    result = infer(LEFT, RIGHT, "--depth", tmp_path / "z.pfm", option, value, *other)
    assert result.exit_code == 2 and result.stderr.startswith(f"error: Invalid value for '{option}': ")
    assert len(result.stderr.splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_a_size_that_does_not_fit_in_memory_is_refused_with_a_scale_to_try(tmp_path, monkeypatch):
    from dmn_runtime.validation import memory

    monkeypatch.setattr(memory, "available_memory", lambda: memory.BYTES_PER_PIXEL["inference"] * 1224 * 200 // 4)
    result = infer(LEFT, RIGHT, "-o", tmp_path / "d.png")
    assert result.exit_code == 1
    assert result.stderr.splitlines()[-1] == (f"error: {LEFT}: 1224x200 needs about 93 MiB for inference, more than "
                                              "the 23 MiB available; try --scale 0.5")
    assert list(tmp_path.iterdir()) == []


def test_a_truncated_png_gives_no_libpng_line_on_the_terminal(tmp_path):
    """libpng prints on file descriptor 2 itself, which CliRunner does not see: a real process."""
    import subprocess
    import sys

    left = write_copy(tmp_path, "cut.png", (SAMPLES / "left.png").read_bytes()[:5000])
    result = subprocess.run([sys.executable, "-c", "from dmn_runtime.cli.infer import main; main()", str(left), RIGHT,
                             "-o", str(tmp_path / "d.png")], capture_output=True, text=True)
    assert result.returncode == 1
    assert result.stderr.splitlines()[1:] == [DEFAULT_LINE,
                                              f"error: {left}: not a readable image (unknown format or truncated)"]


def test_vis_max_sets_the_top_of_the_colour_range(tmp_path, expected):
    assert infer(LEFT, RIGHT, "--vis", tmp_path / "v.png", "--vis-max", 40).exit_code == 0
    np.testing.assert_array_equal(read_image(tmp_path / "v.png"), colorize(expected, 40))
    assert infer(LEFT, RIGHT, "--vis", tmp_path / "w.png").exit_code == 0
    default_range = card(DEFAULT_MODEL).max_disparity
    np.testing.assert_array_equal(read_image(tmp_path / "w.png"), colorize(expected, default_range))


@pytest.mark.parametrize("name", ["SIGTERM", "SIGHUP"])
def test_sigterm_or_a_hang_up_during_a_video_run_leaves_no_temporary_file(tmp_path, small_pair, name):
    import signal
    import subprocess
    import sys

    number = getattr(signal, name)

    write_video(tmp_path / "l.avi", [small_pair[0]] * 400)
    write_video(tmp_path / "r.avi", [small_pair[1]] * 400)
    process = subprocess.Popen([sys.executable, "-c", "from dmn_runtime.cli.infer import main; main()", "l.avi", "r.avi",
                                "--vis", "vis.mp4", "-o", "out"], cwd=tmp_path, stderr=subprocess.PIPE, text=True)
    wait_for(lambda: (tmp_path / "out" / "frame_000001.png").exists())  # frames are in the video being written
    process.send_signal(number)
    assert process.wait(timeout=60) == 128 + number
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l.avi", "out", "r.avi"]
    assert not [p for p in (tmp_path / "out").iterdir() if not p.name.startswith("frame_")]


def test_a_pair_whose_files_cannot_all_be_written_keeps_the_files_of_an_earlier_run(tmp_path, small_pair):
    for side, image in zip("LR", small_pair):
        (tmp_path / side).mkdir()
        cv2.imwrite(str(tmp_path / side / "p1.png"), image)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "p1.png").write_bytes(b"an earlier run's disparity")
    (tmp_path / "vis" / "p1.png").mkdir(parents=True)  # a folder where the pair's --vis file goes
    (tmp_path / "vis" / "p1.png" / "k").write_bytes(b"")
    result = infer(tmp_path / "L", tmp_path / "R", "-o", tmp_path / "out", "--vis", tmp_path / "vis")
    assert result.exit_code == 1
    assert result.stderr.splitlines()[-2] == f"failed: {tmp_path}/vis/p1.png: cannot write (Is a directory)"
    assert [path.name for path in (tmp_path / "out").iterdir()] == ["p1.png"]
    assert (tmp_path / "out" / "p1.png").read_bytes() == b"an earlier run's disparity"
    assert [path.name for path in (tmp_path / "vis").iterdir()] == ["p1.png"]


@pytest.mark.parametrize("where", ["-o", "LEFT", "--model"])
def test_a_name_that_is_not_utf8_is_one_line_and_writes_nothing(tmp_path, monkeypatch, where):
    import os

    monkeypatch.chdir(tmp_path)
    odd = os.fsdecode(b"\xff.onnx" if where == "--model" else b"\xff.png")
    shutil.copy(LEFT, odd)
    arguments = {"-o": [LEFT, RIGHT, "-o", odd], "LEFT": [odd, RIGHT, "-o", "d.png"],
                 "--model": [LEFT, RIGHT, "-o", "d.png", "--model", odd]}[where]
    result = infer(*arguments)
    assert result.exit_code == 1
    assert result.stderr.splitlines()[-1] == (f"error: \\xff{odd[1:]} ({where}): the name is not valid UTF-8 (OpenCV "
                                              "and ONNX Runtime take names as UTF-8); rename it")
    assert os.listdir(".") == [odd]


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


@pytest.mark.parametrize("option, value, message", [
    ("--actors", "0", "--actors must be >= 1 and <= 1e+06, got 0"),
    ("--actors", "1.5", "--actors must be a whole number, got 1.5"),
    ("--batch", "0", "--batch must be >= 1 and <= 4096, got 0"),
    ("--batch", "nan", "--batch must be a finite number, got nan"),
    ("--engine", "spark", "'spark' is not one of 'local', 'ray'"),
])
def test_a_bad_engine_option_is_a_usage_error(tmp_path, option, value, message):
    engine = [] if option == "--engine" else ["--engine", "ray"]  # an option is given once
    result = infer(tmp_path, tmp_path, "-o", tmp_path / "out", *engine, option, value)
    assert result.exit_code == 2
    assert result.stderr == f"error: Invalid value for '{option}': {message}.\n"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("option, value, message", [
    ("--camera", "-1", "--camera must be >= 0 and <= 9999, got -1"),
    ("--frames", "0", "--frames must be >= 1 and <= 1e+09, got 0"),
    ("--seconds", "nan", "--seconds must be a finite number, got nan"),
    ("--timeout", "0", "--timeout must be > 0 and <= 3600, got 0"),
])
def test_a_bad_live_number_is_a_usage_error(tmp_path, option, value, message):
    result = infer("--camera", "0", "--sbs", "-o", tmp_path / "out", option, value)
    assert result.exit_code == 2
    assert result.stderr == f"error: Invalid value for '{option}': {message}.\n"


@pytest.mark.parametrize("name", ["SIGINT", "SIGHUP"])
def test_ctrl_c_or_a_hang_up_ends_a_live_run_after_the_pair_in_flight_and_still_reports(tmp_path, small_pair, name):
    import signal
    import subprocess
    import sys

    write_video(tmp_path / "sbs.avi", [np.concatenate(small_pair, axis=1)] * 400)  # 80 s at 5 fps in realtime
    process = subprocess.Popen([sys.executable, "-c", "from dmn_runtime.cli.infer import main; main()", "--capture",
                                "sbs.avi", "--sbs", "--realtime", "-o", "out"], cwd=tmp_path, stderr=subprocess.PIPE,
                               text=True)
    wait_for((tmp_path / "out" / "frame_000000.png").exists)
    process.send_signal(getattr(signal, name))
    assert process.wait(timeout=60) == 0
    lines = process.stderr.read().splitlines()
    assert lines[-2].endswith(f" frames captured, stopped by {name}")
    done = int(lines[-1].split()[0])
    assert lines[-1].startswith(f"{done} pairs done, 0 failed") and done >= 1
    assert len(list((tmp_path / "out").iterdir())) == done
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize("args, message", [
    pytest.param(["{LEFT}", "{RIGHT}", "-o", "d.png", "--actors", "2"],
                 "--ray-address, --actors and --batch go with --engine ray", id="option_conflict"),
    pytest.param(["left", "right", "-o", "left"], "left (-o): is the input left (LEFT); it would be overwritten",
                 id="output_onto_an_input"),
    pytest.param(["left", "right", "-o", "out", "--vis", "out"], "out: given to both -o and --vis",
                 id="two_kinds_in_one_folder"),
    pytest.param(["--camera", "99", "--sbs", "-o", "out"], "camera 99: does not open (no such camera, or it is busy)",
                 id="camera_that_does_not_open"),
    pytest.param(["{LEFT}", "{RIGHT}", "-o", "bad\x1b[2J\nname.jpg"],
                 "bad\\x1b[2J\\nname.jpg: -o output must end in .png, .pfm, .npy", id="control_characters_escaped"),
])
def test_a_plan_that_cannot_run_is_one_error_line_and_nothing_is_written(tmp_path, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    for side, source in (("left", LEFT), ("right", RIGHT)):
        (tmp_path / side).mkdir()
        shutil.copy(source, tmp_path / side / "a.png")
    before = sorted(tmp_path.rglob("*"))
    result = infer(*(arg.format(LEFT=LEFT, RIGHT=RIGHT) for arg in args))
    assert (result.exit_code, result.stderr) == (1, f"error: {message}\n")
    assert sorted(tmp_path.rglob("*")) == before


def test_a_failed_line_stays_one_line_whatever_the_file_name(tmp_path):
    for side, source in (("left", b"broken"), ("right", RIGHT)):
        (tmp_path / side).mkdir()
        (tmp_path / side / "a\nb.png").write_bytes(source if isinstance(source, bytes) else open(source, "rb").read())
    result = infer(tmp_path / "left", tmp_path / "right", "-o", tmp_path / "out")
    assert result.exit_code == 1
    assert result.stderr.splitlines()[2] == (f"failed: {tmp_path / 'left'}/a\\nb.png: not a readable image (unknown "
                                             "format or truncated)")


@pytest.mark.onnx
@pytest.mark.parametrize("many", [False, True])
def test_a_models_own_confidence_is_written_and_masks_the_disparity(tmp_path, many):
    """A model with a confidence output: dmn-infer writes that confidence (one pair, or folders through the
    pipeline) and --min-confidence marks the pixels below it invalid."""
    from ...helpers import write_confident_model

    model = write_confident_model(tmp_path / "confident.onnx")
    left = np.full((16, 24, 3), 51, np.uint8)
    right = np.zeros((16, 24, 3), np.uint8)
    right[:, 12:] = 255  # confidence 0 on the left half, 1 on the right half
    for folder in ("l", "r"):
        (tmp_path / folder).mkdir()
    cv2.imwrite(str(tmp_path / "l" / "a.png"), left)
    cv2.imwrite(str(tmp_path / "r" / "a.png"), right)
    sources = [tmp_path / "l", tmp_path / "r"] if many else [tmp_path / "l" / "a.png", tmp_path / "r" / "a.png"]
    out, conf = (tmp_path / "out", tmp_path / "conf") if many else (tmp_path / "d.pfm", tmp_path / "c.pfm")
    result = infer(*sources, "--model", model, "-o", out, "--confidence", conf, "--min-confidence", "0.5",
                   "--format", "pfm", "--backend", "onnxruntime", "--precision", "fp32")
    assert result.exit_code == 0, result.output
    assert "confidence on (the model's own, pixels below 0.5 invalid)" in result.stderr
    disparity = read_pfm(out / "a.pfm" if many else out)
    confidence = read_pfm(conf / "a.pfm" if many else conf)
    assert confidence[:, :12].max() == 0 and confidence[:, 12:].min() == 1
    assert np.isinf(disparity[:, :12]).all() and np.allclose(disparity[:, 12:], 20.0)
