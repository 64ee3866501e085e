"""What pyproject.toml declares, for the CI scripts beside this file: a dependency's minimum version and the
tolerance of the oldest-version checks."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TOLERANCE = 1e-4  # of the max disparity: the bound dmn-export verifies against PyTorch


def minimum(package: str) -> str:
    """'onnxruntime>=1.17' in pyproject.toml -> '1.17.0' (a version of at least three parts, as pip pins it)."""
    match = re.search(rf'"{re.escape(package)}>=([0-9.]+)"', (ROOT / "pyproject.toml").read_text())
    if match is None:
        raise SystemExit(f"pyproject.toml declares no {package}>= minimum")
    parts = match.group(1).split(".")
    return ".".join(parts + ["0"] * (3 - len(parts)))
