"""``dmn-eval``: accuracy of exported models (and StereoSGBM) on a benchmark in its real on-disk layout."""
from __future__ import annotations

import click

from dmn_runtime.cli.common import COMMAND_SETTINGS, options_of, progress, reports_errors, say
from dmn_runtime.io.reports import Column, format_table
from dmn_runtime.running.signals import signal_exit_code, signals_stop

from dmn_eval.plan import EvalOptions

# The table dmn-eval prints (``io.reports.format_table``): the metrics, the areas under the sparsification curves
# with --confidence, and the rate.
FIRST_COLUMNS = (Column("model", width=16), Column("dataset", width=14), Column("images", width=6))
METRIC_COLUMNS = tuple(Column(key, "{:.3f}", 8, header) for key, header in (
    ("epe", "EPE px"), ("d1", "D1 %"), ("bad1", "bad1 %"), ("bad2", "bad2 %"), ("bad3", "bad3 %"),
    ("density", "density")))
CONFIDENCE_COLUMNS = (Column("auc", "{:.3f}", 8, "AUC px"), Column("auc_optimal", "{:.3f}", 8, "AUCopt"))
RATE_COLUMN = Column("hz", "{:.2f}", 7, "Hz")


def format_rows(rows: list[dict], *, confidence: bool = False) -> str:
    """Rows (measured, or the paper's with only ``epe``) -> the table, with ``confidence`` the areas under the
    sparsification curves too; missing and NaN values print as '-'."""
    columns = (*FIRST_COLUMNS, *METRIC_COLUMNS, *(CONFIDENCE_COLUMNS if confidence else ()), RATE_COLUMN)
    return format_table(rows, columns, gap=" ")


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
    from dmn_runtime.registry import CARDS

    row = next(card.table_ii for card in CARDS.values() if card.table_ii and card.table_ii.dataset == column)
    return [{"model": f"paper {method}", "dataset": column, "images": None, "epe": epe} for method, epe in row.epe.items()]


@click.command(**COMMAND_SETTINGS)
@options_of(EvalOptions)
@reports_errors
def main(**options) -> int:
    """Measure EPE, D1 and bad-1/2/3 of MODELs on a stereo benchmark, beside the paper's figures.

    \b
    Layouts (--root is the folder that holds them):
      kitti2015   training/image_2, image_3, disp_occ_0, disp_noc_0 (*_10.png)
      sceneflow   frames_cleanpass|frames_finalpass/.../left|right/*.png, disparity/.../left/*.pfm
      sintel      training/clean_left|clean_right|final_left|final_right, disparities, occlusions
      middlebury  <Scene>/im0.png, im1.png, disp0.pfm (inf = unknown), calib.txt
      middeval3   training?/<Scene>/im0.png, im1.png, disp0GT.pfm, mask0nocc.png, calib.txt
      list        a file of 'left right truth' lines (.pfm, KITTI .png or .npy truth; '#' comments; paths
                  relative to the file; each left image once)

    Metrics are over pixels with valid ground truth (and non-occluded with --noc): EPE = mean absolute
    error; D1 = % off by > 3 px and > 5 %; badN = % off by > N px. The table is pixel-weighted over all
    images; the JSON also has image-averaged values and each image. SGBM holes count as errors (sgbm), are
    filled (sgbm-filled) or are not scored (sgbm-valid); density is the share of pixels with valid ground truth
    that have a prediction. With --confidence, the sparsification curve keeps the most confident share of the
    scored pixels (1.0 .. 0.1) and takes their EPE; AUC is its area, AUCopt that of the curve ranked by the
    true error (lower is better). Ground
    truth must be one channel of disparities within 0 and 1e6 px (inf where unknown). Every image that
    could not be scored is named on stderr with the reason, and the exit code is then 1. No output may be
    one of the files read.
    """
    from dmn_runtime.io.reports import write_json

    from dmn_eval.plan import plan_eval
    from dmn_eval.run import run_plan

    plan = plan_eval(EvalOptions(**options))
    heard: list[str] = []
    with signals_stop(heard.append):  # the first signal ends the scoring after the image in progress
        report = run_plan(plan, progress=lambda items, length: progress(items, "images", length), say=say,
                          heard=heard)
    if heard:  # scores of a part of the set would read as the set's: no table, no --json
        scored = ", ".join(f"{row['model']} {row['images']}" for row in report["results"])
        say(f"interrupted by {heard[0]}: images scored of {report['samples']}: {scored}; no table, nothing written")
        return signal_exit_code(heard[0])
    column = table_ii_column(plan.format_name, report["model_names"])
    paper = paper_rows(column) if column else []
    click.echo(format_rows(report["results"] + paper, confidence=plan.confidence))
    click.echo("paper (Table II): no column for this dataset" if column is None else
               f"paper rows: Table II of the paper, EPE px on its own 10 % test split of {column}")
    for problem in report["problems"]:
        say(f"skipped: {problem}")
    for row in report["results"]:
        for failure in row["failures"]:
            say(f"failed: {row['model']}: {failure}")
    if plan.json_path:
        write_json(plan.json_path, {"results": report["results"], "problems": report["problems"],
                                    "paper_table_ii": paper})
    if plan.plot_path:
        from dmn_eval.plot import plot_sparsification

        plot_sparsification(plan.plot_path, report["results"])
    return 1 if report["problems"] or any(row["failures"] for row in report["results"]) else 0
