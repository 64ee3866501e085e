"""Shared fixtures, and the one place that decides which marked tests can run here.

A test that needs an extra carries its marker (registered in pyproject.toml): ``onnx`` and ``torch`` (the export
extra), ``openvino``, ``ray``, and ``bf16`` / ``int8`` (OpenVINO on a CPU with those instructions; both imply
``openvino``, so ``-m openvino`` selects them). The folders and modules in IMPORTS_AT_TOP hold only such tests:
their tests carry their markers, and each is one skip where one is missing. A marked test is skipped, with the
reason (tests.helpers.missing), where what it needs is missing, except that DMN_REQUIRE=onnx,ray (markers, comma
separated; CI sets it) makes a missing one an error: an environment that installed an extra runs its tests.

Tests that need ../shared (the published checkpoints) skip cleanly without it, except where DMN_REQUIRE_SHARED=1
(CI sets it): there a missing ../shared fails them, so exactness is always checked."""
from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np
import pytest

from dmn_runtime.registry import bundled_file

from .helpers import IMPLIED, IMPORTS_AT_TOP, MARKERS, SHARED, cpu_of, missing, missing_shared, onnx
from .model_edits import EDITS

HERE = Path(__file__).resolve().parent


def _required() -> set[str]:
    return {marker for marker in os.environ.get("DMN_REQUIRE", "").split(",") if marker}


def _relative(path: Path) -> str:
    """``path`` relative to tests/ ('' outside it)."""
    resolved = path.resolve()
    return resolved.relative_to(HERE).as_posix() if resolved.is_relative_to(HERE) else ""


def _path_markers(path: Path) -> tuple[str, ...]:
    """The markers IMPORTS_AT_TOP gives what lies at ``path``."""
    relative = _relative(path)
    return tuple(marker for where, markers in IMPORTS_AT_TOP.items() for marker in markers
                 if relative == where or relative.startswith(f"{where}/"))


def _skip_reason(path: Path) -> str:
    """Why the folder or module of IMPORTS_AT_TOP at ``path`` cannot even be imported here, or ''."""
    if _relative(path) not in IMPORTS_AT_TOP:
        return ""
    return next((missing(marker) for marker in _path_markers(path)
                 if marker not in _required() and missing(marker)), "")


class _SkippedFolder(pytest.Directory):
    """A folder of IMPORTS_AT_TOP whose needs are missing: one skip, with the reason, instead of its modules."""

    def collect(self):
        pytest.skip(f"{_relative(self.path)}: {_skip_reason(self.path)}")


class _SkippedModule(pytest.Module):
    """A module of IMPORTS_AT_TOP whose needs are missing: one skip, with the reason, never imported."""

    def collect(self):
        pytest.skip(f"{_relative(self.path)}: {_skip_reason(self.path)}")


def pytest_collect_directory(path: Path, parent):
    if _skip_reason(path):
        return _SkippedFolder.from_parent(parent, path=path)
    return None


def pytest_pycollect_makemodule(module_path: Path, parent):
    if _skip_reason(module_path):
        return _SkippedModule.from_parent(parent, path=module_path)
    return None


def pytest_configure(config) -> None:
    # The signal tests start from the default dispositions, whatever the suite's launcher ignored (nohup ignores
    # SIGHUP, a shell's background job SIGINT): the commands rightly leave an ignored stop signal ignored, in this
    # process and in the children the tests start, so under nohup they would test nothing.
    for number, default in ((signal.SIGINT, signal.default_int_handler), (signal.SIGHUP, signal.SIG_DFL),
                            (signal.SIGTERM, signal.SIG_DFL)):
        if signal.getsignal(number) is signal.SIG_IGN:
            signal.signal(number, default)


def _markers(item: pytest.Item) -> set[str]:
    """The MARKERS ``item`` carries, its folder gives it, or those imply."""
    names = {mark.name for mark in item.iter_markers() if mark.name in MARKERS} | set(_path_markers(item.path))
    return names | {implied for name in names for implied in IMPLIED.get(name, ())}


@pytest.hookimpl(tryfirst=True)  # before -m selects on the markers added here
def pytest_collection_modifyitems(config, items):
    required = _required()
    if required - MARKERS:
        raise pytest.UsageError(f"DMN_REQUIRE names unknown markers: {', '.join(sorted(required - MARKERS))}")
    for item in items:
        present = {mark.name for mark in item.iter_markers()}
        for marker in sorted(_markers(item)):
            if marker not in present:
                item.add_marker(marker)
            reason = missing(marker)
            if reason and marker in required:
                raise pytest.UsageError(f"{item.nodeid}: {reason}, and DMN_REQUIRE={','.join(sorted(required))} "
                                        "says it must run")
            if reason:
                item.add_marker(pytest.mark.skip(reason=reason))


@pytest.fixture(scope="session")
def shared_weights() -> Path:
    weights = SHARED / "weights"
    if not (weights / "driving.densemapnet.weights.h5").is_file():
        missing_shared("../shared/weights")
    return weights


@pytest.fixture(scope="session")
def golden() -> dict[str, np.ndarray]:
    path = SHARED / "reference" / "keras_golden.npz"
    if not path.is_file():
        missing_shared("../shared/reference/keras_golden.npz")
    with np.load(path) as data:
        return {key: data[key] for key in data.files}


@pytest.fixture(scope="session")
def cones_pair() -> tuple[np.ndarray, np.ndarray]:
    """Middlebury Cones (im0, im1), uint8 375 x 450 x 3 RGB: for evaluation only, never for calibration."""
    from dmn_runtime.io.images import read_image

    folder = SHARED / "data" / "cones"
    if not (folder / "im0.png").is_file() or not (folder / "im1.png").is_file():
        missing_shared("../shared/data/cones")
    return read_image(folder / "im0.png"), read_image(folder / "im1.png")


@pytest.fixture
def edited_model(tmp_path):
    """edit name (EDITS) -> the path of an edited copy of the bundled kitti2015 model (tests marked onnx)."""

    def edit(name: str) -> Path:
        proto = onnx.load(bundled_file("kitti2015"))
        EDITS[name](proto, onnx)
        path = tmp_path / f"{name}.onnx"
        onnx.save(proto, path)
        return path
    return edit


@pytest.fixture
def cpu_with(monkeypatch):
    """flags -> this CPU seen as one with those /proc/cpuinfo flags by everything that reads it (dmn_runtime.cpu,
    the one reader; tests that load OpenVINO through it carry the openvino marker)."""
    from dmn_runtime import cpu

    def set_flags(*flags: str) -> None:
        fake = cpu_of(set(flags), cpu.this_cpu().cores)
        monkeypatch.setattr(cpu, "this_cpu", lambda: fake)
    return set_flags
