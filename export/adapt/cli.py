"""``dmn-adapt``: fit DenseMapNet to a camera's own pairs, without their truth, within a time budget, and write an
ordinary ONNX model (with a confidence output) only where it beats its start on the no-truth score."""
from __future__ import annotations

import sys
import time

import click

from dmn_runtime.errors import NOT_BETTER_EXIT
from dmn_runtime.extras import require_modules
from dmn_runtime.cli.common import COMMAND_SETTINGS, options_of, reports_errors, say

from dmn_export.adapt.plan import AdaptOptions


@click.command(**COMMAND_SETTINGS)
@options_of(AdaptOptions)
@reports_errors
def adapt_command(**options) -> None:
    """Adapt DenseMapNet to LEFT RIGHT (one pair, two folders, two globs, two videos, --sbs video or --list) and
    write OUTPUT (.onnx), ready for dmn-infer, dmn-bench and dmn-eval.

    \b
    dmn-adapt left.png right.png -o mine.onnx                  # five minutes, the best bundled start
    dmn-adapt left/ right/ -o mine.onnx --minutes 10 --vis report.png
    dmn-adapt rig.mp4 --sbs -o mine.onnx                       # frames spread over the video

    Ctrl-C (or SIGTERM) stops the training and writes the best model so far; --resume continues a stopped run.
    """
    from dmn_export.adapt.plan import plan_adapt

    started = time.perf_counter()  # --minutes counts from here
    plan = plan_adapt(AdaptOptions(**options))
    require_modules("dmn-adapt", "export", "torch", "onnx")
    from dmn_export.adapt.run import NotBetter, run_adapt

    try:
        adapted = run_adapt(plan, report=say, started=started)
    except NotBetter as error:
        say(f"error: {error}")
        sys.exit(NOT_BETTER_EXIT)
    say(f"{adapted.output}: adapted from {adapted.init} in {adapted.steps} steps ({adapted.train_seconds:.0f} s of "
        f"training, {adapted.seconds:.0f} s in all); no-truth score {adapted.before:.4f} -> {adapted.after:.4f}")
