from pathlib import Path

import numpy as np
import onnx
import onnxruntime
import pytest
import torch

from dmn_export.checkpoint import load_checkpoint
from dmn_export.errors import VerificationError
from dmn_export.model import DenseMapNet
from dmn_export.folding import SHAPE_OPS
from dmn_export.onnx_export import _check_contract, check_graph, export_onnx, verification_sizes, verify
from dmn_runtime import load_model
from dmn_runtime.errors import InputError
from dmn_runtime.registry import BUNDLED

from .helpers import BUNDLED_PT, metadata, random_state

BUNDLED_ONNX = Path(__file__).resolve().parents[2] / "dmn_runtime" / "models"
NAMES = BUNDLED  # the five published models and the project's own

def random_model(in_channels=3):
    model = DenseMapNet(in_channels)
    model.load_state_dict(random_state(in_channels))
    return model.eval()


def run(path, left, right):
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return session.run(["disparity"], {"left": left.numpy(), "right": right.numpy()})[0]


def test_verification_grid_covers_every_remainder_the_minimum_a_wide_strip_and_a_batch():
    sizes = verification_sizes()
    assert {(h % 8, w % 8) for _, h, w in sizes} == {(a, b) for a in range(8) for b in range(8)}
    assert (1, 8, 8) in sizes and any(w >= 100 * h for _, h, w in sizes) and any(n == 2 for n, _, _ in sizes)


@pytest.mark.parametrize("fast", [True, False], ids=["fast", "plain"])
@pytest.mark.parametrize("in_channels", [1, 3])
def test_export_has_symbolic_shapes_metadata_and_matches_pytorch(tmp_path, fast, in_channels):
    model = random_model(in_channels)
    report = export_onnx(model, metadata(in_channels=in_channels), tmp_path / "m.onnx", fast=fast)
    assert report.sizes == len(verification_sizes()) and report.max_error_normalised < 1e-4
    proto = onnx.load(tmp_path / "m.onnx")
    dims = [[d.dim_param or d.dim_value for d in value.type.tensor_type.shape.dim]
            for value in (*proto.graph.input, *proto.graph.output)]
    assert [value.name for value in (*proto.graph.input, *proto.graph.output)] == ["left", "right", "disparity"]
    assert dims == [["batch", in_channels, "height", "width"]] * 2 + [["batch", 1, "height", "width"]]
    props = {prop.key: prop.value for prop in proto.metadata_props}
    assert {key: props[key] for key in ("max_disparity", "in_channels", "trained_on", "format_version",
                                        "source_sha256", "max_disparity_certain", "graph")} == {
        "max_disparity": "192.0", "in_channels": str(in_channels), "trained_on": "nothing", "format_version": "1",
        "source_sha256": "0" * 64, "max_disparity_certain": "true", "graph": "fast" if fast else "plain"}
    assert list(tmp_path.iterdir()) == [tmp_path / "m.onnx"]


def test_verification_fails_on_a_model_that_disagrees(tmp_path):
    export_onnx(random_model(), metadata(), tmp_path / "m.onnx", sizes=[(1, 16, 16)])
    other = DenseMapNet(3).eval()
    with pytest.raises(VerificationError, match=r"^at 1x16x16: ONNX differs from PyTorch by .* px"):
        verify(tmp_path / "m.onnx", other, 192.0, sizes=[(1, 16, 16)])


def test_a_graph_with_a_fixed_size_breaks_the_contract(tmp_path):
    example = (torch.rand(1, 3, 16, 16), torch.rand(1, 3, 16, 16))
    torch.onnx.export(random_model(), example, tmp_path / "fixed.onnx", input_names=["left", "right"],
                      output_names=["disparity"], dynamo=True, verbose=False)
    with pytest.raises(VerificationError, match=r"^left: shape \[1, 3, 16, 16\] is not \[N, 3, H, W\] with "
                                                r"symbolic N, H, W$"):
        _check_contract(onnx.load(tmp_path / "fixed.onnx"), 3)


@pytest.mark.parametrize("fast", [True, False], ids=["fast", "plain"])
def test_a_static_export_fixes_its_shape_folds_the_shape_arithmetic_and_matches_pytorch(tmp_path, fast):
    path = tmp_path / "static.onnx"
    report = export_onnx(random_model(1), metadata(in_channels=1), path, fast=fast, static=(2, 21, 30))
    assert (report.sizes, report.max_error_normalised < 1e-4) == (1, True)
    proto = onnx.load(path)
    dims = [[d.dim_param or d.dim_value for d in value.type.tensor_type.shape.dim]
            for value in (*proto.graph.input, *proto.graph.output)]
    assert dims == [[2, 1, 21, 30]] * 2 + [[2, 1, 21, 30]]
    assert not {node.op_type for node in proto.graph.node} & SHAPE_OPS
    props = {prop.key: prop.value for prop in proto.metadata_props}
    assert (props["static_size"], props["static_batch"]) == ("30x21", "2")
    model = load_model(path, provider="cpu")
    images = [np.zeros((21, 30), np.uint8)] * 2
    assert model.predict_batch(images, images).shape == (2, 21, 30)
    with pytest.raises(InputError, match=r"a static model takes 30x21 x 2 only, got 30x21 \(run"):
        model.predict(images[0], images[0])


def test_a_static_contract_refuses_symbolic_dimensions_and_shape_arithmetic(tmp_path):
    proto = onnx.load(BUNDLED_ONNX / "kitti2015.onnx")
    with pytest.raises(VerificationError, match=r"^left: shape \['batch', 1, 'height', 'width'\] is not "
                                                r"\[1, 1, 16, 24\]$"):
        _check_contract(proto, 1, (1, 16, 24))
    for value in (*proto.graph.input, *proto.graph.output):
        for dim, size in zip(value.type.tensor_type.shape.dim, (1, None, 16, 24)):
            if size is not None:
                dim.dim_value = size
    with pytest.raises(VerificationError) as error:
        _check_contract(proto, 1, (1, 16, 24))
    assert str(error.value) == "a static graph still computes shapes (ConstantOfShape, Range, Shape)"


def test_a_graph_the_onnx_checker_refuses_is_one_verification_error():
    node = onnx.helper.make_node("NoSuchOp", ["left"], ["disparity"])
    value = onnx.helper.make_tensor_value_info
    graph = onnx.helper.make_graph([node], "g", [value("left", onnx.TensorProto.FLOAT, [1])],
                                   [value("disparity", onnx.TensorProto.FLOAT, [1])])
    with pytest.raises(VerificationError) as error:
        check_graph(onnx.helper.make_model(graph))
    assert str(error.value).startswith("the ONNX checker refuses the graph: ")
    assert "NoSuchOp" in str(error.value) and "\n" not in str(error.value)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("width, height", [(741, 500), (131, 97), (1242, 375)])
def test_shipped_models_match_pytorch_at_sizes_the_original_could_not_run(name, width, height):
    model, meta = load_checkpoint(BUNDLED_PT / f"{name}.pt")
    generator = torch.Generator().manual_seed(width)
    left, right = (torch.rand(1, model.in_channels, height, width, generator=generator) for _ in range(2))
    with torch.no_grad():
        expected = model(left, right).numpy()
    got = run(BUNDLED_ONNX / f"{name}.onnx", left, right) / meta.max_disparity
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-4)


@pytest.mark.parametrize("name", NAMES)
def test_re_export_of_the_shipped_pt_agrees_with_the_shipped_onnx(tmp_path, name):
    model, meta = load_checkpoint(BUNDLED_PT / f"{name}.pt")
    export_onnx(model, meta, tmp_path / "again.onnx", sizes=[(1, 37, 45)])
    shipped = onnx.load(BUNDLED_ONNX / f"{name}.onnx")
    assert {p.key: p.value for p in shipped.metadata_props}["source_sha256"] == meta.source_sha256
    left, right = (torch.rand(2, model.in_channels, 45, 67) for _ in range(2))
    np.testing.assert_allclose(run(tmp_path / "again.onnx", left, right) / meta.max_disparity,
                               run(BUNDLED_ONNX / f"{name}.onnx", left, right) / meta.max_disparity,
                               rtol=0, atol=1e-4)


def _wrapping_export(stop: BaseException):
    def export(*args, **kwargs):
        try:
            raise stop
        except BaseException as heard:
            raise RuntimeError("Failed to export the model with torch.export. \x1b[96mThis is step 1/3\x1b[0m of "
                               "exporting the model to ONNX. Next steps:\n- Modify the model code.") from heard
    return export


@pytest.mark.parametrize("stop, expected", [(SystemExit(143), SystemExit), (KeyboardInterrupt(), KeyboardInterrupt)])
def test_a_stop_signal_torch_onnx_export_wraps_ends_the_export_as_the_signal_and_leaves_no_file(
        tmp_path, monkeypatch, stop, expected):
    monkeypatch.setattr(torch.onnx, "export", _wrapping_export(stop))
    with pytest.raises(expected):
        export_onnx(DenseMapNet(), metadata(), tmp_path / "x.onnx")
    assert list(tmp_path.iterdir()) == []


def test_a_failed_torch_onnx_export_is_whole_sentences_without_escapes(tmp_path, monkeypatch):
    monkeypatch.setattr(torch.onnx, "export", _wrapping_export(ValueError("Dim 'height' was specialized")))
    with pytest.raises(VerificationError) as error:
        export_onnx(DenseMapNet(), metadata(), tmp_path / "x.onnx")
    assert str(error.value) == ("torch.onnx.export failed: Failed to export the model with torch.export. This is step "
                                "1/3 of exporting the model to ONNX. (Dim 'height' was specialized)")
