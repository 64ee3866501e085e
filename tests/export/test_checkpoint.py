import pytest
import torch

from dmn_export.checkpoint import load_checkpoint, load_weights, metadata_for_keras, save_checkpoint
from dmn_export.onnx_export import metadata_props
from dmn_runtime.contract import REQUIRED, ModelMetadata
from dmn_export.errors import CheckpointError
from dmn_export.model import DenseMapNet
from dmn_runtime.registry import card_for_keras_sha256

from ..helpers import PUBLISHED_NAMES
from .keras_h5 import write_keras_h5
from .helpers import BUNDLED_PT, metadata, random_state

def test_save_and_load_round_trip_weights_and_metadata(tmp_path):
    model = DenseMapNet(3)
    model.load_state_dict(random_state(3))
    save_checkpoint(model, metadata(), tmp_path / "m.pt")
    loaded, meta = load_checkpoint(tmp_path / "m.pt")
    assert meta == metadata()
    assert all(torch.equal(a, b) for a, b in zip(loaded.state_dict().values(), model.state_dict().values()))
    assert not loaded.training


def test_metadata_missing_a_key_is_refused_on_save(tmp_path):
    incomplete = metadata()
    del incomplete["max_disparity"], incomplete["source_sha256"]
    with pytest.raises(CheckpointError, match="m.pt: not a DenseMapNet model: metadata lacks max_disparity, "
                                              "source_sha256$"):
        save_checkpoint(DenseMapNet(3), incomplete, tmp_path / "m.pt")
    assert list(tmp_path.iterdir()) == []


def test_a_foreign_torch_file_is_refused(tmp_path):
    torch.save({"state_dict": {}}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="other.pt: not a DenseMapNet checkpoint "
                                              r"\(format tag 'densemapnet-checkpoint' missing\)$"):
        load_checkpoint(tmp_path / "other.pt")


def test_a_corrupt_file_is_refused(tmp_path):
    (tmp_path / "bad.pt").write_bytes(b"\x00garbage")
    with pytest.raises(CheckpointError, match=r"bad.pt: not a readable checkpoint"):
        load_checkpoint(tmp_path / "bad.pt")


def test_a_newer_format_version_is_refused(tmp_path):
    from dmn_export.checkpoint import FORMAT

    torch.save({"format": FORMAT, "metadata": metadata(format_version=99), "state_dict": DenseMapNet(3).state_dict()},
               tmp_path / "m.pt")
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(tmp_path / "m.pt")
    assert str(error.value) == f"{tmp_path / 'm.pt'}: metadata: format version 99 is not supported (this reads 1)"


def test_training_provenance_travels_from_the_pt_into_the_onnx_properties(tmp_path):
    """dmn-train's keys: optional, kept by save/load, written into metadata_props, read by the runtime."""
    provenance = {"training_config": '{"steps": 200, "lr": 0.001}', "training_steps": 200, "init_sha256": ""}
    save_checkpoint(DenseMapNet(3), metadata(**provenance), tmp_path / "m.pt")
    _, meta = load_checkpoint(tmp_path / "m.pt")
    assert meta == metadata(**provenance)
    properties = metadata_props(meta, "fast")
    runtime = ModelMetadata.from_properties(properties, "m.onnx")
    assert (runtime.training_config, runtime.training_steps, runtime.init_sha256, runtime.graph) == (
        '{"steps": 200, "lr": 0.001}', 200, "", "fast")


def test_an_unpublished_h5_needs_max_disparity_and_training_set(tmp_path):
    write_keras_h5(random_state(3), tmp_path / "mine.h5")
    with pytest.raises(CheckpointError, match=r"mine.h5: not one of the published checkpoints .*give "
                                              r"--max-disparity and --trained-on$"):
        load_weights(tmp_path / "mine.h5")
    _, meta = load_weights(tmp_path / "mine.h5", max_disparity=128, trained_on="my rig")
    assert (meta["name"], meta["max_disparity"], meta["trained_on"], meta["max_disparity_source"]) == (
        "mine", 128.0, "my rig", "given at conversion")
    assert set(meta) == set(REQUIRED)


@pytest.mark.parametrize("stem", sorted(PUBLISHED_NAMES))
def test_published_checkpoints_are_recognised_by_checksum(shared_weights, stem):
    meta = metadata_for_keras(shared_weights / f"{stem}.densemapnet.weights.h5", 1 if stem == "kitti2015" else 3)
    assert meta["name"] == PUBLISHED_NAMES[stem]
    assert card_for_keras_sha256(meta["source_sha256"]).name == PUBLISHED_NAMES[stem]


@pytest.mark.parametrize("name, max_disparity, certain, channels", [
    ("driving", 355.0, True, 3), ("flying", 6772.0, False, 3), ("monkaa", 10500.0, False, 3),
    ("sintel", 255.0, False, 3), ("kitti2015", 43887 / 256, True, 1)])
def test_bundled_checkpoints_carry_their_metadata(name, max_disparity, certain, channels):
    model, meta = load_checkpoint(BUNDLED_PT / f"{name}.pt")
    assert (meta["max_disparity"], meta["max_disparity_certain"], meta["in_channels"]) == (
        max_disparity, certain, channels)
    assert model.in_channels == channels
    assert meta["license"].startswith("MIT")
