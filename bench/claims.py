"""The paper's speed claims (Atienza, ICRA 2018, GTX 1080Ti) and the presets that reproduce them."""
from __future__ import annotations

from dataclasses import dataclass

from dmn_runtime.contract import MIN_SIZE
from dmn_runtime.errors import InputError


@dataclass(frozen=True)
class Preset:
    name: str
    resolution: str    # "WxH"
    model: str         # bundled model the paper timed at this size
    claim_hz: float    # frames/s the paper reports
    claim: str         # the paper's words


PRESETS = {
    "driving": Preset("driving", "960x540", "driving", 30.0, ">= 30 Hz at 960x540 (SceneFlow), GTX 1080Ti"),
    "sintel": Preset("sintel", "1024x436", "sintel", 35.0, "35 Hz at 1024x436 (MPI Sintel), GTX 1080Ti"),
    "kitti": Preset("kitti", "1224x200", "kitti2015", 66.0, "66 Hz at 1224x200 (KITTI crop, gray), GTX 1080Ti"),
}


def claim_for(resolution: str) -> Preset | None:
    """The paper's claim at exactly this resolution, if it made one."""
    return next((preset for preset in PRESETS.values() if preset.resolution == resolution), None)


def parse_resolution(text: str) -> tuple[int, int]:
    """"1024x436" -> (1024, 436): width first, as the paper writes it."""
    try:
        width, height = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise InputError(f"resolution must be WIDTHxHEIGHT, got {text!r}") from None
    if width < MIN_SIZE or height < MIN_SIZE:
        raise InputError(f"resolution {text} is below the model's minimum of {MIN_SIZE}x{MIN_SIZE}")
    return width, height


# The paper's Table II (EPE, px; Atienza, ICRA 2018, "Benchmark on different datasets"), as transcribed in
# ../shared/README.md; the DispNet, SGM and MC-CNN-fast rows are quoted there from Mayer et al., CVPR 2016.
# None = not reported. The figures are on the paper's own random 10 % test split of each dataset.
TABLE_II_METHODS = ("DenseMapNet", "DispNet", "SGM", "MC-CNN-fast")
TABLE_II_EPE: dict[str, dict[str, float | None]] = {
    "sintel": {"DenseMapNet": 4.41, "DispNet": 5.38, "SGM": 19.62, "MC-CNN-fast": 11.94},
    "driving": {"DenseMapNet": 6.56, "DispNet": 15.62, "SGM": 40.19, "MC-CNN-fast": 19.58},
    "flyingthings3d": {"DenseMapNet": 5.07, "DispNet": 2.02, "SGM": 8.70, "MC-CNN-fast": 4.09},
    "monkaa": {"DenseMapNet": 4.45, "DispNet": 5.99, "SGM": 20.16, "MC-CNN-fast": 6.71},
    "kitti2015": {"DenseMapNet": 2.52, "DispNet": 2.19, "SGM": 7.21, "MC-CNN-fast": None},
}
# dmn-eval's --format (or, for sceneflow, the model's name) -> the Table II column it is compared with.
TABLE_II_DATASET = {"kitti2015": "kitti2015", "sintel": "sintel", "driving": "driving", "flying": "flyingthings3d",
                    "monkaa": "monkaa"}
