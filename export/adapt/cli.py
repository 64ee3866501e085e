"""``dmn-adapt``: fit DenseMapNet to a camera's own pairs, without their truth, within a time budget, and write an
ordinary ONNX model (with a confidence output) only where it beats its start on the no-truth score."""
from __future__ import annotations

import sys
import time
from pathlib import Path

import click

from dmn_runtime.errors import NOT_BETTER_EXIT
from dmn_runtime.extras import require_modules
from dmn_runtime.cli.common import (COMMAND_SETTINGS, FiniteFloat, reports_errors,
                                   say, whole_number)
from dmn_runtime.registry import BUNDLED
from dmn_runtime.validation.numbers import MAX_SEED, MAX_THREADS

from dmn_export.adapt.plan import (DEFAULT_MAX_PAIRS, DEFAULT_MINUTES, INIT_AUTO, MAX_MINUTES, MAX_PAIRS, TEACHERS,
                                   AdaptOptions)
from dmn_export.options import TEXT


@click.command(**COMMAND_SETTINGS)
@click.argument("left", required=False)
@click.argument("right", required=False)
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True, help="The adapted model (.onnx).")
@click.option("--list", "list_file", type=click.Path(path_type=Path), default=None,
              help="A file of 'left right' lines (paths relative to it) instead of LEFT RIGHT.")
@click.option("--sbs", is_flag=True, help="LEFT is a side-by-side video (left half, right half).")
@click.option("--minutes", type=FiniteFloat(0, MAX_MINUTES, min_open=True), default=DEFAULT_MINUTES,
              show_default=True, help="Wall-clock budget of the whole run on this machine, writing included.")
@click.option("--init", default=INIT_AUTO, show_default=True, metavar="auto|NAME|PATH",
              help=f"The start: auto (the bundled model that scores best on the pairs), {', '.join(BUNDLED)}, "
                   "or an .onnx file.")
@click.option("--teacher", type=click.Choice(TEACHERS), default="sgbm", show_default=True,
              help="sgbm: StereoSGBM's left-right-checked disparity guides the head where it has one.")
@click.option("--vis", type=click.Path(path_type=Path), default=None,
              help="A picture (.png): per pair, the left image, the start, the adapted model, the teacher and the "
                   "confidence.")
@click.option("--max-pairs", type=whole_number(1, MAX_PAIRS), default=DEFAULT_MAX_PAIRS, show_default=True,
              help="Pairs to adapt on, spread over a video or over many files.")
@click.option("--resume", is_flag=True, help="Continue the run whose state is beside -o (OUTPUT without .onnx + .adapt/).")
@click.option("--force", is_flag=True, help="Write the model even where it does not beat its start.")
@click.option("--overwrite", is_flag=True, help="Replace an existing OUTPUT, --vis and state.")
@click.option("--threads", type=whole_number(1, MAX_THREADS), default=None, help="torch and ONNX Runtime threads.")
@click.option("--seed", type=whole_number(0, MAX_SEED), default=0, show_default=True)
@click.option("--name", type=TEXT, default=None, help="Model name in the metadata. [OUTPUT's stem]")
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
