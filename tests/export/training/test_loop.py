import os
import signal

import cv2
import numpy as np
import pytest
import torch

from dmn_export.model import DenseMapNet
from dmn_export.training.loop import (TrainingInterrupted, batch_loss, load_state, make_optimizer, make_scaler,
                                     optimizer_step, save_state, synthetic_validation, train, trained_metadata)
from dmn_export.training.config import TrainConfig, lr_at
from dmn_export.training.data import DataMix, SyntheticSource, unlabelled_source
from dmn_export.errors import TrainingError
from dmn_runtime.inputs.pairs import StereoPair

from ..helpers import metadata as metadata_of


def tiny_config(**changes) -> TrainConfig:
    settings = dict(max_disparity=16.0, in_channels=3, crop_height=32, crop_width=64, steps=6, batch_size=2,
                    precision="fp32", optimizer="adam", checkpoint_every=100, log_every=2, threads=1)
    return TrainConfig(**{**settings, **changes})


def tiny_data(config: TrainConfig) -> DataMix:
    source = SyntheticSource(config.crop_height, config.crop_width, config.max_disparity, config.in_channels)
    return DataMix([source], [1.0], config.batch_size, config.seed)


def fresh_model() -> DenseMapNet:
    torch.manual_seed(0)
    return DenseMapNet(3)


def fit(config: TrainConfig, batch, steps: int) -> tuple[list[float], dict[str, float]]:
    """``steps`` of the loop's own optimiser steps on one fixed batch -> (the loss of each step, the last step's
    parts)."""
    model = fresh_model().train()
    optimizer, scaler = make_optimizer(config, model), make_scaler(config)
    losses = []
    for _ in range(steps):
        loss, parts = batch_loss(model, batch, config)
        optimizer_step(loss, optimizer, scaler)
        losses.append(float(loss.detach()))
    return losses, parts


def test_a_few_steps_on_one_fixed_batch_reduce_the_loss():
    config = tiny_config(lr=2e-3)
    losses, parts = fit(config, tiny_data(config).batch(0), 25)
    assert set(parts) == {"supervised"}
    assert losses[-1] < 0.8 * losses[0]


def test_self_supervised_steps_on_one_fixed_pair_reduce_the_loss():
    config = tiny_config(lr=1e-3)
    sample = tiny_data(config).sources[0].draw(np.random.default_rng(5))
    pair = StereoPair("a", "a", lambda: (sample.left, sample.right))
    batch = DataMix([unlabelled_source([pair], "test", 32, 64, 3)], [1.0], 2, 0).batch(0)
    assert batch.kind == "self-supervised" and batch.disparity is None
    losses, parts = fit(config, batch, 20)
    assert set(parts) == {"photometric", "smoothness", "lr_consistency"}
    assert losses[-1] < losses[0]


def run(tmp_path, config, resume=False, on_row=lambda row: None, name="run", expect_stop=False):
    model = fresh_model()
    arguments = {"state_path": tmp_path / f"{name}.state.pt", "log_path": tmp_path / f"{name}.csv",
                 "resume": resume, "on_row": on_row}
    if expect_stop:
        with pytest.raises(TrainingInterrupted):
            train(model, config, tiny_data(config), **arguments)
        return model, None
    return model, train(model, config, tiny_data(config), **arguments)


def stop_at(step: int, number: int = signal.SIGINT):
    """An on_row callback that asks the run to stop (as Ctrl-C, or signal ``number``, does) when the log reaches
    ``step``."""
    def interrupt(row):
        if int(row["step"]) == step:
            os.kill(os.getpid(), number)
    return interrupt


def test_resume_reproduces_an_uninterrupted_run(tmp_path):
    straight, _ = run(tmp_path, tiny_config(), name="straight")
    run(tmp_path, tiny_config(steps=3), name="split")
    resumed, result = run(tmp_path, tiny_config(), resume=True, name="split")
    assert result.steps == 6
    for (key, a), b in zip(straight.state_dict().items(), resumed.state_dict().values()):
        assert torch.equal(a, b), key
    # The log goes on from the saved step: the same losses at the same steps (a row more at the split).
    def rows(name):
        import csv
        with open(tmp_path / f"{name}.csv") as handle:
            return {row["step"]: (row["loss"], row["lr"]) for row in csv.DictReader(handle)}
    straight_rows, split_rows = rows("straight"), rows("split")
    assert list(split_rows) == ["2", "3", "4", "6"]
    assert [straight_rows[step] for step in ("2", "6")] == [split_rows[step] for step in ("2", "6")]


@pytest.mark.parametrize("number", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=["SIGINT", "SIGTERM", "SIGHUP"])
def test_a_stop_request_saves_the_state_and_resume_finishes_the_same_run(tmp_path, number):
    straight, _ = run(tmp_path, tiny_config(), name="straight")
    with pytest.raises(TrainingInterrupted, match=r"interrupted at step 2; state saved in .*: run the same command") \
            as interrupted:
        run(tmp_path, tiny_config(), on_row=stop_at(2, number), name="stopped")
    # the command exits as every command a signal ends: SIGTERM 143, SIGHUP 129 (dmn-train exited 130 for all)
    assert (interrupted.value.signal, interrupted.value.exit_status) == (signal.Signals(number).name, 128 + number)
    resumed, _ = run(tmp_path, tiny_config(), resume=True, name="stopped")
    assert all(torch.equal(a, b) for a, b in zip(straight.state_dict().values(), resumed.state_dict().values()))


class StopWhenDrawn:
    """A run's data that asks the run to stop (as SIGTERM does) when it draws the batch of step ``step`` + 1:
    between two log rows."""
    def __init__(self, data: DataMix, step: int):
        self.data, self.step = data, step

    def batches(self, first: int, last: int):
        for step, batch in enumerate(self.data.batches(first, last), first):
            if step == self.step:
                os.kill(os.getpid(), signal.SIGTERM)
            yield batch


def test_a_resumed_run_logs_the_rows_of_an_uninterrupted_run(tmp_path):
    """The first row after --resume averaged only the steps since the resume (D7): the log's window of losses
    travels in the state."""
    config = tiny_config(log_every=3)
    run(tmp_path, config, name="straight")
    arguments = {"state_path": tmp_path / "split.state.pt", "log_path": tmp_path / "split.csv"}
    with pytest.raises(TrainingInterrupted, match="interrupted at step 2;"):
        train(fresh_model(), config, StopWhenDrawn(tiny_data(config), 1), **arguments)
    train(fresh_model(), config, tiny_data(config), resume=True, **arguments)

    def rows(name):
        import csv
        with open(tmp_path / f"{name}.csv") as handle:
            return [(row["step"], row["loss"], row["photometric"], row["lr"]) for row in csv.DictReader(handle)]
    assert rows("split") == rows("straight") and [row[0] for row in rows("split")] == ["3", "6"]


def test_a_version_1_state_without_the_window_still_resumes(tmp_path):
    """A state saved before the window travelled (version 1) resumes to the same weights; its first row after the
    resume averages the steps since the resume, as it did then."""
    config = tiny_config(log_every=3)
    straight, _ = run(tmp_path, config, name="straight")
    arguments = {"state_path": tmp_path / "old.state.pt", "log_path": tmp_path / "old.csv"}
    with pytest.raises(TrainingInterrupted, match="interrupted at step 2;"):
        train(fresh_model(), config, StopWhenDrawn(tiny_data(config), 1), **arguments)
    state = torch.load(arguments["state_path"], weights_only=False)
    del state["window"]
    torch.save({**state, "version": 1}, arguments["state_path"])
    resumed = fresh_model()
    train(resumed, config, tiny_data(config), resume=True, **arguments)
    assert all(torch.equal(a, b) for a, b in zip(straight.state_dict().values(), resumed.state_dict().values()))


@pytest.mark.parametrize("change, message", [
    ({"lr": 5e-3}, r"made with other settings \(lr\)"),
    ({"steps": 2}, r"already has 3 steps, more than --steps 2"),
])
def test_resume_refuses_a_different_or_finished_run(tmp_path, change, message):
    run(tmp_path, tiny_config(steps=3), name="r")
    with pytest.raises(TrainingError, match=message):
        load_state(tmp_path / "r.state.pt", tiny_config(**{"steps": 6, **change}))


def test_resume_at_the_saved_step_finishes_the_run_without_training(tmp_path):
    # A run stopped at step 3 and finished with --steps 3 is the run of --steps 3: the batches and the
    # learning rate of a step do not depend on the total.
    straight, _ = run(tmp_path, tiny_config(steps=3), name="straight")
    run(tmp_path, tiny_config(steps=6, log_every=1), on_row=stop_at(3), name="stopped", expect_stop=True)
    finished, result = run(tmp_path, tiny_config(steps=3), resume=True, name="stopped")
    assert result.steps == 3
    assert all(torch.equal(a, b) for a, b in zip(straight.state_dict().values(), finished.state_dict().values()))


def test_resume_without_a_state_is_an_error(tmp_path):
    with pytest.raises(TrainingError, match="--resume: no saved state at"):
        load_state(tmp_path / "missing.pt", tiny_config())


@pytest.mark.parametrize("schedule, step, expected", [
    ("keras", 0, 1e-3), ("keras", 1000, 1e-3 / 1.001), ("cosine", 0, 1e-3), ("cosine", 3, 5e-4),
    ("cosine", 6, 0.0), ("constant", 5, 1e-3)])
def test_learning_rate_schedules(schedule, step, expected):
    assert lr_at(tiny_config(schedule=schedule, lr=1e-3), step) == pytest.approx(expected, abs=1e-12)


def test_synthetic_validation_scores_with_the_eval_metrics():
    config = tiny_config()
    metrics = synthetic_validation(config, 2).score(fresh_model().eval())
    assert set(metrics) == {"epe", "d1", "bad1", "bad2", "bad3"}
    assert 0 < metrics["epe"] < 16 and 0 <= metrics["d1"] <= 100


def test_trained_metadata_records_data_init_and_configuration():
    config = tiny_config(init="sintel", init_sha256="ab" * 32)
    init = metadata_of(name="sintel", trained_on="MPI Sintel", license="MIT, Copyright (c) 2018 Rowel Atienza")
    metadata = trained_metadata(config, tiny_data(config), "mine", init, 6)
    assert metadata.trained_on == ("procedural synthetic scenes (dmn_export.training.synthetic_stereo), disparity 0-16 px: "
                                      "100% of batches; initialised from sintel (MPI Sintel)")
    assert (metadata.max_disparity, metadata.in_channels, metadata.training_steps) == (16.0, 3, 6)
    assert metadata.init_sha256 == "ab" * 32 and metadata.license == init.license
    assert metadata.native_resolution == "64x32 (training crops)"
    assert TrainConfig(**{k: tuple(v) if isinstance(v, list) else v
                          for k, v in __import__("json").loads(metadata.training_config).items()}) == config


def one_step(config: TrainConfig, scaler, scale_loss: float = 1.0) -> tuple[DenseMapNet, torch.optim.Optimizer]:
    """The loop's optimiser step on batch 0 with ``scaler`` (the loss times ``scale_loss``) -> (model, optimiser)."""
    model = fresh_model().train()
    optimizer = make_optimizer(config, model)
    loss, _ = batch_loss(model, tiny_data(config).batch(0), config)
    optimizer_step(loss * scale_loss, optimizer, scaler)
    return model, optimizer


@pytest.mark.parametrize("precision, scaler", [("fp32", None), ("bf16", None), ("fp16", "cpu")])
def test_make_scaler_gives_fp16_alone_a_gradient_scaler_on_the_runs_device(precision, scaler):
    made = make_scaler(tiny_config(precision=precision))
    assert (None if made is None else (type(made), made.is_enabled(), made.get_scale())) == (
        None if scaler is None else (torch.amp.GradScaler, True, 65536.0))


def test_optimizer_step_without_a_scaler_is_backward_then_step():
    config = tiny_config()
    stepped, _ = one_step(config, None)
    model = fresh_model().train()
    optimizer = make_optimizer(config, model)
    loss, _ = batch_loss(model, tiny_data(config).batch(0), config)
    loss.backward()
    optimizer.step()
    assert all(torch.equal(a, b) for a, b in zip(model.state_dict().values(), stepped.state_dict().values()))


def test_the_fp16_scaler_scales_the_loss_and_unscales_the_gradients_before_the_step():
    # The scale is a power of two: scaling and unscaling the fp32 gradients is exact, so the step is the same.
    config = tiny_config()
    plain, _ = one_step(config, None)
    scaler = make_scaler(tiny_config(precision="fp16"))
    scaled, optimizer = one_step(config, scaler)
    assert all(torch.equal(a, b) for a, b in zip(plain.state_dict().values(), scaled.state_dict().values()))
    assert scaler.get_scale() == 65536.0 and optimizer.state_dict()["state"][0]["step"] == 1


def test_the_fp16_scaler_skips_a_step_whose_gradients_overflow_and_halves_its_scale():
    config = tiny_config()
    scaler = make_scaler(tiny_config(precision="fp16"))
    stepped, optimizer = one_step(config, scaler, scale_loss=float("inf"))
    before = dict(fresh_model().named_parameters())  # the batch-norm statistics did see the forward pass
    assert all(torch.equal(before[key], value) for key, value in stepped.named_parameters())
    assert scaler.get_scale() == 32768.0 and optimizer.state_dict()["state"] == {}


@pytest.mark.parametrize("checkpoint_every, saved", [(100, "no state was saved"),
                                                     (1, "the state of step 1 is in {state}")])
def test_weights_that_turn_infinite_stop_the_run_and_are_never_saved(tmp_path, checkpoint_every, saved):
    config = tiny_config(lr=1e10, optimizer="rmsprop", checkpoint_every=checkpoint_every)
    state = tmp_path / "run.state.pt"
    with pytest.raises(TrainingError) as error:
        run(tmp_path, config)
    assert str(error.value) == (f"step 2: the weights are NaN or inf after it, so neither they nor a model is "
                                f"written ({saved.format(state=state)}); lower --lr or check the data")
    if checkpoint_every == 1:
        assert torch.isfinite(torch.load(state, weights_only=True)["model"]["refine.weight"]).all()
    else:
        assert not state.exists()


def test_save_state_refuses_weights_that_are_not_finite(tmp_path):
    from dmn_export.errors import CheckpointError

    config = tiny_config()
    model = fresh_model()
    with torch.no_grad():
        model.refine.bias.fill_(float("nan"))
    with pytest.raises(CheckpointError) as error:
        save_state(tmp_path / "s.pt", config, 1, 0.0, model, make_optimizer(config, model), None, window={})
    assert str(error.value) == f"{tmp_path / 's.pt'}: refine.bias holds NaN or inf at 16 of 16 elements"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("log, got", [("step,loss\nabc,1\n", "'abc'"), ("loss\n1\n", "None"),
                                      ("step,loss\n2,1\n,1\n", "''")])
def test_resume_with_a_log_of_no_step_numbers_is_an_error(tmp_path, log, got):
    run(tmp_path, tiny_config(steps=3), name="r")
    (tmp_path / "r.csv").write_text(log)
    line = 3 if log.count("\n") == 3 else 2
    with pytest.raises(TrainingError) as error:
        run(tmp_path, tiny_config(), resume=True, name="r")
    assert str(error.value) == (f"{tmp_path / 'r.csv'}: line {line} has no step number (got {got}); the log is not "
                                "one dmn-train wrote: move it away or give --log")


def test_running_out_of_memory_reading_a_state_is_not_called_a_corrupt_file(tmp_path, monkeypatch):
    run(tmp_path, tiny_config(steps=3), name="r")
    monkeypatch.setattr(torch, "load", lambda *arguments, **options: (_ for _ in ()).throw(MemoryError()))
    with pytest.raises(MemoryError):
        load_state(tmp_path / "r.state.pt", tiny_config())


def test_a_full_disk_saving_the_state_is_one_line_and_keeps_the_state_saved_before(tmp_path, monkeypatch):
    import errno

    from dmn_runtime.errors import OutputError
    from dmn_runtime.io import atomic

    config = tiny_config()
    model = fresh_model()
    save_state(tmp_path / "s.pt", config, 1, 0.0, model, make_optimizer(config, model), None, window={})
    saved = (tmp_path / "s.pt").read_bytes()

    def full(descriptor, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(atomic.os, "write", full)
    with pytest.raises(OutputError) as error:
        save_state(tmp_path / "s.pt", config, 2, 0.0, model, make_optimizer(config, model), None, window={})
    assert str(error.value) == f"{tmp_path / 's.pt'}: cannot write (No space left on device)"
    assert os.listdir(tmp_path) == ["s.pt"] and (tmp_path / "s.pt").read_bytes() == saved


def test_a_validation_sample_that_fails_when_scored_stops_the_run_naming_it_not_an_epe_of_nan(tmp_path):
    from dmn_export.training.loop import dataset_validation

    rng = np.random.default_rng(0)
    for name in ("l.png", "r.png"):
        cv2.imwrite(str(tmp_path / name), rng.integers(0, 255, (48, 80, 3), np.uint8))
    np.save(tmp_path / "d.npy", np.full((48, 80), 4.0, np.float32))
    (tmp_path / "val.txt").write_text("l.png r.png d.npy\n")
    validation = dataset_validation(tiny_config(), "list", tmp_path / "val.txt", None)  # its truth is fine
    (tmp_path / "l.png").write_bytes(b"no longer a PNG")  # and its left view breaks after the run started
    with pytest.raises(TrainingError) as error:
        validation.score(fresh_model().eval())
    assert str(error.value) == (f"--val-root {tmp_path / 'val.txt'}: 1 of 1 samples cannot be scored, first: l: "
                                f"{tmp_path / 'l.png'}: not a readable image (unknown format or truncated)")
