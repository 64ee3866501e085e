"""``dmn-infer``: disparity (and depth) from a stereo pair, two folders, two videos, a side-by-side video, or live
input (two cameras or capture URLs, or one side-by-side stream).

The command is click (built from ``InferOptions``, each option declared once) -> ``plan_infer`` (every value
checked, every rule between the options, every output checked against every input) -> ``run_plan``.
"""
from __future__ import annotations

import click

from dmn_runtime.cli.common import COMMAND_SETTINGS, options_of, progress, reports_errors, say
from dmn_runtime.running.options import InferOptions
from dmn_runtime.running.signals import signals_stop


@click.command(**COMMAND_SETTINGS)
@options_of(InferOptions)
@reports_errors
def main(**given) -> int:
    """Estimate disparity for LEFT and RIGHT (images, folders, glob patterns or videos), or for live input."""
    from dmn_runtime.running.plan import plan_infer
    from dmn_runtime.running.run import run_plan

    # Every input and output checked (the plan), then the run -> exit code (0: all pairs done, 1: some failed).
    return run_plan(plan_infer(InferOptions(**given)), say=say, progress=progress, stop_on_signals=signals_stop)
