"""How well the no-truth score (``dmn_runtime.scoring``) ranks disparity maps by their true error: Spearman's rank
correlation between the score and the end-point error, over every bundled model and the untrained refinement
head on each, on procedural scenes and the bundled sample (scenes with exact truth; Middlebury stays for
evaluation). ``python -m dmn_bench.score_rank [--scenes N]`` prints a row per scene and the correlations."""
from __future__ import annotations

from dataclasses import dataclass

import click
import numpy as np

from dmn_runtime.cli.common import COMMAND_SETTINGS, options_of, reports_errors
from dmn_runtime.options import checked, number
from dmn_runtime.validation.numbers import MAX_SEED

MAX_SCENES = 64


def spearman(a: list[float], b: list[float]) -> float:
    """Spearman's rank correlation of two equally long sequences (ties ranked by order)."""
    ranks = [np.argsort(np.argsort(np.asarray(values))) for values in (a, b)]
    return float(np.corrcoef(*ranks)[0, 1])


def scenes(count: int, seed: int) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """``count`` procedural scenes (256x512, up to 128 px) and the bundled sample -> (name, left, right, truth)."""
    from dmn_export.training.synthetic_stereo import render_sample
    from dmn_runtime.io.formats import read_pfm
    from dmn_runtime.io.images import read_image
    from dmn_runtime.registry import sample_file

    made = [(f"procedural {index}", *(lambda s: (s.left, s.right, s.disparity))(
        render_sample(np.random.default_rng([seed, index]), 256, 512, 128, channels=3))) for index in range(count)]
    sample = (read_image(sample_file("left.png")), read_image(sample_file("right.png")),
              read_pfm(sample_file("disparity.pfm")))
    return [*made, ("bundled sample", *sample)]


def estimates(left: np.ndarray, right: np.ndarray, models: dict) -> dict[str, np.ndarray]:
    """Every bundled model's disparity, and the untrained refinement head's on each -> {name: H x W px}."""
    import torch

    from dmn_export.adapt.data import prepare_pair
    from dmn_export.adapt.head import RefineHead

    head, maps = RefineHead().eval(), {}
    for name, model in models.items():
        maps[name] = model.predict(left, right)
        pair = prepare_pair(name, left, right, maps[name], maps[name])
        with torch.no_grad():
            maps[f"{name}+head"] = head(pair.left, pair.right, pair.base)[0][0, 0].numpy()
    return maps


@dataclass(frozen=True, kw_only=True)
class ScoreRankOptions:
    """The command line, each option declared once (``dmn_runtime.options``): the click command is built from this
    record and ``main`` checks it once (``options.checked``)."""
    scenes_count: int = number("--scenes", minimum=0, maximum=MAX_SCENES, whole=True, default=8, show_default=True,
                               help="Procedural scenes (the bundled sample is added).").field()
    seed: int = number("--seed", minimum=0, maximum=MAX_SEED, whole=True, default=5, show_default=True).field()


@click.command(**COMMAND_SETTINGS)
@options_of(ScoreRankOptions)
@reports_errors
def main(**given) -> None:
    """How well the no-truth score ranks disparity maps by their true error (Spearman, per scene and overall)."""
    options = checked(ScoreRankOptions(**given))

    from dmn_export.adapt.pairs import sgbm_teacher
    from dmn_runtime.model import load_model
    from dmn_runtime.registry import BUNDLED
    from dmn_runtime.scoring import score_pair

    models = {name: load_model(name, provider="cpu") for name in BUNDLED}
    every_score, every_error, within = [], [], []
    for name, left, right, truth in scenes(options.scenes_count, options.seed):
        teacher = sgbm_teacher(left, right, 192)
        known = np.isfinite(truth)
        rows = [(score_pair(left, right, disparity, teacher).total, float(np.abs(disparity - truth)[known].mean()))
                for disparity in estimates(left, right, models).values()]
        scores, errors = zip(*rows)
        within.append(spearman(scores, errors))
        every_score += scores
        every_error += errors
        print(f"{name:>16}: {len(rows)} maps, EPE {min(errors):.2f}-{max(errors):.2f} px, rank correlation "
              f"{within[-1]:.3f}")
    print(f"within a scene (mean over {len(within)} scenes): {np.mean(within):.3f}; all maps of all scenes: "
          f"{spearman(every_score, every_error):.3f}")


if __name__ == "__main__":
    main()
