"""``dmn-infer``: disparity (and depth) from a stereo pair, two folders, two videos, a side-by-side video, or live
input (two cameras or capture URLs, or one side-by-side stream)."""
from __future__ import annotations

import contextlib
import importlib.util
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import click

from dmn_runtime.cli.common import DEFAULT_TIMEOUT, POSITIVE, FiniteFloat, live_options, progress, reports_errors
from dmn_runtime.registry import BUNDLED, DEFAULT_MODEL
from dmn_runtime.backends.providers import PRECISIONS, PROVIDER_CHOICES
from dmn_runtime.validation.numbers import MAX_THREADS

if TYPE_CHECKING:
    from dmn_runtime.running.pipeline import RunSummary
    from dmn_runtime.running.outputs import Outputs
    from dmn_runtime.inputs.pairs import StereoPair

FOLDER_FORMATS = ("png", "pfm", "npy")
MAX_SCALE = 8.0
ENGINES = ("local", "ray")
MAX_BATCH = 4096
MAX_LIVE_SECONDS = 7 * 24 * 3600.0


@dataclass(frozen=True)
class InferOptions:
    """dmn-infer's command line, as given."""
    left: str | None = None
    right: str | None = None
    output: Path | None = None
    model: str = DEFAULT_MODEL
    provider: str = "auto"
    precision: str = "fp32"
    threads: int | None = None
    max_disparity: float | None = None
    scale: float = 1.0
    vis: Path | None = None
    vis_max: float | None = None
    focal: float | None = None
    baseline: float | None = None
    calib: Path | None = None
    depth: Path | None = None
    ply: Path | None = None
    sbs: bool = False
    file_format: str = "png"
    list_file: Path | None = None
    skip_existing: bool = False
    engine: str = "local"
    ray_address: str | None = None
    actors: int | None = None
    batch: int | None = None
    cameras: tuple[int, ...] = ()
    captures: tuple[str, ...] = ()
    realtime: bool = False
    timeout: float | None = None
    frames: int | None = None
    seconds: float | None = None


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("left", required=False)
@click.argument("right", required=False)
@click.option("-o", "--output", type=click.Path(path_type=Path),
              help="Disparity: .png (KITTI 16-bit), .pfm or .npy; a folder for many pairs.")
@click.option("--model", default=DEFAULT_MODEL, metavar="NAME|PATH", show_default=True,
              help=f"Bundled model ({', '.join(BUNDLED)}) or an .onnx file.")
@click.option("--provider", type=click.Choice(PROVIDER_CHOICES), default="auto", show_default=True)
@click.option("--precision", type=click.Choice(PRECISIONS), default="fp32", show_default=True,
              help="fp32: exact (ONNX Runtime); bf16: OpenVINO on the CPU's bf16 instructions (the openvino extra); "
                   "int8: a dmn-quantize model, OpenVINO on the CPU's int8 instructions (each: fp32 with a note "
                   "where the CPU has none).")
@click.option("--threads", type=click.IntRange(1, MAX_THREADS), default=None, help="Intra-op threads.")
@click.option("--max-disparity", type=POSITIVE, default=None, help="Override the model's stored disparity scale (px).")
@click.option("--scale", type=FiniteFloat(0, MAX_SCALE, min_open=True), default=1.0, show_default=True,
              help="Run the network at this fraction of the input size; disparity stays in input pixels.")
@click.option("--vis", type=click.Path(path_type=Path),
              help="Colour visualisation (KITTI colormap): .png; a folder, or a video file for videos.")
@click.option("--vis-max", type=POSITIVE, default=None,
              help="Disparity (px) at the top of the colour range. [default: the model's max disparity]")
@click.option("--focal", type=POSITIVE, default=None, help="Focal length (px).")
@click.option("--baseline", type=POSITIVE, default=None, help="Baseline (m).")
@click.option("--calib", type=click.Path(path_type=Path), default=None,
              help="KITTI calib_cam_to_cam.txt / P2,P3 file, or Middlebury calib.txt.")
@click.option("--depth", type=click.Path(path_type=Path),
              help="Depth in metres: .pfm, .npy or .png (16-bit mm); a folder for many pairs.")
@click.option("--ply", type=click.Path(path_type=Path), help="Coloured point cloud (.ply); a folder for many pairs.")
@click.option("--sbs", is_flag=True,
              help="LEFT, or the one live stream, is side-by-side video (left half, right half).")
@click.option("--format", "file_format", type=click.Choice(FOLDER_FORMATS), default="png",
              show_default=True, help="File type of disparity and depth written into folders.")
@click.option("--list", "list_file", type=click.Path(path_type=Path), default=None,
              help="A text file of 'left right' lines (paths relative to it), instead of LEFT and RIGHT.")
@click.option("--skip-existing", is_flag=True, help="Many pairs: skip a pair whose files are all there already.")
@click.option("--engine", type=click.Choice(ENGINES), default="local", show_default=True,
              help="Run many pairs here, or on a Ray cluster (the ray extra).")
@click.option("--ray-address", default=None, metavar="ADDR",
              help="Ray cluster to join ('auto', 'ray://host:port'). [default: a local Ray for this run]")
@click.option("--actors", type=click.IntRange(1, 1_000_000), default=None,
              help="Ray actors, one model each. [default: one per CPU but one, or one per GPU]")
@click.option("--batch", type=click.IntRange(1, MAX_BATCH), default=None, help="Pairs per Ray task. [default: 4]")
@live_options
@click.option("--frames", type=click.IntRange(1, 10 ** 9), default=None, metavar="N",
              help="Live input: stop after N pairs.")
@click.option("--seconds", type=FiniteFloat(0, MAX_LIVE_SECONDS, min_open=True), default=None,
              help="Live input: stop after this many seconds. [default: at the stream's end, or Ctrl-C]")
@reports_errors
def main(**given) -> int:
    """Estimate disparity for LEFT and RIGHT (images, folders, glob patterns or videos), or for live input."""
    return infer(InferOptions(**given))


def infer(options: InferOptions) -> int:
    """Check every input and output, then run -> exit code (0: all pairs done, 1: some failed)."""
    with contextlib.ExitStack() as resources:  # live captures: released on every path
        return _infer(options, resources)


def _infer(options: InferOptions, resources: contextlib.ExitStack) -> int:
    from dmn_runtime.running.pipeline import run_pair, run_pairs
    from dmn_runtime.io.calibration import StereoCalibration, read_calibration
    from dmn_runtime.inputs.live import open_live, stream_specs
    from dmn_runtime.cli.common import signals_stop
    from dmn_runtime.errors import InputError
    from dmn_runtime.io.atomic import create_folder, remove_if_empty
    from dmn_runtime.io.images import VideoSink, video_fps
    from dmn_runtime.model import load_model
    from dmn_runtime.running.outputs import Outputs, check_file_outputs, check_folder_outputs
    from dmn_runtime.inputs.pairs import check_unique_names, file_pair, image_pairs, is_many, is_video, list_pairs, video_pairs

    left, right = options.left, options.right
    live = bool(options.cameras or options.captures)
    ray_engine = options.engine == "ray"
    if not ray_engine and (options.ray_address, options.actors, options.batch) != (None, None, None):
        raise InputError("--ray-address, --actors and --batch go with --engine ray")
    if ray_engine and options.precision != "fp32":
        raise InputError(f"--engine ray runs fp32; --precision {options.precision} goes with --engine local")
    if live:
        if left is not None or options.list_file is not None:
            raise InputError("give LEFT and RIGHT, --list, or live input (--camera, --capture), not two of them")
        if ray_engine or options.skip_existing:
            raise InputError("live input runs here, each frame once: no --engine ray, no --skip-existing")
    elif options.realtime or (options.timeout, options.frames, options.seconds) != (None, None, None):
        raise InputError("--realtime, --timeout, --frames and --seconds go with live input (--camera, --capture)")
    elif options.list_file is not None:
        if left is not None or options.sbs:
            raise InputError("give LEFT and RIGHT, or --list, not both")
    elif left is None or (right is None) != options.sbs:
        raise InputError("give LEFT and RIGHT, or one side-by-side video with --sbs (see --help)")
    if not any((options.output, options.vis, options.depth, options.ply)):
        raise InputError("nothing to write: give -o, --vis, --depth or --ply")
    if (options.focal is None) != (options.baseline is None):
        raise InputError("--focal and --baseline go together")
    if options.calib is not None and options.focal is not None:
        raise InputError("give --calib or --focal/--baseline, not both")
    listed = options.list_file is not None
    video = live or (not listed and (options.sbs or is_video(left)))
    if options.sbs and not live and not is_video(left):
        raise InputError(f"{left}: --sbs needs a side-by-side video")
    if not listed and not live and not options.sbs and is_video(left) != is_video(right):
        raise InputError(f"{left}, {right}: give two videos or two images (or folders), not one of each")
    calibration = read_calibration(options.calib) if options.calib else (
        StereoCalibration(options.focal, options.baseline) if options.focal is not None else None)
    if (options.depth or options.ply) and calibration is None:
        raise InputError("--depth and --ply need --focal and --baseline, or --calib")
    many = listed or video or (not live and is_many(left, right))
    vis_video = video and options.vis is not None and bool(options.vis.suffix)
    if ray_engine and (video or not many):
        raise InputError("--engine ray runs many image pairs (folders, patterns or --list), not videos or one pair")
    if options.skip_existing and (not many or vis_video):
        raise InputError("--skip-existing goes with many pairs written into folders (not one pair, not a --vis "
                         "video, which is written whole)")
    if ray_engine and importlib.util.find_spec("ray") is None:
        raise InputError("--engine ray needs Ray: pip install 'densemapnet-runtime[ray]'")
    outputs = Outputs(options.output, options.vis, options.vis_max or 0.0, options.depth, options.ply, calibration)
    if many:
        check_folder_outputs(outputs, vis_video)
        if live:
            source = resources.enter_context(open_live(stream_specs(options.cameras, options.captures), options.sbs,
                                                       options.realtime, options.timeout or DEFAULT_TIMEOUT))
            pairs, unmatched = source.pairs(options.frames, options.seconds), []
            resources.enter_context(signals_stop(source.stop))
        elif listed:
            pairs, unmatched = list_pairs(options.list_file)
            check_unique_names(pairs)
        elif video:
            pairs, unmatched = video_pairs(Path(left), None if options.sbs else Path(right)), []
        else:
            pairs, unmatched = image_pairs(left, right)
            unmatched = [f"{name}: no partner on the other side" for name in unmatched]
    else:
        check_file_outputs(outputs)
        pair = file_pair(left, right)

    # The ray engine's actors load their own models; this one checks the model before Ray starts.
    # Many pairs run as a pipeline: ONNX Runtime's idle threads sleep, leaving the CPU to reading and writing.
    model = load_model(options.model, provider="cpu" if ray_engine else options.provider, threads=options.threads,
                       max_disparity=options.max_disparity, precision=options.precision, busy_wait=not many)
    meta = model.metadata
    click.echo(f"model {meta.name} ({meta.trained_on}), max disparity {model.max_disparity:g} px"
               f"{'' if ray_engine else f', provider {model.provider}'}"
               f"{'' if model.precision == 'fp32' else f', precision {model.precision} (OpenVINO)'}", err=True)
    if not ray_engine and model.session.choice.note:
        click.echo(f"note: {model.session.choice.note}", err=True)
    if options.max_disparity is None and not meta.max_disparity_certain:
        click.echo(f"note: the stored max disparity is uncertain ({meta.max_disparity_source}); "
                   "--max-disparity overrides it", err=True)
    outputs = Outputs(options.output, options.vis, options.vis_max or model.max_disparity, options.depth,
                      options.ply, calibration)

    if not many:
        disparity = run_pair(model, pair, outputs, options.scale)
        written = ", ".join(str(path) for path in outputs.paths().values())
        click.echo(f"{left}: {disparity.shape[1]}x{disparity.shape[0]}, disparity {disparity.min():.2f} .. "
                   f"{disparity.max():.2f} px -> {written}", err=True)
        return 0

    sink = VideoSink(options.vis, source.fps if live else video_fps(Path(left))) if vis_video else None
    folders = Outputs(options.output, None if vis_video else options.vis, outputs.vis_max, options.depth,
                      options.ply, calibration)
    suffix = f".{options.file_format}"
    created = [made for folder in folders.paths().values() for made in create_folder(folder)]
    try:
        if ray_engine:
            summary, provider = _run_on_ray(options, pairs, folders, suffix)
        else:
            summary = run_pairs(model, pairs, folders, suffix, options.scale, sink,
                                lambda items: progress(items, "pairs", None if video else len(pairs)),
                                options.skip_existing, read_ahead=not options.realtime,
                                on_halt=(lambda: source.stop("an error")) if live else None)
            provider = model.provider
    finally:
        remove_if_empty(created)
    summary.failures[:0] = unmatched
    if live:
        source.close()  # the grabbers stop counting
        summary.dropped = source.dropped
        click.echo(source.end_line(), err=True)
    for message in summary.failures:
        click.echo(f"failed: {message}", err=True)
    click.echo(summary.line(provider), err=True)
    return summary.exit_code


def _run_on_ray(options: InferOptions, pairs: list[StereoPair], folders: Outputs,
                suffix: str) -> tuple[RunSummary, str]:
    """The ray engine over image-file pairs -> (RunSummary, the provider the actors ran on)."""
    from dmn_runtime.running.pipeline import RunSummary, already_written
    from dmn_runtime.running.ray_engine import plan_actors, run_pairs_on_ray

    todo = [pair for pair in pairs if not (options.skip_existing and already_written(folders, suffix, pair.name))]
    if not todo:  # nothing to run: no cluster to start
        return RunSummary(skipped=len(pairs)), options.provider
    run = run_pairs_on_ray(
        todo, folders, suffix,
        lambda cpus, gpus: plan_actors(cpus, gpus, options.provider, options.actors, options.threads), dict(
            model=options.model, max_disparity=options.max_disparity, scale=options.scale),
        options.ray_address, options.batch or 4, lambda rows: progress(rows, "pairs", len(todo)),
        lambda line: click.echo(line, err=True))
    run.summary.skipped = len(pairs) - len(todo)
    click.echo(f"ray: cluster {run.cluster_seconds:.1f} s, first pair back after {run.first_result_seconds:.1f} s "
               f"(actors start, models load), all {len(todo)} after {run.summary.seconds:.1f} s", err=True)
    return run.summary, run.provider
