import dataclasses
import math

from ..helpers import onnx
import pytest

from dmn_runtime.contract import REQUIRED, ModelMetadata, Stage, bf16_stages_json
from dmn_runtime.errors import ModelError
from dmn_runtime.registry import bundled_file

# Written by hand: the schema as docs/MODELS.md states it.
EXPECTED_REQUIRED = ("format_version", "name", "in_channels", "max_disparity", "max_disparity_source",
                     "max_disparity_certain", "trained_on", "native_resolution", "input_normalization",
                     "color_order", "source_file", "source_sha256", "license")
PROPERTIES = {"format_version": "1", "name": "x", "in_channels": "3", "max_disparity": "192.5",
              "max_disparity_source": "given", "max_disparity_certain": "false", "trained_on": "t",
              "native_resolution": "64x32", "input_normalization": "uint8 / 255 -> [0, 1]", "color_order": "RGB",
              "source_file": "x.h5", "source_sha256": "ab", "license": "MIT"}


def test_required_keys_are_the_documented_schema():
    assert REQUIRED == EXPECTED_REQUIRED


def test_properties_round_trip_with_their_types():
    meta = ModelMetadata.from_properties(PROPERTIES, "m.onnx")
    assert (meta.in_channels, meta.max_disparity, meta.max_disparity_certain) == (3, 192.5, False)
    assert (meta.training_config, meta.training_steps, meta.init_sha256, meta.graph) == (None, None, None, None)
    assert (meta.precision, meta.calibration) == (None, None)  # absent = fp32
    assert meta.to_properties() == PROPERTIES
    assert ModelMetadata.from_dict(meta.to_dict(), "m.pt") == meta


def test_training_provenance_travels_from_the_pt_dict_to_onnx_properties_and_back():
    values = {**ModelMetadata.from_properties(PROPERTIES, "m").to_dict(),
              "training_config": '{"steps": 10, "lr": 0.001}', "training_steps": 10, "init_sha256": ""}
    meta = ModelMetadata.from_dict(values, "m.pt")
    properties = meta.to_properties()
    assert (properties["training_config"], properties["training_steps"], properties["init_sha256"]) == (
        '{"steps": 10, "lr": 0.001}', "10", "")
    assert ModelMetadata.from_properties(properties, "m.onnx") == meta


def test_quantization_provenance_round_trips_through_onnx_properties():
    calibration = '{"source": "synthetic", "count": 4, "method": "minmax", "fp32_nodes": ["node_conv2d_14"]}'
    properties = {**PROPERTIES, "precision": "int8", "calibration": calibration}
    meta = ModelMetadata.from_properties(properties, "m.int8.onnx")
    assert (meta.precision, meta.calibration) == ("int8", calibration)
    assert meta.to_properties() == properties


@pytest.mark.parametrize("missing", ["max_disparity_certain", "format_version", "license"])
def test_every_required_key_is_required(missing):
    properties = {key: value for key, value in PROPERTIES.items() if key != missing}
    with pytest.raises(ModelError) as error:
        ModelMetadata.from_properties(properties, "m.onnx")
    assert str(error.value) == f"m.onnx: not a DenseMapNet model: metadata lacks {missing}"


@pytest.mark.parametrize("change, message", [
    ({"format_version": "2"}, "metadata: format version 2 is not supported (this reads 1)"),
    ({"max_disparity": "abc"}, "metadata max_disparity='abc' is not a float"),
    ({"max_disparity": "inf"}, "metadata: max_disparity must be a finite number, got inf"),
    ({"max_disparity": "nan"}, "metadata: max_disparity must be a finite number, got nan"),
    ({"max_disparity": "-3"}, "metadata: max_disparity must be >= 0.00390625 and <= 1e+06, got -3"),
    ({"max_disparity": "1e-30"}, "metadata: max_disparity must be >= 0.00390625 and <= 1e+06, got 1e-30"),
    ({"max_disparity": "1e38"}, "metadata: max_disparity must be >= 0.00390625 and <= 1e+06, got 1e+38"),
    ({"in_channels": "4"}, "metadata: in_channels must be 1 or 3, got 4"),
    ({"in_channels": "3.0"}, "metadata in_channels='3.0' is not a int"),
    ({"max_disparity_certain": "yes"}, "metadata max_disparity_certain='yes' is not a bool"),
    ({"training_steps": "-1"}, "metadata: training_steps must be >= 0, got -1"),
    ({"training_config": "{oops"}, "metadata: training_config is not JSON"),
    ({"training_config": "[1]"}, "metadata: training_config is not a JSON object"),
    ({"precision": "int4", "calibration": "{}"},
     "metadata: precision must be one of int8 (absent = fp32), got 'int4'"),
    ({"precision": "int8"}, "metadata: precision and calibration go together (a quantized model carries both)"),
    ({"calibration": "{}"}, "metadata: precision and calibration go together (a quantized model carries both)"),
    ({"precision": "int8", "calibration": "{oops"}, "metadata: calibration is not JSON (or holds NaN or Infinity)"),
    ({"precision": "int8", "calibration": '{"count": NaN}'},
     "metadata: calibration is not JSON (or holds NaN or Infinity)"),
    ({"precision": "int8", "calibration": '["minmax"]'}, "metadata: calibration is not a JSON object"),
    ({"static_size": "64x32"}, "metadata: static_size and static_batch go together (a static model carries both)"),
    ({"static_batch": "1"}, "metadata: static_size and static_batch go together (a static model carries both)"),
    ({"static_size": "64", "static_batch": "1"},
     "metadata: static_size must be WIDTHxHEIGHT (e.g. 1024x436), got '64'"),
    ({"static_size": "64x4", "static_batch": "1"}, "metadata: static_size 64x4 is below the model's minimum of 8x8"),
    ({"static_size": "64x32", "static_batch": "0"}, "metadata: static_batch must be 1 to 256, got 0"),
    ({"static_size": "64x32", "static_batch": "257"}, "metadata: static_batch must be 1 to 256, got 257"),
    ({"static_size": "64x32", "static_batch": "2.0"}, "metadata static_batch='2.0' is not a int"),
])
def test_metadata_values_are_checked(change, message):
    with pytest.raises(ModelError) as error:
        ModelMetadata.from_properties({**PROPERTIES, **change}, "m.onnx")
    assert str(error.value) == f"m.onnx: {message}"


@pytest.mark.parametrize("change, message", [
    ({"max_disparity": math.inf}, "max_disparity must be a finite number, got inf"),
    ({"max_disparity": 1e7}, "max_disparity must be >= 0.00390625 and <= 1e+06, got 1e+07"),
    ({"in_channels": True}, "in_channels must be int, got True"),
    ({"max_disparity_certain": 1}, "max_disparity_certain must be bool, got 1"),
    ({"training_steps": 2.5}, "training_steps must be int, got 2.5"),
])
def test_pt_dict_values_are_checked(change, message):
    values = {**ModelMetadata.from_properties(PROPERTIES, "m").to_dict(), **change}
    with pytest.raises(ModelError) as error:
        ModelMetadata.from_dict(values, "m.pt")
    assert str(error.value) == f"m.pt: metadata: {message}"


@pytest.mark.onnx
@pytest.mark.parametrize("name", ["driving", "kitti2015"])
def test_the_bundled_models_carry_the_schema_and_no_training_provenance(name):
    properties = {p.key: p.value for p in onnx.load(bundled_file(name)).metadata_props}
    meta = ModelMetadata.from_properties(properties, name)
    assert set(EXPECTED_REQUIRED) <= set(properties)
    assert dataclasses.replace(meta, graph=None).training_steps is None and meta.graph == "fast"


@pytest.mark.onnx
@pytest.mark.parametrize("name", ["driving", "flying", "monkaa", "sintel", "kitti2015"])
def test_the_bundled_models_are_written_at_the_contracts_ir_version_and_opset(name):
    from dmn_runtime.contract import ONNX_IR_VERSION, ONNX_OPSET

    proto = onnx.load(bundled_file(name))
    assert (proto.ir_version, [(o.domain, o.version) for o in proto.opset_import]) == (
        ONNX_IR_VERSION, [("", ONNX_OPSET)])


@pytest.mark.parametrize("stages, message", [
    ("[", "bf16_stages is not JSON"),
    ("[]", "bf16_stages is not a non-empty JSON list"),
    ('[{"precision": "int8", "inputs": ["left"], "outputs": ["disparity"]}]',
     "bf16_stages[0] is not {'precision': 'bf16' | 'fp32', 'inputs': [...], 'outputs': [...]}"),
    ('[{"precision": "bf16", "inputs": ["x"], "outputs": ["disparity"]}]',
     "bf16_stages[0] reads x, which no earlier stage writes"),
    ('[{"precision": "bf16", "inputs": ["left", "right"], "outputs": ["a"]}]',
     "bf16_stages: the last stage must write disparity alone"),
])
def test_bad_bf16_stages_are_refused(stages, message):
    with pytest.raises(ModelError) as error:
        ModelMetadata.from_properties({**PROPERTIES, "bf16_stages": stages}, "m.onnx")
    assert str(error.value) == f"m.onnx: metadata: {message}"


def test_a_static_model_carries_its_size_and_batch_and_a_dynamic_one_none():
    properties = {**PROPERTIES, "static_size": "64x32", "static_batch": "2"}
    meta = ModelMetadata.from_properties(properties, "m.onnx")
    assert (meta.static_size, meta.static_batch, meta.static_shape) == ("64x32", 2, (2, 32, 64))
    assert meta.to_properties() == properties
    assert ModelMetadata.from_properties(PROPERTIES, "m.onnx").static_shape is None


def test_bf16_stages_round_trip_through_their_json():
    stages = (Stage(False, ("left", "right"), ("a",)), Stage(True, ("a", "left"), ("disparity",)))
    metadata = ModelMetadata.from_properties({**PROPERTIES, "bf16_stages": bf16_stages_json(stages)}, "m.onnx")
    assert (metadata.stages("bf16"), metadata.stages("int8")) == (stages, None)


def test_a_quantized_model_carries_no_bf16_stages():
    stages = bf16_stages_json((Stage(True, ("left", "right"), ("disparity",)),))
    with pytest.raises(ModelError) as error:
        ModelMetadata.from_properties({**PROPERTIES, "precision": "int8", "calibration": "{}", "bf16_stages": stages},
                                      "m.onnx")
    assert str(error.value) == "m.onnx: metadata: an int8 model carries no bf16_stages (they describe an fp32 graph)"


def test_a_model_named_with_a_newline_is_named_on_one_line():
    with pytest.raises(ModelError) as error:
        ModelMetadata.from_properties({**PROPERTIES, "in_channels": "4"}, "bad\nname.onnx")
    assert str(error.value) == "bad\\nname.onnx: metadata: in_channels must be 1 or 3, got 4"


@pytest.mark.parametrize("static", [{}, {"static_size": "64x32", "static_batch": "2"}])
def test_a_pinned_files_metadata_reads_as_the_checked_one_with_its_static_shape(static):
    properties = {**PROPERTIES, **static}
    assert ModelMetadata.from_properties(properties, "m.onnx", pinned=True) == ModelMetadata.from_properties(
        properties, "m.onnx")
    assert ModelMetadata.from_properties(properties, "m.onnx", pinned=True).static_shape == (
        (2, 32, 64) if static else None)
