"""What every command shares: one-line errors and reports, number options held to check_number."""
import dataclasses
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from dmn_runtime import options
from dmn_runtime.cli.common import COMMAND_SETTINGS, OneLineUsageCommand, options_of, reports_errors, say
from dmn_runtime.errors import InputError


@click.command()
@click.argument("text")
@reports_errors
def fails(text):
    raise InputError(text)


@pytest.mark.parametrize("text, line", [
    pytest.param("a.png: no such file", "error: a.png: no such file", id="plain"),
    pytest.param("a\nb.png: no such file", "error: a\\nb.png: no such file", id="newline"),
    pytest.param("\x1b[31mred.png: no such file", "error: \\x1b[31mred.png: no such file", id="escape"),
    pytest.param("\udcff.png: no such file", "error: \\xff.png: no such file", id="undecodable_byte"),
    pytest.param("\ud800.png: no such file", "error: \\ud800.png: no such file", id="lone_surrogate"),
])
def test_an_error_is_one_line_with_control_characters_escaped_and_exit_1(text, line):
    result = CliRunner().invoke(fails, [text])
    assert (result.exit_code, result.stderr) == (1, f"{line}\n")


def _raise(kind):
    from dmn_runtime.io.formats import SaturationWarning

    raise {"os": OSError(5, "Input/output error"), "os_file": OSError(5, "Input/output error", "a.png"),
           "os_bare": OSError(), "memory": MemoryError("Unable to allocate 8.00 GiB"), "memory_bare": MemoryError(),
           "warning": DeprecationWarning("`x` is deprecated"),
           "our_warning": SaturationWarning("d.png: 3 disparity values above 255.996 px saturated")}[kind]


@click.command()
@click.argument("kind")
@reports_errors
def raises(kind):
    _raise(kind)


@click.command()
@reports_errors
def stopped_while_importing():
    try:
        raise SystemExit(129)  # exit_on_signals' SIGHUP, raised inside onnxruntime's module initialisation
    except SystemExit as stop:
        raise ImportError("initialization failed") from stop


def test_a_stop_signal_during_a_c_extensions_import_stops_the_command_as_anywhere_else():
    result = CliRunner().invoke(stopped_while_importing, [])
    assert (result.exit_code, result.stderr) == (129, "")


@click.command()
@click.argument("stop", type=int)
@reports_errors
def stopped_inside_a_library(stop):
    """torch.onnx.export heard SIGTERM while importing torch._dynamo: its next line met a half-imported module (an
    AttributeError while handling the SystemExit), which it wrapped in a TorchExportError of its own."""
    try:
        try:
            raise KeyboardInterrupt() if stop == 130 else SystemExit(stop)
        except BaseException:
            raise AttributeError("module 'torch._dynamo' has no attribute 'exc'")
    except AttributeError as first:
        raise InputError("torch.onnx.export failed: Failed to export the model with torch.export.") from first


@pytest.mark.parametrize("stop, exit_code, stderr", [
    (143, 143, ""), (129, 129, ""), (130, 130, ""),
    # a SystemExit that is no stop signal's (a library's own sys.exit(1)) leaves the error as it is
    (1, 1, "error: torch.onnx.export failed: Failed to export the model with torch.export.\n"),
])
def test_a_stop_signal_a_library_wrapped_in_its_own_error_stops_the_command_as_the_signal(stop, exit_code, stderr):
    result = CliRunner().invoke(stopped_inside_a_library, [str(stop)])
    assert (result.exit_code, result.stderr) == (exit_code, stderr)


@click.command()
@click.argument("kind")
@click.option("--scale", default=1.0)
@reports_errors
def raises_with_scale(kind, scale):
    _raise(kind)


@pytest.mark.parametrize("command, kind, line", [
    (raises, "os", "error: Input/output error"),
    (raises, "os_file", "error: a.png: Input/output error"),
    (raises, "os_bare", "error: OSError"),
    (raises_with_scale, "memory", "error: out of memory (Unable to allocate 8.00 GiB); try smaller images, a smaller "
                                  "--scale or fewer at once"),
    (raises_with_scale, "memory_bare", "error: out of memory; try smaller images, a smaller --scale or fewer at once"),
    # a command without --scale (dmn-convert, dmn-train) is not told to use one
    (raises, "memory", "error: out of memory (Unable to allocate 8.00 GiB)"),
    (raises, "memory_bare", "error: out of memory"),
    # a warning that a filter (PYTHONWARNINGS=error) raised: ours is one of our errors, a library's says what it is
    (raises, "warning", "error: `x` is deprecated (DeprecationWarning, an error by the warnings filter)"),
    (raises, "our_warning", "error: d.png: 3 disparity values above 255.996 px saturated"),
])
def test_an_os_or_memory_error_or_a_raised_warning_is_one_line_and_exit_1(command, kind, line):
    result = CliRunner().invoke(command, [kind])
    assert (result.exit_code, result.stderr) == (1, f"{line}\n")


def test_say_prints_one_line_on_stderr(capsys):
    say("failed: a\rb.png\u2028: not a readable image")
    assert capsys.readouterr().err == "failed: a\\rb.png\\u2028: not a readable image\n"


@pytest.mark.parametrize("arguments, message", [
    (["-o", "a.pfm", "--output", "b.pfm"], "error: -o/--output is given twice; give it once"),
    (["--model", "kitti2015", "--model", "synthetic"], "error: --model is given twice; give it once"),
    (["--scale=0.5", "--scale", "0.25"], "error: --scale is given twice; give it once"),
])
def test_a_single_value_option_given_twice_is_a_usage_error_not_the_last_one_kept(arguments, message):
    from dmn_runtime.cli.infer import main

    result = CliRunner().invoke(main, ["l.png", "r.png", *arguments])
    assert (result.exit_code, result.stderr) == (2, f"{message}\n")


@pytest.mark.parametrize("arguments, message", [
    (["l.png", "r.png", "-o", ""], "error: -o/--output is empty ('' given); give a path"),
    (["l.png", "r.png", "-o", "d.pfm", "--model", ""], "error: --model is empty ('' given)"),
    (["", "r.png", "-o", "d.pfm"], "error: LEFT is empty ('' given)"),
    (["l.png", "r.png", "-o", "d.pfm", "--vis", ""], "error: --vis is empty ('' given); give a path"),
    (["--capture", "", "--sbs", "-o", "out"], "error: --capture is empty ('' given)"),
])
def test_an_empty_value_is_a_usage_error_naming_its_option(arguments, message):
    from dmn_runtime.cli.infer import main

    result = CliRunner().invoke(main, arguments)
    assert (result.exit_code, result.stderr) == (2, f"{message}\n")


@click.command(cls=OneLineUsageCommand)
@click.argument("name")
@click.option("--count", type=int, default=1)
@click.option("--kind", default="a")
@reports_errors
def counted(name, count, kind):
    if kind != "a":
        raise click.BadParameter(f"{kind!r} is not a kind", param_hint="'--kind'")
    if name == "stop":
        raise KeyboardInterrupt
    if name == "stop_while_importing":
        try:
            raise KeyboardInterrupt  # Ctrl-C inside onnxruntime's module initialisation
        except KeyboardInterrupt as stop:
            raise ImportError("initialization failed") from stop


@pytest.mark.parametrize("arguments, line", [
    (["a", "--count", "x"], "error: Invalid value for '--count': 'x' is not a valid integer."),
    (["a", "--cuont", "2"], "error: No such option '--cuont'. Did you mean '--count'?"),
    ([], "error: Missing argument 'NAME'. (Usage: counted [OPTIONS] NAME)"),
    (["a", "--kind", "b"], "error: Invalid value for '--kind': 'b' is not a kind"),  # raised by the command
])
def test_a_usage_error_is_one_line_and_exit_2_not_clicks_four(arguments, line):
    result = CliRunner().invoke(counted, arguments)
    assert (result.exit_code, result.stderr) == (2, f"{line}\n")


@pytest.mark.parametrize("name", ["stop", "stop_while_importing"])
def test_ctrl_c_is_a_clean_stop_with_exit_130_as_sigterm_is_143(name):
    result = CliRunner().invoke(counted, [name])
    assert (result.exit_code, result.stderr) == (130, "")


def test_help_stays_clicks_help():
    result = CliRunner().invoke(counted, ["--help"])
    assert result.exit_code == 0 and result.stdout.splitlines()[0] == "Usage: counted [OPTIONS] NAME"


@click.command()
@click.argument("kind")
@reports_errors
def fails_natively(kind):
    raise {"import": ImportError("/venv/lib/python3.11/site-packages/onnxruntime/capi/x.so: failed to map segment "
                                 "from shared object", path="/venv/lib/python3.11/site-packages/onnxruntime/capi/x.so"),
           "runtime": RuntimeError("DefaultCPUAllocator: can't allocate memory: you tried to allocate 8 bytes")}[kind]


@pytest.mark.parametrize("kind, line", [
    ("import", "error: not enough memory to load onnxruntime (failed to map segment from shared object)"),
    ("runtime", "error: out of memory (you tried to allocate 8 bytes)"),
])
def test_a_native_library_out_of_memory_at_a_commands_top_is_one_line_naming_memory(monkeypatch, kind, line):
    from dmn_runtime.validation import memory

    monkeypatch.setattr(memory, "ADDRESS_SPACE_LIMIT", None)  # no `ulimit -v` here
    result = CliRunner().invoke(fails_natively, [kind])
    assert (result.exit_code, result.stderr) == (1, f"{line}\n")


@dataclasses.dataclass(kw_only=True)
class _Required:
    output: Path = options.path("--output", "", short="-o", required=True).field()
    scale: float = options.number("--scale", minimum=0, min_open=True, default=1.0).field()


@click.command("needs-o", **COMMAND_SETTINGS)
@options_of(_Required)
def _required_command(**given):
    click.echo(f"ran {given['output']} {given['scale']}")


@pytest.mark.parametrize("args, code, output", [
    ([], 2, "error: Missing option '-o' / '--output'. (Usage: needs-o [OPTIONS])"),      # click 8.2+ took the given default None as a value
    (["-o", "x.pfm"], 0, "ran x.pfm 1.0"),
])
def test_a_required_option_built_from_its_spec_is_required(args, code, output):
    result = CliRunner().invoke(_required_command, args)
    assert (result.exit_code, result.output.strip().splitlines()[0]) == (code, output)


def test_no_command_asks_click_whether_a_path_is_readable():
    """An existing output the user may not read is replaced by a rename: click.Path's readable=True refused it as a
    usage error ('Path ... is not readable', exit 2); readability is the plan's to check, with its own message."""
    from importlib.metadata import entry_points

    import click

    commands = [point.load() for point in entry_points(group="console_scripts") if point.value.startswith("dmn_")]
    assert len(commands) == 8
    paths = [param for command in commands for param in getattr(command, "params", [])
             if isinstance(param.type, click.Path)]
    assert paths and [param.name for param in paths if param.type.readable] == []
