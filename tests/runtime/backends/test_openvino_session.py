import dataclasses
import sys

import cv2
import numpy as np
from ...helpers import onnx
import pytest
from click.testing import CliRunner

from dmn_runtime import load_model
from dmn_runtime.cli.infer import main
from dmn_runtime.contract import WHOLE_GRAPH, ModelMetadata
from dmn_runtime.registry import BUNDLED, BUNDLED_INT8
from dmn_runtime.errors import InputError, ModelError
from dmn_runtime.io.formats import read_pfm
from dmn_runtime.registry import bundled_file
from dmn_runtime.backends.budget import check_accuracy, check_budget

from ...helpers import DEFAULT_LINE, EXACT, SAMPLES, missing, signal_stack

# Small sizes of the sample: half size (area-averaged, 320x180) and a 256x128 crop, at scale 1
SMALL = {"half": lambda image: cv2.resize(image, (320, 180), interpolation=cv2.INTER_AREA),
         "crop": lambda image: image[100:228, 200:456]}


@pytest.fixture(scope="module")
def bundled_metadata() -> dict[str, ModelMetadata]:
    return {name: load_model(name, provider="cpu", **EXACT).metadata for name in BUNDLED}


@pytest.mark.parametrize("name", ["flying", "monkaa"])
def test_bf16_is_refused_for_the_models_measured_outside_the_accuracy_budget(bundled_metadata, name):
    metadata = bundled_metadata[name]
    with pytest.raises(InputError) as error:
        check_budget("bf16", metadata, metadata.max_disparity)
    assert str(error.value) == (f"precision='bf16': {name} was not measured within the accuracy budget (its "
                                "metadata holds no bf16_stages); use fp32")


def test_bf16_is_refused_for_a_model_that_does_not_say_where_it_was_measured(bundled_metadata):
    retrained = dataclasses.replace(bundled_metadata["sintel"], bf16_stages=None)
    with pytest.raises(InputError, match="sintel was not measured within the accuracy budget"):
        check_budget("bf16", retrained, 255.0)


def test_a_model_name_is_shown_on_one_line(bundled_metadata):
    renamed = dataclasses.replace(bundled_metadata["flying"], name="fly\ning")
    with pytest.raises(InputError) as error:
        check_budget("bf16", renamed, renamed.max_disparity)
    assert str(error.value).startswith("precision='bf16': fly\\ning was not measured within the accuracy budget")


def test_bf16_is_refused_above_the_max_disparity_its_budget_was_measured_at(bundled_metadata):
    with pytest.raises(InputError) as error:
        check_budget("bf16", bundled_metadata["sintel"], 400.0)
    assert str(error.value) == ("precision='bf16': a max disparity of 400 px is above the 255 px its accuracy "
                                "budget was measured at; use fp32")


@pytest.mark.openvino
@pytest.mark.parametrize("name, max_disparity", [("monkaa", None), ("driving", 800.0)])
def test_fp32_is_exact_and_held_to_no_budget(name, max_disparity):  # not even where bf16 has none, or above it
    model = load_model(name, backend="openvino", precision="fp32", max_disparity=max_disparity)
    assert (model.backend, model.precision, model.max_disparity) == ("openvino", "fp32", max_disparity or 10500.0)


@pytest.mark.parametrize("precision, name, max_disparity, reduced", [
    ("bf16", "sintel", 255.0, [True]), ("bf16", "sintel", 100.0, [True]),
    ("bf16", "driving", 355.0, [False, True, False]),
    ("bf16", "kitti2015", 171.43359375, [False, True, False]),
    ("bf16", "synthetic", 128.0, [False, True, False])])
def test_a_precision_within_its_budget_passes_the_checks_and_gives_its_stages(bundled_metadata, precision, name,
                                                                              max_disparity, reduced):
    assert [stage.reduced for stage in check_budget(precision, bundled_metadata[name], max_disparity)] == reduced


def test_int8_runs_the_whole_quantized_graph(bundled_metadata):
    assert check_budget("int8", bundled_metadata["sintel"], 255.0) == WHOLE_GRAPH


def test_bf16_without_openvino_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "openvino", None)  # import openvino -> ImportError
    hint = r"needs openvino, from the openvino extra \(pip install 'densemapnet-runtime\[openvino\]'\)"
    with pytest.raises(InputError, match=hint):
        load_model("sintel", precision="bf16")


# The models bf16 keeps the accuracy budget for (their metadata's bf16_stages, from export/bf16_plans.py)
WITHIN = ("sintel", "driving", "kitti2015", "synthetic")


@pytest.fixture(scope="module")
def model_pairs():
    """name -> (fp32, bf16) models, loaded once."""
    loaded = {}

    def get(name):
        if name not in loaded:
            loaded[name] = load_model(name, provider="cpu", **EXACT), load_model(name, precision="bf16")
        return loaded[name]
    return get


@pytest.mark.bf16
@pytest.mark.parametrize("size", SMALL)
@pytest.mark.parametrize("name", WITHIN)
def test_bf16_stays_within_the_accuracy_budget_of_fp32(model_pairs, sample_pair, name, size):
    left, right = (SMALL[size](image) for image in sample_pair)
    exact, reduced = (model.predict(left, right) for model in model_pairs(name))
    assert reduced.shape == exact.shape == left.shape[:2] and reduced.dtype == np.float32
    assert check_accuracy(reduced, exact, f"{name} bf16").max_px > 0  # bf16 really ran: it is not bit-exact


@pytest.mark.bf16
@pytest.mark.parametrize("name", WITHIN)
def test_bf16_stays_within_the_accuracy_budget_on_cones_at_half_size(model_pairs, cones_pair, name):
    left, right = (cv2.resize(image, (225, 187), interpolation=cv2.INTER_AREA) for image in cones_pair)
    exact, reduced = (model.predict(left, right) for model in model_pairs(name))
    check_accuracy(reduced, exact, f"{name} bf16 on Cones")


@pytest.mark.bf16
@pytest.mark.parametrize("name, precisions", [("sintel", ["bf16"]), ("driving", ["f32", "bf16", "f32"])])
def test_bf16_runs_the_whole_graph_or_only_the_tail_in_bf16_as_measured(model_pairs, name, precisions):
    import openvino

    session = model_pairs(name)[1].session
    session.run(*(np.zeros((1, 3, 32, 64), np.float32),) * 2)
    assert [request.get_compiled_model().get_property("INFERENCE_PRECISION_HINT")
            for request in session._requests] == [getattr(openvino.Type, precision) for precision in precisions]


@pytest.mark.bf16
@pytest.mark.onnx
def test_bf16_refuses_a_graph_without_the_tensors_it_cuts_at(tmp_path):
    proto = onnx.load(bundled_file("driving"))
    for node in proto.graph.node:
        node.input[:] = ["renamed" if name == "cat_10" else name for name in node.input]
        node.output[:] = ["renamed" if name == "cat_10" else name for name in node.output]
    onnx.save(proto, tmp_path / "renamed.onnx")
    with pytest.raises(ModelError) as error:
        load_model(tmp_path / "renamed.onnx", precision="bf16")
    assert str(error.value) == (f"{tmp_path / 'renamed.onnx'}: the graph lacks the tensors cat_10 that --precision "
                                "bf16 cuts it at (a re-exported graph?); use fp32")


@pytest.mark.bf16
def test_a_bf16_model_reads_the_same_metadata_and_follows_the_frame_shape(sample_pair):
    exact, reduced = load_model("sintel", provider="cpu", **EXACT), load_model("sintel", precision="bf16")
    assert reduced.metadata == exact.metadata
    assert (reduced.precision, reduced.provider, exact.precision) == ("bf16", "cpu", "fp32")
    small = [image[:64, :96] for image in sample_pair]
    assert reduced.predict(*small).shape == (64, 96)
    assert reduced.predict(*sample_pair, scale=0.25).shape == (200, 1224)  # recompiled for the new shape


@pytest.mark.bf16
def test_bf16_refuses_a_model_beyond_its_budget():
    with pytest.raises(InputError, match="flying was not measured within the accuracy budget"):
        load_model("flying", precision="bf16")
    with pytest.raises(InputError, match="a max disparity of 400 px is above the 255 px"):
        load_model("sintel", precision="bf16", max_disparity=400)


@pytest.mark.openvino
@pytest.mark.parametrize("precision", ["fp32", pytest.param("bf16", marks=pytest.mark.bf16)])
def test_an_openvino_profile_names_each_layer_its_kernel_time_and_multiply_accumulates(precision):
    model = load_model("kitti2015", backend="openvino", precision=precision, profile=True)
    frame = np.zeros((1, 1, 32, 48), np.float32)
    for _ in range(3):
        model.run_arrays(frame, frame)
    profile = model.session.end_profiling()
    assert (profile.backend, profile.shape, profile.runs) == ("openvino", (1, 1, 32, 48), 2)  # the first left out
    convolutions = [layer for layer in profile.layers if layer.op == "Convolution"]
    assert convolutions and all(layer.milliseconds > 0 and layer.kernel for layer in profile.layers)
    assert sum(layer.macs for layer in convolutions) > 0
    rows = profile.rows()
    assert [row["ms"] for row in rows] == sorted((row["ms"] for row in rows), reverse=True)
    assert sum(row["share"] for row in rows) == pytest.approx(100)


@pytest.mark.bf16
@pytest.mark.parametrize("model, header", [
    (["--model", "sintel"], "model sintel (MPI Sintel), max disparity 255 px, provider cpu"),
    ([], DEFAULT_LINE)])  # the default model
def test_dmn_infer_runs_bf16_and_says_so(tmp_path, model, header):
    left, right = str(SAMPLES / "left.png"), str(SAMPLES / "right.png")
    runs = {precision: CliRunner().invoke(main, [left, right, "-o", str(tmp_path / f"{precision}.pfm"), *model,
                                                 "--scale", "0.5", "--precision", precision])
            for precision in ("fp32", "bf16")}  # fp32: exact on either backend
    assert [result.exit_code for result in runs.values()] == [0, 0], runs["bf16"].output
    assert runs["bf16"].stderr.splitlines()[:2] == ["bf16 on OpenVINO: --precision bf16", header]
    check_accuracy(read_pfm(tmp_path / "bf16.pfm"), read_pfm(tmp_path / "fp32.pfm"), "dmn-infer --precision bf16")


@pytest.mark.openvino
def test_only_the_identity_max_pool_is_bypassed():
    import openvino

    from dmn_runtime.backends.openvino_session import _bypass_identity_pools

    model = openvino.Core().read_model(str(bundled_file("sintel")))
    pools = lambda: sorted(list(op.get_attributes()["kernel"]) for op in model.get_ordered_ops()  # noqa: E731
                           if op.get_type_name() == "MaxPool")
    before = pools()
    _bypass_identity_pools(model)
    model.validate_nodes_and_infer_types()
    assert [kernel for kernel in before if kernel != [1, 1]] == pools() and len(before) == 3
    assert [1, 1] in before and [1, 1] not in pools()  # the identity pool goes; the 8x8 and 1/8-resolution pools stay


FP32_NOTE = "{}: this CPU has no bf16 instructions (avx512_bf16 or amx_bf16); running fp32 (exact)"


@pytest.fixture
def cpu_without_bf16(cpu_with):
    """The CPU's flags without bf16 (its tests are marked openvino)."""
    cpu_with("avx2", "avx512f", "avx512_vnni")


@pytest.mark.openvino
def test_bf16_on_a_cpu_without_the_instructions_says_so_and_runs_fp32(cpu_without_bf16, sample_pair):
    small = [image[:64, :96] for image in sample_pair]
    model, exact = load_model("sintel", precision="bf16"), load_model("sintel", precision="fp32")
    assert (model.precision, model.provider, model.session.choice.note) == ("fp32", "cpu",
                                                                            FP32_NOTE.format("precision='bf16'"))
    assert model.backend == exact.backend
    np.testing.assert_array_equal(model.predict(*small), exact.predict(*small))


@pytest.mark.openvino
def test_bf16_on_a_cpu_without_the_instructions_keeps_the_budget_check(cpu_without_bf16):
    with pytest.raises(InputError, match="monkaa was not measured within the accuracy budget"):
        load_model("monkaa", precision="bf16")


@pytest.mark.openvino
def test_dmn_infer_says_it_runs_fp32_where_the_cpu_lacks_bf16(cpu_without_bf16, tmp_path):
    result = CliRunner().invoke(main, [str(SAMPLES / "left.png"), str(SAMPLES / "right.png"), "-o",
                                       str(tmp_path / "d.pfm"), "--model", "sintel", "--scale", "0.25",
                                       "--precision", "bf16"])
    assert result.exit_code == 0, result.output
    assert result.stderr.splitlines()[1:3] == ["model sintel (MPI Sintel), max disparity 255 px, provider cpu",
                                               f"note: {FP32_NOTE.format('--precision bf16')}"]
    assert result.stderr.splitlines()[0].startswith("fp32 on ")


@pytest.fixture(scope="module")
def int8_file(tmp_path_factory):
    """sintel quantized by dmn-quantize on two small procedural scenes (the export extra's onnx: its tests are
    marked onnx)."""
    from dmn_export.quantization.quantize import quantize_model, synthetic_calibration
    from dmn_runtime.registry import bundled_file

    path = tmp_path_factory.mktemp("int8") / "sintel.int8.onnx"
    quantize_model(bundled_file("sintel"), path, synthetic_calibration(3, 2, 64, 48, 16.0, seed=3))
    return path


def test_int8_of_a_bundled_name_without_an_int8_artifact_is_refused():
    name = next(name for name in BUNDLED if name not in BUNDLED_INT8)
    with pytest.raises(ModelError) as error:
        load_model(name, precision="int8")
    assert str(error.value) == (
        f"{name}: no bundled int8 model (bundled int8: {', '.join(BUNDLED_INT8) or 'none'}; "
        "the others leave the accuracy budget); quantize one with dmn-quantize and pass its path")


@pytest.mark.onnx
@pytest.mark.parametrize("backend", ["auto", "onnxruntime", pytest.param("openvino", marks=pytest.mark.openvino)])
def test_an_int8_file_is_refused_as_fp32(int8_file, backend):
    with pytest.raises(ModelError) as error:
        load_model(int8_file, backend=backend, precision="fp32")
    assert str(error.value) == f"{int8_file}: an int8 model (quantized by dmn-quantize); pass precision='int8'"


@pytest.mark.int8
@pytest.mark.onnx
def test_int8_needs_an_int8_file_and_an_int8_file_needs_int8(int8_file):
    from dmn_runtime.registry import bundled_file

    fp32 = bundled_file("sintel")
    with pytest.raises(ModelError) as error:
        load_model(fp32, precision="int8")
    assert str(error.value) == f"{fp32}: an fp32 model; precision='int8' needs one quantized by dmn-quantize"
    if not missing("bf16"):
        with pytest.raises(ModelError, match="an int8 model .quantized by dmn-quantize.; pass precision='int8'"):
            load_model(int8_file, precision="bf16")


@pytest.mark.int8
@pytest.mark.onnx
def test_an_int8_file_runs_in_openvino_close_to_fp32(int8_file, sample_pair):
    left, right = (SMALL["half"](image) for image in sample_pair)
    model = load_model(int8_file, precision="int8")
    assert (model.precision, model.provider, model.metadata.precision) == ("int8", "cpu", "int8")
    reduced, exact = model.predict(left, right), load_model("sintel", provider="cpu", **EXACT).predict(left, right)
    assert reduced.shape == exact.shape == (180, 320) and reduced.dtype == np.float32
    assert 0 < np.abs(reduced - exact).mean() < 1  # int8 really ran, and the graph is the model's


@pytest.mark.openvino
@pytest.mark.onnx
@pytest.mark.parametrize("precision", ["int8", "auto"])  # auto: an int8 file runs int8 or not at all
def test_int8_on_a_cpu_without_the_instructions_is_refused_in_one_line(cpu_with, int8_file, precision):
    from dmn_runtime.errors import ProviderError

    cpu_with("avx2", "avx512f", "avx512_bf16")
    with pytest.raises(ProviderError) as error:
        load_model(int8_file, precision=precision)
    # named by what asked for int8: --precision, else the file itself (dmn-adapt --init, dmn-infer --model)
    what = "precision='int8'" if precision == "int8" else f"{int8_file}: an int8 model"
    assert str(error.value) == (f"{what}: this CPU has no int8 dot-product instructions (avx512_vnni or "
                                "avx_vnni or amx_int8): an int8 file has no fp32 model beside it to run instead; "
                                "run the fp32 model it was quantized from")


@pytest.mark.int8
@pytest.mark.onnx
def test_dmn_infer_runs_int8_and_says_so(tmp_path, int8_file):
    result = CliRunner().invoke(main, [str(SAMPLES / "left.png"), str(SAMPLES / "right.png"), "-o",
                                       str(tmp_path / "d.pfm"), "--model", str(int8_file), "--scale", "0.25",
                                       "--precision", "int8"])
    assert result.exit_code == 0, result.output
    assert result.stderr.splitlines()[:2] == ["int8 on OpenVINO: --precision int8",
                                              "model sintel (MPI Sintel), max disparity 255 px, provider cpu"]
    assert read_pfm(tmp_path / "d.pfm").shape == (200, 1224)


@pytest.mark.onnx
@pytest.mark.parametrize("name", BUNDLED_INT8)
def test_a_bundled_int8_artifact_names_its_fp32_source_and_calibration(name):
    import hashlib
    import json

    from dmn_runtime.contract import ModelMetadata
    from dmn_runtime.registry import bundled_file

    properties = {entry.key: entry.value for entry in onnx.load(str(bundled_file(name, "int8"))).metadata_props}
    meta = ModelMetadata.from_properties(properties, name)
    calibration = json.loads(meta.calibration)
    # The generator's module path when the artifact was made (dmn-quantize records where its scenes came from).
    assert (meta.precision, meta.name, calibration["source"], calibration["seed"]) == (
        "int8", name, "synthetic (dmn_export.training.synthetic_stereo)", 0)
    assert calibration["fp32_sha256"] == hashlib.sha256(bundled_file(name).read_bytes()).hexdigest()


@pytest.mark.int8
@pytest.mark.parametrize("name", BUNDLED_INT8)
@pytest.mark.parametrize("size", SMALL)
def test_bundled_int8_stays_within_the_accuracy_budget_of_fp32(sample_pair, name, size):
    left, right = (SMALL[size](image) for image in sample_pair)
    exact = load_model(name, provider="cpu", **EXACT).predict(left, right)
    reduced = load_model(name, precision="int8").predict(left, right)
    assert reduced.shape == exact.shape == left.shape[:2] and reduced.dtype == np.float32
    assert check_accuracy(reduced, exact, f"{name} int8").max_px > 0  # int8 really ran: it is not bit-exact


@pytest.mark.int8
@pytest.mark.parametrize("name", BUNDLED_INT8)
def test_bundled_int8_stays_within_the_accuracy_budget_on_cones_at_half_size(cones_pair, name):
    left, right = (cv2.resize(image, (225, 187), interpolation=cv2.INTER_AREA) for image in cones_pair)
    check_accuracy(load_model(name, precision="int8").predict(left, right),
                   load_model(name, provider="cpu", **EXACT).predict(left, right), f"{name} int8 on Cones")


@pytest.mark.openvino
@pytest.mark.parametrize("name", BUNDLED_INT8)
def test_int8_of_a_bundled_name_on_a_cpu_without_the_instructions_runs_fp32_and_says_so(cpu_with, name):
    cpu_with("avx2", "avx512f", "avx512_bf16")
    model = load_model(name, precision="int8")
    assert (model.precision, model.provider, model.metadata.precision) == ("fp32", "cpu", None)
    assert model.session.choice.note == ("precision='int8': this CPU has no int8 dot-product instructions "
                                         "(avx512_vnni or avx_vnni or amx_int8); running fp32 (exact)")


@pytest.mark.openvino
def test_openvino_f32_is_exact_on_every_stream_and_auto_streams_are_openvinos_number(sample_pair):
    from dmn_runtime.backends.openvino_session import OpenVinoSession

    small = [image[:96, :128] for image in sample_pair]
    exact = load_model("kitti2015", provider="cpu", **EXACT).predict(*small)
    model = load_model("kitti2015", backend="openvino", precision="fp32", streams=2, threads=2)
    assert (model.backend, model.precision, model.streams) == ("openvino", "fp32", 2)
    for stream in (1, 0):
        assert check_accuracy(model.predict_batch([small[0]], [small[1]], stream=stream)[0], exact,
                              "OpenVINO f32").max_px < 1e-3
    session = OpenVinoSession(bundled_file("kitti2015"), precision="fp32", streams=None)
    [probe] = session._compiled[1]  # the first compile (THROUGHPUT, OpenVINO's number of streams) fixed it
    assert session.streams == probe.get_property("OPTIMAL_NUMBER_OF_INFER_REQUESTS") >= 1


@pytest.mark.openvino
@pytest.mark.onnx
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="sigaltstack as Linux lays it out")
def test_openvinos_cpu_plugin_leaves_the_threads_signal_stack_as_it_was(edited_model):
    """The plugin gave the thread a stack of its own and freed it with itself: after two Cores freed out of order,
    a Ctrl-C handled on the freed stack was a segmentation fault (it ended the test suite)."""
    from dmn_runtime.backends.openvino_session import OpenVinoSession

    before = signal_stack()
    kept = OpenVinoSession(bundled_file("kitti2015"), precision="fp32")  # the first Core's plugin loads
    with pytest.raises(ModelError):
        OpenVinoSession(edited_model("half_size"), precision="fp32")  # a second, refused after compiling
    assert signal_stack() == before
    del kept


@pytest.mark.openvino
@pytest.mark.parametrize("name, file, precision, shape", [
    ("sintel", "onnx", "fp32", (1, 3, 436, 1024)),  # dmn-bench --res 1024x436
    ("kitti2015", "onnx", "fp32", (2, 1, 37, 51)),  # gray, a batch, sides that are no multiple of 8
    ("sintel", "int8", "int8", (1, 3, 40, 56)),     # the quantized graph
])
def test_the_multiply_adds_come_from_the_sessions_own_graph_with_onnx_runtimes_figures(name, file, precision, shape):
    from dmn_runtime.backends.flops import node_macs
    from dmn_runtime.backends.openvino_session import OpenVinoSession

    path = bundled_file(name, file)
    assert OpenVinoSession(path, precision=precision).macs(shape) == node_macs(path, *shape)


@pytest.mark.parametrize("text, reason", [
    ("Exception from src/inference/src/cpp/infer_request.cpp:224:\nParameterMismatch: Can not clone with new dims.\n\n",
     "ParameterMismatch: Can not clone with new dims."),
    ("Exception from src/inference/src/cpp/core.cpp:117:\nException from src/inference/src/dev/plugin.cpp:54:\n"
     "can't alloc\n\n", "out of memory (can't alloc)"),
    ("", "RuntimeError"),
])
def test_an_openvino_failure_is_told_by_its_last_line_and_memory_named(monkeypatch, text, reason):
    from dmn_runtime.backends.openvino_session import _reason
    from dmn_runtime.validation import memory

    monkeypatch.setattr(memory, "ADDRESS_SPACE_LIMIT", None)  # no `ulimit -v` here
    assert _reason(RuntimeError(text)) == reason


@pytest.mark.openvino  # installed, but its library not mapped
def test_openvino_that_cannot_be_mapped_for_want_of_memory_is_an_input_error_naming_memory(monkeypatch):
    import builtins

    real_import = builtins.__import__
    so = "/venv/lib/python3.11/site-packages/openvino/_pyopenvino.so"

    def low_memory_import(name, *args, **kwargs):
        if name == "openvino":
            raise ImportError(f"{so}: failed to map segment from shared object", name="openvino._pyopenvino", path=so)
        return real_import(name, *args, **kwargs)

    monkeypatch.delitem(sys.modules, "openvino", raising=False)
    monkeypatch.setattr(builtins, "__import__", low_memory_import)
    monkeypatch.setattr("dmn_runtime.validation.memory.limit_note", lambda: "")
    with pytest.raises(InputError) as raised:
        load_model("kitti2015", backend="openvino")
    assert str(raised.value) == "not enough memory to load openvino (failed to map segment from shared object)"
