"""Memory: the address-space limit (ulimit -v) counts beside MemAvailable, and a native library's failure for want
of memory is named as such."""
import contextlib
import re

import pytest

from dmn_runtime.errors import InputError
from dmn_runtime.validation import memory
from dmn_runtime.validation.messages import to_commands

INFINITY = memory.resource.RLIM_INFINITY
MiB = 2 ** 20


def mapped() -> int:
    with open("/proc/self/status") as handle:
        return next(int(line.split()[1]) * 1024 for line in handle if line.startswith("VmSize:"))


@pytest.fixture
def limit(monkeypatch):
    """Pretend `ulimit -v` leaves ``left`` bytes beside what this process has mapped."""
    def set_limit(left: int | None) -> None:
        monkeypatch.setattr(memory, "ADDRESS_SPACE_LIMIT", None if left is None else mapped() + left)
    return set_limit


def test_the_address_space_limit_bounds_the_memory_available(limit):
    limit(None)
    unlimited = memory.available_memory()
    assert memory.ADDRESS_SPACE_LIMIT is None and unlimited > 300 * MiB and memory.limit_note() == ""
    limit(300 * MiB)
    assert memory.available_memory() == pytest.approx(300 * MiB, abs=16 * MiB)  # VmSize moves a little
    assert memory.limit_note().startswith("the address-space limit (ulimit -v) is ")


@pytest.mark.parametrize("audience, advice", [(contextlib.nullcontext, "try scale=1.84"),
                                               (to_commands, "try --scale 1.84")])
def test_a_job_over_the_address_space_limit_is_refused_naming_it(monkeypatch, audience, advice):
    """The advice in the caller's terms: the API's argument, or (within a command) its flag."""
    monkeypatch.setattr(memory, "ADDRESS_SPACE_LIMIT", 2 ** 30)
    with pytest.raises(InputError) as raised, audience():
        memory.check_memory("inference", 2560, 1440, scale=4.0, available=300 * MiB)
    assert str(raised.value) == ("2560x1440 needs about 1.4 GiB for inference, more than the 300 MiB available (the "
                                 f"address-space limit (ulimit -v) is 1.0 GiB); {advice}")


ORT_SO = "/venv/lib/python3.11/site-packages/onnxruntime/capi/onnxruntime_pybind11_state.so"


@pytest.mark.parametrize("error, line", [
    (ImportError(f"{ORT_SO}: failed to map segment from shared object", name="onnxruntime_pybind11_state",
                 path=ORT_SO), "not enough memory to load onnxruntime (failed to map segment from shared object)"),
    (RuntimeError("Exception from src/inference/src/cpp/core.cpp:117:\nException from src/inference/src/dev/"
                  "plugin.cpp:54:\ncan't alloc\n\n"), "out of memory (can't alloc)"),
    (RuntimeError("[enforce fail at alloc_cpu.cpp:127] data. DefaultCPUAllocator: not enough memory: you tried to "
                  "allocate 100 bytes. Error code 12 (Cannot allocate memory)"),
     "out of memory (you tried to allocate 100 bytes. Error code 12 (Cannot allocate memory))"),
    (MemoryError("Unable to allocate 8.00 GiB"), "out of memory (Unable to allocate 8.00 GiB)"),
    (MemoryError(), "out of memory"),
    (ImportError("libgomp.so.1: cannot allocate memory in static TLS block"), None),
    (ImportError("No module named 'openvino'"), None),
    (RuntimeError("a bug"), None),
])
def test_a_native_librarys_failure_for_want_of_memory_is_named(limit, error, line):
    limit(None)
    assert memory.memory_shortage(error) == line


@pytest.mark.parametrize("limit", [None, 2 ** 30, 4 * 2 ** 30])
def test_an_address_space_of_at_least_1_gib_or_none_set_is_enough(limit):
    assert memory.address_space_refusal(limit) is None


def test_this_processs_address_space_limit_is_read_once_from_rlimit_as():
    soft = memory.resource.getrlimit(memory.resource.RLIMIT_AS)[0]
    assert memory.ADDRESS_SPACE_LIMIT == (None if soft == INFINITY else soft)
    assert memory.ADDRESS_SPACE_REFUSAL == memory.address_space_refusal(memory.ADDRESS_SPACE_LIMIT)


def test_a_command_under_an_address_space_limit_its_libraries_crash_in_is_refused_before_it_loads_them(monkeypatch):
    from click.testing import CliRunner

    from dmn_runtime.cli.infer import main

    monkeypatch.setattr(memory, "ADDRESS_SPACE_REFUSAL", memory.address_space_refusal(440 * MiB))
    result = CliRunner().invoke(main, ["l.png", "r.png", "-o", "d.pfm"])
    assert (result.exit_code, result.stderr) == (1, (
        "error: the address-space limit (ulimit -v) is 440 MiB; the commands need at least 1.0 GiB to load their "
        "native libraries (OpenCV, ONNX Runtime, OpenVINO, torch), which crash below it\n"))


@pytest.mark.parametrize("left, available, message", [
    # the address-space limit bounds: the backend's own counted, and the scale it advises leaves room for it
    (300 * MiB, 300 * MiB, "640x360 needs about 88 MiB for inference and about 256 MiB of OpenVINO's own address "
                           "space, more than the 300 MiB available (the address-space limit (ulimit -v) is 1.0 GiB); "
                           "try scale=0.7"),
    (200 * MiB, 200 * MiB, "640x360 needs about 88 MiB for inference and about 256 MiB of OpenVINO's own address "
                           "space, more than the 200 MiB available (the address-space limit (ulimit -v) is 1.0 GiB); "
                           "raise the address-space limit (ulimit -v)"),
    # MemAvailable bounds (virtual reservations take none of it): the reserve is not counted
    (900 * MiB, 80 * MiB, "640x360 needs about 88 MiB for inference, more than the 80 MiB available (the address-"
                          "space limit (ulimit -v) is 1.0 GiB); try scale=0.95"),
])
def test_a_backends_own_address_space_is_counted_where_the_limit_bounds(monkeypatch, left, available, message):
    reserve = ("OpenVINO", 256 * MiB)
    monkeypatch.setattr(memory, "ADDRESS_SPACE_LIMIT", 2 ** 30)
    monkeypatch.setattr(memory, "address_space_left", lambda: left)
    with pytest.raises(InputError) as raised:
        memory.check_memory("inference", 640, 360, available=available, reserve=reserve)
    assert str(raised.value) == message
    advised = re.search(r"scale=([0-9.]+)", message)
    if advised:  # following the advice passes the check
        scale = float(advised.group(1))
        memory.check_memory("inference", round(640 * scale), round(360 * scale), scale=scale, available=available,
                            reserve=reserve)
