import numpy as np
import pytest
import torch

from dmn_export.errors import CheckpointError
from dmn_export.keras_import import convert_keras_weights, keras_layer_map, load_keras_checkpoint, read_keras_h5
from dmn_export.model import DenseMapNet

from ..helpers import PUBLISHED_NAMES
from .helpers import random_state
from .keras_h5 import KERAS_LAYERS, write_keras_h5


def test_layer_map_is_the_hand_written_one():
    assert {layer.keras_layer: (layer.torch_prefix, layer.kind) for layer in keras_layer_map()} == KERAS_LAYERS


def test_layer_map_covers_every_parameter_once():
    prefixes = [layer.torch_prefix for layer in keras_layer_map()]
    modules = {name.rsplit(".", 1)[0] for name, _ in DenseMapNet(3).named_parameters()}
    assert sorted(prefixes) == sorted(modules)
    assert len({layer.keras_layer for layer in keras_layer_map()}) == len(prefixes) == 30


@pytest.mark.parametrize("in_channels", [1, 3])
def test_import_of_a_keras_layout_file_round_trips_the_weights(tmp_path, in_channels):
    state = random_state(in_channels)
    write_keras_h5(state, tmp_path / "w.h5")
    model = load_keras_checkpoint(tmp_path / "w.h5")
    assert model.in_channels == in_channels
    for key, value in model.state_dict().items():
        if not key.endswith("num_batches_tracked"):
            assert torch.equal(value, state[key]), key


def test_keras_kernels_are_transposed_from_hwio(tmp_path):
    state = random_state(3)
    write_keras_h5(state, tmp_path / "w.h5")
    layers = read_keras_h5(tmp_path / "w.h5")
    assert layers["conv2d_3"]["kernel"].shape == (5, 5, 6, 32)
    assert layers["conv2d_transpose_1"]["kernel"].shape == (9, 9, 1, 49)
    np.testing.assert_array_equal(layers["conv2d_3"]["kernel"][1, 2, 3, 4],
                                  state["stereo_features.weight"][4, 3, 1, 2].numpy())
    # Conv2DTranspose (kh, kw, out, in) -> ConvTranspose2d (in, out, kh, kw)
    np.testing.assert_array_equal(layers["conv2d_transpose_1"]["kernel"][1, 2, 0, 40],
                                  state["output_deconv.weight"][40, 0, 1, 2].numpy())


def test_a_missing_layer_is_named(tmp_path):
    write_keras_h5(random_state(3), tmp_path / "w.h5", drop_layer="conv2d_17")
    with pytest.raises(CheckpointError) as error:
        load_keras_checkpoint(tmp_path / "w.h5")
    assert str(error.value) == f"{tmp_path / 'w.h5'}: not a DenseMapNet checkpoint: missing layers conv2d_17"


def test_an_unexpected_layer_is_named(tmp_path):
    write_keras_h5(random_state(3), tmp_path / "w.h5", extra_layers=("dense_1",))
    with pytest.raises(CheckpointError) as error:
        load_keras_checkpoint(tmp_path / "w.h5")
    assert str(error.value) == f"{tmp_path / 'w.h5'}: not a DenseMapNet checkpoint: unexpected layers dense_1"


def test_a_wrong_shape_is_named():
    layers = {name: dict(weights) for name, weights in read_layers_of(random_state(3)).items()}
    layers["conv2d_9"]["kernel"] = np.zeros((3, 3, 64, 16), np.float32)
    with pytest.raises(CheckpointError, match=r"^layer conv2d_9/kernel: shape \(16, 64, 3, 3\) does not fit "
                                              r"dense_blocks.0.conv.weight \(16, 64, 5, 5\)$"):
        convert_keras_weights(layers)


def test_a_file_without_the_stereo_conv_is_not_a_densemapnet():
    with pytest.raises(CheckpointError, match=r"^not a DenseMapNet checkpoint: layer 'conv2d_3' \(stereo conv\) "
                                              r"is missing$"):
        convert_keras_weights({"dense_1": {"kernel": np.zeros((2, 2))}})


@pytest.mark.parametrize("shape", [(6,), (3, 6), (3, 3, 6)])
def test_a_stereo_kernel_of_fewer_than_four_dimensions_is_not_a_densemapnet(shape):
    with pytest.raises(CheckpointError) as error:
        convert_keras_weights({"conv2d_3": {"kernel": np.zeros(shape, np.float32)}})
    assert str(error.value) == (f"not a DenseMapNet checkpoint: conv2d_3's kernel has shape {shape}, expected 4 "
                                "dimensions (height, width, in, out)")


def test_a_file_that_is_not_hdf5_is_refused(tmp_path):
    path = tmp_path / "w.h5"
    path.write_bytes(b"not hdf5 at all")
    with pytest.raises(CheckpointError, match=r"w.h5: not an HDF5 file"):
        read_keras_h5(path)


def test_an_hdf5_file_that_is_not_keras_is_refused(tmp_path):
    import h5py

    with h5py.File(tmp_path / "w.h5", "w") as handle:
        handle.create_dataset("x", data=np.zeros(3))
    with pytest.raises(CheckpointError, match=r"w.h5: not a Keras weights file \(no 'layer_names' attribute\)$"):
        read_keras_h5(tmp_path / "w.h5")


@pytest.mark.parametrize("case, message", [
    ("dangling_weight", "{path}: layer conv2d_5: weight conv2d_5/kernel:0 is listed but missing"),
    ("scalar_layer_names", "{path}: 'layer_names' is not a list of names"),
    ("number_layer_names", "{path}: 'layer_names' is not a list of names"),
    ("nan_weight", "{path}: conv2d_9/kernel holds NaN or inf at 1 of 25600 elements"),
    ("inf_weight", "{path}: batch_normalization_3/moving_variance holds NaN or inf at 1 of 64 elements"),
])
def test_a_broken_keras_file_is_one_typed_error(tmp_path, case, message):
    state = random_state(3)
    path = tmp_path / "w.h5"
    if case == "nan_weight":
        state["dense_blocks.0.conv.weight"][0, 0, 0, 0] = float("nan")
    if case == "inf_weight":
        state["dense_blocks.0.bn_mid.running_var"][3] = float("inf")
    write_keras_h5(state, path, dangling_weight="conv2d_5" if case == "dangling_weight" else None,
                   layer_names={"scalar_layer_names": b"conv2d_1", "number_layer_names": [1, 2]}.get(case))
    with pytest.raises(CheckpointError) as error:
        load_keras_checkpoint(path)
    assert str(error.value) == message.format(path=path)


def read_layers_of(state):
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as folder:
        write_keras_h5(state, Path(folder) / "w.h5")
        return read_keras_h5(Path(folder) / "w.h5")


@pytest.mark.parametrize("stem", sorted(PUBLISHED_NAMES))
def test_pytorch_reproduces_the_original_network(shared_weights, golden, stem):
    model = load_keras_checkpoint(shared_weights / f"{stem}.densemapnet.weights.h5")
    to_input = lambda image: torch.from_numpy(image).permute(2, 0, 1)[None].float() / 255  # noqa: E731
    with torch.no_grad():
        out = model(to_input(golden[f"{stem}_left"]), to_input(golden[f"{stem}_right"]))[0, 0].numpy()
    assert out.shape == golden[f"{stem}_output"].shape
    np.testing.assert_allclose(out, golden[f"{stem}_output"], rtol=0, atol=1e-4)


def _edit(path, case):
    """One malformed Keras file of the fuzz pass, made from a good one."""
    import h5py

    with h5py.File(path, "a") as handle:
        group = handle["conv2d_9"]
        if case == "declared_60000x60000":  # 1.3 MB on disk, 13.4 GiB once read: chunked, compressed, never written
            del group["conv2d_9/kernel:0"]
            group.create_dataset("conv2d_9/kernel:0", shape=(60000, 60000), dtype="f4", chunks=(1000, 1000),
                                 compression="gzip")
        elif case == "no_dataspace":
            del group["conv2d_9/kernel:0"]
            group.create_dataset("conv2d_9/kernel:0", data=h5py.Empty("f4"))
        elif case == "layer_loop":
            del handle["conv2d_5"]
            handle["conv2d_5"] = h5py.SoftLink("/conv2d_5")
        elif case == "weight_loop":
            del group["conv2d_9/kernel:0"]
            group["conv2d_9/kernel:0"] = h5py.SoftLink("/conv2d_9/conv2d_9/kernel:0")
        elif case == "external":
            del group["conv2d_9/kernel:0"]
            group["conv2d_9/kernel:0"] = h5py.ExternalLink("/elsewhere.h5", "/kernel")
        elif case == "layer_not_utf8":
            handle.attrs["layer_names"] = [b"input_1", b"conv2d_\xff"]
        elif case == "weight_not_utf8":
            group.attrs["weight_names"] = [b"conv2d_9/\xff:0"]


@pytest.mark.parametrize("case, message", [
    ("declared_60000x60000", "layer conv2d_9/kernel: shape (60000, 60000) does not fit dense_blocks.0.conv.weight "
                             "(16, 64, 5, 5)"),
    ("no_dataspace", "layer conv2d_9/kernel: shape () does not fit dense_blocks.0.conv.weight (16, 64, 5, 5)"),
    ("layer_loop", "layer conv2d_5: conv2d_5 is a soft link (to /conv2d_5); a Keras weights file holds its layers and "
                   "weights themselves"),
    ("weight_loop", "layer conv2d_9: weight conv2d_9/kernel:0: kernel:0 is a soft link (to "
                    "/conv2d_9/conv2d_9/kernel:0); a Keras weights file holds its layers and weights themselves"),
    ("external", "layer conv2d_9: weight conv2d_9/kernel:0: kernel:0 is an external link (to /kernel); a Keras "
                 "weights file holds its layers and weights themselves"),
    ("layer_not_utf8", "'layer_names': conv2d_\\xff is not UTF-8 text"),
    ("weight_not_utf8", "layer conv2d_9: 'weight_names': conv2d_9/\\xff:0 is not UTF-8 text"),
])
def test_a_malformed_keras_file_is_refused_before_any_weight_is_read(tmp_path, monkeypatch, case, message):
    from dmn_export import keras_import

    write_keras_h5(random_state(3), tmp_path / "w.h5")
    _edit(tmp_path / "w.h5", case)
    read = []
    monkeypatch.setattr(keras_import, "_read", lambda dataset, what: read.append(what))
    with pytest.raises(CheckpointError) as error:
        load_keras_checkpoint(tmp_path / "w.h5")
    assert (str(error.value), read) == (f"{tmp_path / 'w.h5'}: {message}", [])
