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
from .helpers import BUNDLED_PT, metadata, metadata_dict, random_state


def test_save_and_load_round_trip_weights_and_metadata(tmp_path):
    model = DenseMapNet(3)
    model.load_state_dict(random_state(3))
    save_checkpoint(model, metadata(), tmp_path / "m.pt")
    loaded, meta = load_checkpoint(tmp_path / "m.pt")
    assert meta == metadata()
    assert all(torch.equal(a, b) for a, b in zip(loaded.state_dict().values(), model.state_dict().values()))
    assert not loaded.training


def test_metadata_missing_a_key_is_refused_on_load(tmp_path):
    from dmn_export.checkpoint import FORMAT

    incomplete = metadata_dict()
    del incomplete["max_disparity"], incomplete["source_sha256"]
    torch.save({"format": FORMAT, "metadata": incomplete, "state_dict": DenseMapNet(3).state_dict()},
               tmp_path / "m.pt")
    with pytest.raises(CheckpointError, match="m.pt: not a DenseMapNet model: metadata lacks max_disparity, "
                                              "source_sha256$"):
        load_checkpoint(tmp_path / "m.pt")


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

    torch.save({"format": FORMAT, "metadata": metadata_dict(format_version=99),
                "state_dict": DenseMapNet(3).state_dict()}, tmp_path / "m.pt")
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
    assert (meta.name, meta.max_disparity, meta.trained_on, meta.max_disparity_source) == (
        "mine", 128.0, "my rig", "given at conversion")
    assert set(meta.to_dict()) == set(REQUIRED)


@pytest.mark.parametrize("stem", sorted(PUBLISHED_NAMES))
def test_published_checkpoints_are_recognised_by_checksum(shared_weights, stem):
    meta = metadata_for_keras(shared_weights / f"{stem}.densemapnet.weights.h5", 1 if stem == "kitti2015" else 3)
    assert meta.name == PUBLISHED_NAMES[stem]
    assert card_for_keras_sha256(meta.source_sha256).name == PUBLISHED_NAMES[stem]


@pytest.mark.parametrize("name, max_disparity, certain, channels", [
    ("driving", 355.0, True, 3), ("flying", 6772.0, False, 3), ("monkaa", 10500.0, False, 3),
    ("sintel", 255.0, False, 3), ("kitti2015", 43887 / 256, True, 1)])
def test_bundled_checkpoints_carry_their_metadata(name, max_disparity, certain, channels):
    model, meta = load_checkpoint(BUNDLED_PT / f"{name}.pt")
    assert (meta.max_disparity, meta.max_disparity_certain, meta.in_channels) == (
        max_disparity, certain, channels)
    assert model.in_channels == channels
    assert meta.license.startswith("MIT")


def _state_with(change: str) -> dict[str, torch.Tensor]:
    state = random_state(3)
    if change in ("missing", "all"):
        del state["left_features.weight"], state["left_features.bias"]
    if change in ("unexpected", "all"):
        state["extra.weight"] = torch.zeros(1)
    if change in ("shape", "all"):
        state["left_skip.bias"] = torch.zeros(5)
    if change == "many missing":
        for key in list(state)[:5]:
            del state[key]
    return state


@pytest.mark.parametrize("change, problems", [
    ("missing", "missing left_features.weight, left_features.bias"),
    ("unexpected", "unexpected extra.weight"),
    ("shape", "other shape left_skip.bias (5,) (expected (1,))"),
    ("all", "missing left_features.weight, left_features.bias; unexpected extra.weight; "
            "other shape left_skip.bias (5,) (expected (1,))"),
    ("many missing", "missing left_features.weight, left_features.bias, left_skip.weight and 2 more"),
])
def test_a_state_dict_that_does_not_fit_names_its_keys_in_one_line(tmp_path, change, problems):
    from dmn_export.checkpoint import FORMAT

    torch.save({"format": FORMAT, "metadata": metadata_dict(), "state_dict": _state_with(change)}, tmp_path / "w.pt")
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(tmp_path / "w.pt")
    assert str(error.value) == f"{tmp_path / 'w.pt'}: weights do not fit DenseMapNet: {problems}"


def test_save_checkpoint_never_writes_weights_that_are_not_finite(tmp_path):
    model = DenseMapNet(3)
    with torch.no_grad():
        model.refine.weight[0, 0, 0, 0] = float("inf")
    with pytest.raises(CheckpointError) as error:
        save_checkpoint(model, metadata(), tmp_path / "m.pt")
    assert str(error.value) == f"{tmp_path / 'm.pt'}: refine.weight holds NaN or inf at 1 of 13200 elements"
    assert list(tmp_path.iterdir()) == []


def test_running_out_of_memory_reading_a_checkpoint_is_not_called_a_corrupt_file(monkeypatch):
    monkeypatch.setattr(torch, "load", lambda *arguments, **options: (_ for _ in ()).throw(MemoryError()))
    with pytest.raises(MemoryError):
        load_checkpoint(BUNDLED_PT / "synthetic.pt")


class corrupt:  # noqa: N801 - a class named as in the fuzz pass: the message must not read "corrupt" as a verdict
    pass


def _tensor_as(kind: str, tensor: torch.Tensor):
    import warnings

    with warnings.catch_warnings():  # torch calls sparse CSR beta, quantized tensors deprecated
        warnings.simplefilter("ignore")
        return {"sparse_coo": lambda: tensor.to_sparse(), "sparse_csr": lambda: tensor.reshape(16, -1).to_sparse_csr(),
                "quantized": lambda: torch.quantize_per_tensor(tensor, 0.1, 0, torch.qint8),
                "meta": lambda: torch.empty(tensor.shape, device="meta"), "number": lambda: 3}[kind]()


@pytest.mark.parametrize("kind, message", [
    ("sparse_coo", "left_features.weight is a sparse_coo tensor; weights are dense tensors"),
    ("sparse_csr", "left_features.weight is a sparse_csr tensor; weights are dense tensors"),
    ("quantized", "left_features.weight is a quantized tensor; weights are dense tensors"),
    ("meta", "left_features.weight is a meta tensor; weights are dense tensors"),
    ("number", "state_dict is not a dict of tensors (left_features.weight is int)"),
])
def test_a_weight_that_is_no_dense_tensor_is_one_checkpoint_error(tmp_path, kind, message):
    from dmn_export.checkpoint import FORMAT

    state = DenseMapNet(3).state_dict()
    state["left_features.weight"] = _tensor_as(kind, state["left_features.weight"])
    torch.save({"format": FORMAT, "metadata": metadata_dict(), "state_dict": state}, tmp_path / "w.pt")
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(tmp_path / "w.pt")
    assert str(error.value) == f"{tmp_path / 'w.pt'}: {message}"


def _write_unloadable(kind: str, path) -> None:
    import pickle

    import numpy as np

    if kind == "global":
        torch.save({"format": "densemapnet-checkpoint", "x": corrupt()}, path)
    elif kind == "numpy":
        torch.save({"format": "densemapnet-checkpoint", "x": np.zeros(3)}, path)
    elif kind == "torchscript":
        import warnings

        with warnings.catch_warnings():  # torch 2.13 calls torch.jit.save deprecated
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.jit.save(torch.jit.script(torch.nn.Linear(2, 2)), path)
    else:  # a plain pickle, of a protocol torch warns about
        path.write_bytes(pickle.dumps({"a": 1}, protocol=4))


@pytest.mark.parametrize("kind, message", [
    ("global", "holds a Python object (tests.export.test_checkpoint.corrupt) besides tensors and plain data, and "
               "only those are read (torch.load weights_only)"),
    ("numpy", "holds a Python object ({numpy}) besides tensors and plain data, and only those are read (torch.load "
              "weights_only)"),
    ("torchscript", "a TorchScript archive (torch.jit.save), not a file torch.save wrote"),
    ("pickle", "not a readable checkpoint (corrupt, or not written by torch.save)"),
])
def test_a_file_torch_will_not_load_says_what_it_holds_and_torch_says_nothing(tmp_path, capfd, kind, message):
    import warnings

    _write_unloadable(kind, tmp_path / "w.pt")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # torch's own warnings ('Detected pickle protocol 4 ...') would raise here
        with pytest.raises(CheckpointError) as error:
            load_checkpoint(tmp_path / "w.pt")
    import numpy as np

    rebuild = np.zeros(1).__reduce__()[0]  # numpy._core.multiarray._reconstruct (numpy.core... before numpy 2)
    numpy = f"{rebuild.__module__}.{rebuild.__name__}"
    assert str(error.value) == f"{tmp_path / 'w.pt'}: {message.format(numpy=numpy)}"
    assert capfd.readouterr().err == ""
