import hashlib
import json
import os

import numpy as np
import onnx
import onnxruntime
import pytest
from click.testing import CliRunner

from dmn_export.cli import quantize_command
from dmn_export.quantization.quantize import (QuantizationError, check_options, conv_macs, conv_nodes,
                                              default_fp32_nodes, node_sensitivity, quantize_model, read_fp32_model,
                                              select_int8_nodes, synthetic_calibration)
from dmn_runtime.contract import ModelMetadata
from dmn_runtime.errors import InputError
from dmn_runtime.io.images import write_image
from dmn_runtime.registry import bundled_file

from ...synthetic import render_stereo_pair

# The gray bundled model, calibrated on two procedural scenes at 64x48: quick, and enough to check the graph.
SOURCE = bundled_file("synthetic")
# The fast graph's head 1x1 conv and its sub-pixel upsampling convs (docs/PERFORMANCE.md, the per-node sweep).
FAST_FP32 = ("node_conv2d_14", "node_conv2d_15", "node_conv2d_16", "node_conv2d_17", "node_conv2d_18",
             "node_conv2d_19")


@pytest.fixture(scope="module")
def calibration():
    return synthetic_calibration(1, 2, 64, 48, 16.0, seed=3)


@pytest.fixture(scope="module")
def quantized(tmp_path_factory, calibration):
    path = tmp_path_factory.mktemp("int8") / "synthetic.int8.onnx"
    return path, quantize_model(SOURCE, path, calibration)


def _properties(path) -> dict[str, str]:
    return {entry.key: entry.value for entry in onnx.load(str(path)).metadata_props}


def test_the_calibration_scenes_follow_the_seed():
    first, again, other = (synthetic_calibration(3, 2, 32, 16, 8.0, seed=seed) for seed in (5, 5, 6))
    assert [pair[0].shape for pair in first.inputs] == [(1, 3, 16, 32)] * 2
    assert all(np.array_equal(a[0], b[0]) for a, b in zip(first.inputs, again.inputs))
    assert not np.array_equal(first.inputs[0][0], other.inputs[0][0])
    assert first.provenance == {"source": "synthetic (dmn_export.training.synthetic_stereo)", "count": 2, "size": "32x16",
                                "seed": 5, "max_disparity": 8.0}


def test_the_int8_model_carries_its_precision_and_calibration(quantized):
    path, report = quantized
    properties = _properties(path)
    fp32 = ModelMetadata.from_properties(_properties(SOURCE), "fp32")
    meta = ModelMetadata.from_properties(properties, str(path))
    assert meta.precision == "int8"
    # all of the fp32 model's metadata but its bf16 stages, which describe the fp32 graph
    assert meta.to_dict() == {**{key: value for key, value in fp32.to_dict().items() if key != "bf16_stages"},
                              "precision": "int8", "calibration": meta.calibration}
    calibration = json.loads(meta.calibration)
    assert calibration == {
        "source": "synthetic (dmn_export.training.synthetic_stereo)", "count": 2, "size": "64x48", "seed": 3,
        "max_disparity": 16.0, "method": "minmax", "per_channel": True, "weights": "int8",
        "activations": "uint8 (Conv inputs; Conv outputs stay fp32)", "fp32_nodes": list(FAST_FP32),
        "fp32_sha256": hashlib.sha256(SOURCE.read_bytes()).hexdigest(), "onnxruntime": onnxruntime.__version__}
    assert report.fp32_nodes == FAST_FP32
    assert len(report.quantized_nodes) == len(conv_nodes(onnx.load(str(SOURCE)))) - len(FAST_FP32)


def test_the_int8_graph_keeps_the_contract_signature_and_the_fp32_nodes(quantized):
    path, _ = quantized
    proto = onnx.load(str(path))
    assert proto.ir_version == 9
    types = {node.op_type for node in proto.graph.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= types
    initializers = {entry.name for entry in proto.graph.initializer}
    kept = [node for node in proto.graph.node if node.name in FAST_FP32]
    assert len(kept) == len(FAST_FP32) and all(node.input[1] in initializers for node in kept)
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    shapes = {value.name: value.shape for value in (*session.get_inputs(), *session.get_outputs())}
    assert all(len(shape) == 4 and shape[1] == 1 and all(isinstance(dim, str) for dim in (shape[0], *shape[2:]))
               for shape in shapes.values())


@pytest.mark.parametrize("options, message", [
    ({"method": "mse"}, "'mse': unknown calibration method (choose from minmax, entropy, percentile)"),
    ({"fp32_nodes": ("node_nope",)}, "node_nope: not a Conv node of this graph (its Conv nodes: node_conv2d, "),
    ({"fp32_nodes": "all"}, "every Conv node is kept fp32: nothing to quantize"),
])
def test_bad_options_are_refused_before_any_file_is_written(tmp_path, calibration, options, message):
    if options.get("fp32_nodes") == "all":
        options = {"fp32_nodes": conv_nodes(onnx.load(str(SOURCE)))}
    with pytest.raises(QuantizationError) as error:
        quantize_model(SOURCE, tmp_path / "q.onnx", calibration, **options)
    assert str(error.value).startswith(message)
    assert list(tmp_path.iterdir()) == []


def test_a_graph_without_conv_nodes_is_named_for_that():
    """It was told 'every Conv node is kept fp32' (D9)."""
    from onnx import TensorProto, helper

    value = helper.make_tensor_value_info
    graph = helper.make_graph([helper.make_node("Add", ["left", "right"], ["disparity"], name="add")], "add",
                              [value(name, TensorProto.FLOAT, [1, 1, 8, 8]) for name in ("left", "right")],
                              [value("disparity", TensorProto.FLOAT, [1, 1, 8, 8])])
    with pytest.raises(QuantizationError) as error:
        check_options(helper.make_model(graph), "minmax", ())
    assert str(error.value) == ("the graph has no Conv node: nothing to quantize (dmn-quantize quantizes the "
                                "convolutions of a DenseMapNet model dmn-export wrote)")


def test_an_int8_model_or_a_calibration_of_other_channels_is_refused(tmp_path, quantized, calibration):
    path, _ = quantized
    with pytest.raises(QuantizationError, match=r"already quantized \(int8\); start from the fp32 model"):
        quantize_model(path, tmp_path / "q.onnx", calibration)
    with pytest.raises(QuantizationError, match=r"calibration inputs have 3 channel\(s\), the model takes 1"):
        quantize_model(SOURCE, tmp_path / "q.onnx", synthetic_calibration(3, 1, 32, 16, 8.0))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("arguments, message", [
    ((0, 32, 16, 8.0), "calibration count must be >= 1 and <= 10000, got 0"),
    ((1.5, 32, 16, 8.0), "calibration count must be a whole number, got 1.5"),
    ((1, 4, 16, 8.0), "calibration size 4x16 is below the model's minimum of 8x8"),
    ((1, 32, 16, float("nan")), "calibration max disparity must be a finite number, got nan"),
    ((1, 32, 16, 1e39), "calibration max disparity must be >= 0.00390625 and <= 1e+06, got 1e+39"),
])
def test_bad_calibration_settings_are_refused(arguments, message):
    with pytest.raises(InputError) as error:
        synthetic_calibration(3, *arguments)
    assert str(error.value) == message


@pytest.mark.parametrize("count, size, message", [
    (1, (100_000, 100_000), "100000x100000 needs about 3725.3 GiB for inference, more than the 1.0 GiB available; "
                            "use a smaller --calibration-size or --calibration-count"),
    (10_000, (448, 256), "448x256 x 10000 needs about 427.2 GiB for inference, more than the 1.0 GiB available; use "
                         "a smaller --calibration-size or --calibration-count"),
])
def test_a_calibration_set_beyond_the_memory_is_refused_before_it_is_made(monkeypatch, count, size, message):
    monkeypatch.setattr("dmn_runtime.validation.memory.available_memory", lambda: 2 ** 30)
    with pytest.raises(InputError) as error:
        synthetic_calibration(3, count, *size, 8.0)
    assert str(error.value) == message


def test_node_sensitivity_quantizes_one_node_at_a_time(calibration):
    rows = node_sensitivity(SOURCE, calibration, calibration, nodes=("node_conv2d", "node_conv2d_15"))
    assert [row[0] for row in rows] == ["node_conv2d", "node_conv2d_15"]
    assert all(mean > 0 and 0 <= off <= 1 for _, mean, off in rows)


def test_the_source_folder_is_left_as_it_was(tmp_path, calibration):
    source = tmp_path / "source" / "m.onnx"
    source.parent.mkdir()
    source.write_bytes(SOURCE.read_bytes())
    quantize_model(source, tmp_path / "m.int8.onnx", calibration)
    assert list(source.parent.iterdir()) == [source]  # no '-inferred.onnx' of the quantizer beside it


def test_conv_macs_count_every_conv_node():
    macs = conv_macs(SOURCE, 1)
    assert set(macs) == set(conv_nodes(onnx.load(str(SOURCE))))
    assert macs["node_conv2d_1"] == 64 * 64 * 32 * 2 * 5 * 5  # full resolution, 32 out, 2 gray views in, 5x5


@pytest.mark.parametrize("mean_limit, expected", [(float("inf"), ("node_conv2d", "node_conv2d_1")), (0.0, ())])
def test_select_keeps_the_nodes_within_the_limits(calibration, mean_limit, expected):
    others = tuple(name for name in conv_nodes(onnx.load(str(SOURCE))) if name not in ("node_conv2d", "node_conv2d_1"))
    chosen = select_int8_nodes(SOURCE, calibration, calibration, mean_limit=mean_limit, off_limit=1.0,
                               fp32_nodes=others)
    assert chosen == expected


def test_dmn_quantize_writes_an_int8_model(tmp_path):
    result = CliRunner().invoke(quantize_command, ["synthetic", str(tmp_path / "s.onnx"), "--calibration-count", "1",
                                                   "--calibration-size", "48x32", "--method", "percentile"])
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith(f"{tmp_path / 's.onnx'}: synthetic int8, 20 Conv nodes quantized, 6 kept fp32; "
                                    "calibrated on synthetic (dmn_export.training.synthetic_stereo) (1 at 48x32, percentile)")
    assert json.loads(_properties(tmp_path / "s.onnx")["calibration"])["method"] == "percentile"


def test_dmn_quantize_refuses_a_calibration_beyond_the_memory_in_one_line(tmp_path, monkeypatch):
    monkeypatch.setattr("dmn_runtime.validation.memory.available_memory", lambda: 2 ** 30)
    result = CliRunner().invoke(quantize_command, ["synthetic", str(tmp_path / "q.onnx"), "--calibration-count", "1",
                                                   "--calibration-size", "100000x100000"])
    assert (result.exit_code, result.output) == (1, "error: 100000x100000 needs about 3725.3 GiB for inference, more "
                                                    "than the 1.0 GiB available; use a smaller --calibration-size or "
                                                    "--calibration-count\n")
    assert list(tmp_path.iterdir()) == []


def test_dmn_quantize_calibrates_on_a_list_of_your_pairs(tmp_path):
    for number in range(2):
        left, right, _ = render_stereo_pair(64, 48, seed=number)
        write_image(tmp_path / f"l{number}.png", left), write_image(tmp_path / f"r{number}.png", right)
    (tmp_path / "pairs.txt").write_text("l0.png r0.png\nl1.png r1.png  # second\n")
    result = CliRunner().invoke(quantize_command, ["synthetic", str(tmp_path / "s.onnx"), "--calibration-size",
                                                   "48x32", "--calibration-list", str(tmp_path / "pairs.txt")])
    assert result.exit_code == 0, result.output
    calibration = json.loads(_properties(tmp_path / "s.onnx")["calibration"])
    assert (calibration["source"], calibration["count"], calibration["size"]) == (
        f"pairs ({tmp_path / 'pairs.txt'})", 2, "48x32")
    refused = CliRunner().invoke(quantize_command, ["synthetic", str(tmp_path / "t.onnx"), "--calibration-count",
                                                    "3", "--calibration-list", str(tmp_path / "pairs.txt")])
    assert (refused.exit_code, refused.stderr) == (
        1, "error: --calibration-count sets the procedural scenes: your pairs are all used\n")


def test_dmn_quantize_refuses_a_calibration_pair_of_two_sizes_naming_its_line(tmp_path):
    for name, (width, height) in (("l", (64, 48)), ("r", (128, 96))):
        write_image(tmp_path / f"{name}.png", render_stereo_pair(width, height, seed=0)[0])
    (tmp_path / "pairs.txt").write_text("l.png r.png\n")
    result = CliRunner().invoke(quantize_command, ["synthetic", str(tmp_path / "s.onnx"), "--calibration-size",
                                                   "48x32", "--calibration-list", str(tmp_path / "pairs.txt")])
    assert (result.exit_code, result.stderr) == (1, f"error: {tmp_path / 'pairs.txt'}:1: left is 64x48 but right is "
                                                    "128x96\n")
    assert not (tmp_path / "s.onnx").exists()


def test_dmn_quantize_of_a_model_stored_with_external_data_writes_one_int8_file(tmp_path):
    (tmp_path / "m").mkdir()
    onnx.save(onnx.load(str(SOURCE)), str(tmp_path / "m" / "m.onnx"), save_as_external_data=True,
              location="m.data")
    result = CliRunner().invoke(quantize_command, [str(tmp_path / "m" / "m.onnx"), str(tmp_path / "s.onnx"),
                                                   "--calibration-count", "1", "--calibration-size", "48x32"])
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith(f"{tmp_path / 's.onnx'}: synthetic int8, 20 Conv nodes quantized")
    assert sorted(path.name for path in tmp_path.iterdir()) == ["m", "s.onnx"]  # the weights inside
    assert sorted(path.name for path in (tmp_path / "m").iterdir()) == ["m.data", "m.onnx"]


def test_dmn_quantize_int8_nodes_quantizes_only_those(tmp_path):
    result = CliRunner().invoke(quantize_command, ["synthetic", str(tmp_path / "s.onnx"), "--calibration-count", "1",
                                                   "--calibration-size", "48x32", "--int8-node", "node_conv2d"])
    assert result.exit_code == 0, result.output
    assert "1 Conv nodes quantized, 25 kept fp32" in result.stdout
    fp32_nodes = json.loads(_properties(tmp_path / "s.onnx")["calibration"])["fp32_nodes"]
    assert fp32_nodes == [name for name in conv_nodes(onnx.load(str(SOURCE))) if name != "node_conv2d"]


@pytest.mark.parametrize("arguments, message", [
    (["synthetic", "{tmp}/q.txt"], "error: {tmp}/q.txt: ONNX output must end in .onnx\n"),
    (["nope", "{tmp}/q.onnx"], "error: nope: neither a bundled model (driving, flying, monkaa, sintel, kitti2015, "
                               "synthetic) nor an existing file\n"),
    (["synthetic", "{tmp}/q.onnx", "--calibration-size", "48by32"],
     "error: --calibration-size must be WIDTHxHEIGHT (e.g. 1024x436), got '48by32'\n"),
    (["synthetic", "{tmp}/q.onnx", "--calibration-size", "4x32"],
     "error: --calibration-size 4x32 is below the model's minimum of 8x8\n"),
    (["synthetic", "{tmp}/q.onnx", "--calibration-list", "{tmp}/pairs.txt", "--calibration-left", "{tmp}"],
     "error: --calibration-list or --calibration-left/--calibration-right, not both\n"),
    (["synthetic", "{tmp}/q.onnx", "--calibration-left", "{tmp}"],
     "error: --calibration-left and --calibration-right go together\n"),
    (["synthetic", "{tmp}/q.onnx", "--calibration-left", "{samples}", "--calibration-right", "{samples}"],
     "error: {samples}/left.png: the bundled sample is an evaluation pair, not calibration data\n"),
    (["synthetic", "{tmp}/q.onnx", "--fp32-node", "node_nope"],
     "error: node_nope: not a Conv node of this graph (its Conv nodes: "),
    (["synthetic", "{tmp}/q.onnx", "--int8-node", "node_nope"],
     "error: node_nope: not a Conv node of this graph (its Conv nodes: "),
    (["synthetic", "{tmp}/q.onnx", "--int8-node", "node_conv2d", "--select"],
     "error: --int8-node names the nodes to quantize: not with --fp32-node or --select\n"),
    (["{tmp}/nothing.onnx", "{tmp}/q.onnx"], "error: {tmp}/nothing.onnx: neither a bundled model "),
    (["{tmp}/fifo.onnx", "{tmp}/q.onnx"], "error: {tmp}/fifo.onnx: is a FIFO, not a regular file\n"),
    (["/dev/null", "{tmp}/q.onnx"], "error: /dev/null: is a device, not a regular file\n"),
    (["synthetic", "{tmp}/q.onnx", "--calibration-list", "{tmp}/fifo.onnx"],
     "error: {tmp}/fifo.onnx: is a FIFO, not a regular file\n"),
])
def test_dmn_quantize_refuses_bad_input_in_one_line(tmp_path, arguments, message):
    os.mkfifo(tmp_path / "fifo.onnx")
    samples = bundled_file("synthetic").parent.parent / "samples"
    fill = {"tmp": tmp_path, "samples": samples}
    result = CliRunner().invoke(quantize_command, [argument.format(**fill) for argument in arguments])
    assert result.exit_code == 1
    assert result.stderr.startswith(message.format(**fill)) and result.stderr.count("\n") == 1
    assert not (tmp_path / "q.onnx").exists()


def test_a_file_that_is_not_onnx_is_one_line(tmp_path):
    (tmp_path / "broken.onnx").write_text("junk")
    with pytest.raises(QuantizationError) as error:
        read_fp32_model(tmp_path / "broken.onnx")
    assert str(error.value).startswith(f"{tmp_path / 'broken.onnx'}: not an ONNX model (")


def _write_calibration_pairs(folder):
    for side in ("l", "r"):
        (folder / side).mkdir()
    for number in range(2):
        left, right, _ = render_stereo_pair(64, 48, seed=number)
        write_image(folder / "l" / f"{number}.png", left), write_image(folder / "r" / f"{number}.png", right)


@pytest.mark.parametrize("model, output, extra, message", [
    ("{tmp}/m.onnx", "{tmp}/m.onnx", [], "{tmp}/m.onnx (ONNX): is the input {tmp}/m.onnx (MODEL); it would be "
                                         "overwritten"),
    ("{tmp}/m.onnx", "{tmp}/link.onnx", [], "{tmp}/link.onnx (ONNX): is the input {tmp}/m.onnx (MODEL); it would be "
                                            "overwritten"),
    ("synthetic", str(SOURCE), [], f"{SOURCE} (ONNX): is the input {SOURCE} (MODEL); it would be overwritten"),
    ("{tmp}/m.onnx", "{tmp}/l/q.onnx", ["--calibration-left", "{tmp}/l", "--calibration-right", "{tmp}/r"],
     "{tmp}/l/q.onnx (ONNX): lies inside the input folder {tmp}/l (--calibration-left)"),
])
def test_dmn_quantize_never_writes_onto_or_into_what_it_reads(tmp_path, model, output, extra, message):
    (tmp_path / "m.onnx").write_bytes(SOURCE.read_bytes())
    (tmp_path / "link.onnx").symlink_to(tmp_path / "m.onnx")
    _write_calibration_pairs(tmp_path)
    before = {path: path.read_bytes() for path in (SOURCE, tmp_path / "m.onnx")}
    arguments = [argument.format(tmp=tmp_path) for argument in (model, output, *extra)]
    result = CliRunner().invoke(quantize_command, [*arguments, "--calibration-size", "48x32"])
    assert (result.exit_code, result.stderr) == (1, f"error: {message.format(tmp=tmp_path)}\n")
    assert {path: path.read_bytes() for path in before} == before
    assert not (tmp_path / "l" / "q.onnx").exists()


def _conv_graph(weights: list[tuple[str, str]]):
    """A chain of 1x1 Conv nodes (node name, weight name) over a [1, 1, 8, 8] input."""
    value = onnx.helper.make_tensor_value_info
    nodes, inits, previous = [], [], "left"
    for index, (name, weight) in enumerate(weights):
        inits.append(onnx.helper.make_tensor(weight, onnx.TensorProto.FLOAT, [1, 1, 1, 1], [1.0]))
        output = "disparity" if index == len(weights) - 1 else f"t{index}"
        nodes.append(onnx.helper.make_node("Conv", [previous, weight], [output], name=name))
        previous = output
    graph = onnx.helper.make_graph(nodes, "g", [value("left", onnx.TensorProto.FLOAT, [1, 1, 8, 8])],
                                   [value("disparity", onnx.TensorProto.FLOAT, [1, 1, 8, 8])], inits)
    return onnx.helper.make_model(graph)


# dmn-export --plain's graph: the head's 1x1 conv and refine by their modules' weights, not left_skip (its node
# names are the fast graph's for other layers); dmn-adapt's: its base (the fast graph) under base/, and its head.
PLAIN = [("node_conv2d_13", "network.dense_blocks.3.conv.weight"), ("node_conv2d_14", "network.head_squeeze.weight"),
         ("node_conv2d_15", "network.left_skip.weight"), ("node_conv2d_16", "network.refine.weight")]
ADAPTED = [("base/node_conv2d_14", "base/network.head_weight"),
           ("base/node_conv2d_15", "base/network.refine_upsampled.weight_0"),
           ("base/node_conv2d_21", "base/network.refine_full"), ("head/Conv_3", "head/weight_0")]


@pytest.mark.parametrize("weights, expected", [
    (PLAIN, ("node_conv2d_14", "node_conv2d_16")),
    (ADAPTED, ("base/node_conv2d_14", "base/node_conv2d_15", "head/Conv_3")),
])
def test_the_default_fp32_nodes_follow_the_layers_in_every_graph_the_project_writes(weights, expected):
    assert default_fp32_nodes(_conv_graph(weights)) == expected


def test_the_default_fp32_nodes_of_the_fast_graph_are_its_six_measured_ones():
    assert default_fp32_nodes(onnx.load(str(SOURCE))) == FAST_FP32


def test_conv_nodes_without_names_are_refused_in_words():
    with pytest.raises(QuantizationError) as error:
        check_options(_conv_graph([("", "w0"), ("b", "w1")]), "minmax", ())
    assert str(error.value) == ("1 of the graph's 2 Conv nodes have no name, and the quantizer picks nodes by name; "
                                "name them (or export the model with dmn-export)")


def test_an_adapted_models_base_graph_quantizes_with_its_defaults(tmp_path, calibration):
    proto = onnx.load(str(SOURCE))
    graph, keep = proto.graph, {"left", "right", "disparity"}
    rename = lambda name: name if not name or name in keep else f"base/{name}"  # noqa: E731
    for node in graph.node:
        node.name = rename(node.name)
        node.input[:] = [rename(name) for name in node.input]
        node.output[:] = [rename(name) for name in node.output]
    for entry in (*graph.initializer, *graph.value_info):
        entry.name = rename(entry.name)
    onnx.save(proto, tmp_path / "adapted.onnx")
    report = quantize_model(tmp_path / "adapted.onnx", tmp_path / "adapted.int8.onnx", calibration)
    assert report.fp32_nodes == tuple(f"base/{name}" for name in FAST_FP32)
    assert len(report.quantized_nodes) == len(conv_nodes(proto)) - len(FAST_FP32)
