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


@pytest.mark.parametrize("flags, given, precisions, notes", [
    (("avx2",), (), ("fp32",), ["note: --train-precision's default bf16 left out: this cpu has no bf16 support "
                                "(AVX512-BF16 or AMX)"]),
    (("avx2", "avx512_bf16"), (), ("fp32", "bf16"), []),
    (("avx2",), ("fp32",), ("fp32",), []),
])
def test_train_precisions_default_to_what_this_cpu_runs_and_say_what_they_left_out(cpu_with, flags, given,
                                                                                  precisions, notes):
    from dmn_bench.train_timing import train_precisions

    cpu_with(*flags)
    assert train_precisions(given, "cpu") == ("cpu", precisions, notes)


@pytest.mark.parametrize("given, provider, message", [
    (("bf16",), "cpu", "--train-precision bf16: this cpu has no bf16 support (AVX512-BF16 or AMX); use fp32"),
    (("fp16",), "cpu", "--train-precision fp16 is for CUDA; on a CPU use bf16 or fp32"),
    (("fp32",), "cuda", "--provider cuda: this torch build sees no CUDA GPU"),
])
def test_train_precisions_given_are_refused_in_their_options_words(cpu_with, given, provider, message):
    import torch

    from dmn_bench.train_timing import train_precisions
    from dmn_export.errors import TrainingError

    if provider == "cuda" and torch.cuda.is_available():
        pytest.skip("this torch sees a CUDA GPU")
    cpu_with("avx2")
    with pytest.raises(TrainingError) as error:
        train_precisions(given, provider)
    assert str(error.value) == message


def test_dmn_bench_train_with_its_defaults_runs_on_a_cpu_without_bf16(cpu_with):
    cpu_with("avx2")
    result = CliRunner().invoke(main, ["--train", "--res", "16x16", "--batch", "1", "--iters", "1", "--warmup", "0",
                                       "--no-peak"])
    assert result.exit_code == 0, result.output
    assert "train-fp32" in result.stdout and "train-bf16" not in result.stdout
    assert "note: --train-precision's default bf16 left out: this cpu has no bf16 support" in result.stdout
