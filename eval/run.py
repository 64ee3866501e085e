"""dmn-eval's run: a checked plan -> a row per model (and per baseline), every path checked before any work."""
from __future__ import annotations

from typing import Callable, Iterable, Sequence

import numpy as np

from dmn_runtime.running.signals import until_stopped
from dmn_runtime.validation.paths import Input, check_paths

from dmn_eval.datasets import Sample, read_dataset
from dmn_eval.evaluate import Predictor, evaluate
from dmn_eval.plan import EvalPlan


def sample_inputs(samples: Iterable[Sample]) -> list[Input]:
    """Every file the samples are read from, as inputs no output may overwrite."""
    return [Input("--root", path) for sample in samples
            for path in (sample.left, sample.right, sample.truth, sample.nonoccluded, sample.calib) if path is not None]


def model_predictor(model, scale: float, *, confidence: bool = False) -> Predictor:
    """A model at ``scale`` as a Predictor (with ``confidence``: disparity and confidence from one batch of 2,
    ``confidence.predict_with_confidence``); each image's memory is checked before the network runs on it."""
    from dmn_runtime.confidence import predict_with_confidence
    from dmn_runtime.validation.memory import check_memory
    from dmn_runtime.validation.sizes import check_size

    def predict(left: np.ndarray, right: np.ndarray, sample: Sample):
        size = check_size(left.shape[1], left.shape[0], scale=scale)
        check_memory("inference", *size, batch=2 if confidence else 1, scale=scale)
        if confidence:
            return predict_with_confidence(model, left, right, scale=scale)
        return model.predict(left, right, scale=scale)
    return predict


def sgbm_predictor(fallback_range: float, *, filled: bool = False) -> Predictor:
    """OpenCV StereoSGBM as a Predictor (NaN = hole; with ``filled`` holes filled along their row,
    ``sgbm.fill_holes``): Middlebury's ndisp where the calibration gives it, else ``fallback_range``."""
    from dmn_runtime.io.calibration import read_ndisp
    from dmn_runtime.running.outputs import to_uint8_rgb
    from dmn_runtime.sgbm import fill_holes, sgbm_disparity, sgbm_matcher, sgbm_range

    def predict(left: np.ndarray, right: np.ndarray, sample: Sample) -> np.ndarray:
        ndisp = read_ndisp(sample.calib) if sample.calib else None
        matcher = sgbm_matcher(3, sgbm_range(ndisp or fallback_range, left.shape[1]))
        disparity = sgbm_disparity(matcher, to_uint8_rgb(left), to_uint8_rgb(right))
        return fill_holes(disparity) if filled else disparity
    return predict


def _load(plan: EvalPlan, name: str, say: Callable[[str], None]):
    """One model in the plan's variant, its choice said ('sintel: bf16 on OpenVINO: AMX') and its note."""
    from dmn_runtime import load_model

    request = plan.request
    model = load_model(name, provider=request.provider, backend=request.backend, precision=request.precision,
                       threads=plan.threads)
    say(f"{name}: {model.variant.line()}")
    if model.session.choice.note:
        say(f"note: {model.session.choice.note}")
    return model


def run_plan(plan: EvalPlan, *, progress: Callable[[Iterable, int], Iterable] = lambda items, length: items,
             say: Callable[[str], None] = lambda line: None, heard: Sequence[str] = ()) -> dict:
    """-> {"results": a row per model (and baseline), "problems": files the layout lacks, "model_names",
    "samples": how many images each row was to score}; ``say`` gets each model's variant line as it loads (the
    run's first lines). A stop signal's name in ``heard`` (``signals_stop(heard.append)``) ends the scoring after
    the image in progress (the rows then hold fewer images) and no adapted row is trained.

    The dataset is read and every path checked (no output is an input) before a model is loaded."""
    samples, problems = read_dataset(plan.format_name, plan.root, plan.render_pass)
    check_paths([*plan.inputs, *sample_inputs(samples)], plan.outputs)
    samples = samples[:plan.max_images] if plan.max_images else samples
    loaded = [_load(plan, name, say) for name in plan.models]
    labels = _labels(plan.models, loaded)
    runs = [(label, model_predictor(model, plan.scale, confidence=plan.confidence),
             dict(confidence=plan.confidence)) for label, model in zip(labels, loaded)]
    runs += [(name, sgbm_predictor(loaded[0].max_disparity, filled=name == "sgbm-filled"),
              dict(skip_holes=name == "sgbm-valid")) for name in plan.baselines]
    rows = [evaluate(name, plan.format_name, samples, predict, nonoccluded=plan.noc, kitti_crop=plan.kitti_crop,
                     progress=lambda items: progress(until_stopped(items, heard), len(samples)), **how).row()
            for name, predict, how in runs]
    if plan.adapt_minutes is not None and not heard:
        rows += [_adapted_row(plan, name, label, samples, progress, say)
                 for name, label in zip(plan.models, labels)]
    return {"results": rows, "problems": problems, "model_names": labels, "samples": len(samples)}


def _labels(given: tuple[str, ...], loaded: list) -> list[str]:
    """--model as given and the models loaded from it (DisparityModel) -> each row's label: its stored name, and
    where two models share one (a bundled model and a copy of it), 'name (--model as given)': no two rows alike."""
    names = [model.metadata.name for model in loaded]
    return [name if names.count(name) == 1 else f"{name} ({text})" for name, text in zip(names, given)]


def _adapted_row(plan: EvalPlan, init: str, shown: str, samples: list[Sample], progress, say) -> dict:
    """The online protocol's row of one model: each scene adapted on by dmn-adapt first (``dmn_eval.adaptation``),
    each scene's dmn-adapt line said; no Hz (the timing would hold the adaptation)."""
    from dmn_runtime import load_model

    from dmn_eval.adaptation import adapted_predictor

    request = plan.request

    def load(model):
        return load_model(model, provider=request.provider, backend=request.backend, precision=request.precision,
                          threads=plan.threads)

    predict, cleanup, done = adapted_predictor(init, plan.adapt_minutes, plan.threads, load,
                                               lambda model: model_predictor(model, plan.scale, confidence=plan.confidence))
    try:
        row = evaluate(f"{shown} adapted {plan.adapt_minutes:g} min", plan.format_name, samples, predict,
                       nonoccluded=plan.noc, kitti_crop=plan.kitti_crop, confidence=plan.confidence,
                       progress=lambda items: progress(items, len(samples))).row()
    finally:
        cleanup()
    for note in done.notes:
        say(f"dmn-adapt: {note}")
    return {**row, "hz": None, "adapted": {name: model is not None for name, model in done.models.items()}}
