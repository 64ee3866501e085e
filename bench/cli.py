"""``dmn-bench``: throughput and latency per resolution, against the paper's claims, with optional baselines."""
from __future__ import annotations

import sys
from pathlib import Path

import click

from dmn_export.training.config import PRECISIONS  # plain data: no torch at import
from dmn_runtime.backends.providers import PROVIDER_CHOICES
from dmn_runtime.cli.common import (COMMAND_SETTINGS, FiniteFloat, live_options, reports_errors, variant_options,
                                   whole_number)
from dmn_runtime.validation.numbers import MAX_THREADS

from dmn_bench.plan import COMPARE, MAX_BATCH, MAX_ITERS, MAX_SECONDS, MAX_WARMUP, PRESET_CHOICES


@click.command(**COMMAND_SETTINGS)
@click.option("--res", "resolutions", multiple=True, metavar="WxH", help="Resolution, repeatable (e.g. 1024x436).")
@click.option("--preset", type=click.Choice(PRESET_CHOICES), default=None,
              help="The paper's resolutions with their models.")
@click.option("--model", default=None, metavar="NAME|PATH", help="Model for every resolution.")
@click.option("--provider", type=click.Choice(PROVIDER_CHOICES), default="auto", show_default=True)
@variant_options(streams="Each dmn row")
@click.option("--batch", "batches", type=whole_number(1, MAX_BATCH), multiple=True, help="Batch size, repeatable. [1]")
@click.option("--threads", type=whole_number(1, MAX_THREADS), default=None, help="Intra-op threads. [ORT default]")
@click.option("--warmup", type=whole_number(0, MAX_WARMUP), default=3, show_default=True)
@click.option("--iters", type=whole_number(1, MAX_ITERS), default=None, help="Timed calls (instead of --seconds).")
@click.option("--seconds", type=FiniteFloat(0, MAX_SECONDS, min_open=True), default=5.0, show_default=True,
              help="Time each row (or the live input) for this long.")
@click.option("--compare", multiple=True, type=click.Choice(COMPARE),
              help="Extra rows: naive (legacy export of the plain port), torch (eager), sgbm (OpenCV), variants "
                   "(every explicit --backend/--precision that runs here, beside the default's row).")
@click.option("--files", is_flag=True,
              help="Also time dmn-infer's pipeline on PNG pairs in a temporary folder (read, run, KITTI PNGs written): "
                   "the dmn-files rows, pairs/s end to end.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None)
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False, path_type=Path), default=None)
@click.option("--no-peak", is_flag=True, help="Skip the numpy SGEMM measurement of the CPU's practical peak.")
@click.option("--profile", "profile_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Also profile each resolution per layer on both backends (ONNX Runtime fp32; OpenVINO in the "
                   "default's precision): print the tables (time, multiply-adds, GFLOP/s, share of the frame) and "
                   "write them and ONNX Runtime's trace here.")
@click.option("--train", "train", is_flag=True,
              help="Time training steps instead: samples/s at each --res as the crop WxH (needs the export extra).")
@click.option("--train-precision", "train_precisions", multiple=True,
              type=click.Choice([p for p in PRECISIONS if p != "auto"]),
              help="With --train, repeatable. [fp32 and bf16]")
@live_options
@click.option("--sbs", is_flag=True, help="The one live stream is side-by-side (left half, right half).")
@reports_errors
def main(**options) -> None:
    """Measure DenseMapNet's speed per resolution, beside the paper's claims; or on live input (--camera,
    --capture) end to end, capture to disparity, for --seconds or --iters pairs."""
    from dmn_runtime.cli.common import say
    from dmn_runtime.io.reports import format_table, write_csv, write_json
    from dmn_runtime.validation.messages import one_line

    from dmn_bench.harness import ROW_COLUMNS
    from dmn_bench.plan import BenchOptions, plan_bench
    from dmn_bench.profiling import format_profile
    from dmn_bench.run import run_bench

    plan = plan_bench(BenchOptions(**options))
    report = run_bench(plan, say=say)
    report["command"] = ["dmn-bench", *sys.argv[1:]]
    click.echo(format_table(report["results"], ROW_COLUMNS))
    for note in report["notes"]:
        click.echo(one_line(note))
    for profile in report.get("profiles", ()):
        click.echo(format_profile(profile))
    if plan.options.json_path:
        write_json(plan.options.json_path, report)
    if plan.options.csv_path:
        write_csv(plan.options.csv_path, report["results"])
