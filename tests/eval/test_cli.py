import json

import numpy as np
import pytest
from click.testing import CliRunner

from dmn_eval.cli import main
from dmn_runtime import load_model
from dmn_runtime.formats import write_pfm
from dmn_runtime.imageio import write_image
from ..synthetic import render_stereo_pair


@pytest.fixture(scope="module")
def middlebury(tmp_path_factory):
    """A Middlebury-2014-layout scene: the project's rendered pair, disp0.pfm with unknown (inf) pixels."""
    root = tmp_path_factory.mktemp("middlebury")
    scene = root / "Synthetic-perfect"
    scene.mkdir()
    left, right, truth = render_stereo_pair(320, 192, seed=5)
    truth[:10, :20] = np.inf
    write_image(scene / "im0.png", left), write_image(scene / "im1.png", right)
    write_pfm(scene / "disp0.pfm", truth)
    (scene / "calib.txt").write_text("cam0=[300 0 160; 0 300 96; 0 0 1]\ncam1=[300 0 160; 0 300 96; 0 0 1]\n"
                                     "doffs=0\nbaseline=100\nwidth=320\nheight=192\nndisp=70\n")
    return root, left, right, truth


def test_middlebury_metrics_equal_an_independent_computation_and_sgbm_has_a_row(tmp_path, middlebury):
    root, left, right, truth = middlebury
    result = CliRunner().invoke(main, ["--format", "middlebury", "--root", str(root), "--model", "driving",
                                       "--baseline", "sgbm", "--json", str(tmp_path / "e.json")])
    assert result.exit_code == 0, result.output
    rows = json.loads((tmp_path / "e.json").read_text())["results"]
    assert [(row["model"], row["dataset"], row["images"]) for row in rows] == [
        ("driving", "middlebury", 1), ("sgbm", "middlebury", 1)]
    # Independently: the same prediction, numpy only.
    prediction = load_model("driving").predict(left, right)
    valid = np.isfinite(truth)
    error = np.abs(prediction - truth)[valid]
    expected = {"epe": error.mean(), "d1": 100 * ((error > 3) & (error > 0.05 * truth[valid])).mean(),
                **{f"bad{n}": 100 * (error > n).mean() for n in (1, 2, 3)}}
    for key, value in expected.items():
        assert rows[0][key] == pytest.approx(value, rel=0.01), key
    assert all(rows[1][key] >= 0 for key in expected) and rows[1]["hz"] > 0
    assert "driving" in result.stdout and "sgbm" in result.stdout
    assert "paper (Table II): no column for this dataset" in result.stdout


def test_max_images_and_a_missing_root(tmp_path, middlebury):
    root = middlebury[0]
    result = CliRunner().invoke(main, ["--format", "middlebury", "--root", str(root), "--max-images", "1",
                                       "--model", "kitti2015"])
    assert result.exit_code == 0, result.output
    missing = CliRunner().invoke(main, ["--format", "kitti2015", "--root", str(tmp_path / "nope")])
    assert (missing.exit_code, missing.stderr) == (1, f"error: {tmp_path / 'nope'}: no such dataset folder\n")
