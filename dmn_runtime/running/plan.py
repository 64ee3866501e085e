"""dmn-infer's run, planned before any work: ``plan_infer`` checks every option's value (once: ``options.checked``,
which also resolves the model), applies every rule that relates the options to each other, lists the pairs that
files, folders, patterns or a list name (``inputs.sources.recorded``), and checks every output against every input
(``validation.paths.check_paths``).
It loads no model, opens no stream and writes nothing; ``run.run_plan`` runs what it returns, trusting it."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dmn_runtime.backends.choice import Request, check_combination, check_stream_threads
from dmn_runtime.errors import InputError
from dmn_runtime.extras import installed, require_modules
from dmn_runtime.inputs.live import StreamSpec, stream_specs
from dmn_runtime.inputs.pairs import StereoPair
from dmn_runtime.inputs.sources import Recorded, recorded
from dmn_runtime.options import checked
from dmn_runtime.registry import ResolvedModel
from dmn_runtime.running.options import InferOptions
from dmn_runtime.running.outputs import Outputs, path_plan
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.paths import Input, check_paths

SOURCES = ("pair", "images", "list", "videos", "live")  # one pair, or many: folders/patterns, --list, videos, live


@dataclass(frozen=True, kw_only=True)
class InferPlan:
    """What one dmn-infer run does, every value checked: its ``options`` (typed), ``source`` (one of SOURCES), the
    ``model`` resolved, the pairs listed before any work (pair, images, list), the lines of those that cannot run
    (no partner, bad list lines), and its outputs: files for one pair, folders for many (vis: a video file where
    ``vis_video``). The calibration file is read, and the colour range without --vis-max is the model's, when the
    plan runs."""
    options: InferOptions
    source: str
    model: ResolvedModel
    request: Request
    outputs: Outputs
    model_streams: int | None = 1  # --streams for many pairs read ahead here (None: auto), else 1
    pairs: tuple[StereoPair, ...] = ()
    unmatched: tuple[str, ...] = ()
    vis_video: bool = False
    streams: tuple[StreamSpec, ...] = ()  # live: the streams, left first

    @property
    def video(self) -> bool:
        return self.source in ("videos", "live")


def _check_rules(options: InferOptions) -> tuple[Request, Recorded, bool]:
    """The rules between the options -> (the variant asked for, the input they name: its source, one of SOURCES, and
    a recorded one's pairs, listed; whether --vis is one video file); InputError for the first they break (the
    variant's, the engine's, live input's, the input's, then the outputs', the calibration's and the source's), or
    where they name no input, or two."""
    request = check_combination(Request(options.backend, options.precision, options.provider))
    if options.precision == "int8":
        options.model.file("int8")  # a bundled name without an int8 artifact: refused, naming those that have one
    check_stream_threads(options.streams, options.threads)
    ray = options.engine == "ray"
    if not ray and (options.ray_address, options.actors, options.batch) != (None, None, None):
        raise InputError("--ray-address, --actors and --batch go with --engine ray")
    if ray and (options.ray_address or "").startswith("ray://") and not installed("grpc"):
        # Ray's own message came out as "cannot reach the Ray cluster at ray://...", no connection tried
        raise InputError(f"--ray-address {one_line(options.ray_address)}: a ray:// address is Ray Client's, which "
                         "needs the ray[client] package (pip install 'ray[client]'); not installed here")
    if options.streams not in (None, 1) and (ray or options.realtime):
        raise InputError(f"--streams {options.streams} goes with --engine local, read ahead: "
                         f"{'--engine ray runs --actors' if ray else '--realtime runs the newest frame, one at a time'}")
    if options.cameras or options.captures:
        if options.left is not None or options.list_file is not None:
            raise InputError("give LEFT and RIGHT, --list, or live input (--camera, --capture), not two of them")
        if ray or options.skip_existing:
            raise InputError("live input runs here, each frame once: no --engine ray, no --skip-existing")
        named = Recorded(source="live")
    elif options.realtime or (options.timeout, options.frames, options.seconds) != (None, None, None):
        raise InputError("--realtime, --timeout, --frames and --seconds go with live input (--camera, --capture)")
    else:
        named = recorded(options.left, options.right, options.list_file, options.sbs)
    source = named.source
    vis_video = source in ("videos", "live") and options.vis is not None and bool(options.vis.suffix)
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
    if ray and source not in ("images", "list"):
        raise InputError("--engine ray runs many image pairs (folders, patterns or --list), not videos or one pair")
    if source == "pair" and options.streams not in (None, 1):
        raise InputError(f"--streams {options.streams} goes with many pairs (folders, patterns, --list, videos, live "
                         "input): one pair runs on one stream")
    if options.skip_existing and (source == "pair" or vis_video):
        raise InputError("--skip-existing goes with many pairs written into folders (not one pair, not a --vis "
                         "video, which is written whole)")
    if ray:
        require_modules("--engine ray", "ray", "ray")
    return request, named, vis_video


def _live_inputs(options: InferOptions) -> list[Input]:
    """The capture files live input reads, and the folder of a numbered image pattern (frame_%06d.png)."""
    inputs = [Input("--capture", Path(url)) for url in options.captures if Path(url).is_file()]
    return inputs + [Input("--capture", Path(url).parent, whole=False) for url in options.captures
                     if "%" in Path(url).name and Path(url).parent.is_dir()]


def plan_infer(options: InferOptions) -> InferPlan:
    """The options, as given -> the run they ask for, every value checked and typed; InputError (OptionError for a
    value its option refuses) or OutputError for the first rule they break, before any work (no model loaded, no
    stream opened, nothing written)."""
    options = checked(options)
    request, named, vis_video = _check_rules(options)
    source = named.source
    outputs = Outputs(disparity=options.output, vis=options.vis, vis_max=options.vis_max, depth=options.depth,
                      ply=options.ply, suffix=f".{options.file_format}", confidence=options.confidence,
                      min_confidence=options.min_confidence)
    entries = path_plan(outputs, folders=source != "pair", vis_video=vis_video)  # an output's form first
    streams = stream_specs(options.cameras, options.captures) if source == "live" else []
    live = _live_inputs(options) if source == "live" else []
    calib = [Input("--calib", options.calib)] if options.calib is not None else []
    model = options.model  # resolved, its file checked, by its spec (the default where it was declared)
    check_paths([*named.inputs, *live, *calib, *(Input("--model", path) for path in model.files)], entries)
    # One pair, --realtime, and the ray engine's check before its actors load their own run on one stream.
    read_ahead = source != "pair" and options.engine != "ray" and not options.realtime
    return InferPlan(options=options, source=source, model=model, request=request, outputs=outputs,
                     model_streams=options.streams if read_ahead else 1, pairs=named.pairs,
                     unmatched=named.problems, vis_video=vis_video, streams=tuple(streams))
