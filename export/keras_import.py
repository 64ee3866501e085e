"""Import of the published Keras DenseMapNet checkpoints (``save_weights`` HDF5, Keras 2.1.3).

``keras_layer_map`` is the one explicit mapping from Keras layer names to PyTorch parameter prefixes;
``convert_keras_weights`` is pure (arrays in, tensors out): layout transpose, shape check, and no
layer left over on either side.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np
import torch

from dmn_runtime.errors import InputError
from dmn_runtime.validation.arrays import check_map
from dmn_runtime.validation.messages import library_reason, one_line
from dmn_runtime.validation.paths import check_readable_file

from dmn_export.errors import CheckpointError
from dmn_export.model import DENSE_BLOCKS, DenseMapNet

KerasWeights = Mapping[str, Mapping[str, np.ndarray]]


@dataclass(frozen=True)
class LayerMapping:
    keras_layer: str
    torch_prefix: str
    kind: str  # "conv", "conv_transpose" or "batchnorm"


def keras_layer_map() -> tuple[LayerMapping, ...]:
    """Keras layer name -> PyTorch module, in the creation order of the original ``build_model``."""
    conv = [("conv2d_1", "left_features"), ("conv2d_2", "left_skip"), ("conv2d_3", "stereo_features")]
    conv += [(f"conv2d_{4 + index}", f"correspondence.{index}") for index in range(4)]
    batchnorm = [("batch_normalization_1", "stereo_bn")]
    for index in range(DENSE_BLOCKS):
        conv += [(f"conv2d_{8 + 2 * index}", f"dense_blocks.{index}.squeeze"),
                 (f"conv2d_{9 + 2 * index}", f"dense_blocks.{index}.conv")]
        batchnorm += [(f"batch_normalization_{2 + 2 * index}", f"dense_blocks.{index}.bn_in"),
                      (f"batch_normalization_{3 + 2 * index}", f"dense_blocks.{index}.bn_mid")]
    conv += [("conv2d_16", "head_squeeze"), ("conv2d_17", "refine")]
    batchnorm += [("batch_normalization_10", "head_bn"), ("batch_normalization_11", "refine_bn"),
                  ("batch_normalization_12", "output_bn")]
    return (tuple(LayerMapping(k, t, "conv") for k, t in conv)
            + (LayerMapping("conv2d_transpose_1", "output_deconv", "conv_transpose"),)
            + tuple(LayerMapping(k, t, "batchnorm") for k, t in batchnorm))


# Keras weight name -> (PyTorch parameter, layout change Keras -> PyTorch).
_KERAS_TO_TORCH = {
    # HWIO -> OIHW
    "conv": {"kernel": ("weight", (3, 2, 0, 1)), "bias": ("bias", None)},
    # Keras stores Conv2DTranspose kernels as (kh, kw, out, in); PyTorch wants (in, out, kh, kw).
    "conv_transpose": {"kernel": ("weight", (3, 2, 0, 1)), "bias": ("bias", None)},
    "batchnorm": {"gamma": ("weight", None), "beta": ("bias", None),
                  "moving_mean": ("running_mean", None), "moving_variance": ("running_var", None)},
}


def read_keras_h5(path: Path) -> KerasWeights:
    """The weighted layers of a Keras ``save_weights`` file: {layer: {"kernel": array, ...}}. Its names must be
    UTF-8 and its layers and weights plain groups and datasets (a soft or external link, which could loop or
    reach into another file, is refused), and every weight's shape is checked against DenseMapNet's from the
    file's metadata (``check_keras_layout``) before any weight is read: a header may declare any size."""
    import h5py

    check_readable_file(path)
    try:
        handle = h5py.File(path, "r")
    except OSError as error:
        raise CheckpointError(f"{path}: not an HDF5 file ({error})") from None
    with handle:
        if "layer_names" not in handle.attrs:
            raise CheckpointError(f"{path}: not a Keras weights file (no 'layer_names' attribute)")
        datasets = _weight_datasets(handle, path)
        try:
            check_keras_layout(datasets)
        except CheckpointError as error:
            raise CheckpointError(f"{one_line(path)}: {error}") from None
        return {layer: {name: _read(dataset, f"{one_line(path)}: {layer}/{name}") for name, dataset in named.items()}
                for layer, named in datasets.items()}


def _weight_datasets(handle, path: Path) -> dict[str, dict[str, object]]:
    """{layer: {"kernel": h5py.Dataset, ...}} of the layers with weights that 'layer_names' lists; nothing read."""
    import h5py

    layers: dict[str, dict[str, object]] = {}
    for name in _names(handle.attrs["layer_names"], f"{path}: 'layer_names'"):
        group = _member(handle, name, f"{path}: layer {one_line(name)}")
        if not isinstance(group, h5py.Group):
            raise CheckpointError(f"{path}: layer {one_line(name)} is listed but has no group")
        weights = {}
        for weight in _names(group.attrs.get("weight_names", []), f"{path}: layer {one_line(name)}: 'weight_names'"):
            what = f"{path}: layer {one_line(name)}: weight {one_line(weight)}"
            dataset = _member(group, weight, what)
            if not isinstance(dataset, h5py.Dataset):
                raise CheckpointError(f"{what} is listed but missing")
            # "conv2d_3/kernel:0" -> "kernel"
            weights[weight.split("/")[-1].split(":")[0]] = dataset
        if weights:
            layers[name] = weights
    return layers


def _member(group, name: str, what: str) -> object | None:
    """``group[name]`` (a path of '/'-separated parts), or None where a part is missing; CheckpointError naming
    ``what`` where a part is a soft or external link (never followed: a loop, or another file)."""
    import h5py

    node = group
    for part in (part for part in name.split("/") if part):
        link = node.get(part, getlink=True) if isinstance(node, h5py.Group) else None
        if link is None:
            return None
        if not isinstance(link, h5py.HardLink):
            kind = "an external link" if isinstance(link, h5py.ExternalLink) else "a soft link"
            raise CheckpointError(f"{what}: {one_line(part)} is {kind} (to {one_line(link.path)}); a Keras weights "
                                  "file holds its layers and weights themselves")
        node = node[part]
    return node


def _read(dataset, what: str) -> np.ndarray:
    """An h5py.Dataset whose shape is checked -> its array; CheckpointError naming ``what`` where HDF5 cannot read
    it (a filter this h5py lacks, a truncated file)."""
    try:
        return np.asarray(dataset)
    except (OSError, ValueError, TypeError) as error:
        raise CheckpointError(f"{what}: cannot be read ({library_reason(error, 200)})") from None


def _names(attribute: object, what: str) -> list[str]:
    """An HDF5 attribute holding a list of names (bytes or str, UTF-8) -> the names; anything else is a
    CheckpointError."""
    array = np.asarray(attribute)
    if array.ndim != 1 or not all(isinstance(item, (bytes, str, np.bytes_, np.str_)) for item in array):
        raise CheckpointError(f"{what} is not a list of names")
    names = [item.decode("utf-8", "surrogateescape") if isinstance(item, bytes) else str(item) for item in array]
    for name in names:
        try:
            name.encode("utf-8")
        except UnicodeEncodeError:  # a byte that is no UTF-8, kept as a lone surrogate
            raise CheckpointError(f"{what}: {one_line(name)} is not UTF-8 text") from None
    return names


def check_finite(arrays: Mapping[str, np.ndarray], origin: str) -> None:
    """Raise CheckpointError naming the first array that is not real numbers, finite and within float32's range
    (``validation.arrays.check_map``, any number of dimensions)."""
    for name, array in arrays.items():
        try:
            check_map(array, f"{origin}: {name}", ndim=None)
        except InputError as error:
            raise CheckpointError(str(error)) from None


def keras_in_channels(weights: KerasWeights) -> int:
    """Input channels of the checkpoint, read off conv2d_3, the conv on concat(left, right)."""
    if "conv2d_3" not in weights or "kernel" not in weights["conv2d_3"]:
        raise CheckpointError("not a DenseMapNet checkpoint: layer 'conv2d_3' (stereo conv) is missing")
    shape = _shape_of(weights["conv2d_3"]["kernel"])
    if len(shape) != 4:
        raise CheckpointError(f"not a DenseMapNet checkpoint: conv2d_3's kernel has shape {shape}, expected "
                              "4 dimensions (height, width, in, out)")
    stereo_in = shape[2]
    if stereo_in not in (2, 6):
        raise CheckpointError(f"not a DenseMapNet checkpoint: conv2d_3 takes {stereo_in} channels, "
                              "expected 6 (RGB pair) or 2 (grayscale pair)")
    return stereo_in // 2


def _shape_of(weight: object) -> tuple[int, ...]:
    """An array's or an h5py dataset's shape (a dataset without a dataspace has none: ())."""
    return tuple(getattr(weight, "shape", None) or ())


def _keras_shape(shape: tuple[int, ...], permutation: tuple[int, ...] | None) -> tuple[int, ...]:
    """A Keras weight's shape -> its shape once laid out for PyTorch."""
    return tuple(shape) if permutation is None else tuple(shape[axis] for axis in permutation)


def check_keras_layout(weights: Mapping[str, Mapping[str, object]]) -> int:
    """Keras layers -> in_channels; CheckpointError unless they are DenseMapNet's, each with its weights of
    DenseMapNet's shapes. Reads only ``.shape``: the layers may hold h5py datasets, unread."""
    in_channels = keras_in_channels(weights)
    expected = DenseMapNet(in_channels).state_dict()
    mapping = keras_layer_map()
    missing = [m.keras_layer for m in mapping if m.keras_layer not in weights]
    if missing:
        raise CheckpointError(f"not a DenseMapNet checkpoint: missing layers {', '.join(missing)}")
    unexpected = sorted(set(weights) - {m.keras_layer for m in mapping})
    if unexpected:
        raise CheckpointError(f"not a DenseMapNet checkpoint: unexpected layers {', '.join(map(one_line, unexpected))}")
    for layer in mapping:
        rules = _KERAS_TO_TORCH[layer.kind]
        got = set(weights[layer.keras_layer])
        if got != set(rules):
            raise CheckpointError(f"layer {layer.keras_layer}: weights {sorted(map(one_line, got))}, expected "
                                  f"{sorted(rules)}")
        for keras_name, (torch_name, permutation) in rules.items():
            shape = _shape_of(weights[layer.keras_layer][keras_name])
            key = f"{layer.torch_prefix}.{torch_name}"
            wanted = tuple(expected[key].shape)
            laid_out = _keras_shape(shape, permutation) if len(shape) == len(wanted) else shape
            if laid_out != wanted:
                raise CheckpointError(f"layer {layer.keras_layer}/{keras_name}: shape {laid_out} does not fit {key} "
                                      f"{wanted}")
    return in_channels


def convert_keras_weights(weights: KerasWeights) -> tuple[int, dict[str, torch.Tensor]]:
    """Keras layers -> (in_channels, state_dict for ``DenseMapNet(in_channels)``), every shape checked
    (``check_keras_layout``)."""
    in_channels = check_keras_layout(weights)
    expected = DenseMapNet(in_channels).state_dict()
    state: dict[str, torch.Tensor] = {}
    for layer in keras_layer_map():
        for keras_name, (torch_name, permutation) in _KERAS_TO_TORCH[layer.kind].items():
            array = weights[layer.keras_layer][keras_name]
            if permutation is not None:
                array = array.transpose(permutation)
            state[f"{layer.torch_prefix}.{torch_name}"] = torch.from_numpy(np.ascontiguousarray(array,
                                                                                             dtype=np.float32))
    # num_batches_tracked is PyTorch bookkeeping with no Keras counterpart.
    for key, value in expected.items():
        if key.endswith("num_batches_tracked"):
            state[key] = torch.zeros_like(value)
    return in_channels, state


def load_keras_checkpoint(path: Path) -> DenseMapNet:
    """A published ``.h5`` -> DenseMapNet in eval mode, loaded strictly."""
    weights = read_keras_h5(path)
    check_finite({f"{layer}/{name}": array for layer, named in weights.items() for name, array in named.items()},
                 str(path))
    in_channels, state = convert_keras_weights(weights)
    model = DenseMapNet(in_channels)
    model.load_state_dict(state, strict=True)
    return model.eval()
