"""The oldest OpenCV the project declares must run the runtime as the newest does, and its DNN module the static
exports of every bundled model (from OpenCV 5 on also the bundled files, whose shapes are symbolic).

    python .ci/oldest_opencv.py minimum                 # the declared minimum, from pyproject.toml
    python .ci/oldest_opencv.py reference DIR           # here: static exports (dmn-export --static at the sample's
                                                        # size), network inputs, dmn-infer's disparities -> DIR
    python .ci/oldest_opencv.py compare DIR 4.8.0.76    # in the old one: the same within 1e-4 of the max disparity

``.ci/check_oldest_opencv`` runs the three, the last in a throwaway virtual environment.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from declared import ROOT, TOLERANCE, minimum  # .ci/declared.py, beside this script


def sample_pair():
    from dmn_runtime.io.images import read_image
    from dmn_runtime.registry import sample_file

    return read_image(sample_file("left.png")), read_image(sample_file("right.png"))


def reference(folder: Path) -> None:
    """Every bundled model's static export at the sample's size, its network inputs and dmn-infer's disparity."""
    import numpy as np

    from dmn_runtime.model import load_model
    from dmn_runtime.preprocess import prepare_pair
    from dmn_runtime.registry import BUNDLED

    left, right = sample_pair()
    arrays = {}
    for name in BUNDLED:
        subprocess.run(["dmn-export", str(ROOT / "export" / "models" / f"{name}.pt"), str(folder / f"{name}.onnx"),
                        "--static", f"{left.shape[1]}x{left.shape[0]}"], check=True, stdout=subprocess.DEVNULL)
        model = load_model(name, provider="cpu", backend="onnxruntime", precision="fp32")  # ONNX Runtime itself
        arrays[f"{name}_left"], arrays[f"{name}_right"] = prepare_pair(left, right, model.metadata.in_channels)
        arrays[name] = model.predict(left, right)
    np.savez(folder / "reference.npz", **arrays)


def opencv_dnn(path: Path, left, right):
    """OpenCV's DNN module alone on float32 [C, H, W] network inputs -> float32 H x W disparity."""
    import cv2

    net = cv2.dnn.readNetFromONNX(str(path))
    net.setInput(left[None], "left")
    net.setInput(right[None], "right")
    return net.forward()[0, 0]


def compare(folder: Path) -> bool:
    """Each bundled model: the runtime here, the static export in OpenCV DNN and (OpenCV 5 on) the bundled file in
    OpenCV DNN against the reference -> whether all are within the bound."""
    import cv2
    import numpy as np

    from dmn_runtime.model import load_model
    from dmn_runtime.registry import BUNDLED, CARDS, bundled_file

    reference, left, right, passed = np.load(folder / "reference.npz"), *sample_pair(), True
    dynamic = int(cv2.__version__.split(".")[0]) >= 5
    for name in BUNDLED:
        inputs = reference[f"{name}_left"], reference[f"{name}_right"]
        exact = load_model(name, provider="cpu", backend="onnxruntime", precision="fp32")  # ONNX Runtime itself
        runs = {"dmn-infer": lambda: exact.predict(left, right),
                "static file in DNN": lambda: opencv_dnn(folder / f"{name}.onnx", *inputs)}
        if dynamic:
            runs["bundled file in DNN"] = lambda: opencv_dnn(bundled_file(name), *inputs)
        for what, run in runs.items():
            error = float(np.abs(run() - reference[name]).max()) / CARDS[name].max_disparity
            passed &= error <= TOLERANCE
            print(f"{name}: {what}, OpenCV {cv2.__version__} vs the newest: {error:.2g} of the max disparity "
                  f"({'ok' if error <= TOLERANCE else 'FAILS'}, bound {TOLERANCE})")
        if not dynamic:
            print(f"{name}: bundled file in DNN: OpenCV {cv2.__version__}'s importer takes static shapes only (skipped)")
    return passed


def main(argv: list[str]) -> int:
    if argv[:1] == ["minimum"]:
        print(minimum("opencv-python-headless"))
        return 0
    if argv[:1] == ["reference"] and len(argv) == 2:
        reference(Path(argv[1]))
        return 0
    if argv[:1] == ["compare"] and len(argv) == 3:
        import cv2

        if not argv[2].startswith(f"{cv2.__version__}."):
            print(f"OpenCV {cv2.__version__} is not the declared minimum {argv[2]}")
            return 1
        return 0 if compare(Path(argv[1])) else 1
    print(__doc__)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
