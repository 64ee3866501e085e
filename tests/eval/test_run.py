import numpy as np

from dmn_eval.plan import EvalOptions, plan_eval
from dmn_eval.run import run_plan
from dmn_runtime.io.images import write_image
from ..synthetic import render_stereo_pair


def write_list(folder, sizes: dict[str, tuple[int, int]]) -> None:
    """A rendered pair and its truth for each name's (width, height), listed in ``folder/pairs.txt``."""
    lines = []
    for name, (width, height) in sizes.items():
        left, right, disparity = render_stereo_pair(width, height, seed=1)
        write_image(folder / f"{name}_l.png", left), write_image(folder / f"{name}_r.png", right)
        np.save(folder / f"{name}.npy", disparity)
        lines.append(f"{name}_l.png {name}_r.png {name}.npy\n")
    (folder / "pairs.txt").write_text("".join(lines))


def test_an_image_too_large_for_memory_fails_alone_and_names_the_scale_that_fits(tmp_path, monkeypatch):
    import dmn_runtime.validation.memory as memory

    write_list(tmp_path, {"small": (64, 32), "large": (128, 64)})
    monkeypatch.setattr(memory, "available_memory", lambda: 2 * 2 ** 20)
    plan = plan_eval(EvalOptions(format_name="list", root=tmp_path / "pairs.txt", models=("kitti2015",)))
    [row] = run_plan(plan)["results"]
    assert (row["images"], row["failures"]) == (1, [
        "large_l: 128x64 needs about 3 MiB for inference, more than the 2 MiB available; try scale=0.8"])


def test_stereosgbm_on_a_pair_narrower_than_its_range_fails_that_pair_alone(tmp_path):
    write_list(tmp_path, {"narrow": (16, 32), "wide": (64, 32)})
    plan = plan_eval(EvalOptions(format_name="list", root=tmp_path / "pairs.txt", models=("kitti2015",),
                                 baselines=("sgbm",)))
    model, sgbm = run_plan(plan)["results"]
    assert (model["images"], model["failures"]) == (2, [])
    assert (sgbm["images"], sgbm["failures"]) == (1, [
        "narrow_l: StereoSGBM's range of 16 px needs images wider than 16 px; this pair is 16x32"])


def test_two_models_of_one_name_get_rows_that_say_which_is_which(tmp_path):
    import shutil

    from dmn_runtime.registry import bundled_file

    write_list(tmp_path, {"small": (64, 32)})
    copy = tmp_path / "mine.onnx"
    shutil.copyfile(bundled_file("kitti2015"), copy)
    plan = plan_eval(EvalOptions(format_name="list", root=tmp_path / "pairs.txt", models=("kitti2015", str(copy)),
                                 baselines=("sgbm",)))
    run = run_plan(plan)
    assert [row["model"] for row in run["results"]] == ["kitti2015 (kitti2015)", f"kitti2015 ({copy})", "sgbm"]
    assert run["model_names"] == ["kitti2015 (kitti2015)", f"kitti2015 ({copy})"]
