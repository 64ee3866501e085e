"""What many test modules share, without any extra: the bundled sample, ../shared and its checkpoints, and
modules of the extras imported at their first use (a module names them at its top; only the tests marked for
them, which tests/conftest.py skips where they are missing, touch them)."""
from __future__ import annotations

import functools
import importlib
import importlib.util
import os
from pathlib import Path
from types import ModuleType
from typing import Callable

import cv2
import numpy as np
import pytest

from dmn_runtime.extras import missing_extra
from dmn_runtime.registry import CARDS, DEFAULT_MODEL, sample_file

# load_model's exact reference, whatever this CPU's default: ONNX Runtime fp32
EXACT = {"backend": "onnxruntime", "precision": "fp32"}
# The installed package's sample pair (left.png, right.png, disparity.pfm), wherever the tests run from.
SAMPLES = sample_file("left.png").parent
SHARED = Path(__file__).resolve().parent.parent.parent / "shared"
# The first line a run of the default model on the CPU prints about its model (dmn_runtime.running.run).
DEFAULT_LINE = (f"model {DEFAULT_MODEL} ({CARDS[DEFAULT_MODEL].trained_on}), max disparity "
                f"{CARDS[DEFAULT_MODEL].max_disparity:g} px, provider cpu")
# Checkpoint file stem in ../shared -> the project's model name (from the registry's cards).
PUBLISHED_NAMES = {card.keras_file.split(".")[0]: card.name for card in CARDS.values() if card.keras_file}
# The markers of tests that need an extra (pyproject.toml registers them), and what bf16 / int8 imply.
EXTRA_OF = {"onnx": "export", "torch": "export", "openvino": "openvino", "ray": "ray"}
IMPLIED = {"bf16": ("openvino",), "int8": ("openvino",)}
MARKERS = set(EXTRA_OF) | set(IMPLIED)
# Folders and modules (relative to tests/) that import a marker's module at their top: each of their tests
# carries the marker, and where it is missing the folder or module is one skip, with the reason, uncollected.
IMPORTS_AT_TOP = {"export": ("torch", "onnx"), "runtime/running/test_ray_engine.py": ("ray",)}


def why_missing(marker: str, installed: Callable[[str], bool], lacks: Callable[[str], str]) -> str:
    """Why the tests marked ``marker`` cannot run, or '' where they can: its module is not ``installed``, or
    (bf16, int8) OpenVINO is not, or the CPU ``lacks`` the precision's instructions (its message, '' if none)."""
    for module in IMPLIED.get(marker, (marker,)):
        if not installed(module):
            return str(missing_extra("", module, EXTRA_OF[module])).lstrip()
    return lacks(marker) if marker in IMPLIED else ""


def _lacks(precision: str) -> str:
    """'' where this CPU runs ``precision`` natively (its flags, else OpenVINO's capabilities), else which
    instructions it lacks."""
    from dmn_runtime import cpu
    from dmn_runtime.backends.openvino_session import capabilities

    here = cpu.this_cpu()
    here = cpu.with_capabilities(here, capabilities()) if here.flags is None else here
    return "" if precision in here.native else f"--precision {precision}: {here.lacks(precision)}"


def cpu_of(flags: set[str] | None, cores: int = 2, model: str = "a test CPU"):
    """A dmn_runtime.cpu.Cpu with these /proc/cpuinfo ``flags`` (None: no /proc/cpuinfo), as parse_cpuinfo reads it."""
    from dmn_runtime.cpu import parse_cpuinfo

    return parse_cpuinfo(None if flags is None else f"model name\t: {model}\nflags\t\t: {' '.join(sorted(flags))}\n",
                         cores)


@functools.cache
def missing(marker: str) -> str:
    """why_missing here: what is installed, and this CPU's instructions."""
    return why_missing(marker, lambda module: importlib.util.find_spec(module) is not None, _lacks)


def missing_shared(what: str) -> None:
    """Skip a test whose part of ../shared is not here; fail it instead where DMN_REQUIRE_SHARED=1 (CI)."""
    if os.environ.get("DMN_REQUIRE_SHARED") == "1":
        pytest.fail(f"{what} is not here, and DMN_REQUIRE_SHARED=1 says it must be")
    pytest.skip(f"{what} is not here")


class Deferred:
    """A module imported at its first attribute: ``onnx = Deferred("onnx")`` at a test module's top costs nothing
    where onnx is not installed, and ``onnx.load`` in a test marked ``onnx`` imports it."""

    def __init__(self, name: str) -> None:
        self._name = name

    def __getattr__(self, attribute: str):
        module: ModuleType = importlib.import_module(self._name)
        return getattr(module, attribute)


onnx = Deferred("onnx")


def _varint(data: bytes, at: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = data[at]
        value, shift, at = value | (byte & 0x7F) << shift, shift + 7, at + 1
        if byte < 0x80:
            return value, at


def without_metadata(model: bytes) -> bytes:
    """An .onnx file's bytes without its metadata_props (field 14 of ModelProto), cut from the protobuf wire
    format so that no onnx is needed; every other field is kept byte for byte."""
    kept, at = bytearray(), 0
    while at < len(model):
        start = at
        key, at = _varint(model, at)
        if key & 7 == 0:
            at = _varint(model, at)[1]
        elif key & 7 == 2:
            length, at = _varint(model, at)
            at += length
        else:
            at += {1: 8, 5: 4}[key & 7]
        if key >> 3 != 14:
            kept += model[start:at]
    return bytes(kept)


def marked(cases: list, marker: str, *needing) -> list:
    """``cases`` for ``pytest.mark.parametrize``, those in ``needing`` carrying ``marker`` (a table of which
    only some rows need an extra)."""
    unknown = [case for case in needing if case not in cases]
    if unknown:
        raise ValueError(f"not among the cases: {', '.join(map(str, unknown))}")
    return [pytest.param(case, marks=getattr(pytest.mark, marker)) if case in needing else case for case in cases]


def write_video(path: Path, frames: list[np.ndarray], fps: float = 5) -> Path:
    """uint8 H x W x 3 RGB frames -> an MJPG video at ``path``."""
    import cv2

    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, frames[0].shape[1::-1])
    for frame in frames:
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    writer.release()
    return path


def wait_for(condition: Callable[[], bool], timeout: float = 60.0) -> None:
    """Return once ``condition()`` holds (looked at every 50 ms); fail after ``timeout`` s."""
    import threading
    import time

    deadline, tick = time.monotonic() + timeout, threading.Event()
    while not condition():
        assert time.monotonic() < deadline, "the condition never held"
        tick.wait(0.05)


# Of the max disparity: the bound dmn-export verifies against PyTorch (dmn_export.onnx_export.TOLERANCE)
PORTABLE_TOLERANCE = 1e-4
# OpenCV's DNN importer takes symbolic shapes from OpenCV 5 on (4.x: "dynamic 'zero' shapes are not supported")
OPENCV_DYNAMIC = int(cv2.__version__.split(".")[0]) >= 5


def opencv_dnn(path: Path, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """An .onnx file run by OpenCV's DNN module alone, as a user without this package would: float32 (left, right)
    [N, C, H, W] in [0, 1] -> float32 [N, 1, H, W] disparity in px."""
    net = cv2.dnn.readNetFromONNX(str(path))
    net.setInput(np.ascontiguousarray(left, np.float32), "left")
    net.setInput(np.ascontiguousarray(right, np.float32), "right")
    return net.forward()


def save_contract_model(path: Path, name: str, nodes: list, weights: list, ports: list, **properties: str) -> Path:
    """A graph of ``nodes`` and ``weights`` between ``ports`` (the inputs left and right, then the outputs) saved at
    ``path`` (needs onnx) with the contract's metadata of a 3-channel model of max disparity 100 px, named ``name``,
    and ``properties`` added or replaced."""
    helper = onnx.helper
    proto = helper.make_model(helper.make_graph(nodes, name, ports[:2], ports[2:], weights),
                              opset_imports=[helper.make_opsetid("", 18)], ir_version=9)
    helper.set_model_props(proto, {
        "format_version": "1", "name": name, "in_channels": "3", "max_disparity": "100",
        "max_disparity_source": "given", "max_disparity_certain": "true", "trained_on": "nothing",
        "native_resolution": "unknown", "input_normalization": "uint8 / 255 -> [0, 1]", "color_order": "RGB",
        "source_file": "none", "source_sha256": "00", "license": "MIT", **properties})
    onnx.save(proto, str(path))
    return path


def write_static_model(path: Path) -> Path:
    """A static graph of the contract at ``path`` (needs onnx): fixed at 24x16, batch 1, RGB; the disparity is the
    mean of the left image's channels x 100 px."""
    helper, tensor = onnx.helper, onnx.TensorProto
    ports = [helper.make_tensor_value_info(name, tensor.FLOAT, [1, channels, 16, 24])
             for name, channels in (("left", 3), ("right", 3), ("disparity", 1))]
    return save_contract_model(path, "flat", [helper.make_node("Conv", ["left", "mean"], ["disparity"])],
                               [helper.make_tensor("mean", tensor.FLOAT, [1, 3, 1, 1], [100 / 3] * 3)], ports,
                               native_resolution="24x16", static_size="24x16", static_batch="1")


def write_confident_model(path: Path, confidence_offset: float = 0.0) -> Path:
    """A graph of the contract with the optional confidence output at ``path`` (needs onnx), symbolic N, H, W, RGB:
    the disparity is the mean of the left image's channels x 100 px, the confidence the mean of the right image's
    channels plus ``confidence_offset`` (an offset that leaves [0, 1] makes a model the load check refuses)."""
    helper, tensor = onnx.helper, onnx.TensorProto
    ports = [helper.make_tensor_value_info(name, tensor.FLOAT, ["n", channels, "h", "w"])
             for name, channels in (("left", 3), ("right", 3), ("disparity", 1), ("confidence", 1))]
    nodes = [helper.make_node("Conv", ["left", "scaled"], ["disparity"]),
             helper.make_node("Conv", ["right", "mean"], ["share"]),
             helper.make_node("Add", ["share", "offset"], ["confidence"])]
    weights = [helper.make_tensor("scaled", tensor.FLOAT, [1, 3, 1, 1], [100 / 3] * 3),
               helper.make_tensor("mean", tensor.FLOAT, [1, 3, 1, 1], [1 / 3] * 3),
               helper.make_tensor("offset", tensor.FLOAT, [], [confidence_offset])]
    return save_contract_model(path, "confident", nodes, weights, ports, graph="adapted")


def signal_stack() -> tuple[int, int, int]:
    """The calling thread's signal stack (sigaltstack): (address, flags, size)."""
    import ctypes

    class Stack(ctypes.Structure):
        _fields_ = [("ss_sp", ctypes.c_void_p), ("ss_flags", ctypes.c_int), ("ss_size", ctypes.c_size_t)]

    stack = Stack()
    ctypes.CDLL(None).sigaltstack(None, ctypes.byref(stack))
    return stack.ss_sp or 0, stack.ss_flags, stack.ss_size
