"""Shared fixtures. Tests that need ../shared (the published checkpoints) skip cleanly without it, except where
DMN_REQUIRE_SHARED=1 (CI sets it): there a missing ../shared fails them, so exactness is always checked."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from dmn_runtime.registry import CARDS

SHARED = Path(__file__).resolve().parent.parent.parent / "shared"
# Checkpoint file stem in ../shared -> the project's model name (from the registry's cards).
PUBLISHED_NAMES = {card.keras_file.split(".")[0]: card.name for card in CARDS.values() if card.keras_file}


def _missing(what: str) -> None:
    if os.environ.get("DMN_REQUIRE_SHARED") == "1":
        pytest.fail(f"{what} is not here, and DMN_REQUIRE_SHARED=1 says it must be")
    pytest.skip(f"{what} is not here")


@pytest.fixture(scope="session")
def shared_weights() -> Path:
    weights = SHARED / "weights"
    if not (weights / "driving.densemapnet.weights.h5").is_file():
        _missing("../shared/weights")
    return weights


@pytest.fixture(scope="session")
def golden() -> dict[str, np.ndarray]:
    path = SHARED / "reference" / "keras_golden.npz"
    if not path.is_file():
        _missing("../shared/reference/keras_golden.npz")
    with np.load(path) as data:
        return {key: data[key] for key in data.files}


@pytest.fixture(scope="session")
def cones_pair() -> tuple[np.ndarray, np.ndarray]:
    """Middlebury Cones (im0, im1), uint8 375 x 450 x 3 RGB: for evaluation only, never for calibration."""
    from dmn_runtime.io.images import read_image

    folder = SHARED / "data" / "cones"
    if not (folder / "im0.png").is_file() or not (folder / "im1.png").is_file():
        _missing("../shared/data/cones")
    return read_image(folder / "im0.png"), read_image(folder / "im1.png")


def _torch_installed() -> bool:
    import importlib.util

    return importlib.util.find_spec("torch") is not None


# The export side needs the export extra (torch); a runtime-only install still runs the runtime tests.
collect_ignore_glob = [] if _torch_installed() else ["export/*", "bench/test_torch_*"]
