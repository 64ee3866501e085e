import json

import pytest
from click.testing import CliRunner

from dmn_bench.cli import main
from dmn_bench.harness import Budget
from dmn_bench.train_timing import train_rows

pytestmark = pytest.mark.torch


def test_training_rows_are_samples_per_second_per_crop_and_precision():
    rows = train_rows([(32, 64)], batch=2, precisions=("fp32",), device="cpu", threads=1,
                      budget=Budget(warmup=0, iterations=2))
    assert len(rows) == 1
    row = rows[0]
    assert (row["resolution"], row["variant"], row["batch"], row["iterations"]) == ("64x32", "train-fp32", 2, 2)
    assert row["hz"] > 0 and row["extra"]["samples_per_s"] == row["hz"] and row["extra"]["crop"] == "32x64"


def test_dmn_bench_train_writes_its_rows_to_json(tmp_path):
    result = CliRunner().invoke(main, ["--train", "--res", "64x32", "--batch", "1", "--iters", "1", "--warmup", "0",
                                       "--train-precision", "fp32", "--json", str(tmp_path / "t.json")])
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "t.json").read_text())
    assert [(r["variant"], r["resolution"]) for r in report["results"]] == [("train-fp32", "64x32")]
    assert "training samples/s" in report["notes"][0]


@pytest.mark.parametrize("arguments, message", [
    (["--compare", "sgbm"], "--train times training steps alone: no --compare, --preset, --profile, --model or "
                            "--files"),
    (["--provider", "tensorrt"], "--train runs in torch: --provider auto, cpu or cuda, not tensorrt"),
])
def test_dmn_bench_train_refuses_what_does_not_apply(arguments, message):
    result = CliRunner().invoke(main, ["--train", "--res", "64x32", "--iters", "1", *arguments])
    assert (result.exit_code, result.stderr) == (1, f"error: {message}\n")
