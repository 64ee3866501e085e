"""Where each bundled model keeps the accuracy budget in bf16 (mean |d - d_fp32| <= 0.1 px, <= 1 % of pixels off
by more than 1 px, on Middlebury Cones and the bundled sample at full size, 320x180 and a 256x128 crop;
docs/PERFORMANCE.md, "Accuracy budget"): the stages ``python -m dmn_export.bundle`` writes into the model's
``bf16_stages`` metadata, which ``dmn-infer --precision bf16`` runs. The measured error follows the weights, not
the max disparity or the channels, hence one entry per model.
"""
from __future__ import annotations

from pathlib import Path

import onnx

from dmn_runtime.contract import INPUT_NAMES, OUTPUT_NAME, WHOLE_GRAPH, Stage

from .errors import ExportError

# fp32 up to the 1/8-resolution refine share (cat_10), the left skip features (relu_11) and the full-resolution
# output share of the upsampled features (permute_5); the refine and output convolutions in bf16 (-> conv2d_25);
# their sum, the sigmoid and the scale in fp32. The names are those of the fast graph (export/fast.py) as torch's
# exporter writes them. For driving, bf16 in the first convolutions alone, or in all that follows the
# 1/8-resolution body, leaves the budget.
TAIL = (Stage(False, INPUT_NAMES, ("cat_10", "relu_11", "permute_5")),
        Stage(True, ("cat_10", "relu_11", *INPUT_NAMES), ("conv2d_25",)),
        Stage(False, ("permute_5", "conv2d_25"), (OUTPUT_NAME,)))
# Whole graph: sintel 0.03-0.07 px mean. Tail: driving 0.016-0.035 px (whole graph 0.20-0.42), kitti2015
# 0.069-0.078 (0.06-0.16), synthetic 0.040-0.089 (0.05-0.11); no pixel off by 1 px. flying and monkaa leave the
# budget either way (tail: 0.20-1.07 px mean), so they carry no bf16 stages.
BF16_STAGES = {"sintel": WHOLE_GRAPH, "driving": TAIL, "kitti2015": TAIL, "synthetic": TAIL}


def check_stage_tensors(graph: onnx.GraphProto, stages: tuple[Stage, ...], origin: Path | str) -> None:
    """Raise ExportError naming ``origin`` unless ``graph`` has every tensor ``stages`` cut it at."""
    names = {value.name for value in graph.input} | {name for node in graph.node for name in node.output}
    missing = sorted({name for stage in stages for name in (*stage.inputs, *stage.outputs)} - names)
    if missing:
        raise ExportError(f"{origin}: the graph lacks the tensors {', '.join(missing)} that its bf16 stages cut it at "
                          "(the exporter renamed them? measure the budget again and update export/bf16_plans.py)")
