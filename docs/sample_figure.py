"""The README's picture: the bundled sample pair and its true disparity, what the default model (and, with
--adapt-minutes, that model adapted to the pair by dmn-adapt) makes of it, each row a disparity and its error map
with its EPE / D1 against the sample's exact truth, and the depth, true and the default model's.

    python docs/sample_figure.py -o docs/images/sample.png --adapt-minutes 2 [--adapted kept.onnx]
    python docs/sample_figure.py -o docs/images/sample.png --adapted kept.onnx     # an adapted model kept before

Every model's disparity, depth and disparity colours come from the commands themselves (dmn-infer -o, --depth,
--vis; dmn-adapt); this script scores them, colours the depth and the error and lays them out. Depth is for the
sample's camera (tests/street.py: KITTI's, a 721.5377 px focal length and a 0.5327 m baseline).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
from pathlib import Path

import cv2
import numpy as np

from dmn_eval.metrics import image_errors
from dmn_runtime.io.formats import colorize, read_pfm
from dmn_runtime.io.images import read_image
from dmn_runtime.registry import DEFAULT_MODEL, sample_file

FOCAL, BASELINE = 721.5377, 0.5327    # px, m: the sample's camera (tests/street.py)
VIS_MAX, DEPTH_MAX, ERROR_MAX = 64.0, 40.0, 10.0  # px, m, px: the colour ranges of every panel
PANEL = (612, 100)                     # width, height of a panel: half the sample's 1224x200
LINE_ROWS = 14                         # a label's line


def infer(model: str, folder: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """dmn-infer on the sample -> (float32 H x W disparity px, float32 H x W depth m, uint8 H x W x 3 RGB vis)."""
    folder.mkdir(parents=True)
    subprocess.run(["dmn-infer", str(sample_file("left.png")), str(sample_file("right.png")), "--model", model,
                    "-o", str(folder / "d.pfm"), "--depth", str(folder / "z.pfm"), "--focal", str(FOCAL),
                    "--baseline", str(BASELINE), "--vis", str(folder / "v.png"), "--vis-max", str(VIS_MAX)],
                   check=True)
    return read_pfm(folder / "d.pfm"), read_pfm(folder / "z.pfm"), read_image(folder / "v.png")


def adapt(minutes: float, output: Path) -> Path:
    """dmn-adapt of the default model to the sample pair (its two images only, never its truth) -> the model."""
    subprocess.run(["dmn-adapt", str(sample_file("left.png")), str(sample_file("right.png")), "-o", str(output),
                    "--init", DEFAULT_MODEL, "--minutes", str(minutes), "--overwrite"], check=True)
    return output


def adapted_name(model: Path) -> str:
    """'START + dmn-adapt, S s' from the adapted model's own lineage (its ``adaptation`` metadata)."""
    from dmn_runtime.model import load_model

    lineage = json.loads(load_model(model, backend="onnxruntime", precision="fp32").metadata.adaptation)
    return f"{lineage['init']} + dmn-adapt {lineage['seconds'] / 60:.1f} min"


def coloured(values: np.ndarray, top: float, colormap: int) -> np.ndarray:
    """float32 H x W in [0, top] (inf and NaN shown as 0) -> uint8 H x W x 3 RGB through an OpenCV colormap."""
    scaled = np.clip(np.nan_to_num(values, nan=0.0, posinf=0.0) / top, 0, 1)
    return cv2.cvtColor(cv2.applyColorMap(np.rint(scaled * 255).astype(np.uint8), colormap), cv2.COLOR_BGR2RGB)


def panel(image: np.ndarray, *label: str) -> np.ndarray:
    """uint8 H x W x 3 RGB -> uint8 (2 label lines + PANEL height) x PANEL width x 3: resized, the label above."""
    body = cv2.resize(image, PANEL, interpolation=cv2.INTER_AREA)
    strip = np.full((2 * LINE_ROWS + 4, PANEL[0], 3), 255, np.uint8)
    for number, line in enumerate(label):
        cv2.putText(strip, line, (3, 12 + number * LINE_ROWS), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 1,
                    cv2.LINE_AA)
    return np.vstack([strip, body])


def model_row(name: str, model: str, truth: np.ndarray, folder: Path) -> tuple[np.ndarray, np.ndarray, str]:
    """One model's row (disparity, error map) -> (uint8 RGB row, its depth's panel, 'name: EPE x px, D1 y %')."""
    disparity, depth, vis = infer(model, folder)
    scores = image_errors(disparity, truth, np.isfinite(truth)).metrics()
    score = f"EPE {scores['epe']:.2f} px, D1 {scores['d1']:.1f} %"
    error = coloured(np.abs(disparity - truth), ERROR_MAX, cv2.COLORMAP_INFERNO)
    row = np.hstack([panel(vis, name, f"disparity, 0-{VIS_MAX:g} px"),
                     panel(error, name, f"{score}; error 0-{ERROR_MAX:g} px")])
    depth_panel = panel(coloured(depth, DEPTH_MAX, cv2.COLORMAP_TURBO), name, f"depth, 0-{DEPTH_MAX:g} m")
    return row, depth_panel, f"{name}: {score}"


def figure(adapted: Path | None, folder: Path) -> tuple[np.ndarray, list[str]]:
    """-> (uint8 RGB picture: the sample's row, one row per model, the depths' row; the lines of figures it shows)."""
    truth = read_pfm(sample_file("disparity.pfm"))
    rows = [np.hstack([panel(read_image(sample_file("left.png")), "the bundled sample", "left image"),
                       panel(colorize(truth, VIS_MAX), "truth (exact)", f"disparity, 0-{VIS_MAX:g} px")])]
    models = [(f"{DEFAULT_MODEL} (the default)", DEFAULT_MODEL)]
    if adapted is not None:
        models.append((adapted_name(adapted), str(adapted)))
    lines, depths = [], [panel(coloured(FOCAL * BASELINE / truth, DEPTH_MAX, cv2.COLORMAP_TURBO), "truth",
                               f"depth, 0-{DEPTH_MAX:g} m")]
    for number, (name, model) in enumerate(models):
        row, depth, line = model_row(name, model, truth, folder / f"run{number}")
        rows.append(row)
        lines.append(line)
        depths.append(depth)
    rows.append(np.hstack(depths[:2]))
    return np.vstack(rows), lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("-o", "--output", type=Path, default=Path("docs/images/sample.png"))
    parser.add_argument("--adapt-minutes", type=float, help="run dmn-adapt: the default model adapted to the pair")
    parser.add_argument("--adapted", type=Path, help="the adapted model's row: written by --adapt-minutes, else read")
    options = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        adapted = options.adapted
        if options.adapt_minutes is not None:
            adapted = adapt(options.adapt_minutes, adapted or Path(scratch) / "adapted.onnx")
        picture, lines = figure(adapted, Path(scratch))
    cv2.imwrite(str(options.output), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print("\n".join(lines))


if __name__ == "__main__":
    main()
