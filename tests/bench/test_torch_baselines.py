"""Baselines that need the export extra (torch); skipped with a runtime-only install."""
import json

import pytest
from click.testing import CliRunner

from dmn_bench.cli import main

pytestmark = [pytest.mark.torch, pytest.mark.onnx]


def test_naive_and_torch_rows_are_measured_beside_the_export(tmp_path):
    result = CliRunner().invoke(main, ["--res", "48x32", "--iters", "2", "--warmup", "0", "--compare", "naive",
                                       "--compare", "torch", "--no-peak", "--backend", "onnxruntime", "--json",
                                       str(tmp_path / "b.json")])
    assert result.exit_code == 0, result.output
    rows = json.loads((tmp_path / "b.json").read_text())["results"]
    assert [(r["variant"], r["provider"]) for r in rows] == [("dmn", "cpu"), ("naive", "cpu"), ("torch", "torch-cpu")]
    # the naive graph does the work of the layer-for-layer network; the exported one less
    assert rows[1]["gflop_per_frame"] > rows[0]["gflop_per_frame"]
    assert "48x32 batch 1: the exported model runs at " in result.stdout


def test_torch_timing_rows_cover_both_variants_and_every_dtype(tmp_path):
    from dmn_bench.torch_timing import main as torch_timing

    result = CliRunner().invoke(torch_timing, ["--res", "48x32", "--device", "cpu", "--dtype", "float32",
                                               "--dtype", "bfloat16", "--warmup", "0", "--iters", "1",
                                               "--json", str(tmp_path / "t.json")])
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "t.json").read_text())
    assert report["device"] == "cpu"
    assert [(r["variant"], r["extra"]["dtype"]) for r in report["results"]] == [
        ("plain", "float32"), ("plain", "bfloat16"), ("fast", "float32"), ("fast", "bfloat16")]
    assert all(r["provider"] == "torch-cpu" and r["iterations"] == 1 and r["claim_hz"] is None
               for r in report["results"])


def test_torch_timing_rates_the_paper_presets_against_their_claims():
    from dmn_bench.harness import Budget
    from dmn_bench.plan import Run
    from dmn_bench.torch_timing import torch_rows

    rows = torch_rows([Run("1224x200", 1224, 200, "kitti2015")], device="cpu", dtypes=("float32",),
                      budget=Budget(warmup=0, iterations=1))
    assert [(r["variant"], r["claim_hz"]) for r in rows] == [("plain", 66.0), ("fast", 66.0)]
    assert all(r["ratio_to_claim"] == r["hz"] / 66.0 for r in rows)
