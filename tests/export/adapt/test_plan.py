import os

import cv2
import numpy as np
import pytest

from dmn_export.adapt.plan import AdaptOptions, plan_adapt
from dmn_runtime.errors import DmnError


@pytest.fixture()
def pair(tmp_path):
    """Two 64x48 PNG images in tmp_path -> (left, right) as the command line gives them."""
    rng = np.random.default_rng(0)
    for name in ("l.png", "r.png"):
        cv2.imwrite(str(tmp_path / name), rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
    return str(tmp_path / "l.png"), str(tmp_path / "r.png")


def options(tmp_path, pair, **changes) -> AdaptOptions:
    return AdaptOptions(**{"output": tmp_path / "mine.onnx", "left": pair[0], "right": pair[1], **changes})


def test_a_pair_plans_its_state_beside_the_output(tmp_path, pair):
    plan = plan_adapt(options(tmp_path, pair))
    assert (plan.source, len(plan.pairs), plan.state_dir) == ("pair", 1, tmp_path / "mine.adapt")
    assert plan.seconds == 300.0


@pytest.mark.parametrize(("changes", "message"), [
    ({"minutes": 0}, "--minutes must be > 0 and <= 1440, got 0"),
    ({"minutes": -1.0}, "--minutes must be > 0 and <= 1440, got -1"),
    ({"minutes": float("nan")}, "--minutes must be a finite number, got nan"),
    ({"minutes": 1441}, "--minutes must be > 0 and <= 1440, got 1441"),
    ({"max_pairs": 0}, "--max-pairs must be >= 1 and <= 10000, got 0"),
    ({"max_pairs": 2.5}, "--max-pairs must be a whole number, got 2.5"),
    ({"seed": -1}, "--seed must be >= 0 and <= 4294967295, got -1"),
    ({"threads": 0}, "--threads must be >= 1 and <= 256, got 0"),
    ({"teacher": "bm"}, "--teacher bm: one of sgbm, none"),
    ({"resume": True, "overwrite": True},
     "--resume continues the saved run; --overwrite starts again: give one of them"),
    ({"init": "mine.h5"},
     "--init mine.h5: not auto, a bundled model (driving, flying, monkaa, sintel, kitti2015, synthetic) or an .onnx file"),
    ({"init": "missing.onnx"}, "missing.onnx: no such model file"),
    ({"output": "mine.pt"}, "mine.pt: -o output must end in .onnx"),
    ({"vis": "report.jpg"}, "report.jpg: --vis output must end in .png"),
    ({"left": None, "right": None}, "give LEFT and RIGHT, or one side-by-side video with --sbs (see --help)"),
])
def test_bad_options_are_refused_in_one_line(tmp_path, pair, changes, message):
    with pytest.raises(DmnError) as raised:
        plan_adapt(options(tmp_path, pair, **changes))
    assert str(raised.value) == message


def test_the_output_may_not_be_an_input_or_inside_an_input_folder(tmp_path, pair):
    with pytest.raises(DmnError, match=r"is the input"):
        plan_adapt(options(tmp_path, pair, output=tmp_path / "l.onnx", left=str(tmp_path / "l.onnx")))
    (tmp_path / "left").mkdir()
    (tmp_path / "right").mkdir()
    for side in ("left", "right"):
        os.link(pair[0], tmp_path / side / "a.png")
    with pytest.raises(DmnError, match=r"inside the input"):
        plan_adapt(options(tmp_path, (str(tmp_path / "left"), str(tmp_path / "right")),
                           output=tmp_path / "left" / "mine.onnx"))


def test_folders_with_no_pair_in_common_are_refused(tmp_path, pair):
    for side, name in (("left", "a.png"), ("right", "b.png")):
        (tmp_path / side).mkdir()
        os.link(pair[0], tmp_path / side / name)
    with pytest.raises(DmnError) as raised:
        plan_adapt(options(tmp_path, (str(tmp_path / "left"), str(tmp_path / "right"))))
    assert str(raised.value) == f"{tmp_path / 'left'}: no pairs to adapt on (a.png: no partner on the other side)"


def test_an_unwritable_output_folder_is_refused(tmp_path, pair):
    with pytest.raises(DmnError, match=r"no such folder|cannot"):
        plan_adapt(options(tmp_path, pair, output=tmp_path / "absent" / "mine.onnx"))


def test_overwrite_never_replaces_a_file_the_list_names(tmp_path, pair):
    (tmp_path / "t.png").write_bytes(b"truth")
    (tmp_path / "pairs.txt").write_text("l.png r.png t.png\n")
    with pytest.raises(DmnError) as raised:
        plan_adapt(options(tmp_path, (None, None), list_file=tmp_path / "pairs.txt", vis=tmp_path / "t.png",
                           overwrite=True))
    truth = tmp_path / "t.png"
    assert str(raised.value) == f"{truth} (--vis): is the input {truth} (--list); it would be overwritten"
    assert truth.read_bytes() == b"truth"


def test_a_static_init_model_is_refused_at_the_plan(tmp_path, pair):
    from tests.helpers import write_static_model

    static = write_static_model(tmp_path / "static.onnx")
    with pytest.raises(DmnError) as raised:
        plan_adapt(options(tmp_path, pair, init=str(static)))
    assert str(raised.value) == (f"--init {static}: a static model (dmn-export --static 24x16) cannot be adapted; "
                                 "give a model exported without --static")
