"""The test infrastructure CI relies on: the README's commands as .ci/run reads them, the markers and the one
function that decides which marked tests run, and the helpers that let the runtime's tests run without onnx."""
import subprocess
from pathlib import Path

import pytest

from dmn_runtime.registry import bundled_file

from .helpers import IMPORTS_AT_TOP, MARKERS, marked, onnx, why_missing, without_metadata

ROOT = Path(__file__).resolve().parent.parent
OPENVINO = "needs openvino, from the openvino extra (pip install 'densemapnet-runtime[openvino]')"
LACKS = "--precision {}: this CPU has none"


def readme_command(number: int) -> str:
    return subprocess.run(["bash", ROOT / ".ci" / "readme_command", str(number)], capture_output=True, text=True,
                          check=True).stdout.rstrip("\n")


@pytest.mark.skipif(not (ROOT / ".ci" / "run").is_file(), reason="these tests are not in the project's tree")
def test_ci_runs_the_readmes_two_opening_commands_as_written():
    readme = (ROOT / "README.md").read_text().splitlines()
    first, second = readme_command(1), readme_command(2)
    assert first in readme and second in readme
    assert first.startswith("pip install . && dmn-infer ")
    # The pinned CPU wheel before the extras, which would otherwise pull an unpinned torch.
    assert second.startswith("pip install torch==2.13.0 && pip install -e \".[export,dev]\" && ")
    assert second.endswith("python -m pytest -q")
    assert ".ci/readme_command 1" in (ROOT / ".ci" / "run").read_text()
    assert ".ci/readme_command 2" in (ROOT / ".ci" / "run").read_text()


def test_the_registered_markers_are_those_the_conftest_decides_on(pytestconfig):
    assert {line.split(":")[0] for line in pytestconfig.getini("markers")} >= MARKERS


@pytest.mark.parametrize("where", IMPORTS_AT_TOP)
def test_every_path_marked_whole_exists(where):
    assert (ROOT / "tests" / where).exists()


@pytest.mark.parametrize("marker, installed, expected", [
    ("onnx", set(), "needs onnx, from the export extra (pip install 'densemapnet-runtime[export]')"),
    ("torch", {"onnx"}, "needs torch, from the export extra (pip install 'densemapnet-runtime[export]')"),
    ("ray", set(), "needs ray, from the ray extra (pip install 'densemapnet-runtime[ray]')"),
    ("openvino", {"ray"}, OPENVINO),
    ("onnx", {"onnx"}, ""),
    ("openvino", {"openvino"}, ""),
    ("bf16", set(), OPENVINO),                           # OpenVINO first: it reads the CPU's capabilities
    ("int8", {"onnx"}, OPENVINO),
    ("bf16", {"openvino"}, "--precision bf16: this CPU has none"),
    ("int8", {"openvino"}, "--precision int8: this CPU has none"),
])
def test_a_marked_test_runs_only_where_its_module_and_instructions_are(marker, installed, expected):
    assert why_missing(marker, installed.__contains__, LACKS.format) == expected


def test_a_cpu_with_the_instructions_runs_the_precisions_tests():
    assert why_missing("bf16", {"openvino"}.__contains__, lambda precision: "") == ""


@pytest.mark.parametrize("needing, expected", [
    (("b",), ["a", pytest.param("b", marks=pytest.mark.onnx), "c"]),
    ((), ["a", "b", "c"]),
])
def test_only_the_rows_that_need_an_extra_carry_its_marker(needing, expected):
    assert marked(["a", "b", "c"], "onnx", *needing) == expected


def test_a_row_that_is_not_in_the_table_is_refused():
    with pytest.raises(ValueError, match="^not among the cases: d$"):
        marked(["a", "b"], "onnx", "d")


@pytest.mark.onnx
@pytest.mark.parametrize("name", ["kitti2015", "driving"])
def test_a_bundled_model_without_its_metadata_is_the_same_graph(name):
    data = bundled_file(name).read_bytes()
    expected = onnx.load_from_string(data)
    del expected.metadata_props[:]
    assert without_metadata(data) == expected.SerializeToString()
