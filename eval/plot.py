"""dmn-eval --plot: the sparsification curves of the rows with confidence, and their optimal curves, drawn with
matplotlib (the plot extra) into a PNG written atomically."""
from __future__ import annotations

import io
from pathlib import Path

from dmn_runtime.io.atomic import write_bytes


def plot_sparsification(path: Path, rows: list[dict]) -> int:
    """Rows of dmn-eval (those with a ``sparsification`` curve, and each one's ``sparsification_optimal``) ->
    a PNG at ``path`` of EPE (px) against density: a solid line per row, its optimal curve dashed -> the number of
    rows drawn."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot

    drawn = [row for row in rows if row.get("sparsification")]
    figure, axes = pyplot.subplots(figsize=(6.4, 4.4), dpi=100)
    try:
        for row in drawn:
            line, = axes.plot(*zip(*row["sparsification"]), marker="o", label=f"{row['model']} (AUC {row['auc']:.3f})")
            axes.plot(*zip(*row["sparsification_optimal"]), linestyle="--", color=line.get_color(),
                      label=f"{row['model']} optimal (AUC {row['auc_optimal']:.3f})")
        axes.set_xlabel("density (share of pixels kept, most confident first)")
        axes.set_ylabel("EPE (px)")
        axes.set_xlim(1.0, 0.0)
        axes.grid(True, alpha=0.3)
        axes.legend(fontsize="small")
        figure.tight_layout()
        image = io.BytesIO()
        figure.savefig(image, format="png")
        write_bytes(Path(path), image.getbuffer())
    finally:
        pyplot.close(figure)
    return len(drawn)
