"""The benchmark's scripts (python -m dmn_bench.<script>) check their options by the same specs as dmn-bench: a
value out of bounds is a usage error naming its option, a missing file one line."""
import pytest
from click.testing import CliRunner

from dmn_bench import graph_compare, portability, tensorrt_check, torch_timing
from dmn_runtime import load_model
from dmn_runtime.registry import bundled_file

SYNTHETIC = str(bundled_file("synthetic"))


@pytest.mark.parametrize("command, arguments, message", [
    (graph_compare.main, [SYNTHETIC, SYNTHETIC, "--threads", "0"], "--threads must be >= 1 and <= 256, got 0."),
    (graph_compare.main, [SYNTHETIC, SYNTHETIC, "--seconds", "4000"], "--seconds must be > 0 and <= 3600, got 4000."),
    (graph_compare.main, [SYNTHETIC, SYNTHETIC, "--rounds", "1.5"], "--rounds must be a whole number, got 1.5."),
    (portability.main, [SYNTHETIC, SYNTHETIC, "--seconds", "0"], "--seconds must be > 0 and <= 3600, got 0."),
    (tensorrt_check.main, [SYNTHETIC, "--seconds", "nan"], "--seconds must be a finite number, got nan."),
    (torch_timing.main, ["--iters", "0"], "--iters must be >= 1 and <= 1e+06, got 0."),
    (torch_timing.main, ["--warmup", "-1"], "--warmup must be >= 0 and <= 10000, got -1."),
])
def test_a_value_out_of_bounds_is_a_usage_error_naming_its_option(command, arguments, message):
    result = CliRunner().invoke(command, arguments)
    option = next(argument for argument in arguments if argument.startswith("--"))
    assert (result.exit_code, result.stderr) == (2, f"error: Invalid value for '{option}': {message}\n")


@pytest.mark.parametrize("command, arguments, message", [
    (tensorrt_check.main, ["nope.onnx"], "error: nope.onnx: no such model file\n"),
    (portability.main, ["nope.onnx", SYNTHETIC], "error: nope.onnx: neither a bundled model (driving, flying, monkaa, "
                                               "sintel, kitti2015, synthetic) nor an existing file\n"),
])
def test_a_missing_model_file_is_one_line(command, arguments, message):
    result = CliRunner().invoke(command, arguments)
    assert (result.exit_code, result.stderr) == (1, message)


@pytest.mark.torch
@pytest.mark.parametrize("arguments, message", [
    (["--device", "potato"], "error: --device potato: not a torch device (cpu, cuda or cuda:N)\n"),
    (["--device", "meta"], "error: --device meta: runs on cpu or cuda, not meta\n"),
    (["--res", "16X16", "--device", "cpu"], "error: --res 16x16 is given twice\n"),
    # the rows were written as JSON over whatever the name held (an image)
    (["--device", "cpu", "--json", "l.png"], "error: l.png: --json output must end in .json\n"),
])
def test_torch_timing_refuses_a_device_it_cannot_run_on_or_a_size_twice_in_one_line(arguments, message):
    result = CliRunner().invoke(torch_timing.main, ["--res", "16x16", "--iters", "1", *arguments])
    assert (result.exit_code, result.stderr) == (1, message)


@pytest.mark.torch
def test_torch_timing_default_device_on_a_machine_without_cuda_is_one_line():
    import torch

    if torch.cuda.is_available():
        pytest.skip("this torch sees a CUDA GPU")
    result = CliRunner().invoke(torch_timing.main, ["--res", "16x16", "--iters", "1"])
    assert (result.exit_code, result.stderr) == (1, "error: --device cuda: this torch build sees no CUDA GPU\n")


@pytest.mark.parametrize("command, arguments, message", [
    (graph_compare.main, [str(bundled_file("sintel")), str(bundled_file("kitti2015")), "--res", "16x16"],
     f"error: OLD and NEW are not exports of one model: {bundled_file('sintel')} is sintel (3 input channels, "
     f"weights {load_model('sintel', backend='onnxruntime').metadata.source_sha256[:12]}), {bundled_file('kitti2015')} "
     f"is kitti2015 (1 input channel, weights "
     f"{load_model('kitti2015', backend='onnxruntime').metadata.source_sha256[:12]})\n"),
    (portability.main, [str(bundled_file("sintel")), str(bundled_file("kitti2015"))],
     f"error: DYNAMIC and STATIC are not exports of one model: {bundled_file('sintel')} is sintel (3 input channels, "
     f"weights {load_model('sintel', backend='onnxruntime').metadata.source_sha256[:12]}), {bundled_file('kitti2015')} "
     f"is kitti2015 (1 input channel, weights "
     f"{load_model('kitti2015', backend='onnxruntime').metadata.source_sha256[:12]})\n"),
])
def test_two_files_that_are_not_exports_of_one_model_are_one_line_before_any_timing(command, arguments, message):
    result = CliRunner().invoke(command, arguments)
    assert (result.exit_code, result.stderr) == (1, message)
