"""dmn-infer's run, planned before any work: ``plan_infer`` applies every rule that relates the options to each
other, lists the pairs that files, folders, patterns or a list name, and checks every output against every input
(``validation.paths.check_paths``). It loads no model, opens no stream and writes nothing; ``run.run_plan`` runs
what it returns."""
from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path

from dmn_runtime.backends.choice import Request, check_request, check_streams
from dmn_runtime.errors import InputError
from dmn_runtime.inputs.live import MAX_TIMEOUT, StreamSpec, stream_specs
from dmn_runtime.inputs.pairs import (StereoPair, check_unique_names, file_pair, image_pairs, images_in, is_many,
                                      is_pattern, is_video, list_pairs)
from dmn_runtime.registry import DEFAULT_MODEL, model_inputs
from dmn_runtime.running.outputs import Outputs, path_plan
from dmn_runtime.validation.choices import check_choice
from dmn_runtime.validation.numbers import check_max_disparity, check_optional, check_scale, check_threads
from dmn_runtime.validation.paths import Input, check_paths

SOURCES = ("pair", "images", "list", "videos", "live")  # one pair, or many: folders/patterns, --list, videos, live
FOLDER_FORMATS = ("png", "pfm", "npy")  # --format: the disparity files written into folders
ENGINES = ("local", "ray")
MAX_ACTORS = 1_000_000
MAX_BATCH = 4096  # pairs per Ray task
MAX_FRAMES = 10 ** 9
MAX_LIVE_SECONDS = 7 * 24 * 3600.0
# The number options beside --scale, --threads and the disparity scales: (field, option, check_number's limits).
NUMBERS = (
    ("min_confidence", "--min-confidence", dict(minimum=0, maximum=1)),
    ("focal", "--focal", dict(minimum=0, min_open=True)),
    ("baseline", "--baseline", dict(minimum=0, min_open=True)),
    ("actors", "--actors", dict(minimum=1, maximum=MAX_ACTORS, whole=True)),
    ("batch", "--batch", dict(minimum=1, maximum=MAX_BATCH, whole=True)),
    ("timeout", "--timeout", dict(minimum=0, maximum=MAX_TIMEOUT, min_open=True)),
    ("frames", "--frames", dict(minimum=1, maximum=MAX_FRAMES, whole=True)),
    ("seconds", "--seconds", dict(minimum=0, maximum=MAX_LIVE_SECONDS, min_open=True)),
)


@dataclass(frozen=True)
class InferOptions:
    """dmn-infer's command line, as given."""
    # what to read
    left: str | None = None
    right: str | None = None
    list_file: Path | None = None
    sbs: bool = False
    # the network
    model: str = DEFAULT_MODEL
    provider: str = "auto"
    backend: str = "auto"
    precision: str = "auto"
    threads: int | None = None
    streams: int | None = None  # None: auto (the backend's best for many pairs; one pair, realtime: 1)
    max_disparity: float | None = None
    scale: float = 1.0
    # what to write
    output: Path | None = None
    vis: Path | None = None
    vis_max: float | None = None
    depth: Path | None = None
    ply: Path | None = None
    file_format: str = "png"
    skip_existing: bool = False
    # depth's calibration
    focal: float | None = None
    baseline: float | None = None
    calib: Path | None = None
    # the ray engine
    engine: str = "local"
    ray_address: str | None = None
    actors: int | None = None
    batch: int | None = None
    # live input
    cameras: tuple[int, ...] = ()
    captures: tuple[str, ...] = ()
    realtime: bool = False
    timeout: float | None = None
    frames: int | None = None
    seconds: float | None = None
    confidence: Path | None = None
    min_confidence: float | None = None


@dataclass(frozen=True)
class InferPlan:
    """What one dmn-infer run does: its ``source`` (one of SOURCES), the pairs listed before any work (pair,
    images, list), the lines of those that cannot run (no partner, bad list lines), and its outputs: files for one
    pair, folders for many (vis: a video file where ``vis_video``). ``outputs`` has no colour range or calibration
    yet: the model and the calibration file are read when the plan runs."""
    options: InferOptions
    source: str
    outputs: Outputs
    pairs: tuple[StereoPair, ...] = ()
    unmatched: tuple[str, ...] = ()
    vis_video: bool = False
    streams: tuple[StreamSpec, ...] = ()  # live: the streams, left first

    @property
    def many(self) -> bool:
        return self.source != "pair"

    @property
    def video(self) -> bool:
        return self.source in ("videos", "live")

    @property
    def model_streams(self) -> int | None:
        """The streams the model is loaded with: --streams for many pairs read ahead here (None: auto), else 1 (one
        pair, --realtime, and the ray engine's check before its actors load their own)."""
        here = self.options.engine != "ray" and not self.options.realtime
        return self.options.streams if self.many and here else 1


def _source(options: InferOptions) -> str:
    """Which input the options name (one of SOURCES); InputError where they name none, or two."""
    left, right = options.left, options.right
    if options.cameras or options.captures:
        if left is not None or options.list_file is not None:
            raise InputError("give LEFT and RIGHT, --list, or live input (--camera, --capture), not two of them")
        if options.engine == "ray" or options.skip_existing:
            raise InputError("live input runs here, each frame once: no --engine ray, no --skip-existing")
        return "live"
    if options.realtime or (options.timeout, options.frames, options.seconds) != (None, None, None):
        raise InputError("--realtime, --timeout, --frames and --seconds go with live input (--camera, --capture)")
    if options.list_file is not None:
        if left is not None or options.sbs:
            raise InputError("give LEFT and RIGHT, or --list, not both")
        return "list"
    if left is None or (right is None) != options.sbs:
        raise InputError("give LEFT and RIGHT, or one side-by-side video with --sbs (see --help)")
    if options.sbs and not is_video(left):
        raise InputError(f"{left}: --sbs needs a side-by-side video")
    if not options.sbs and is_video(left) != is_video(right):
        raise InputError(f"{left}, {right}: give two videos or two images (or folders), not one of each")
    if options.sbs or is_video(left):
        return "videos"
    return "images" if is_many(left, right) else "pair"


def _check_numbers(options: InferOptions) -> None:
    """Every number option held to the bounds its click option has (the API gets no click)."""
    for field, option, limits in NUMBERS:
        check_optional(getattr(options, field), option, **limits)
    check_threads(options.threads)
    check_scale(options.scale)
    for field, option in (("max_disparity", "--max-disparity"), ("vis_max", "--vis-max")):
        if getattr(options, field) is not None:
            check_max_disparity(getattr(options, field), option)


def _check_options(options: InferOptions) -> None:
    """The rules between options that hold whatever the input."""
    _check_numbers(options)
    check_request(Request(options.backend, options.precision, options.provider))
    check_streams(options.streams, options.threads)
    check_choice(options.engine, "--engine", ENGINES)
    check_choice(options.file_format, "--format", FOLDER_FORMATS)
    ray = options.engine == "ray"
    if not ray and (options.ray_address, options.actors, options.batch) != (None, None, None):
        raise InputError("--ray-address, --actors and --batch go with --engine ray")
    if options.streams not in (None, 1) and (ray or options.realtime):
        raise InputError(f"--streams {options.streams} goes with --engine local, read ahead: "
                         f"{'--engine ray runs --actors' if ray else '--realtime runs the newest frame, one at a time'}")


def _check_outputs(options: InferOptions, source: str, vis_video: bool) -> None:
    """The rules between the outputs, the calibration and the source."""
    if not any((options.output, options.vis, options.depth, options.ply, options.confidence)):
        raise InputError("nothing to write: give -o, --vis, --depth, --ply or --confidence")
    if options.min_confidence is not None and not any((options.output, options.depth, options.ply)):
        raise InputError("--min-confidence marks pixels invalid in -o, --depth and --ply: give one of them")
    if (options.focal is None) != (options.baseline is None):
        raise InputError("--focal and --baseline go together")
    if options.calib is not None and options.focal is not None:
        raise InputError("give --calib or --focal/--baseline, not both")
    if (options.depth or options.ply) and options.calib is None and options.focal is None:
        raise InputError("--depth and --ply need --focal and --baseline, or --calib")
    if options.engine == "ray" and source not in ("images", "list"):
        raise InputError("--engine ray runs many image pairs (folders, patterns or --list), not videos or one pair")
    if source == "pair" and options.streams not in (None, 1):
        raise InputError(f"--streams {options.streams} goes with many pairs (folders, patterns, --list, videos, live "
                         "input): one pair runs on one stream")
    if options.skip_existing and (source == "pair" or vis_video):
        raise InputError("--skip-existing goes with many pairs written into folders (not one pair, not a --vis "
                         "video, which is written whole)")
    if options.engine == "ray" and importlib.util.find_spec("ray") is None:
        raise InputError("--engine ray needs Ray: pip install 'densemapnet-runtime[ray]'")


def _pairs(options: InferOptions, source: str) -> tuple[list[StereoPair], list[str]]:
    """The pairs listed before any work (videos and live streams give theirs as they run), and the lines of the
    ones that cannot run."""
    if source == "pair":
        return [file_pair(options.left, options.right)], []
    if source == "list":
        pairs, problems = list_pairs(options.list_file)
        check_unique_names(pairs)
        return pairs, problems
    if source == "images":
        pairs, unmatched = image_pairs(options.left, options.right)
        return pairs, [f"{name}: no partner on the other side" for name in unmatched]
    return [], []


def _side_inputs(option: str, argument: str | None, source: str) -> list[Input]:
    """LEFT or RIGHT as inputs: a file, a folder, or each file a pattern matches."""
    if argument is None:
        return []
    if source == "images" and is_pattern(argument):
        return [Input(option, path) for path in images_in(argument).values()]
    return [Input(option, Path(argument))]


def _inputs(options: InferOptions, source: str, pairs: list[StereoPair]) -> list[Input]:
    """Every path the run reads: LEFT and RIGHT, the list and the files it names, capture files, --calib, and
    the --model files (a bundled name's too)."""
    inputs = [*_side_inputs("LEFT", options.left, source), *_side_inputs("RIGHT", options.right, source)]
    if source == "list":
        inputs.append(Input("--list", Path(options.list_file)))
        inputs += [Input("--list", path) for pair in pairs for path in pair.paths]
    inputs += [Input("--capture", Path(url)) for url in options.captures if Path(url).is_file()]
    # A numbered image pattern (frame_%06d.png) reads the files of its folder.
    inputs += [Input("--capture", Path(url).parent) for url in options.captures
               if "%" in Path(url).name and Path(url).parent.is_dir()]
    if options.calib is not None:
        inputs.append(Input("--calib", Path(options.calib)))
    return [*inputs, *model_inputs("--model", options.model, precision=options.precision)]


def plan_infer(options: InferOptions) -> InferPlan:
    """The options -> the run they ask for; InputError or OutputError for the first rule they break, before any
    work (no model loaded, no stream opened, nothing written)."""
    _check_options(options)
    source = _source(options)
    vis_video = source in ("videos", "live") and options.vis is not None and bool(Path(options.vis).suffix)
    _check_outputs(options, source, vis_video)
    output, vis, depth, ply, confidence = (None if path is None else Path(path) for path in (
        options.output, options.vis, options.depth, options.ply, options.confidence))
    outputs = Outputs(output, vis, options.vis_max or 0.0, depth, ply, suffix=f".{options.file_format}",
                      confidence=confidence, min_confidence=options.min_confidence)
    entries = path_plan(outputs, folders=source != "pair", vis_video=vis_video)  # an output's form first
    streams = stream_specs(options.cameras, options.captures) if source == "live" else []
    pairs, unmatched = _pairs(options, source)
    check_paths(_inputs(options, source, pairs), entries)
    return InferPlan(options, source, outputs, tuple(pairs), tuple(unmatched), vis_video, tuple(streams))
