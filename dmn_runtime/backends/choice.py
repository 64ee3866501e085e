"""Which backend and precision a model runs in: the one rule (``choose``), and the line every command prints
first (``Variant.line``: "bf16 on OpenVINO: AMX", "fp32 on OpenVINO: AVX2, measured 1.2x ONNX Runtime").

``--precision auto`` (the default) takes the fastest variant on this CPU whose output stays within the accuracy
budget of exact fp32 (``backends.budget``), in this order: bf16 on OpenVINO where the CPU has bf16 instructions
(AVX512-BF16, AMX) and the model's metadata says which part of its graph keeps the budget in bf16; int8 on
OpenVINO where the CPU has int8 dot-product instructions, a bundled int8 artifact (or the file itself) keeps the
budget and int8 was measured faster than fp32 on CPUs of its kind; OpenVINO f32 where it was measured faster than
ONNX Runtime on CPUs of its kind (``MEASURED``, from docs/PERFORMANCE.md); ONNX Runtime fp32 otherwise, and always
on a GPU provider. ``--precision`` and ``--backend`` override it; fp32 is exact on either backend. The CPU is read
once (``dmn_runtime.cpu``)."""
from __future__ import annotations

import numbers
from dataclasses import dataclass

from dmn_runtime.backends.budget import budget_refusal
from dmn_runtime.backends.providers import PROVIDER_CHOICES
from dmn_runtime.contract import ModelMetadata
from dmn_runtime.cpu import Cpu
from dmn_runtime.errors import InputError, ModelError, ProviderError
from dmn_runtime.extras import install_hint, missing_extra
from dmn_runtime.validation.choices import check_choice
from dmn_runtime.validation.messages import one_line, option
from dmn_runtime.validation.numbers import check_optional

BACKENDS = ("auto", "onnxruntime", "openvino")
BACKEND_NAMES = {"onnxruntime": "ONNX Runtime", "openvino": "OpenVINO"}
# fp32: exact (ONNX Runtime or OpenVINO f32). bf16: OpenVINO on the CPU's bf16 instructions. int8: a model
# quantized by dmn-quantize (its metadata says so), in OpenVINO on the CPU's int8 dot-product instructions.
PRECISIONS = ("auto", "fp32", "bf16", "int8")
REDUCED = ("bf16", "int8")
GPU_PROVIDERS = ("cuda", "tensorrt")
MAX_STREAMS = 64
AUTO_STREAMS = 8  # the most ONNX Runtime sessions --streams auto opens


@dataclass(frozen=True)
class Measured:
    """What dmn-bench measured on one CPU kind, each the lowest ratio over the bundled models and the presets in one
    run: OpenVINO f32's rate over ONNX Runtime fp32's, and int8's over the faster fp32 (None: not measured)."""
    openvino_f32: float
    int8: float | None
    cpu: str     # the CPU it was measured on
    source: str  # where the figures and their commands are


# Facts, not guesses: a kind without a row runs ONNX Runtime fp32 (and bf16 where it has the instructions).
MEASURED = {
    "AMX": Measured(1.26, 1.11, "Intel Xeon (AMX), 2 vCPU", "docs/PERFORMANCE.md, int8"),
    "AVX-512": Measured(1.10, None, "Intel Xeon (AVX-512F, no VNNI/BF16/AMX), 2 vCPU", "issue 22"),
    "AVX2": Measured(1.03, None, "AMD EPYC (AVX2), 2 vCPU", "docs/PERFORMANCE.md, AMD EPYC"),
}


@dataclass(frozen=True)
class Request:
    """What was asked for: --backend, --precision, --provider (checked by ``check_request``)."""
    backend: str = "auto"
    precision: str = "auto"
    provider: str = "auto"


@dataclass(frozen=True)
class ModelFacts:
    """What the rule reads of a model: where it came from (a bundled name or a path, for messages), its name and
    stored max disparity, whether bf16 keeps the accuracy budget (its bf16_stages), whether the file is an int8
    model (dmn-quantize's) and whether a bundled int8 artifact of it keeps the budget."""
    source: str
    name: str
    max_disparity: float
    bf16: bool
    int8_file: bool = False
    int8_artifact: bool = False

    @classmethod
    def of(cls, source: str, metadata: ModelMetadata, int8_artifact: bool = False) -> ModelFacts:
        return cls(source, metadata.name, metadata.max_disparity, metadata.stages("bf16") is not None,
                   metadata.precision == "int8", int8_artifact)


@dataclass(frozen=True)
class Variant:
    """What runs: ``backend`` (onnxruntime, openvino) in ``precision`` (fp32, bf16, int8), and why (``reason``);
    ``note``: what was asked for and does not run here."""
    backend: str
    precision: str
    reason: str
    note: str = ""

    def line(self) -> str:
        """The first line of every command: 'bf16 on OpenVINO: AMX'."""
        return f"{self.precision} on {BACKEND_NAMES[self.backend]}: {self.reason}"


def check_request(request: Request) -> Request:
    """InputError (one line) for an unknown choice or a backend or precision that does not run on the provider."""
    check_choice(request.backend, option("backend"), BACKENDS)
    check_choice(request.precision, option("precision"), PRECISIONS)
    check_choice(request.provider, option("provider"), PROVIDER_CHOICES)
    return check_combination(request)


def check_combination(request: Request) -> Request:
    """``request``, of known choices -> itself; InputError for a backend or precision that does not run on the
    provider."""
    on_gpu = request.provider in GPU_PROVIDERS
    if request.precision in REDUCED and on_gpu:
        raise InputError(f"{option('precision', request.precision)} runs on the CPU (OpenVINO), not on provider "
                         f"{request.provider}")
    if request.backend == "openvino" and on_gpu:
        raise InputError(f"{option('backend', 'openvino')} runs on the CPU, not on provider {request.provider}")
    if request.precision in REDUCED and request.backend == "onnxruntime":
        raise InputError(f"{option('precision', request.precision)} runs on OpenVINO, not on "
                         f"{option('backend', 'onnxruntime')}")
    return request


def check_streams(streams: object, threads: int | None) -> int | None:
    """--streams (None: auto) -> a whole number in [1, MAX_STREAMS] or None; InputError where ``threads`` (intra-op
    threads in all) leaves a stream without a thread."""
    streams = check_optional(streams, option("streams"), minimum=1, maximum=MAX_STREAMS, whole=True)
    check_stream_threads(streams, threads)
    return streams


def check_stream(stream: object, streams: int) -> int:
    """A caller's stream (``predict_batch(stream=...)``) -> int in [0, streams): a whole number (an int or a numpy
    integer; not a float, a bool or a text), not negative (-1 is no 'last stream'); InputError naming the valid
    ones."""
    if isinstance(stream, bool) or not isinstance(stream, numbers.Integral) or not 0 <= stream < streams:
        valid = "0" if streams == 1 else f"0 to {streams - 1}"
        raise InputError(f"stream must be {valid} (the model has {streams} stream{'s' * (streams > 1)}; "
                         f"load_model(streams=N) opens more), got {stream!r}")
    return int(stream)


def check_stream_threads(streams: int | None, threads: int | None) -> None:
    """InputError where ``threads`` (intra-op threads in all) leaves one of ``streams`` without a thread."""
    if streams is not None and threads is not None and streams > threads:
        raise InputError(f"{option('streams', streams)} with {option('threads', threads)}: each stream needs a "
                         "thread of its own")


def onnxruntime_streams(cores: int, threads: int | None) -> int:
    """ONNX Runtime's streams on the CPU for --streams auto: one session of one intra-op thread per core (or per
    --threads), as measured fastest for many pairs on 2 cores (docs/PERFORMANCE.md, *Streams*); at most
    AUTO_STREAMS, which share the cores out (each stream's activations are its own: 8 at 1024x436 hold ~1.4 GB)."""
    return max(1, min(AUTO_STREAMS, threads or cores))


def _refusal(precision: str, facts: ModelFacts, max_disparity: float | None) -> str:
    """Why ``precision`` leaves the accuracy budget for the model scaled to ``max_disparity`` px (None: stored), or
    '' where it keeps it; int8 keeps it only in an int8 file or a bundled int8 artifact."""
    scale = facts.max_disparity if max_disparity is None else max_disparity
    if precision == "int8" and not (facts.int8_file or facts.int8_artifact):
        return (f"{one_line(facts.source)}: an fp32 model; {option('precision', 'int8')} needs one quantized by "
                "dmn-quantize")
    has_stages = precision == "int8" or facts.bf16
    return budget_refusal(precision, facts.name, has_stages, facts.max_disparity, scale)


def _check_asked(precision: str, facts: ModelFacts, max_disparity: float | None, openvino: bool) -> None:
    """An explicit reduced precision, refused in one line where the model leaves its budget (whatever the CPU: the
    answer does not depend on it; ModelError for an fp32 file asked to run int8) or OpenVINO is not installed."""
    refusal = _refusal(precision, facts, max_disparity)
    if refusal and precision == "int8" and not (facts.int8_file or facts.int8_artifact):
        raise ModelError(refusal)
    if refusal:
        raise InputError(refusal)
    if not openvino:
        raise missing_extra(option("precision", precision), "openvino", "openvino")


def _reduced(cpu: Cpu, request: Request, facts: ModelFacts, max_disparity: float | None, *,
             openvino: bool) -> Variant | None:
    """For a reduced precision asked for, or auto where OpenVINO is installed and this CPU runs one natively (the
    caller's ``choose``): the reduced precision that runs, or None (fp32 then; one the CPU lacks is fp32 with a
    note). An int8 file asked to run otherwise is left to the session, which refuses it naming the file."""
    asked = request.precision
    if facts.int8_file and asked not in ("auto", "int8"):
        return None
    if asked in REDUCED:
        _check_asked(asked, facts, max_disparity, openvino)
        return Variant("openvino", asked, option("precision", asked)) if asked in cpu.native else None
    measured = MEASURED.get(cpu.kind)
    for precision in ("int8",) if facts.int8_file else REDUCED:
        pays = precision == "bf16" or facts.int8_file or bool(measured and measured.int8 and measured.int8 > 1)
        if pays and precision in cpu.native and not _refusal(precision, facts, max_disparity):
            return Variant("openvino", precision, cpu.kind)
    return None


def _fp32(cpu: Cpu, request: Request, *, openvino: bool) -> Variant:
    """The exact variant: OpenVINO's where asked for (``choose`` answers --backend onnxruntime), else OpenVINO f32
    where it was measured faster on this CPU kind."""
    if request.backend == "openvino":
        if not openvino:
            raise missing_extra(option("backend", "openvino"), "openvino", "openvino")
        return Variant("openvino", "fp32", option("backend", "openvino"))
    measured = MEASURED.get(cpu.kind)
    if measured is None:
        return Variant("onnxruntime", "fp32", f"{cpu.kind}, OpenVINO f32 not measured on this kind of CPU")
    faster = f"OpenVINO f32 measured {measured.openvino_f32:.2f}x ONNX Runtime"
    if measured.openvino_f32 <= 1:
        return Variant("onnxruntime", "fp32", f"{cpu.kind}, {faster}")
    if not openvino:
        return Variant("onnxruntime", "fp32", f"{cpu.kind}; {faster}: {install_hint('openvino')}")
    return Variant("openvino", "fp32", f"{cpu.kind}, measured {measured.openvino_f32:.2f}x ONNX Runtime")


def choose(cpu: Cpu, request: Request, facts: ModelFacts, *, max_disparity: float | None = None,
           openvino: bool, gpu: bool = False) -> Variant:
    """The variant that runs the model of ``facts`` on ``cpu`` for ``request`` (checked), its output scaled to
    ``max_disparity`` px (None: the stored scale). ``openvino``: whether the openvino extra is installed; ``gpu``:
    whether this onnxruntime has CUDA (provider auto runs it there); what ``cpu`` runs natively: ``cpu.native``
    (its flags, or OpenVINO's capabilities where they are unknown: ``cpu.with_capabilities``). InputError
    (ProviderError for an int8 file this CPU cannot run) for a request that cannot run."""
    if request.provider in GPU_PROVIDERS:
        return Variant("onnxruntime", "fp32", f"provider {request.provider}")
    if gpu and request.provider == "auto" and request.backend == "auto" and request.precision in ("auto", "fp32") \
            and not facts.int8_file:
        return Variant("onnxruntime", "fp32", "provider auto, this onnxruntime has CUDA")
    if request.backend == "onnxruntime" and not facts.int8_file:  # fp32 alone (check_combination refused the rest)
        return Variant("onnxruntime", "fp32", option("backend", "onnxruntime"))
    asked = request.precision
    if asked in REDUCED or asked == "auto" and request.backend != "onnxruntime" and openvino and cpu.native:
        reduced = _reduced(cpu, request, facts, max_disparity, openvino=openvino)
        if reduced is not None:
            return reduced
    if facts.int8_file and asked in ("auto", "int8"):  # an int8 file runs int8 or not at all
        # named by what asked for int8: --precision, else the file the user gave (dmn-adapt has no --precision)
        what = option("precision", "int8") if asked == "int8" else f"{one_line(facts.source)}: an int8 model"
        if not openvino:
            raise missing_extra(what, "openvino", "openvino")
        if _refusal("int8", facts, max_disparity):
            raise InputError(_refusal("int8", facts, max_disparity))
        raise ProviderError(f"{what}: {cpu.lacks('int8')}: an int8 file has no fp32 model beside it to run "
                            "instead; run the fp32 model it was quantized from")
    exact = _fp32(cpu, request, openvino=openvino)
    if asked in REDUCED:  # the CPU lacks its instructions
        return Variant(exact.backend, "fp32", exact.reason,
                       f"{option('precision', asked)}: {cpu.lacks(asked)}; running fp32 (exact)")
    return exact
