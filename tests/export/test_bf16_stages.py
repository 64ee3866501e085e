import onnx
import pytest

from dmn_runtime.contract import ModelMetadata
from dmn_runtime.registry import BF16_TAIL, BUNDLED, CARDS, bundled_file

from dmn_export.errors import ExportError
from dmn_export.onnx_export import check_stage_tensors


@pytest.mark.parametrize("name", BUNDLED)
def test_each_bundled_model_carries_the_stages_of_its_card(name):
    properties = {entry.key: entry.value for entry in onnx.load(bundled_file(name)).metadata_props}
    assert ModelMetadata.from_properties(properties, name).stages("bf16") == CARDS[name].bf16_stages


def test_a_graph_without_the_tensors_its_stages_cut_at_is_refused(tmp_path):
    check_stage_tensors(onnx.load(bundled_file("driving")).graph, BF16_TAIL, bundled_file("driving"))
    proto = onnx.load(bundled_file("driving"))
    for node in proto.graph.node:
        node.output[:] = ["renamed" if name == "conv2d_25" else name for name in node.output]
    with pytest.raises(ExportError) as error:
        check_stage_tensors(proto.graph, BF16_TAIL, tmp_path / "renamed.onnx")
    assert str(error.value) == (f"{tmp_path / 'renamed.onnx'}: the graph lacks the tensors conv2d_25 that its bf16 "
                                "stages cut it at (the exporter renamed them? measure the budget again and update "
                                "its card in dmn_runtime/registry.py)")
