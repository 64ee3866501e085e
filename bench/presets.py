"""dmn-bench's --preset: each resolution the paper timed, the bundled model it timed there and its claim (the
claims are facts about the bundled models: their cards hold them, ``registry.ModelCard.paper_speed``)."""
from __future__ import annotations

from dataclasses import dataclass

from dmn_runtime.registry import CARDS


@dataclass(frozen=True, kw_only=True)
class Preset:
    """A resolution the paper timed, the bundled model it timed there, and its claim."""
    name: str
    resolution: str  # "WxH"
    model: str
    claim_hz: float
    claim: str


# --preset's names -> the bundled model whose paper speed each times
PRESET_MODELS = {"driving": "driving", "sintel": "sintel", "kitti": "kitti2015"}
PRESETS: dict[str, Preset] = {
    name: Preset(name=name, resolution=CARDS[model].paper_speed.resolution, model=model,
                 claim_hz=CARDS[model].paper_speed.hz, claim=CARDS[model].paper_speed.words)
    for name, model in PRESET_MODELS.items()}


def claim_for(resolution: str) -> Preset | None:
    """The paper's speed claim at exactly this "WxH", if it made one."""
    return next((preset for preset in PRESETS.values() if preset.resolution == resolution), None)
