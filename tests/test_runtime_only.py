"""A runtime-only install (``pip install .``, no extras) runs dmn-infer, dmn-bench and dmn-eval: each command
runs here in a process where torch, onnx, onnxscript and h5py (the export extra) cannot be imported."""
import subprocess
import sys

import pytest

from dmn_runtime.io.formats import write_pfm
from dmn_runtime.io.images import write_image
from dmn_runtime.registry import DEFAULT_MODEL

from .helpers import SAMPLES
from .synthetic import render_stereo_pair

EXPORT_EXTRA = ("torch", "onnx", "onnxscript", "h5py")


def run_without_export_extra(module: str, *args, command: str = "main") -> subprocess.CompletedProcess:
    code = (f"import sys\nfor name in {EXPORT_EXTRA!r}:\n    sys.modules[name] = None\n"
            f"from {module} import {command}\nsys.argv = ['command', *sys.argv[1:]]\n{command}()")
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True)


def test_dmn_infer_runs(tmp_path):
    result = run_without_export_extra("dmn_runtime.cli.infer", SAMPLES / "left.png", SAMPLES / "right.png",
                                      "-o", tmp_path / "d.pfm", "--model", "kitti2015")
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "d.pfm").is_file()


def test_dmn_bench_runs_with_flops_and_refuses_only_the_torch_rows(tmp_path):
    result = run_without_export_extra("dmn_bench.cli", "--res", "64x32", "--iters", "1", "--warmup", "0",
                                      "--no-peak", "--compare", "sgbm")
    assert result.returncode == 0, result.stderr
    row = result.stdout.splitlines()[1].split()
    header = result.stdout.splitlines()[0].split()
    assert row[0] == "64x32" and row[1].startswith("dmn") and row[2] == DEFAULT_MODEL  # the default's variant
    assert row[header.index("GFLOP")] != "-"  # GFLOP counted
    refused = run_without_export_extra("dmn_bench.cli", "--res", "64x32", "--compare", "naive")
    assert (refused.returncode, refused.stderr) == (
        1, "error: --compare naive/torch needs onnx, from the export extra (pip install 'densemapnet-runtime[export]')\n")


def test_dmn_eval_runs(tmp_path):
    scene = tmp_path / "data" / "S"
    scene.mkdir(parents=True)
    left, right, truth = render_stereo_pair(64, 32, seed=2)
    write_image(scene / "im0.png", left), write_image(scene / "im1.png", right)
    write_pfm(scene / "disp0.pfm", truth)
    result = run_without_export_extra("dmn_eval.cli", "--format", "middlebury", "--root", tmp_path / "data",
                                      "--model", "kitti2015", "--baseline", "sgbm")
    assert result.returncode == 0, result.stderr
    assert [line.split()[:3] for line in result.stdout.splitlines()[1:3]] == [
        ["kitti2015", "middlebury", "1"], ["sgbm", "middlebury", "1"]]


@pytest.mark.parametrize("module", ["dmn_runtime", "dmn_runtime.cli.infer", "dmn_bench.cli", "dmn_runtime.backends.flops",
                                    "dmn_eval.cli", "dmn_eval.datasets", "dmn_eval.evaluate"])
def test_runtime_modules_import_without_the_export_extra(module):
    code = f"import sys\nfor name in {EXPORT_EXTRA!r}:\n    sys.modules[name] = None\nimport {module}"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("module, command, args, message", [
    ("dmn_export.training.cli", "train_command", ["--synthetic", "--max-disparity", "64", "--steps", "1", "-o", "{tmp}/m.pt"],
     "dmn-train needs torch"),
    ("dmn_export.cli", "export_command", ["{tmp}/m.pt", "{tmp}/m.onnx"], "dmn-export needs torch"),
    ("dmn_export.cli", "convert_command", ["{tmp}/m.h5", "{tmp}/m.pt"], "dmn-convert needs torch"),
])
def test_the_torch_commands_name_the_missing_extra(tmp_path, module, command, args, message):
    result = run_without_export_extra(module, *[a.replace("{tmp}", str(tmp_path)) for a in args], command=command)
    assert (result.returncode, result.stderr) == (
        1, f"error: {message}, from the export extra (pip install 'densemapnet-runtime[export]')\n")
    assert list(tmp_path.iterdir()) == []
