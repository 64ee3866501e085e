import sys

import pytest
from click.testing import CliRunner

from dmn_bench.graph_compare import layer_table, main, openvino_request
from dmn_runtime.registry import bundled_file

from ..helpers import signal_stack


def test_the_layer_table_shows_the_costliest_layers_their_rate_and_the_rest_in_one_row():
    layers = [("conv", "Conv", 4.0, 0.002), ("gather", "Gather", 3.0, None), ("pool", "MaxPool", 2.0, None),
              ("add", "Add", 1.0, None)]
    assert layer_table("ONNX Runtime, old (a.onnx)", layers, top=2) == [
        "ONNX Runtime, old (a.onnx): 4 layers, 10.0 ms summed", "",
        "| layer | op | ms / frame | GMAC | GFLOP/s | share % |", "| --- | --- | ---: | ---: | ---: | ---: |",
        "| `conv` | Conv | 4.0 | 0.002 | 1.0 | 40.0 |", "| `gather` | Gather | 3.0 | - | - | 30.0 |",
        "| 2 more | | 3.0 | | | 30.0 |", ""]


@pytest.mark.openvino
def test_two_files_are_timed_in_both_backends_and_profiled_layer_by_layer():
    synthetic = str(bundled_file("synthetic"))
    result = CliRunner().invoke(main, [synthetic, synthetic, "--res", "24x16", "--seconds", "0.2", "--rounds", "1",
                                       "--profile", "--runs", "1"])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert lines[0] == ("synthetic at 24x16, 1 alternating rounds of 0.2 s in all; new differs from old by at most "
                        "0 px")
    assert [line.split(" | ")[0] for line in lines[3:5]] == ["| ONNX Runtime", "| OpenVINO f32"]
    assert [line.split(":")[0] for line in lines if line.endswith("ms summed")] == [
        "ONNX Runtime, old (synthetic.onnx)", "OpenVINO f32, old (synthetic.onnx)",
        "ONNX Runtime, new (synthetic.onnx)", "OpenVINO f32, new (synthetic.onnx)"]


def test_a_bad_resolution_is_one_line():
    synthetic = str(bundled_file("synthetic"))
    result = CliRunner().invoke(main, [synthetic, synthetic, "--res", "24"])
    assert (result.exit_code, result.stderr) == (1, "error: --res must be WIDTHxHEIGHT (e.g. 1024x436), got '24'\n")


@pytest.mark.openvino
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="sigaltstack as Linux lays it out")
def test_two_requests_freed_out_of_order_leave_the_threads_signal_stack_as_it_was():
    """Each request's Core loads a CPU plugin that sets a signal stack and frees it with itself: left set, the next
    Ctrl-C (a later test's SIGINT) was a segmentation fault of the whole test run."""
    before = signal_stack()
    first, second = (openvino_request(bundled_file(name), (1, 1, 16, 24), None) for name in ("synthetic", "kitti2015"))
    del first, second
    assert signal_stack() == before


def test_a_file_that_is_not_a_model_is_one_line(tmp_path):
    synthetic, text = str(bundled_file("synthetic")), tmp_path / "notes.onnx"
    text.write_text("not a model\n")
    result = CliRunner().invoke(main, [synthetic, str(text), "--res", "24x16"])
    assert result.exit_code == 1
    assert result.stderr.startswith(f"error: {text}: cannot be loaded by ONNX Runtime (")
    assert result.stderr.count("\n") == 1
