"""The ray engine and predict_dataset on a local Ray of 2 CPUs (one for all the tests of this module)."""
import logging

import cv2
import numpy as np
import pytest
import ray
from click.testing import CliRunner

from dmn_runtime import load_model
from dmn_runtime.cli.infer import main
from dmn_runtime.running.ray_engine import ActorPlan, plan_actors, predict_dataset
from dmn_runtime.errors import InputError, ModelError
from dmn_runtime.io.formats import read_pfm
from dmn_runtime.backends.onnxruntime_session import AVAILABLE_PROVIDERS
from dmn_runtime.inputs.pairs import file_pair

MODEL = "kitti2015"  # gray: the smallest input
HEIGHT, WIDTH = 64, 96


@pytest.fixture(scope="module")
def cluster():
    """2 CPUs, and one GPU that Ray counts but no actor can use (this onnxruntime has no CUDA)."""
    ray.init(num_cpus=2, num_gpus=1, include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR)
    yield
    ray.shutdown()


def stereo(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A random-texture uint8 64 x 96 x 3 pair, the right view shifted by 4 px."""
    left = np.random.default_rng(seed).integers(0, 256, (HEIGHT, WIDTH + 4, 3), np.uint8)
    return np.ascontiguousarray(left[:, 4:]), np.ascontiguousarray(left[:, :-4])


def write_pairs(root, names, broken=()):
    for side in ("left", "right"):
        (root / side).mkdir()
    for seed, name in enumerate(names):
        left, right = stereo(seed)
        if name in broken:
            (root / "left" / f"{name}.png").write_bytes(b"broken")
        else:
            cv2.imwrite(str(root / "left" / f"{name}.png"), left)
        cv2.imwrite(str(root / "right" / f"{name}.png"), right)
    (root / "pairs.txt").write_text("".join(f"left/{name}.png right/{name}.png\n" for name in names))
    return root / "left", root / "right"


def infer(*args):
    return CliRunner().invoke(main, [str(arg) for arg in args])


def sources(root, how):
    return ["--list", root / "pairs.txt"] if how == "list" else [root / "left", root / "right"]


def outputs(folder, file_format, confidence=False):
    masked = ["--confidence", folder / "c", "--min-confidence", 0.5] if confidence else []
    return ["-o", folder / "d", "--vis", folder / "v", "--depth", folder / "z", "--ply", folder / "p",
            "--focal", 100, "--baseline", 0.5, "--format", file_format, "--model", MODEL, "--threads", 1,
            "--provider", "cpu", *masked]


def files(folder):
    return sorted(str(path.relative_to(folder)) for path in folder.rglob("*") if path.is_file())


@pytest.mark.parametrize("how, file_format, confidence", [("folder", "pfm", False), ("list", "png", False),
                                                         ("folder", "npy", True)])
def test_the_ray_engine_writes_the_local_engines_files(tmp_path, cluster, how, file_format, confidence):
    write_pairs(tmp_path, ["a", "b", "c"])
    local = infer(*sources(tmp_path, how), *outputs(tmp_path / "local", file_format, confidence))
    assert local.exit_code == 0, local.output
    result = infer(*sources(tmp_path, how), *outputs(tmp_path / "ray", file_format, confidence), "--engine", "ray",
                   "--batch", 2)
    assert result.exit_code == 0, result.output
    assert result.stderr.splitlines()[-1].startswith("3 pairs done, 0 failed, ")
    assert result.stderr.splitlines()[-1].endswith(" pairs/s on cpu")
    assert files(tmp_path / "ray") == files(tmp_path / "local") == sorted(
        f"{kind}/{name}{suffix}" for name in "abc" for kind, suffix in (
            ("d", f".{file_format}"), ("z", f".{file_format}"), ("v", ".png"), ("p", ".ply"),
            *([("c", f".{file_format}")] if confidence else [])))
    for name in files(tmp_path / "local"):
        ours, theirs = tmp_path / "ray" / name, tmp_path / "local" / name
        if ours.suffix == ".pfm":
            np.testing.assert_allclose(read_pfm(ours), read_pfm(theirs), rtol=0, atol=1e-4)
        elif ours.suffix == ".npy":
            np.testing.assert_array_equal(np.load(ours), np.load(theirs))
        else:  # the same onnxruntime at the same threads: the same bytes
            assert ours.read_bytes() == theirs.read_bytes(), name


def test_a_bad_pair_is_reported_and_skipped(tmp_path, cluster):
    left, _ = write_pairs(tmp_path, ["a", "b", "c"], broken=("b",))
    result = infer(*sources(tmp_path, "folder"), "-o", tmp_path / "out", "--format", "pfm", "--model", MODEL,
                   "--engine", "ray", "--actors", 1, "--provider", "cpu")
    assert result.exit_code == 1, result.output
    assert f"failed: {left / 'b.png'}: not a readable image (unknown format or truncated)" in result.stderr
    assert result.stderr.splitlines()[-1].startswith("2 pairs done, 1 failed, ")
    assert files(tmp_path / "out") == ["a.pfm", "c.pfm"]  # no temporary file either
    expected = load_model(MODEL).predict(*(cv2.imread(str(tmp_path / side / "a.png"))[:, :, ::-1]
                                           for side in ("left", "right")))
    np.testing.assert_allclose(read_pfm(tmp_path / "out" / "a.pfm"), expected, rtol=0, atol=1e-4)


def _written_once(tmp_path, engine: str) -> list:
    """Pairs a, b and c in a list, run once by ``engine`` into out/ and vis/ -> that run's arguments."""
    write_pairs(tmp_path, ["a", "b", "c"])
    run = ["--list", tmp_path / "pairs.txt", "-o", tmp_path / "out", "--vis", tmp_path / "vis", "--model", MODEL,
           "--engine", engine, "--provider", "cpu"]
    assert infer(*run).exit_code == 0
    return run


@pytest.mark.parametrize("engine", ["local", "ray"])
def test_skip_existing_runs_only_the_missing_pairs(tmp_path, cluster, engine):
    run = _written_once(tmp_path, engine)
    (tmp_path / "out" / "b.png").unlink()  # b is half-written: run again
    (tmp_path / "vis" / "c.png").unlink()
    kept = (tmp_path / "out" / "a.png").stat().st_mtime_ns
    result = infer(*run, "--skip-existing")
    assert result.exit_code == 0, result.output
    assert result.stderr.splitlines()[-1].startswith("2 pairs done, 0 failed, 1 skipped (already written), ")
    assert files(tmp_path / "out") == ["a.png", "b.png", "c.png"] and files(tmp_path / "vis") == files(tmp_path / "out")
    assert (tmp_path / "out" / "a.png").stat().st_mtime_ns == kept
    result = infer(*run, "--skip-existing")
    assert result.stderr.splitlines()[-1] == "0 pairs done, 0 failed, 3 skipped (already written): nothing left to run"


@pytest.mark.parametrize("engine", ["local", "ray"])
def test_skip_existing_keeps_a_file_that_is_no_whole_output_and_fails_its_pair(tmp_path, cluster, engine):
    run = _written_once(tmp_path, engine)
    (tmp_path / "out" / "a.png").write_bytes(b"")  # what an earlier writer left, or the user's own
    cut = (tmp_path / "vis" / "b.png").read_bytes()[:100]
    (tmp_path / "vis" / "b.png").write_bytes(cut)
    result = infer(*run, "--skip-existing")
    keeps = "--skip-existing keeps it: remove it to run the pair"
    assert result.exit_code == 1, result.output
    assert result.stderr.splitlines()[-3:] == [
        f"failed: {tmp_path / 'pairs.txt'}:1: {tmp_path / 'out' / 'a.png'}: is there but is no whole -o file (0 bytes); "
        f"{keeps}",
        f"failed: {tmp_path / 'pairs.txt'}:2: {tmp_path / 'vis' / 'b.png'}: is there but is no whole --vis file (no PNG "
        f"signature or no PNG end); {keeps}",
        "0 pairs done, 2 failed, 1 skipped (already written)"]
    assert (tmp_path / "out" / "a.png").read_bytes() == b"" and (tmp_path / "vis" / "b.png").read_bytes() == cut


def test_a_ray_run_prints_no_warning_of_rays_own_and_its_actors_are_not_restarted(tmp_path, cluster, capfd):
    from dmn_runtime.running.ray_engine import ACTOR_OPTIONS

    write_pairs(tmp_path, ["a"])
    result = infer(*sources(tmp_path, "list"), "-o", tmp_path / "d", "--model", MODEL, "--engine", "ray")
    assert result.exit_code == 0, result.output
    assert ACTOR_OPTIONS == {"max_restarts": 0}
    native = capfd.readouterr().err  # the core worker's '... has constructor arguments in the object store and
    assert "max_restarts" not in native, native  # max_restarts > 0. If the arguments ... go out of scope ...'
    assert not [line for line in result.stderr.splitlines() if line.startswith("warning:")], result.stderr


def test_an_actor_that_dies_ends_the_run_in_one_line():
    from dmn_runtime.errors import DmnError
    from dmn_runtime.running.pipeline import RunSummary
    from dmn_runtime.running.ray_engine import _collect

    class Died:
        def iter_rows(self):
            raise ray.exceptions.ActorDiedError()
            yield

    with pytest.raises(DmnError) as error:
        _collect(Died(), iter, RunSummary())
    assert str(error.value) == "the Ray run failed: The actor died unexpectedly before finishing this task."


@pytest.mark.skipif("cuda" in AVAILABLE_PROVIDERS, reason="this onnxruntime has CUDA")
def test_an_actor_whose_model_does_not_load_is_one_error_line(tmp_path, cluster):
    write_pairs(tmp_path, ["a"])
    result = infer(*sources(tmp_path, "list"), "-o", tmp_path / "out", "--model", MODEL, "--engine", "ray",
                   "--provider", "cuda")
    assert result.exit_code == 1
    assert result.stderr.splitlines()[-1] == (
        "error: cuda: requested, but this onnxruntime build has no CUDAExecutionProvider (it has cpu; install "
        "onnxruntime-gpu for cuda/tensorrt)")
    # stdout may hold Ray's own '(raylet) Task ... failed ... will be retried' lines, which it prints itself
    assert not (tmp_path / "out").exists() and "Traceback" not in result.stderr


@pytest.mark.parametrize("columns", ["images", "paths"])
def test_predict_dataset_adds_the_disparity_column(tmp_path, cluster, columns):
    pairs = [stereo(seed) for seed in range(3)]
    if columns == "paths":
        write_pairs(tmp_path, ["0", "1", "2"])
        rows = [{"left": str(tmp_path / "left" / f"{i}.png"), "right": str(tmp_path / "right" / f"{i}.png"), "i": i}
                for i in range(3)]
        pairs = [(left[:, :, ::-1], right[:, :, ::-1]) for left, right in pairs]  # written as BGR, read as RGB
    else:
        rows = [{"left": left, "right": right, "i": i} for i, (left, right) in enumerate(pairs)]
    result = predict_dataset(ray.data.from_items(rows), model=MODEL, batch=2).take_all()
    model = load_model(MODEL)
    assert sorted(row["i"] for row in result) == [0, 1, 2]
    for row in result:
        assert row["disparity"].shape == (HEIGHT, WIDTH) and row["disparity"].dtype == np.float32
        np.testing.assert_allclose(row["disparity"], model.predict(*pairs[row["i"]]), rtol=0, atol=1e-4)


def test_predict_dataset_refuses_a_bad_model_before_any_actor(cluster, tmp_path):
    with pytest.raises(ModelError) as error:
        predict_dataset(ray.data.from_items([{"left": 0, "right": 0}]), model=str(tmp_path / "none.onnx"))
    assert str(error.value).startswith(f"{tmp_path / 'none.onnx'}: neither a bundled model (")


@pytest.mark.parametrize("cpus, gpus, provider, actors, threads, plan", [
    # The case that hung: 2 actors of 1 CPU on 2 CPUs. One CPU stays free for Ray Data's tasks.
    (2, 0, "cpu", 2, None, ActorPlan(1, 1.0, 0, 1, "cpu", "--actors 2 cut to 1: the cluster has room for 1 CPU "
                                     "actor (2 CPUs, 1 kept for Ray Data's tasks; 0 GPUs)")),
    (2, 0, "auto", None, None, ActorPlan(1, 1.0, 0, 1, "cpu")),
    (1, 0, "cpu", None, 2, ActorPlan(1, 0.0, 0, 2, "cpu")),
    (16, 0, "cpu", None, None, ActorPlan(15, 1.0, 0, 1, "cpu")),
    (16, 0, "cpu", None, 4, ActorPlan(3, 4.0, 0, 4, "cpu")),
    (16, 0, "cpu", 4, None, ActorPlan(4, 3.0, 0, 3, "cpu")),
    (16, 0, "cpu", 3, 8, ActorPlan(1, 8.0, 0, 8, "cpu", "--actors 3 cut to 1: the cluster has room for 1 CPU actor "
                                   "(16 CPUs, 1 kept for Ray Data's tasks; 0 GPUs)")),
    (8, 2, "cuda", None, None, ActorPlan(2, 3.0, 1, 3, "cuda")),
    (8, 2, "auto", 1, 2, ActorPlan(1, 2.0, 1, 2, "auto")),
    (np.float64(16), np.int64(0), "cpu", 4.0, np.int32(3), ActorPlan(4, 3.0, 0, 3, "cpu")),  # numpy, whole floats
    (3, 1, "tensorrt", 2, None, ActorPlan(1, 2.0, 1, 2, "tensorrt", "--actors 2 cut to 1: the cluster has room for "
                                          "1 GPU actor (3 CPUs, 1 kept for Ray Data's tasks; 1 GPU)")),
])
def test_the_actor_plan(cpus, gpus, provider, actors, threads, plan):
    assert plan_actors(cpus, gpus, provider, actors, threads) == plan


@pytest.mark.parametrize("cpus", [1, 1.5, 2, 3, 7, 64])
@pytest.mark.parametrize("actors", [None, 1, 2, 3, 100])
@pytest.mark.parametrize("threads", [None, 1, 3])
def test_actors_never_reserve_the_last_cpu(cpus, actors, threads):
    plan = plan_actors(cpus, 0, "cpu", actors, threads)
    assert plan.actors >= 1 and plan.actors * plan.num_cpus <= max(cpus - 1, 0)


@pytest.mark.parametrize("arguments, message", [
    ((2, 0, "cuda"), "--provider cuda: the Ray cluster has no GPU"),
    ((float("nan"), 0, "cpu"), "the Ray cluster's CPUs must be a finite number, got nan"),
    ((0, 0, "cpu"), "the Ray cluster's CPUs must be > 0, got 0"),
    (("2", 0, "cpu"), "the Ray cluster's CPUs must be a number, got '2'"),
    ((2, float("inf"), "auto"), "the Ray cluster's GPUs must be a finite number, got inf"),
    ((2, -1, "cpu"), "the Ray cluster's GPUs must be >= 0, got -1"),
])
def test_a_plan_that_cannot_run_is_refused(arguments, message):
    with pytest.raises(InputError) as error:
        plan_actors(*arguments)
    assert str(error.value) == message


@pytest.mark.parametrize("arguments, message", [
    (dict(batch=0), "batch must be >= 1 and <= 4096, got 0"),
    (dict(batch=2.5), "batch must be a whole number, got 2.5"),
    (dict(batch=float("inf")), "batch must be a finite number, got inf"),
    (dict(provider="rocm"), "provider rocm: one of auto, cpu, cuda, tensorrt"),
    (dict(actors=0), "actors must be >= 1 and <= 1e+06, got 0"),
    (dict(actors=1.5), "actors must be a whole number, got 1.5"),
    (dict(actors=float("nan")), "actors must be a finite number, got nan"),
    (dict(actors=True), "actors must be a number, got True"),
    (dict(actors=10 ** 7), "actors must be >= 1 and <= 1e+06, got 1e+07"),
    (dict(threads=0), "threads must be >= 1 and <= 256, got 0"),
    (dict(threads=1.5), "threads must be a whole number, got 1.5"),
])
def test_predict_dataset_refuses_a_bad_argument_at_its_door_before_any_work(arguments, message):
    with pytest.raises(InputError) as error:
        predict_dataset(None, **arguments)
    assert str(error.value) == message


def test_starting_ray_keeps_the_commands_signal_handlers(monkeypatch):
    """ray.init installs its own SIGTERM handler (a native stack dump, exit 15): the command's stays."""
    import signal

    from dmn_runtime.running import ray_engine
    from dmn_runtime.running.signals import STOP_SIGNALS, exit_on_signals

    before = {number: signal.getsignal(number) for number in STOP_SIGNALS}
    try:
        exit_on_signals()
        ours = {number: signal.getsignal(number) for number in STOP_SIGNALS}
        monkeypatch.setattr(ray, "is_initialized", lambda: False)
        monkeypatch.setattr(ray, "init", lambda **options: signal.signal(signal.SIGTERM, lambda *args: None))
        assert ray_engine._start(None) is True
        assert {number: signal.getsignal(number) for number in STOP_SIGNALS} == ours
    finally:
        for number, handler in before.items():
            signal.signal(number, handler)


def test_a_sigterm_while_ray_starts_meets_the_runs_own_handler_not_rays(monkeypatch):
    """Ray's Python handlers (ray.init's exit 15, its node's exit 1) are not installed, its native failure-signal
    handler (a stack dump, exit 134) is off for the driver: the run hears the stop (signals_stop) and ends in one
    line."""
    import os
    import signal

    from ray._private import ray_constants, utils

    from dmn_runtime.running import ray_engine
    from dmn_runtime.running.signals import signals_stop

    seen = []

    def init(**options):  # what ray.init does, then a SIGTERM in the middle of it
        utils.set_sigterm_handler(lambda signum, frame: seen.append("Ray's handler"))  # it exits 15
        seen.append(ray_constants.RAY_DISABLE_FAILURE_SIGNAL_HANDLER)
        os.kill(os.getpid(), signal.SIGTERM)  # Python runs the handler before the next bytecode of this frame
        seen.append(list(heard))

    heard = []
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", init)
    flag = ray_constants.RAY_DISABLE_FAILURE_SIGNAL_HANDLER
    with signals_stop(heard.append):
        assert ray_engine._start(None) is True
    assert (seen, heard) == ([True, ["SIGTERM"]], ["SIGTERM"])
    assert ray_constants.RAY_DISABLE_FAILURE_SIGNAL_HANDLER == flag  # Ray's own again after the start


def test_a_stop_heard_while_the_cluster_starts_starts_no_actor(tmp_path, cluster):
    from dmn_runtime.running.outputs import Outputs
    from dmn_runtime.running.ray_engine import RayJob, run_pairs_on_ray

    write_pairs(tmp_path, ["a"])
    pairs = [file_pair(tmp_path / "left" / "a.png", tmp_path / "right" / "a.png")]
    (tmp_path / "out").mkdir()
    job = RayJob(plan_for=lambda cpus, gpus: plan_actors(cpus, gpus), model_options=dict(model=MODEL))
    run = run_pairs_on_ray(pairs, Outputs(disparity=tmp_path / "out"), job=job, note=print, heard=["SIGTERM"])
    assert (run.summary.done, run.summary.failures, run.first_result_seconds) == (0, [], None)
    assert list((tmp_path / "out").iterdir()) == []


@pytest.mark.parametrize("commands, advice", [(True, "--scale 0.5"), (False, "scale=0.5")])
def test_an_actor_speaks_as_its_driver(tmp_path, commands, advice):
    """An actor is a process of its own: a dmn-infer run's actors give its flags, the API's their arguments."""
    from dmn_runtime.running.outputs import Outputs
    from dmn_runtime.running.ray_engine import PairWriter
    from dmn_runtime.validation.messages import option

    writer = PairWriter(Outputs(disparity=tmp_path), commands=commands, model=MODEL)
    try:
        assert option("scale", 0.5) == advice
    finally:
        writer._audience.close()
    assert option("scale", 0.5) == "scale=0.5"
