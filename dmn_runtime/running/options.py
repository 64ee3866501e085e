"""dmn-infer's options, each declared once (``dmn_runtime.options``): the click command is built from this record,
and ``plan.plan_infer`` checks it, as given on the command line or to the API."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dmn_runtime.options import (BACKEND, CAMERAS, CAPTURES, MODEL, PRECISION, PROVIDER, REALTIME, SCALE, THREADS,
                                 TIMEOUT, Option, choice, disparity_scale, flag, number, path, streams)
from dmn_runtime.registry import ResolvedModel

FOLDER_FORMATS = ("png", "pfm", "npy")  # --format: the disparity files written into folders
ENGINES = ("local", "ray")
MAX_ACTORS = 1_000_000
MAX_BATCH = 4096  # pairs per Ray task
MAX_FRAMES = 10 ** 9
MAX_LIVE_SECONDS = 7 * 24 * 3600.0


@dataclass(frozen=True, kw_only=True)
class InferOptions:
    """dmn-infer's command line, as given (``plan.plan_infer`` checks it), in the order --help lists it."""
    left: str | None = Option(flag="LEFT").field()
    right: str | None = Option(flag="RIGHT").field()
    output: Path | None = path("--output", "Disparity: .png (KITTI 16-bit), .pfm or .npy; a folder for many pairs.",
                               short="-o").field()
    model: str | ResolvedModel = MODEL.field()  # checked: the ResolvedModel
    provider: str = PROVIDER.field()
    backend: str = BACKEND.field()
    precision: str = PRECISION.field()
    streams: int | str | None = streams("Many pairs (folders, --list, videos, live input in order)").field()
    threads: int | None = THREADS.field()
    max_disparity: float | None = disparity_scale(
        "--max-disparity", "Override the model's stored disparity scale (px).").field()
    scale: float = SCALE.field()
    vis: Path | None = path("--vis", "Colour visualisation (KITTI colormap): .png; a folder, or a video file for "
                                     "videos.").field()
    vis_max: float | None = disparity_scale(
        "--vis-max", "Disparity (px) at the top of the colour range. [default: the model's max disparity]").field()
    focal: float | None = number("--focal", minimum=0, min_open=True, help="Focal length (px).").field()
    baseline: float | None = number("--baseline", minimum=0, min_open=True, help="Baseline (m).").field()
    calib: Path | None = path("--calib", "KITTI calib_cam_to_cam.txt / P2,P3 file, or Middlebury calib.txt.").field()
    depth: Path | None = path("--depth", "Depth in metres: .pfm, .npy or .png (16-bit mm); a folder for many "
                                         "pairs.").field()
    ply: Path | None = path("--ply", "Coloured point cloud (.ply); a folder for many pairs.").field()
    confidence: Path | None = path(
        "--confidence", "Per-pixel confidence in [0, 1] from a left-right check (each pair runs with its mirrored, "
                        "swapped twin, a batch of 2): .pfm, .npy or .png (16-bit, round(c * 65535)); a folder for "
                        "many pairs.").field()
    min_confidence: float | None = number(
        "--min-confidence", minimum=0, maximum=1, metavar="C",
        help="Mark pixels of confidence below C invalid in -o, --depth and --ply (computes the confidence as "
             "--confidence does).").field()
    sbs: bool = flag("--sbs", "LEFT, or the one live stream, is side-by-side video (left half, right half).").field()
    file_format: str = choice("--format", FOLDER_FORMATS, default="png", show_default=True,
                              help="File type of disparity, depth and confidence written into folders.").field()
    list_file: Path | None = path("--list", "A text file of 'left right' lines (paths relative to it), instead of "
                                            "LEFT and RIGHT.").field()
    skip_existing: bool = flag("--skip-existing", "Many pairs: skip a pair whose files are all there already.").field()
    engine: str = choice("--engine", ENGINES, default="local", show_default=True,
                         help="Run many pairs here, or on a Ray cluster (the ray extra).").field()
    ray_address: str | None = Option(flag="--ray-address", metavar="ADDR",
                                     help="Ray cluster to join ('auto', 'ray://host:port'). [default: a local Ray for "
                                          "this run]").field()
    actors: int | None = number("--actors", minimum=1, maximum=MAX_ACTORS, whole=True,
                                help="Ray actors, one model each. [default: one per CPU but one, or one per "
                                     "GPU]").field()
    batch: int | None = number("--batch", minimum=1, maximum=MAX_BATCH, whole=True,
                               help="Pairs per Ray task. [default: 4]").field()
    cameras: tuple[int, ...] = CAMERAS.field()
    captures: tuple[str, ...] = CAPTURES.field()
    realtime: bool = REALTIME.field()
    timeout: float | None = TIMEOUT.field()
    frames: int | None = number("--frames", minimum=1, maximum=MAX_FRAMES, whole=True, metavar="N",
                                help="Live input: stop after N pairs.").field()
    seconds: float | None = number("--seconds", minimum=0, maximum=MAX_LIVE_SECONDS, min_open=True,
                                   help="Live input: stop after this many seconds. [default: at the stream's end, "
                                        "or Ctrl-C]").field()
