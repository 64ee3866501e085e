"""``dmn-bench``: throughput and latency per resolution, against the paper's claims, with optional baselines."""
from __future__ import annotations

import sys

import click

from dmn_runtime.cli.common import COMMAND_SETTINGS, options_of, reports_errors

from dmn_bench.plan import BenchOptions


@click.command(**COMMAND_SETTINGS)
@options_of(BenchOptions)
@reports_errors
def main(**options) -> None:
    """Measure DenseMapNet's speed per resolution, beside the paper's claims; or on live input (--camera,
    --capture) end to end, capture to disparity, for --seconds or --iters pairs."""
    from dmn_runtime.cli.common import say
    from dmn_runtime.io.reports import format_table, write_csv, write_json
    from dmn_runtime.validation.messages import one_line

    from dmn_bench.harness import ROW_COLUMNS
    from dmn_bench.plan import plan_bench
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
