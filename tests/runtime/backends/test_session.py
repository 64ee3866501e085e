import numpy as np
import pytest

from dmn_runtime.backends.onnxruntime_session import OnnxRuntimeSession
from dmn_runtime.backends.session import PROBE_TOLERANCE, Port, Session, check_model, check_ports, check_probe
from dmn_runtime.contract import ModelMetadata
from dmn_runtime.errors import ModelError
from dmn_runtime.registry import CARDS, bundled_file

PROPERTIES = {"format_version": "1", "name": "x", "in_channels": "3", "max_disparity": "100",
              "max_disparity_source": "given", "max_disparity_certain": "true", "trained_on": "t",
              "native_resolution": "64x32", "input_normalization": "uint8 / 255 -> [0, 1]", "color_order": "RGB",
              "source_file": "x.h5", "source_sha256": "ab", "license": "MIT"}
METADATA = ModelMetadata.from_properties(PROPERTIES, "m.onnx")
SHAPE = ("n", 3, "h", "w")
INPUTS = [Port("left", "float32", SHAPE), Port("right", "float32", SHAPE)]
OUTPUT = Port("disparity", "float32", ("n", 1, "h", "w"))


def probed(metadata, inputs, outputs):
    """The frames check_model runs a model's probe on (a graph that outputs zeros)."""
    frames = []

    def run(left, right):
        frames.append((left, right))
        return {"disparity": np.zeros((left.shape[0], 1, *left.shape[2:]), np.float32)}
    check_model("m.onnx", metadata, inputs=inputs, outputs=outputs, run=run)
    return frames


@pytest.mark.parametrize("inputs, outputs, message", [
    pytest.param(INPUTS[:1], [OUTPUT], "graph has inputs ['left'] and outputs ['disparity'], expected left, right -> "
                                       "disparity (and optionally confidence)", id="one input"),
    pytest.param(INPUTS, [Port("depth", "float32", OUTPUT.shape)], "graph has inputs ['left', 'right'] and outputs "
                                                                   "['depth'], expected left, right -> disparity (and "
                                                                   "optionally confidence)", id="another output"),
    pytest.param(INPUTS, [OUTPUT, OUTPUT], "graph has inputs ['left', 'right'] and outputs ['disparity', "
                                           "'disparity'], expected left, right -> disparity (and optionally confidence)",
                 id="two outputs"),
    pytest.param(INPUTS, [OUTPUT, Port("confidence", "float32", ("n", 2, "h", "w"))],
                 "confidence has shape [n, 2, h, w], expected [N, 1, H, W] with symbolic N, H, W",
                 id="a two-channel confidence"),
    pytest.param(INPUTS, [Port("disparity", "int64", OUTPUT.shape)], "disparity is int64, expected float32",
                 id="int64 output"),
    pytest.param(INPUTS, [Port("disparity", "float16", OUTPUT.shape)], "disparity is float16, expected float32",
                 id="float16 output"),
    pytest.param([INPUTS[0], Port("right", "uint8", SHAPE)], [OUTPUT], "right is uint8, expected float32",
                 id="uint8 input"),
    pytest.param(INPUTS, [Port("disparity", "float32", ("n", 2, "h", "w"))],
                 "disparity has shape [n, 2, h, w], expected [N, 1, H, W] with symbolic N, H, W", id="two channels"),
    pytest.param(INPUTS, [Port("disparity", "float32", None)],
                 "disparity has shape of unknown rank, expected [N, 1, H, W] with symbolic N, H, W", id="no rank"),
    pytest.param([Port("left", "float32", (1, 3, "h", "w")), INPUTS[1]], [OUTPUT],
                 "left has shape [1, 3, h, w], expected [N, 3, H, W] with symbolic N, H, W", id="static batch"),
    pytest.param([Port("left", "float32", ("?", 1, "?", "?")), INPUTS[1]], [OUTPUT],
                 "left has shape [?, 1, ?, ?], expected [N, 3, H, W] with symbolic N, H, W", id="gray input"),
    pytest.param(INPUTS, [Port("disp\nparity", "float32", OUTPUT.shape)],
                 "graph has inputs ['left', 'right'] and outputs ['disp\\nparity'], expected left, right -> "
                 "disparity (and optionally confidence)", id="a newline in a name"),
])
def test_a_graph_that_does_not_declare_the_contract_is_refused(inputs, outputs, message):
    with pytest.raises(ModelError) as error:
        check_ports("m.onnx", METADATA, inputs, outputs)
    assert str(error.value) == f"m.onnx: {message}"


def test_the_contract_passes_with_unnamed_symbolic_dimensions():
    check_ports("m.onnx", METADATA, INPUTS, [Port("disparity", "float32", ("?", 1, "?", "?"))])


STATIC = ModelMetadata.from_properties({**PROPERTIES, "static_size": "24x16", "static_batch": "2"}, "m.onnx")
STATIC_INPUTS = [Port("left", "float32", (2, 3, 16, 24)), Port("right", "float32", (2, 3, 16, 24))]


def test_a_static_model_declares_the_shape_of_its_metadata_and_is_probed_at_it():
    [(left, right)] = probed(STATIC, STATIC_INPUTS, [Port("disparity", "float32", (2, 1, 16, 24))])
    assert left.shape == right.shape == (2, 3, 16, 24)


@pytest.mark.parametrize("inputs, output, message", [
    pytest.param(STATIC_INPUTS, Port("disparity", "float32", (2, 1, 16, 23)),
                 "disparity has shape [2, 1, 16, 23], expected [2, 1, 16, 24]", id="another width"),
    pytest.param([Port("left", "float32", (1, 3, 16, 24)), STATIC_INPUTS[1]], Port("disparity", "float32", (2, 1, 16, 24)),
                 "left has shape [1, 3, 16, 24], expected [2, 3, 16, 24]", id="another batch"),
    pytest.param(INPUTS, OUTPUT, "left has shape [n, 3, h, w], expected [2, 3, 16, 24]", id="symbolic"),
])
def test_a_static_model_whose_graph_is_not_fixed_at_its_metadatas_shape_is_refused(inputs, output, message):
    with pytest.raises(ModelError) as error:
        check_ports("m.onnx", STATIC, inputs, [output])
    assert str(error.value) == f"m.onnx: {message} (its metadata's static_batch and static_size)"


def probe_output(low: float, high: float, shape=(1, 1, 8, 8)) -> np.ndarray:
    """float32 ``shape`` array from ``low`` to ``high``."""
    return np.linspace(low, high, int(np.prod(shape)), dtype=np.float32).reshape(shape)


@pytest.mark.parametrize("output, message", [
    pytest.param(probe_output(0, 10, (1, 1, 4, 4)), "disparity is 1x1x4x4 for a 1x3x8x8 input, expected 1x1x8x8",
                 id="half size"),
    pytest.param(probe_output(0, 10, (1, 8, 8)), "disparity is 1x8x8 for a 1x3x8x8 input, expected 1x1x8x8",
                 id="no channel axis"),
    pytest.param(probe_output(0, np.nan), "disparity holds NaN or inf for a 1x3x8x8 input (broken weights?)",
                 id="nan"),
    pytest.param(probe_output(-1, 10), "disparity is -1 to 10 px for a 1x3x8x8 input, outside [0, 100] px of its "
                                       "metadata max_disparity (an edited scale?)", id="negative"),
    pytest.param(probe_output(0, 201), "disparity is 0 to 201 px for a 1x3x8x8 input, outside [0, 100] px of its "
                                       "metadata max_disparity (an edited scale?)", id="above the stored scale"),
])
def test_a_probe_output_outside_the_contract_is_refused(output, message):
    with pytest.raises(ModelError) as error:
        check_probe("m.onnx", METADATA, output, (1, 3, 8, 8))
    assert str(error.value) == f"m.onnx: {message}"


@pytest.mark.parametrize("high", [0.0, 100.0, 100.0 * (1 + PROBE_TOLERANCE)])
def test_a_probe_output_up_to_the_stored_scale_passes(high):
    check_probe("m.onnx", METADATA, probe_output(0, high), (1, 3, 8, 8))


def test_the_probe_is_the_smallest_input_in_the_models_channels():
    [(left, right)] = probed(METADATA, INPUTS, [OUTPUT])
    assert all((frame.shape, frame.dtype, frame.any()) == ((1, 3, 8, 8), np.float32, False) for frame in (left, right))


def openvino_session(path):
    from dmn_runtime.backends.openvino_session import OpenVinoSession

    # Built directly: OpenVINO runs the model (in f32) also where the CPU lacks bf16 instructions.
    return OpenVinoSession(path, precision="bf16")


BACKENDS = {"onnxruntime": OnnxRuntimeSession, "openvino": openvino_session}
BACKEND_NAMES = ["onnxruntime", pytest.param("openvino", marks=pytest.mark.openvino)]
RANGE = "must be >= 0.00390625 and <= 1e+06"


@pytest.mark.parametrize("backend", BACKEND_NAMES)
def test_both_sessions_are_sessions(backend):
    assert isinstance(BACKENDS[backend](bundled_file("kitti2015")), Session)


@pytest.mark.openvino
@pytest.mark.parametrize("name, precision", [
    *((card.name, "bf16") for card in CARDS.values() if card.bf16_stages),
    *((card.name, "int8") for card in CARDS.values() if card.int8)])
def test_every_bundled_reduced_precision_passes_the_check_at_load(name, precision):
    from dmn_runtime.backends.openvino_session import OpenVinoSession

    session = OpenVinoSession(bundled_file(name, "int8" if precision == "int8" else "onnx"), precision=precision)
    assert (session.metadata.name, session.precision, session.provider) == (name, precision, "cpu")


@pytest.mark.parametrize("backend", BACKEND_NAMES)
@pytest.mark.parametrize("edit, message", [
    ("int64", "disparity is int64, expected float32"),
    ("float16", "disparity is float16, expected float32"),
    ("half_size", "disparity is 1x1x4x4 for a 1x1x8x8 input, expected 1x1x8x8"),
    ("max_disparity_3", "disparity is 51.3 to 65 px for a 1x1x8x8 input, outside [0, 3] px of its metadata "
                        "max_disparity (an edited scale?)"),
    ("max_disparity_1e-30", f"metadata: max_disparity {RANGE}, got 1e-30"),
    ("max_disparity_1e38", f"metadata: max_disparity {RANGE}, got 1e+38"),
])
@pytest.mark.onnx
def test_an_edited_model_is_refused_at_load_in_one_line_naming_the_field(edited_model, backend, edit, message):
    path = edited_model(edit)
    with pytest.raises(ModelError) as error:
        BACKENDS[backend](path)
    assert str(error.value) == f"{path}: {message}"


@pytest.mark.onnx
def test_a_model_path_with_a_newline_is_named_on_one_line(edited_model, tmp_path):
    path = edited_model("max_disparity_3").rename(tmp_path / "bad\nname.onnx")
    with pytest.raises(ModelError) as error:
        OnnxRuntimeSession(path)
    assert str(error.value).startswith(f"{tmp_path}/bad\\nname.onnx: disparity is 51.3 to 65 px")
