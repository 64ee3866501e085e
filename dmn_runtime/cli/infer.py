"""``dmn-infer``: disparity (and depth) from a stereo pair, two folders, two videos, a side-by-side video, or live
input (two cameras or capture URLs, or one side-by-side stream).

The command is click -> ``InferOptions`` -> ``plan_infer`` (every rule between the options, every output checked
against every input) -> ``run_plan``.
"""
from __future__ import annotations

from pathlib import Path

import click

from dmn_runtime.backends.providers import PROVIDER_CHOICES
from dmn_runtime.cli.common import (COMMAND_SETTINGS, FiniteFloat, MAX_DISPARITY, POSITIVE, live_options, progress,
                                   reports_errors, say, variant_options, whole_number)
from dmn_runtime.registry import BUNDLED, DEFAULT_MODEL
from dmn_runtime.running.plan import (ENGINES, FOLDER_FORMATS, MAX_ACTORS, MAX_BATCH, MAX_FRAMES, MAX_LIVE_SECONDS,
                                      InferOptions)
from dmn_runtime.running.signals import signals_stop
from dmn_runtime.validation.numbers import MAX_SCALE, MAX_THREADS


@click.command(**COMMAND_SETTINGS)
@click.argument("left", required=False)
@click.argument("right", required=False)
@click.option("-o", "--output", type=click.Path(path_type=Path),
              help="Disparity: .png (KITTI 16-bit), .pfm or .npy; a folder for many pairs.")
@click.option("--model", default=DEFAULT_MODEL, metavar="NAME|PATH", show_default=True,
              help=f"Bundled model ({', '.join(BUNDLED)}) or an .onnx file.")
@click.option("--provider", type=click.Choice(PROVIDER_CHOICES), default="auto", show_default=True)
@variant_options(streams="Many pairs (folders, --list, videos, live input in order)")
@click.option("--threads", type=whole_number(1, MAX_THREADS), default=None, help="Intra-op threads.")
@click.option("--max-disparity", type=MAX_DISPARITY, default=None, help="Override the model's stored disparity scale (px).")
@click.option("--scale", type=FiniteFloat(0, MAX_SCALE, min_open=True), default=1.0, show_default=True,
              help="Run the network at this fraction of the input size; disparity stays in input pixels.")
@click.option("--vis", type=click.Path(path_type=Path),
              help="Colour visualisation (KITTI colormap): .png; a folder, or a video file for videos.")
@click.option("--vis-max", type=MAX_DISPARITY, default=None,
              help="Disparity (px) at the top of the colour range. [default: the model's max disparity]")
@click.option("--focal", type=POSITIVE, default=None, help="Focal length (px).")
@click.option("--baseline", type=POSITIVE, default=None, help="Baseline (m).")
@click.option("--calib", type=click.Path(path_type=Path), default=None,
              help="KITTI calib_cam_to_cam.txt / P2,P3 file, or Middlebury calib.txt.")
@click.option("--depth", type=click.Path(path_type=Path),
              help="Depth in metres: .pfm, .npy or .png (16-bit mm); a folder for many pairs.")
@click.option("--ply", type=click.Path(path_type=Path), help="Coloured point cloud (.ply); a folder for many pairs.")
@click.option("--confidence", type=click.Path(path_type=Path),
              help="Per-pixel confidence in [0, 1] from a left-right check (each pair runs with its mirrored, "
                   "swapped twin, a batch of 2): .pfm, .npy or .png (16-bit, round(c * 65535)); a folder for many "
                   "pairs.")
@click.option("--min-confidence", type=FiniteFloat(0, 1), default=None, metavar="C",
              help="Mark pixels of confidence below C invalid in -o, --depth and --ply (computes the confidence "
                   "as --confidence does).")
@click.option("--sbs", is_flag=True,
              help="LEFT, or the one live stream, is side-by-side video (left half, right half).")
@click.option("--format", "file_format", type=click.Choice(FOLDER_FORMATS), default="png",
              show_default=True, help="File type of disparity, depth and confidence written into folders.")
@click.option("--list", "list_file", type=click.Path(path_type=Path), default=None,
              help="A text file of 'left right' lines (paths relative to it), instead of LEFT and RIGHT.")
@click.option("--skip-existing", is_flag=True, help="Many pairs: skip a pair whose files are all there already.")
@click.option("--engine", type=click.Choice(ENGINES), default="local", show_default=True,
              help="Run many pairs here, or on a Ray cluster (the ray extra).")
@click.option("--ray-address", default=None, metavar="ADDR",
              help="Ray cluster to join ('auto', 'ray://host:port'). [default: a local Ray for this run]")
@click.option("--actors", type=whole_number(1, MAX_ACTORS), default=None,
              help="Ray actors, one model each. [default: one per CPU but one, or one per GPU]")
@click.option("--batch", type=whole_number(1, MAX_BATCH), default=None, help="Pairs per Ray task. [default: 4]")
@live_options
@click.option("--frames", type=whole_number(1, MAX_FRAMES), default=None, metavar="N",
              help="Live input: stop after N pairs.")
@click.option("--seconds", type=FiniteFloat(0, MAX_LIVE_SECONDS, min_open=True), default=None,
              help="Live input: stop after this many seconds. [default: at the stream's end, or Ctrl-C]")
@reports_errors
def main(**given) -> int:
    """Estimate disparity for LEFT and RIGHT (images, folders, glob patterns or videos), or for live input."""
    return infer(InferOptions(**given))


def infer(options: InferOptions) -> int:
    """Check every input and output, then run -> exit code (0: all pairs done, 1: some failed)."""
    from dmn_runtime.running.plan import plan_infer
    from dmn_runtime.running.run import run_plan

    return run_plan(plan_infer(options), say=say, progress=progress, stop_on_signals=signals_stop)
