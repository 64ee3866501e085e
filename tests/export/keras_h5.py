"""Writes a DenseMapNet state_dict as a Keras 2 ``save_weights`` HDF5 file, for importer tests.

The layer names and layouts are written out here by hand from ../shared/README.md (not taken from the
importer's own tables), so that a round trip through the importer checks its mapping.
"""
from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import torch

# Keras layer -> (PyTorch module, kind), in the original build_model's creation order.
KERAS_LAYERS = {
    "conv2d_1": ("left_features", "conv"), "conv2d_2": ("left_skip", "conv"), "conv2d_3": ("stereo_features", "conv"),
    "conv2d_4": ("correspondence.0", "conv"), "conv2d_5": ("correspondence.1", "conv"),
    "conv2d_6": ("correspondence.2", "conv"), "conv2d_7": ("correspondence.3", "conv"),
    "conv2d_8": ("dense_blocks.0.squeeze", "conv"), "conv2d_9": ("dense_blocks.0.conv", "conv"),
    "conv2d_10": ("dense_blocks.1.squeeze", "conv"), "conv2d_11": ("dense_blocks.1.conv", "conv"),
    "conv2d_12": ("dense_blocks.2.squeeze", "conv"), "conv2d_13": ("dense_blocks.2.conv", "conv"),
    "conv2d_14": ("dense_blocks.3.squeeze", "conv"), "conv2d_15": ("dense_blocks.3.conv", "conv"),
    "conv2d_16": ("head_squeeze", "conv"), "conv2d_17": ("refine", "conv"),
    "conv2d_transpose_1": ("output_deconv", "conv_transpose"),
    "batch_normalization_1": ("stereo_bn", "batchnorm"),
    "batch_normalization_2": ("dense_blocks.0.bn_in", "batchnorm"),
    "batch_normalization_3": ("dense_blocks.0.bn_mid", "batchnorm"),
    "batch_normalization_4": ("dense_blocks.1.bn_in", "batchnorm"),
    "batch_normalization_5": ("dense_blocks.1.bn_mid", "batchnorm"),
    "batch_normalization_6": ("dense_blocks.2.bn_in", "batchnorm"),
    "batch_normalization_7": ("dense_blocks.2.bn_mid", "batchnorm"),
    "batch_normalization_8": ("dense_blocks.3.bn_in", "batchnorm"),
    "batch_normalization_9": ("dense_blocks.3.bn_mid", "batchnorm"),
    "batch_normalization_10": ("head_bn", "batchnorm"),
    "batch_normalization_11": ("refine_bn", "batchnorm"),
    "batch_normalization_12": ("output_bn", "batchnorm"),
}
# Keras weight -> PyTorch parameter. Conv kernels: Keras HWIO, PyTorch OIHW; Conv2DTranspose: Keras
# (kh, kw, out, in), PyTorch (in, out, kh, kw); both are PyTorch.permute(2, 3, 1, 0).
KERAS_WEIGHTS = {"conv": {"kernel": "weight", "bias": "bias"}, "conv_transpose": {"kernel": "weight", "bias": "bias"},
                 "batchnorm": {"gamma": "weight", "beta": "bias", "moving_mean": "running_mean",
                               "moving_variance": "running_var"}}


def to_keras(array: np.ndarray, keras_name: str) -> np.ndarray:
    return array.transpose(2, 3, 1, 0) if keras_name == "kernel" else array


def write_keras_h5(state: dict[str, torch.Tensor], path: Path, drop_layer: str | None = None,
                   extra_layers: tuple[str, ...] = (), dangling_weight: str | None = None,
                   layer_names: object = None) -> None:
    """Groups and attributes as Keras writes them; ``dangling_weight`` lists a weight of that layer that is not
    stored; ``layer_names`` replaces the root attribute."""
    with h5py.File(path, "w") as handle:
        names = []
        for layer, (prefix, kind) in KERAS_LAYERS.items():
            if layer == drop_layer:
                continue
            names.append(layer)
            group = handle.create_group(layer)
            weight_names = []
            for keras_name, torch_name in KERAS_WEIGHTS[kind].items():
                full = f"{layer}/{keras_name}:0"
                if layer != dangling_weight:
                    group.create_dataset(full, data=to_keras(state[f"{prefix}.{torch_name}"].numpy(), keras_name))
                weight_names.append(full.encode())
            group.attrs["weight_names"] = weight_names
        for name in extra_layers:
            group = handle.create_group(name)
            group.create_dataset(f"{name}/kernel:0", data=np.zeros((1, 1, 1, 1), np.float32))
            group.attrs["weight_names"] = [f"{name}/kernel:0".encode()]
            names.append(name)
        # Layers without weights are listed too, with empty groups, as Keras does.
        for name in ("input_1", "input_2"):
            handle.create_group(name).attrs["weight_names"] = np.array([], dtype="S1")
        handle.attrs["layer_names"] = (layer_names if layer_names is not None
                                       else [b"input_1", b"input_2", *(name.encode() for name in names)])
        handle.attrs["keras_version"] = b"2.1.3"
        handle.attrs["backend"] = b"tensorflow"
