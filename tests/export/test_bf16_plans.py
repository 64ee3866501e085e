import onnx
import pytest

from dmn_export.bf16_plans import BF16_STAGES, TAIL, check_stage_tensors
from dmn_export.errors import ExportError
from dmn_runtime.contract import BUNDLED, ModelMetadata
from dmn_runtime.model import bundled_model_path


@pytest.mark.parametrize("name", BUNDLED)
def test_each_bundled_model_carries_the_bf16_stages_measured_for_it(name):
    properties = {entry.key: entry.value for entry in onnx.load(bundled_model_path(name)).metadata_props}
    assert ModelMetadata.from_properties(properties, name).stages("bf16") == BF16_STAGES.get(name)


def test_the_tail_cuts_the_bundled_graph_at_tensors_it_has(tmp_path):
    check_stage_tensors(onnx.load(bundled_model_path("driving")).graph, TAIL, bundled_model_path("driving"))
    proto = onnx.load(bundled_model_path("driving"))
    for node in proto.graph.node:
        node.output[:] = ["renamed" if name == "conv2d_25" else name for name in node.output]
    with pytest.raises(ExportError) as error:
        check_stage_tensors(proto.graph, TAIL, tmp_path / "renamed.onnx")
    assert str(error.value) == (f"{tmp_path / 'renamed.onnx'}: the graph lacks the tensors conv2d_25 that its bf16 "
                                "stages cut it at (the exporter renamed them? measure the budget again and update "
                                "export/bf16_plans.py)")
