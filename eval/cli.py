"""``dmn-eval``: accuracy of exported models (and StereoSGBM) on a benchmark in its real on-disk layout."""
from __future__ import annotations

import math
from pathlib import Path

import click

from dmn_runtime.cli.common import FiniteFloat, progress, reports_errors
from dmn_runtime.registry import DEFAULT_MODEL
from dmn_runtime.backends.providers import PROVIDER_CHOICES
from dmn_runtime.validation.numbers import MAX_THREADS

from dmn_eval.datasets import FORMATS, NONOCCLUDED_FORMATS

METRIC_COLUMNS = (("epe", "EPE px"), ("d1", "D1 %"), ("bad1", "bad1 %"), ("bad2", "bad2 %"), ("bad3", "bad3 %"))
BASELINES = ("sgbm",)
RENDER_PASSES = ("clean", "final")
MAX_SCALE = 8.0


def _number(value: float | None, width: int, digits: int) -> str:
    return "-".rjust(width) if value is None or not math.isfinite(value) else f"{value:{width}.{digits}f}"


def format_rows(rows: list[dict]) -> str:
    """Rows (measured, or the paper's with only ``epe``) -> the table; missing and NaN values print as '-'."""
    header = f"{'model':>16} {'dataset':>14} {'images':>6} " + " ".join(f"{t:>8}" for _, t in METRIC_COLUMNS) + "      Hz"
    lines = [header]
    for row in rows:
        images = "-" if row.get("images") is None else str(row["images"])
        lines.append(f"{row['model']:>16} {row['dataset']:>14} {images:>6} "
                     + " ".join(_number(row.get(key), 8, 3) for key, _ in METRIC_COLUMNS)
                     + f" {_number(row.get('hz'), 7, 2)}")
    return "\n".join(lines)


def table_ii_column(format_name: str, model_names: list[str]) -> str | None:
    """The paper's Table II column this run compares with (SceneFlow: the one the model was trained on)."""
    from dmn_runtime.registry import CARDS

    def column(name: str) -> str | None:
        entry = CARDS.get(name)
        return entry.table_ii.dataset if entry is not None and entry.table_ii is not None else None

    if format_name == "sceneflow":
        return next((column(name) for name in model_names
                     if column(name) in ("driving", "flyingthings3d", "monkaa")), None)
    return column(format_name)


def paper_rows(column: str) -> list[dict]:
    """Table II's EPE of every method on ``column``, as rows beside the measured ones (None = not reported)."""
    from dmn_runtime.registry import table_ii

    return [{"model": f"paper {method}", "dataset": column, "images": None, "epe": epe}
            for method, epe in table_ii(column).epe.items()]


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--format", "format_name", type=click.Choice(FORMATS), required=True, help="The dataset's layout.")
@click.option("--root", type=click.Path(path_type=Path), required=True,
              help="The dataset's folder (for --format list: the list file).")
@click.option("--model", "models", multiple=True, metavar="NAME|PATH",
              help=f"Bundled model or .onnx, repeatable. [default: {DEFAULT_MODEL}]")
@click.option("--baseline", type=click.Choice(BASELINES), default=None, help="Add OpenCV StereoSGBM as a row.")
@click.option("--max-images", type=click.IntRange(min=1), default=None)
@click.option("--noc", is_flag=True, help=f"Score non-occluded pixels only ({', '.join(NONOCCLUDED_FORMATS)}).")
@click.option("--pass", "render_pass", type=click.Choice(RENDER_PASSES), default="clean", show_default=True,
              help="SceneFlow and Sintel rendering pass.")
@click.option("--kitti-crop", is_flag=True, help="Evaluate the paper's 1224x200 crop (bottom rows, centred).")
@click.option("--scale", type=FiniteFloat(0, MAX_SCALE, min_open=True), default=1.0, show_default=True,
              help="Run the network at this fraction of the image size (disparity stays in full-size px).")
@click.option("--provider", type=click.Choice(PROVIDER_CHOICES), default="auto", show_default=True)
@click.option("--threads", type=click.IntRange(1, MAX_THREADS), default=None)
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None)
@reports_errors
def main(format_name, root, models, baseline, max_images, noc, render_pass, kitti_crop, scale, provider, threads,
         json_path) -> int:
    """Measure EPE, D1 and bad-1/2/3 of MODELs on a stereo benchmark, beside the paper's figures.

    \b
    Layouts (--root is the folder that holds them):
      kitti2015   training/image_2, image_3, disp_occ_0, disp_noc_0 (*_10.png)
      sceneflow   frames_cleanpass|frames_finalpass/.../left|right/*.png, disparity/.../left/*.pfm
      sintel      training/clean_left|clean_right|final_left|final_right, disparities, occlusions
      middlebury  <Scene>/im0.png, im1.png, disp0.pfm (inf = unknown), calib.txt
      middeval3   training?/<Scene>/im0.png, im1.png, disp0GT.pfm, mask0nocc.png, calib.txt
      list        a file of 'left right truth' lines (.pfm, KITTI .png or .npy truth)

    Metrics are over pixels with valid ground truth (and non-occluded with --noc): EPE = mean absolute
    error; D1 = % off by > 3 px and > 5 %; badN = % off by > N px. The table is pixel-weighted over all
    images; the JSON also has image-averaged values and each image. SGBM holes count as errors. Every image
    that could not be scored is named on stderr with the reason, and the exit code is then 1.
    """
    from dmn_runtime.io.reports import write_json
    from dmn_runtime.errors import InputError
    from dmn_runtime.io.atomic import check_writable_file

    if noc and format_name not in NONOCCLUDED_FORMATS:
        raise InputError(f"--noc: the {format_name} layout has no non-occluded masks "
                         f"(those that do: {', '.join(NONOCCLUDED_FORMATS)})")
    if json_path is not None:
        check_writable_file(json_path)
    report = run(format_name, root, models or (DEFAULT_MODEL,), baseline, max_images, noc, render_pass,
                 kitti_crop, scale, provider, threads)
    column = table_ii_column(format_name, report["model_names"])
    click.echo(format_rows(report["results"] + (paper_rows(column) if column else [])))
    if column is None:
        click.echo("paper (Table II): no column for this dataset")
    else:
        click.echo(f"paper rows: Table II of the paper, EPE px on its own 10 % test split of {column}")
    for problem in report["problems"]:
        click.echo(f"skipped: {problem}", err=True)
    for row in report["results"]:
        for failure in row["failures"]:
            click.echo(f"failed: {row['model']}: {failure}", err=True)
    if json_path:
        write_json(json_path, {"results": report["results"], "problems": report["problems"],
                               "paper_table_ii": paper_rows(column) if column else []})
    return 1 if report["problems"] or any(row["failures"] for row in report["results"]) else 0


def run(format_name, root, models, baseline, max_images, noc, render_pass, kitti_crop, scale, provider,
        threads) -> dict:
    """-> {"results": a row per model (and baseline), "problems": files the layout lacks, "model_names"}."""
    from dmn_runtime.sgbm import sgbm_disparity, sgbm_matcher, sgbm_range
    from dmn_runtime import load_model
    from dmn_runtime.io.calibration import read_ndisp
    from dmn_runtime.running.outputs import to_uint8_rgb

    from dmn_eval.datasets import read_dataset
    from dmn_eval.evaluate import evaluate

    samples, problems = read_dataset(format_name, root, render_pass)
    samples = samples[:max_images] if max_images else samples

    def images(items):
        return progress(items, "images", len(samples))

    rows, names = [], []
    loaded = [load_model(name, provider=provider, threads=threads) for name in models]
    for model in loaded:
        names.append(model.metadata.name)
        evaluation = evaluate(model.metadata.name, format_name, samples,
                              lambda left, right, sample: model.predict(left, right, scale), noc, kitti_crop, images)
        rows.append(evaluation.row())
    if baseline == "sgbm":
        fallback = loaded[0].max_disparity

        def predict_sgbm(left, right, sample):
            # The range: Middlebury's ndisp where the calibration gives it, else the model's max disparity.
            ndisp = read_ndisp(sample.calib) if sample.calib else None
            matcher = sgbm_matcher(3, sgbm_range(ndisp or fallback, left.shape[1]))
            return sgbm_disparity(matcher, to_uint8_rgb(left), to_uint8_rgb(right))
        rows.append(evaluate("sgbm", format_name, samples, predict_sgbm, noc, kitti_crop, images).row())
    return {"results": rows, "problems": problems, "model_names": names}
