"""dmn-eval --adapt-minutes: the online protocol's row, with dmn-adapt's child process stood in for (its own
tests run it for real)."""
import shutil
import subprocess

import numpy as np
import pytest

from dmn_eval import adaptation
from dmn_eval.plan import EvalOptions, plan_eval
from dmn_eval.run import run_plan
from dmn_runtime.errors import NOT_BETTER_EXIT
from dmn_runtime.errors import InputError
from dmn_runtime.io.images import write_image
from dmn_runtime.registry import bundled_file

from ..synthetic import render_stereo_pair


@pytest.fixture()
def listed(tmp_path):
    """Two scenes in a 'left right truth' list -> its path."""
    lines = []
    for name in ("a", "b"):
        left, right, disparity = render_stereo_pair(64, 48, seed=ord(name))
        write_image(tmp_path / f"{name}_l.png", left), write_image(tmp_path / f"{name}_r.png", right)
        np.save(tmp_path / f"{name}.npy", disparity)
        lines.append(f"{name}_l.png {name}_r.png {name}.npy\n")
    (tmp_path / "pairs.txt").write_text("".join(lines))
    return tmp_path / "pairs.txt"


def stand_in(outcomes: dict, calls: list):
    """A subprocess.run for dmn-adapt: per scene (its left file's stem) 'written' copies the bundled synthetic
    model to -o, 'not better' exits NOT_BETTER_EXIT, 'failed' exits 1."""
    def run(command, capture_output, text):
        calls.append(command)
        left, output = command[command.index("-m") + 2], command[command.index("-o") + 1]
        outcome = outcomes[left.rsplit("/", 1)[-1].split("_")[0]]
        if outcome == "written":
            shutil.copy(bundled_file("synthetic"), output)
            return subprocess.CompletedProcess(command, 0, "", f"{output}: adapted\n")
        code, line = (NOT_BETTER_EXIT, "error: no better") if outcome == "not better" else (1, "error: broken input")
        return subprocess.CompletedProcess(command, code, "", line + "\n")
    return run


def test_each_scene_is_adapted_on_alone_and_scored_with_what_dmn_adapt_leaves(listed, monkeypatch):
    calls = []
    monkeypatch.setattr(adaptation, "check_adapt_available", lambda: None)
    monkeypatch.setattr(subprocess, "run", stand_in({"a": "written", "b": "not better"}, calls))
    lines = []
    plan = plan_eval(EvalOptions(format_name="list", root=listed, models=("kitti2015",), adapt_minutes=2))
    start, adapted = run_plan(plan, say=lines.append)["results"]
    assert (adapted["model"], adapted["images"], adapted["hz"]) == ("kitti2015 adapted 2 min", 2, None)
    assert adapted["adapted"] == {"a_l": True, "b_l": False}
    assert [call[call.index("--init") + 1] for call in calls] == ["kitti2015", "kitti2015"]
    assert [call[call.index("--minutes") + 1] for call in calls] == ["2", "2"]
    assert "dmn-adapt: b_l: error: no better" in lines
    # b kept its start: its image scores as the start's did
    assert adapted["per_image"][1]["epe"] == start["per_image"][1]["epe"]
    assert adapted["per_image"][0]["epe"] != start["per_image"][0]["epe"]


def test_a_scene_dmn_adapt_fails_on_is_a_failure_of_that_scene(listed, monkeypatch):
    monkeypatch.setattr(adaptation, "check_adapt_available", lambda: None)
    monkeypatch.setattr(subprocess, "run", stand_in({"a": "failed", "b": "written"}, []))
    plan = plan_eval(EvalOptions(format_name="list", root=listed, models=("kitti2015",), adapt_minutes=1))
    adapted = run_plan(plan)["results"][1]
    assert adapted["images"] == 1 and adapted["failures"] == ["a_l: dmn-adapt on a_l failed: broken input"]


@pytest.mark.parametrize(("minutes", "message"), [
    (0, "--adapt-minutes must be > 0 and <= 1440, got 0"),
    (float("inf"), "--adapt-minutes must be a finite number, got inf"),
    (2000, "--adapt-minutes must be > 0 and <= 1440, got 2000"),
])
def test_a_bad_budget_is_refused_in_the_plan(listed, minutes, message):
    with pytest.raises(InputError) as raised:
        plan_eval(EvalOptions(format_name="list", root=listed, adapt_minutes=minutes))
    assert str(raised.value) == message
