"""The accuracy budget every variant but exact fp32 is held to: mean |d - d_fp32| <= MEAN_PX and at most OFF_SHARE
of the pixels off by more than 1 px, against ONNX Runtime's fp32 output of the same pair. Its two checks: which
part of a model's graph keeps it in a reduced precision, as measured and recorded in the model's metadata
(``check_budget``), and whether an output does (``check_accuracy``)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from dmn_runtime.contract import WHOLE_GRAPH, ModelMetadata, Stage
from dmn_runtime.errors import InputError, ModelError
from dmn_runtime.validation.messages import one_line, option

if TYPE_CHECKING:  # numpy is imported where an accuracy is measured: the backend choice (--help) needs none
    import numpy as np

MEAN_PX = 0.1     # mean |d - d_fp32|, px
OFF_SHARE = 0.01  # the share of pixels off by more than OFF_PX
OFF_PX = 1.0


@dataclass(frozen=True)
class Accuracy:
    """How far a variant's disparity is from exact fp32 on one pair: mean and max |d - d_fp32| (px), and the share
    of pixels off by more than OFF_PX."""
    mean_px: float
    off_share: float
    max_px: float

    def within(self, fraction: float = 1.0) -> bool:
        """Whether it keeps ``fraction`` of the budget (1: the budget; dmn-quantize's selection keeps half)."""
        return self.mean_px <= MEAN_PX * fraction and self.off_share <= OFF_SHARE * fraction

    def words(self) -> str:
        """'mean 0.054 px, 0.00 % off by > 1 px, max 0.69 px'."""
        return (f"mean {self.mean_px:.3f} px, {100 * self.off_share:.2f} % off by > {OFF_PX:g} px, "
                f"max {self.max_px:.2f} px")


def measure_accuracy(disparity: np.ndarray, exact: np.ndarray) -> Accuracy:
    """float32 disparity (any shape, px) and exact fp32 disparity of the same shape -> Accuracy."""
    import numpy as np

    from dmn_runtime.validation.arrays import check_same_shape

    check_same_shape(disparity, "disparity", exact, "exact disparity")
    error = np.abs(disparity.astype(np.float64) - exact.astype(np.float64))
    return Accuracy(float(error.mean()), float((error > OFF_PX).mean()), float(error.max()))


def check_accuracy(disparity: np.ndarray, exact: np.ndarray, what: str) -> Accuracy:
    """float32 disparity and exact fp32 disparity of the same shape (px) -> their Accuracy; ModelError naming
    ``what`` (the variant and the pair) where it leaves the budget."""
    accuracy = measure_accuracy(disparity, exact)
    if not accuracy.within():
        raise ModelError(f"{one_line(what)}: leaves the accuracy budget against exact fp32 ({accuracy.words()}; the "
                         f"budget: mean <= {MEAN_PX:g} px, <= {100 * OFF_SHARE:g} % off by > {OFF_PX:g} px)")
    return accuracy


def budget_refusal(precision: str, name: str, has_stages: bool, stored: float, max_disparity: float) -> str:
    """Why ``precision`` leaves the budget for the model ``name`` (whose metadata holds its stages or not, measured at
    the ``stored`` max disparity) scaled to ``max_disparity`` px; '' where it keeps it."""
    if not has_stages:
        return (f"{option('precision', precision)}: {one_line(name)} was not measured within the accuracy budget (its "
                f"metadata holds no {precision}_stages); use fp32")
    if max_disparity > stored:
        return (f"{option('precision', precision)}: a max disparity of {max_disparity:g} px is above the {stored:g} px its "
                "accuracy budget was measured at; use fp32")
    return ""


def check_budget(precision: str, metadata: ModelMetadata, max_disparity: float) -> tuple[Stage, ...]:
    """The stages the model of ``metadata`` runs a reduced ``precision`` in (bf16: its ``bf16_stages``, where the
    accuracy budget was measured to hold; int8: the whole graph), its output scaled to ``max_disparity`` px (fp32 is
    exact: no budget). InputError where the model carries none, or the scale is above the stored one that the budget
    was measured at."""
    # An int8 model (dmn-quantize's, which the session checks it is) runs whole: its budget was measured when it
    # was quantized, and its fp32 nodes are in the graph itself.
    stages = WHOLE_GRAPH if precision == "int8" else metadata.stages(precision)
    refusal = budget_refusal(precision, metadata.name, stages is not None, metadata.max_disparity, max_disparity)
    if refusal:
        raise InputError(refusal)
    return stages
