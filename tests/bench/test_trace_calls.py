import pytest
from click.testing import CliRunner

from dmn_bench.trace_calls import main, project_scripts


def test_the_help_names_the_script_and_its_arguments():
    result = CliRunner().invoke(main, ["--help"])
    assert result.exit_code == 0
    assert result.output.splitlines()[0] == "Usage: main [OPTIONS] SCRIPT [ARGS]..."


@pytest.mark.parametrize("arguments, message", [
    (["dmn-foo"], "error: Invalid value for 'SCRIPT': 'dmn-foo' is not one of this project's commands (dmn-adapt, "
                  "dmn-bench, dmn-convert, dmn-eval, dmn-export, dmn-infer, dmn-quantize, dmn-train)"),
    ([], "error: Missing argument 'SCRIPT'. (Usage: main [OPTIONS] SCRIPT [ARGS]...)"),
])
def test_an_unknown_or_missing_script_is_a_one_line_usage_error(arguments, message):
    result = CliRunner().invoke(main, arguments)
    assert (result.exit_code, result.stderr) == (2, f"{message}\n")


def test_a_traced_command_keeps_its_exit_code_and_its_calls_are_listed():
    result = CliRunner().invoke(main, ["--list", "dmn-export", "w.pt", "w.onnx", "--batch", "0"])
    lines = result.stdout.splitlines()
    assert result.exit_code == 0
    assert "   1  dmn_export.plan.plan_export" in lines
    assert lines[-1].startswith("dmn-export: exit 2; ")
    assert sorted(project_scripts()) == ["dmn-adapt", "dmn-bench", "dmn-convert", "dmn-eval", "dmn-export",
                                         "dmn-infer", "dmn-quantize", "dmn-train"]
