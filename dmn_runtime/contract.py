"""The one contract between dmn_export (which writes models) and dmn_runtime (which runs them).

The graph: inputs ``left``, ``right`` float32 [N, C, H, W] in [0, 1], output ``disparity`` float32
[N, 1, H, W] in px, N, H and W symbolic, H, W >= ``MIN_SIZE``; or, in a static model (``dmn-export --static``),
N, H and W fixed at the metadata's ``static_batch`` and ``static_size``. A model adapted by ``dmn-adapt`` has a
second output, ``confidence`` float32 [N, 1, H, W] in [0, 1] (its own estimate that a pixel's disparity is within
1 px). Written at ONNX IR ``ONNX_IR_VERSION`` and opset ``ONNX_OPSET``, which the oldest onnxruntime the project
declares (1.17) reads.

The metadata: ``ModelMetadata``, stored as Python values in a ``.pt`` (``to_dict``/``from_dict``) and as
strings in an ONNX model's ``metadata_props`` (``to_properties``/``from_properties``). Every field without a
default is required; a model that lacks one, or holds a non-finite number, is refused (a file whose bytes the
registry pins was checked when it was bundled: its metadata is read, not checked again).
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any, Mapping

from dmn_runtime.errors import InputError, ModelError
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.numbers import check_max_disparity
from dmn_runtime.validation.sizes import MIN_SIZE, parse_size

INPUT_NAMES = ("left", "right")
OUTPUT_NAME = "disparity"
CONFIDENCE_NAME = "confidence"  # the optional second output
ONNX_IR_VERSION = 9  # onnxruntime 1.17 reads IR <= 9 (1.17.3 refuses IR 10)
ONNX_OPSET = 18
FORMAT_VERSION = 1
MAX_STATIC_BATCH = 256  # pairs a static model's batch may fix

# Reduced precisions a model file can carry (metadata ``precision``; absent = fp32)
STORED_PRECISIONS = ("int8",)


@dataclass(frozen=True)
class ModelMetadata:
    """A model's metadata, checked when it is made (but for a file the registry pins: ``check=False``), and its
    ``static_shape``, parsed once: (N, H, W) of a static model, None for symbolic N, H, W."""
    format_version: int
    name: str
    in_channels: int             # 3 (RGB) or 1 (grayscale)
    max_disparity: float         # px that the graph's sigmoid 1.0 is scaled to; validation.numbers' range
    max_disparity_source: str
    max_disparity_certain: bool  # False where the paper is silent or doubtful: consider --max-disparity
    trained_on: str
    native_resolution: str       # "WxH" or "unknown"
    input_normalization: str
    color_order: str             # "RGB" or "gray"
    source_file: str
    source_sha256: str
    license: str
    # Training provenance, written by dmn-train; absent for the published models.
    training_config: str | None = None  # the training configuration, a JSON object as text
    training_steps: int | None = None
    init_sha256: str | None = None      # sha256 of the initial weights; "" = trained from scratch
    # ONNX only: which graph dmn-export wrote ("fast", "plain" or "naive").
    graph: str | None = None
    # ONNX only, where bf16 was measured within the accuracy budget: the stages --precision bf16 cuts the graph
    # into, a JSON list of {"precision": "bf16" | "fp32", "inputs": [tensor, ...], "outputs": [tensor, ...]}.
    bf16_stages: str | None = None
    # Quantized models only, written by dmn-quantize: "int8", and how it was calibrated (a JSON object as text).
    precision: str | None = None
    calibration: str | None = None
    # Adapted models only, written by dmn-adapt: its lineage (init name and sha256, the pairs' sha256, minutes,
    # steps, teacher, method, the no-truth score before and after, the head's shape), a JSON object as text.
    adaptation: str | None = None
    # ONNX only, written by dmn-export --static: the one input size ("WxH") and batch the graph takes, or None for
    # symbolic N, H, W. Both or neither.
    static_size: str | None = None
    static_batch: int | None = None

    # False: a file whose bytes the registry pins (``registry.ResolvedModel.pinned``), checked when it was bundled
    check: dataclasses.InitVar[bool] = True

    def __post_init__(self, check: bool) -> None:
        """Unless ``check`` is False, the type and range checks (``_check``); then ``static_shape``, parsed once:
        (N, H, W) the graph is fixed at, or None where they are symbolic (an attribute, not a field: read at every
        frame). ValueError (the readers turn it into ModelError) for a bad value, for static_size and static_batch
        not given together, a static_size not a WxH of the sizes' syntax and a batch outside 1..MAX_STATIC_BATCH."""
        if check:
            self._check()
        if (self.static_size is None) != (self.static_batch is None):
            raise ValueError("static_size and static_batch go together (a static model carries both)")
        static = None
        if self.static_size is not None:
            try:
                width, height = parse_size(self.static_size, "static_size")
            except InputError as error:
                raise ValueError(str(error)) from None
            if not 1 <= self.static_batch <= MAX_STATIC_BATCH:
                raise ValueError(f"static_batch must be 1 to {MAX_STATIC_BATCH}, got {self.static_batch}")
            static = (self.static_batch, height, width)
        object.__setattr__(self, "static_shape", static)

    def _check(self) -> None:
        """Each field's type, and the ranges and syntax of its value; ValueError naming the first that is wrong."""
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            expected = _TYPES[field.name]
            if value is None and field.default is None:
                continue
            if type(value) is not expected and not (expected is float and type(value) is int):
                raise ValueError(f"{field.name} must be {expected.__name__}, got {value!r}")
        if self.in_channels not in (1, 3):
            raise ValueError(f"in_channels must be 1 or 3, got {self.in_channels}")
        try:
            check_max_disparity(self.max_disparity, "max_disparity")
        except InputError as error:
            raise ValueError(str(error)) from None
        if self.format_version != FORMAT_VERSION:
            raise ValueError(f"format version {self.format_version} is not supported (this reads {FORMAT_VERSION})")
        if self.training_steps is not None and self.training_steps < 0:
            raise ValueError(f"training_steps must be >= 0, got {self.training_steps}")
        if self.training_config is not None:
            try:
                config = json.loads(self.training_config)
            except ValueError:
                raise ValueError("training_config is not JSON") from None
            if not isinstance(config, dict):
                raise ValueError("training_config is not a JSON object")
        if self.precision is not None and self.precision not in STORED_PRECISIONS:
            raise ValueError(f"precision must be one of {', '.join(STORED_PRECISIONS)} (absent = fp32), "
                             f"got {self.precision!r}")
        if (self.precision is None) != (self.calibration is None):
            raise ValueError("precision and calibration go together (a quantized model carries both)")
        for name in ("calibration", "adaptation"):
            if getattr(self, name) is not None:
                _check_json_object(getattr(self, name), name)
        if self.bf16_stages is not None:
            if self.precision is not None:
                raise ValueError(f"an {self.precision} model carries no bf16_stages (they describe an fp32 graph)")
            parse_bf16_stages(self.bf16_stages)

    def stages(self, precision: str) -> tuple[Stage, ...] | None:
        """The stages a reduced ``precision`` runs the graph in; None where the model carries none for it."""
        return parse_bf16_stages(self.bf16_stages) if precision == "bf16" and self.bf16_stages else None

    def to_dict(self) -> dict[str, Any]:
        """-> {key: Python value} for a ``.pt``; optional fields that are None are left out."""
        return {key: value for key, value in dataclasses.asdict(self).items() if value is not None}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], origin: str) -> "ModelMetadata":
        """{key: Python value} (a ``.pt``'s metadata) -> ModelMetadata; raises ModelError naming ``origin``."""
        _require(values, origin)
        known = {key: values[key] for key in _TYPES if key in values}
        if isinstance(known.get("max_disparity"), int) and not isinstance(known["max_disparity"], bool):
            known["max_disparity"] = float(known["max_disparity"])
        try:
            return cls(**known)
        except ValueError as error:
            raise ModelError(f"{one_line(origin)}: metadata: {error}") from None

    def to_properties(self) -> dict[str, str]:
        """-> ONNX ``metadata_props``: every value as text, booleans as 'true'/'false'."""
        def text(value: Any) -> str:
            return ("true" if value else "false") if isinstance(value, bool) else str(value)
        return {key: text(value) for key, value in self.to_dict().items()}

    @classmethod
    def from_properties(cls, properties: Mapping[str, str], origin: str, *, pinned: bool = False) -> "ModelMetadata":
        """ONNX ``metadata_props`` -> ModelMetadata; raises ModelError naming ``origin``. ``pinned``: the file's bytes
        are those the registry pins (``registry.ResolvedModel.pinned``): its metadata was checked when it was bundled,
        and is read, not checked again."""
        if not pinned:
            _require(properties, origin)
        values: dict[str, Any] = {}
        for key, kind in _TYPES.items():
            if key not in properties:
                continue
            text = properties[key]
            try:
                if kind is bool:
                    if text not in ("true", "false"):
                        raise ValueError
                    values[key] = text == "true"
                else:
                    values[key] = kind(text)
            except ValueError:
                raise ModelError(f"{one_line(origin)}: metadata {key}={text!r} is not a {kind.__name__}") from None
        try:
            return cls(**values, check=not pinned)
        except ValueError as error:
            raise ModelError(f"{one_line(origin)}: metadata: {error}") from None


@dataclass(frozen=True)
class Stage:
    """One part of the graph, compiled on its own: the tensors it reads and writes, in the reduced precision or
    in fp32."""
    reduced: bool
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]


# The whole graph as one stage in the reduced precision
WHOLE_GRAPH = (Stage(True, INPUT_NAMES, (OUTPUT_NAME,)),)
_STAGE_PRECISIONS = {"bf16": True, "fp32": False}


def bf16_stages_json(stages: tuple[Stage, ...]) -> str:
    """Stages -> the JSON text of the ``bf16_stages`` field."""
    return json.dumps([{"precision": "bf16" if stage.reduced else "fp32", "inputs": list(stage.inputs),
                        "outputs": list(stage.outputs)} for stage in stages])


def parse_bf16_stages(text: str) -> tuple[Stage, ...]:
    """The JSON text of the ``bf16_stages`` field -> its stages; ValueError unless each stage reads the graph's
    inputs or earlier stages' outputs and the last one writes the disparity alone."""
    try:
        entries = json.loads(text)
    except ValueError:
        raise ValueError("bf16_stages is not JSON") from None
    if not isinstance(entries, list) or not entries:
        raise ValueError("bf16_stages is not a non-empty JSON list")
    stages, known = [], set(INPUT_NAMES)
    for index, entry in enumerate(entries):
        if not (isinstance(entry, dict) and set(entry) == {"precision", "inputs", "outputs"}
                and entry["precision"] in _STAGE_PRECISIONS
                and all(isinstance(entry[key], list) and entry[key]
                        and all(isinstance(name, str) for name in entry[key]) for key in ("inputs", "outputs"))):
            raise ValueError(f"bf16_stages[{index}] is not {{'precision': 'bf16' | 'fp32', 'inputs': [...], "
                             "'outputs': [...]}")
        unknown = [name for name in entry["inputs"] if name not in known]
        if unknown:
            raise ValueError(f"bf16_stages[{index}] reads {', '.join(unknown)}, which no earlier stage writes")
        known.update(entry["outputs"])
        stages.append(Stage(_STAGE_PRECISIONS[entry["precision"]], tuple(entry["inputs"]), tuple(entry["outputs"])))
    if list(stages[-1].outputs) != [OUTPUT_NAME]:
        raise ValueError(f"bf16_stages: the last stage must write {OUTPUT_NAME} alone")
    return tuple(stages)


# Each field's value type, read off its annotation ("int", "str | None", ...; annotations are strings here).
_TYPE_NAMES = {"str": str, "int": int, "float": float, "bool": bool}
_TYPES: dict[str, type] = {field.name: _TYPE_NAMES[str(field.type).removesuffix(" | None")]
                           for field in dataclasses.fields(ModelMetadata)}
REQUIRED = tuple(field.name for field in dataclasses.fields(ModelMetadata)
                 if field.default is dataclasses.MISSING)


def _check_json_object(text: str, name: str) -> None:
    """ValueError naming ``name`` unless ``text`` is the text of a JSON object without NaN or Infinity."""
    try:
        value = json.loads(text, parse_constant=_refuse_constant)
    except ValueError:
        raise ValueError(f"{name} is not JSON (or holds NaN or Infinity)") from None
    if not isinstance(value, dict):
        raise ValueError(f"{name} is not a JSON object")


def _refuse_constant(name: str) -> None:
    raise ValueError(name)


def _require(values: Mapping[str, Any], origin: str) -> None:
    missing = [key for key in REQUIRED if key not in values]
    if missing:
        raise ModelError(f"{one_line(origin)}: not a DenseMapNet model: metadata lacks {', '.join(missing)}")
