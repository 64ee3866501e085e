"""The oldest onnxruntime the project declares must run the bundled models as the newest does.

    python .ci/oldest_onnxruntime.py minimum                      # the declared minimum, from pyproject.toml
    python .ci/oldest_onnxruntime.py reference out.npz            # disparities with this environment's onnxruntime
    python .ci/oldest_onnxruntime.py compare out.npz 1.17.0       # in the old one: same within 1e-4 normalised

``.ci/check_oldest_onnxruntime`` runs the three in a throwaway virtual environment.
"""
from __future__ import annotations

import sys

from declared import ROOT, TOLERANCE, minimum  # .ci/declared.py, beside this script


def disparities() -> dict:
    from dmn_runtime.registry import BUNDLED
    from dmn_runtime.io.images import read_image
    from dmn_runtime.model import load_model

    samples = ROOT / "dmn_runtime" / "samples"
    left, right = read_image(samples / "left.png"), read_image(samples / "right.png")
    results = {}
    for name in BUNDLED:
        model = load_model(name, provider="cpu", backend="onnxruntime", precision="fp32")  # ONNX Runtime itself
        results[name] = model.predict(left, right)
        results[f"{name}_max_disparity"] = model.max_disparity
    return results


def main(argv: list[str]) -> int:
    import numpy as np

    if argv[:1] == ["minimum"]:
        print(minimum("onnxruntime"))
        return 0
    if argv[:1] == ["reference"] and len(argv) == 2:
        np.savez(argv[1], **disparities())
        return 0
    if argv[:1] == ["compare"] and len(argv) == 3:
        import onnxruntime

        if onnxruntime.__version__ != argv[2]:
            print(f"onnxruntime {onnxruntime.__version__} is not the declared minimum {argv[2]}")
            return 1
        reference, failed = np.load(argv[1]), False
        for name, disparity in disparities().items():
            if name.endswith("_max_disparity"):
                continue
            error = float(np.abs(disparity - reference[name]).max()) / float(reference[f"{name}_max_disparity"])
            failed |= not error <= TOLERANCE
            print(f"{name}: onnxruntime {onnxruntime.__version__} vs the newest: {error:.2g} of the max disparity "
                  f"({'ok' if error <= TOLERANCE else 'FAILS'}, bound {TOLERANCE})")
        return 1 if failed else 0
    print(__doc__)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
