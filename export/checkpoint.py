"""The project's ``.pt`` checkpoint: a state_dict with the metadata that travels with the weights.

The metadata is a ``dmn_runtime.contract.ModelMetadata`` on both sides (the one the runtime reads from ONNX
``metadata_props``), stored in the file as its dict of Python values (``ModelMetadata.to_dict``);
``validate_metadata`` reads that dict back and says which key is missing or wrong.
"""
from __future__ import annotations

import dataclasses
import io
import re
import warnings
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import torch

from dmn_runtime.contract import FORMAT_VERSION, ModelMetadata
from dmn_runtime.errors import ModelError
from dmn_runtime.io.atomic import write_bytes
from dmn_runtime.io.digest import sha256_of
from dmn_runtime.registry import card, card_for_keras_sha256
from dmn_runtime.running.signals import raise_stop
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.paths import check_readable_file

from dmn_export.errors import CheckpointError
from dmn_export.keras_import import check_finite, load_keras_checkpoint
from dmn_export.plan import is_keras_file
from dmn_export.model import DenseMapNet

FORMAT = "densemapnet-checkpoint"
INPUT_NORMALIZATION = "uint8 / 255 -> [0, 1]"
LICENSE = "MIT, Copyright (c) 2018 Rowel Atienza (original DenseMapNet weights)"
MISMATCHES_NAMED = 3  # keys a state_dict mismatch names of each kind, then the count of the others


def bundled_checkpoint(name: str) -> Path:
    """A bundled name (its registry card) -> the ``.pt`` shipped in dmn_export's models folder."""
    if "pt" not in card(name).sha256:
        raise CheckpointError(f"{name}: no bundled .pt of that name")
    return Path(str(resources.files("dmn_export") / "models" / f"{name}.pt"))


def validate_metadata(metadata: object, origin: str) -> ModelMetadata:
    """A ``.pt``'s metadata dict (or the values a conversion gives), checked against the contract's schema ->
    ModelMetadata; CheckpointError naming ``origin`` and the key that is missing or wrong."""
    if not isinstance(metadata, dict):
        raise CheckpointError(f"{origin}: metadata is not a dict")
    try:
        return ModelMetadata.from_dict(metadata, origin)
    except ModelError as error:
        raise CheckpointError(str(error)) from None


def metadata_for_keras(path: Path, in_channels: int, *, name: str | None = None,
                       max_disparity: float | None = None, trained_on: str | None = None) -> ModelMetadata:
    """Metadata for a Keras checkpoint: from its registry card (found by checksum), else from the caller's values
    (checked by the command's plan: ``dmn_export.plan``)."""
    digest = sha256_of(path)
    known = card_for_keras_sha256(digest)
    if known is None and (max_disparity is None or trained_on is None):
        raise CheckpointError(f"{path}: not one of the published checkpoints (sha256 {digest[:12]}...); "
                              "give --max-disparity and --trained-on")
    overridden = max_disparity is not None
    return validate_metadata({
        "format_version": FORMAT_VERSION,
        "name": name or (known.name if known else path.name.split(".")[0]),
        "in_channels": in_channels,
        "max_disparity": float(max_disparity if overridden else known.max_disparity),
        "max_disparity_source": "given at conversion" if overridden else known.max_disparity_source,
        "max_disparity_certain": overridden or known.max_disparity_certain,
        "trained_on": trained_on or known.trained_on,
        "native_resolution": known.native_resolution if known else "unknown",
        "input_normalization": INPUT_NORMALIZATION,
        "color_order": "RGB" if in_channels == 3 else "gray",
        "source_file": path.name,
        "source_sha256": digest,
        "license": LICENSE,
    }, str(path))


def check_finite_state(state: Mapping[str, torch.Tensor], origin: str) -> None:
    """CheckpointError naming the first tensor of ``state`` that holds NaN or inf."""
    check_finite({key: value.detach().cpu().numpy() for key, value in state.items()}, origin)


def _named(keys: list[str]) -> str:
    shown = ", ".join(one_line(key) for key in keys[:MISMATCHES_NAMED])
    return shown + (f" and {len(keys) - MISMATCHES_NAMED} more" if len(keys) > MISMATCHES_NAMED else "")


def check_tensors(state: object, origin: str) -> None:
    """CheckpointError naming ``origin`` unless ``state`` is a dict whose every value is a dense tensor (not
    sparse, nested, quantized or on the meta device: none is a weight DenseMapNet can take, and each fails far
    from here, in numpy or in load_state_dict)."""
    if not isinstance(state, dict):
        raise CheckpointError(f"{one_line(origin)}: state_dict is not a dict of tensors")
    for key, value in state.items():
        if not isinstance(value, torch.Tensor):
            raise CheckpointError(f"{one_line(origin)}: state_dict is not a dict of tensors ({one_line(key)} is "
                                  f"{type(value).__name__})")
        kind = ("nested" if value.is_nested else "quantized" if value.is_quantized
                else str(value.layout).removeprefix("torch.") if value.layout != torch.strided
                else "meta" if value.is_meta else None)
        if kind is not None:
            raise CheckpointError(f"{one_line(origin)}: {one_line(key)} is a {kind} tensor; weights are dense "
                                  "tensors")


def load_state_dict(model: torch.nn.Module, state: object, origin: str) -> None:
    """``state`` into ``model``, strictly; CheckpointError where it is no dict of dense tensors
    (``check_tensors``), naming the missing and unexpected keys and the tensors of another shape (the first few
    of each) in one line, or the first tensor that is not finite."""
    check_tensors(state, origin)
    expected = model.state_dict()
    missing = [key for key in expected if key not in state]
    unexpected = [key for key in state if key not in expected]
    shapes = [f"{key} {tuple(state[key].shape)} (expected {tuple(value.shape)})" for key, value in expected.items()
              if key in state and tuple(state[key].shape) != tuple(value.shape)]
    problems = [f"{kind} {_named(keys)}" for kind, keys in
                (("missing", missing), ("unexpected", unexpected), ("other shape", shapes)) if keys]
    if problems:
        raise CheckpointError(f"{one_line(origin)}: weights do not fit DenseMapNet: {'; '.join(problems)}")
    check_finite_state(state, origin)
    model.load_state_dict(state, strict=True)


def save_checkpoint(model: DenseMapNet, metadata: ModelMetadata, path: Path) -> None:
    """Write atomically: a half-written checkpoint, or one whose weights are not finite, never appears under
    ``path``; ``metadata`` is written as its dict (``ModelMetadata.to_dict``)."""
    state = model.state_dict()
    check_finite_state(state, str(path))
    payload = {"format": FORMAT, "metadata": metadata.to_dict(), "state_dict": state}
    write_torch_file(path, payload)


def write_torch_file(path: Path, payload: Any) -> None:
    """``payload`` as ``torch.save`` writes it -> ``path``, atomically: saved in memory, then written by
    ``write_bytes``, so a full disk is one line naming ``path`` ('No space left on device'), not torch's
    RuntimeError."""
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    write_bytes(Path(path), buffer.getbuffer())


def read_torch_file(path: Path, error: type[Exception], problem: str) -> Any:
    """What ``torch.save`` wrote at ``path`` (tensors and plain data only: weights_only), read on the CPU; ``error``
    naming the path and what it holds instead (other Python objects, a TorchScript archive), else ``problem``,
    where it cannot be read (a MemoryError stays one). torch's own warnings about the file are not shown: the
    error says what is wrong with it."""
    check_readable_file(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return torch.load(path, map_location="cpu", weights_only=True)
    except MemoryError:
        raise
    except Exception as failure:  # torch.load raises several unrelated types for a corrupt file, a stop signal wrapped
        raise_stop(failure)
        raise error(f"{one_line(path)}: {_unloadable(failure) or problem}") from None


def _unloadable(failure: Exception) -> str | None:
    """What torch.load's error says the file holds instead of tensors and plain data, or None where it does not."""
    named = re.search(r"Unsupported global: GLOBAL (\S+)", str(failure))
    if named:
        return (f"holds a Python object ({one_line(named.group(1))}) besides tensors and plain data, and only "
                "those are read (torch.load weights_only)")
    if "TorchScript archive" in str(failure):
        return "a TorchScript archive (torch.jit.save), not a file torch.save wrote"
    return None


def load_checkpoint(path: Path) -> tuple[DenseMapNet, ModelMetadata]:
    """A ``.pt`` written by ``save_checkpoint`` -> (DenseMapNet in eval mode, metadata)."""
    payload = read_torch_file(path, CheckpointError, "not a readable checkpoint (corrupt, or not written by torch.save)")
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a DenseMapNet checkpoint (format tag '{FORMAT}' missing)")
    metadata = validate_metadata(payload.get("metadata", {}), str(path))
    model = DenseMapNet(metadata.in_channels)
    load_state_dict(model, payload.get("state_dict"), str(path))
    return model.eval(), metadata


def load_weights(path: Path, *, max_disparity: float | None = None,
                 trained_on: str | None = None) -> tuple[DenseMapNet, ModelMetadata]:
    """A ``.pt`` or an original Keras ``.h5`` -> (DenseMapNet in eval mode, metadata); ``max_disparity`` and
    ``trained_on`` as the command's plan checked them (``dmn_export.plan``)."""
    path = Path(path)
    if is_keras_file(path):
        model = load_keras_checkpoint(path)
        return model, metadata_for_keras(path, model.in_channels, max_disparity=max_disparity,
                                         trained_on=trained_on)
    model, metadata = load_checkpoint(path)
    if max_disparity is not None:
        metadata = dataclasses.replace(metadata, max_disparity=max_disparity,
                                       max_disparity_source="given at export", max_disparity_certain=True)
    return model, metadata
