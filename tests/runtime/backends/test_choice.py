"""backends.choice: the one rule that picks the backend and precision, as a table (CPU flags, model, request ->
variant), its overrides, and the one line that says what it picked."""
import pytest

from dmn_runtime.backends import choice
from dmn_runtime.backends.choice import (MEASURED, Measured, ModelFacts, Request, Variant, check_request,
                                         check_streams, choose, onnxruntime_streams)
from dmn_runtime.cpu import with_capabilities
from dmn_runtime.errors import InputError, ModelError, ProviderError
from dmn_runtime.registry import CARDS

from ...helpers import cpu_of

AMX = {"avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile", "amx_bf16", "amx_int8"}
ZEN4 = {"avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16"}
VNNI = {"avx2", "fma", "avx512f", "avx512_vnni"}
AVX512 = {"avx2", "fma", "avx512f"}
AVX_VNNI = {"avx2", "fma", "avx_vnni"}
AVX2 = {"avx2", "fma"}
OPENVINO = "pip install 'densemapnet-runtime[openvino]'"


def facts(name: str) -> ModelFacts:
    """A bundled model's facts, as load_model reads them from its card."""
    card = CARDS[name]
    return ModelFacts(name, name, card.max_disparity, card.bf16_stages is not None, int8_artifact=card.int8)


INT8_FILE = ModelFacts("mine.int8.onnx", "sintel", 255.0, False, int8_file=True)


@pytest.fixture(autouse=True)
def measured(monkeypatch):
    """A table of what was measured, fixed for these tests (the recorded one changes with new measurements)."""
    monkeypatch.setattr(choice, "MEASURED", {
        "AMX": Measured(1.26, 0.8, "a Xeon", "here"), "AVX512-VNNI": Measured(1.2, 1.3, "a Xeon", "here"),
        "AVX-512": Measured(1.1, None, "a Xeon", "here"), "AVX2": Measured(0.9, None, "an EPYC", "here")})


def picked(flags, model, request=Request(), *, openvino=True, gpu=False, max_disparity=None, capabilities=()):
    cpu = with_capabilities(cpu_of(flags), capabilities)
    variant = choose(cpu, request, model if isinstance(model, ModelFacts) else facts(model),
                     max_disparity=max_disparity, openvino=openvino, gpu=gpu)
    return variant.line(), variant.note


@pytest.mark.parametrize("flags, model, request_, openvino, line", [
    # auto: bf16 where the CPU has it and the model keeps the budget in bf16
    (AMX, "sintel", Request(), True, "bf16 on OpenVINO: AMX"),
    (AMX, "driving", Request(), True, "bf16 on OpenVINO: AMX"),  # its tail in bf16 (bf16_stages)
    (ZEN4, "kitti2015", Request(), True, "bf16 on OpenVINO: AVX512-BF16"),
    (AMX, "flying", Request(), True, "fp32 on OpenVINO: AMX, measured 1.26x ONNX Runtime"),  # no bf16 stages
    # int8 where the instructions are, an int8 artifact keeps the budget and int8 was measured to pay
    (VNNI, "sintel", Request(), True, "int8 on OpenVINO: AVX512-VNNI"),
    (VNNI, "driving", Request(), True, "fp32 on OpenVINO: AVX512-VNNI, measured 1.20x ONNX Runtime"),
    (AMX, INT8_FILE, Request(), True, "int8 on OpenVINO: AMX"),  # an int8 file runs int8
    (AVX_VNNI, INT8_FILE, Request(), True, "int8 on OpenVINO: AVX-VNNI"),
    (AVX_VNNI, "sintel", Request(), True, "fp32 on ONNX Runtime: AVX-VNNI, OpenVINO f32 not measured on this kind "
                                          "of CPU"),  # int8 not measured here: no guess
    # OpenVINO f32 only where it was measured faster than ONNX Runtime
    (AVX512, "sintel", Request(), True, "fp32 on OpenVINO: AVX-512, measured 1.10x ONNX Runtime"),
    (AVX2, "sintel", Request(), True, "fp32 on ONNX Runtime: AVX2, OpenVINO f32 measured 0.90x ONNX Runtime"),
    ({"sse4_2"}, "sintel", Request(), True, "fp32 on ONNX Runtime: no AVX2, OpenVINO f32 not measured on this kind "
                                           "of CPU"),
    (AVX512, "sintel", Request(), False, f"fp32 on ONNX Runtime: AVX-512; OpenVINO f32 measured 1.10x ONNX Runtime: "
                                         f"{OPENVINO}"),
    (AMX, "sintel", Request(), False, f"fp32 on ONNX Runtime: AMX; OpenVINO f32 measured 1.26x ONNX Runtime: "
                                      f"{OPENVINO}"),
    # overrides
    (AMX, "sintel", Request(backend="onnxruntime"), True, "fp32 on ONNX Runtime: backend='onnxruntime'"),
    (AMX, "sintel", Request(precision="fp32"), True, "fp32 on OpenVINO: AMX, measured 1.26x ONNX Runtime"),
    (AMX, "sintel", Request(backend="onnxruntime", precision="fp32"), True, "fp32 on ONNX Runtime: backend="
                                                                            "'onnxruntime'"),
    (AVX2, "sintel", Request(backend="openvino"), True, "fp32 on OpenVINO: backend='openvino'"),
    (AMX, "sintel", Request(backend="openvino", precision="fp32"), True, "fp32 on OpenVINO: backend='openvino'"),
    (AMX, "sintel", Request(backend="openvino"), True, "bf16 on OpenVINO: AMX"),
    (AMX, "sintel", Request(precision="int8"), True, "int8 on OpenVINO: precision='int8'"),
    (ZEN4, "sintel", Request(precision="bf16"), True, "bf16 on OpenVINO: precision='bf16'"),
    # a GPU provider runs ONNX Runtime fp32
    (AMX, "sintel", Request(provider="cuda"), True, "fp32 on ONNX Runtime: provider cuda"),
    (AMX, "sintel", Request(provider="tensorrt", precision="fp32"), True, "fp32 on ONNX Runtime: provider tensorrt"),
    # flags unknown (no /proc/cpuinfo): OpenVINO's capabilities decide the instructions
    (None, "sintel", Request(), True, "fp32 on ONNX Runtime: unknown CPU, OpenVINO f32 not measured on this kind of "
                                      "CPU"),
])
def test_the_choice_rule(flags, model, request_, openvino, line):
    assert picked(flags, model, request_, openvino=openvino) == (line, "")


def test_flags_unknown_take_openvinos_word_for_the_instructions():
    assert picked(None, "sintel", capabilities=("FP32", "BF16")) == ("bf16 on OpenVINO: unknown CPU", "")


def test_provider_auto_with_cuda_in_onnxruntime_runs_there_unless_a_cpu_precision_is_asked():
    assert picked(AMX, "sintel", gpu=True) == ("fp32 on ONNX Runtime: provider auto, this onnxruntime has CUDA", "")
    assert picked(AMX, "sintel", Request(precision="bf16"), gpu=True) == ("bf16 on OpenVINO: precision='bf16'", "")
    assert picked(AMX, "sintel", Request(backend="openvino"), gpu=True)[0] == "bf16 on OpenVINO: AMX"


@pytest.mark.parametrize("flags, precision, line", [
    (AVX2, "bf16", "fp32 on ONNX Runtime: AVX2, OpenVINO f32 measured 0.90x ONNX Runtime"),
    (VNNI, "bf16", "fp32 on OpenVINO: AVX512-VNNI, measured 1.20x ONNX Runtime"),
    (AVX512, "int8", "fp32 on OpenVINO: AVX-512, measured 1.10x ONNX Runtime"),
])
def test_an_explicit_precision_the_cpu_lacks_runs_the_exact_choice_with_a_note(flags, precision, line):
    lacks = cpu_of(flags).lacks(precision)
    assert picked(flags, "sintel", Request(precision=precision)) == (
        line, f"precision='{precision}': {lacks}; running fp32 (exact)")


def test_a_max_disparity_above_the_budgets_leaves_bf16_and_int8_for_the_exact_choice():
    assert picked(AMX, "sintel", max_disparity=400.0) == ("fp32 on OpenVINO: AMX, measured 1.26x ONNX Runtime", "")
    assert picked(VNNI, "sintel", max_disparity=400.0)[0] == "fp32 on OpenVINO: AVX512-VNNI, measured 1.20x ONNX " \
                                                             "Runtime"
    assert picked(AMX, "sintel", max_disparity=100.0) == ("bf16 on OpenVINO: AMX", "")


@pytest.mark.parametrize("flags, model, request_, openvino, max_disparity, error, message", [
    # an explicit precision outside the budget is refused whatever the CPU
    (AMX, "flying", Request(precision="bf16"), True, None, InputError,
     "precision='bf16': flying was not measured within the accuracy budget (its metadata holds no bf16_stages); "
     "use fp32"),
    (AVX2, "monkaa", Request(precision="bf16"), True, None, InputError,
     "precision='bf16': monkaa was not measured within the accuracy budget (its metadata holds no bf16_stages); "
     "use fp32"),
    (VNNI, "driving", Request(precision="int8"), True, None, ModelError,
     "driving: an fp32 model; precision='int8' needs one quantized by dmn-quantize"),
    (AMX, "sintel", Request(precision="int8"), True, 400.0, InputError,
     "precision='int8': a max disparity of 400 px is above the 255 px its accuracy budget was measured at; use fp32"),
    # OpenVINO asked for, and not installed
    (AMX, "sintel", Request(precision="bf16"), False, None, InputError, f"precision='bf16' needs openvino, from the openvino extra ({OPENVINO})"),
    (AVX2, "sintel", Request(backend="openvino"), False, None, InputError,
     f"backend='openvino' needs openvino, from the openvino extra ({OPENVINO})"),
    # an int8 file runs int8 or not at all, named by what asked for int8: the file itself, or precision
    (AVX2, INT8_FILE, Request(), True, None, ProviderError,
     "mine.int8.onnx: an int8 model: this CPU has no int8 dot-product instructions (avx512_vnni or avx_vnni or "
     "amx_int8): an int8 file has no fp32 model beside it to run instead; run the fp32 model it was quantized from"),
    (AVX2, INT8_FILE, Request(precision="int8"), True, None, ProviderError,
     "precision='int8': this CPU has no int8 dot-product instructions (avx512_vnni or avx_vnni or amx_int8): an int8 "
     "file has no fp32 model beside it to run instead; run the fp32 model it was quantized from"),
    (VNNI, INT8_FILE, Request(), False, None, InputError,
     f"mine.int8.onnx: an int8 model needs openvino, from the openvino extra ({OPENVINO})"),
    (VNNI, INT8_FILE, Request(), True, 300.0, InputError,
     "precision='int8': a max disparity of 300 px is above the 255 px its accuracy budget was measured at; use fp32"),
])
def test_a_request_that_cannot_run_is_one_line(flags, model, request_, openvino, max_disparity, error, message):
    with pytest.raises(error) as raised:
        picked(flags, model, request_, openvino=openvino, max_disparity=max_disparity)
    assert str(raised.value) == message


def test_an_int8_file_asked_to_run_exact_is_left_to_the_session_that_names_it():
    assert picked(AMX, INT8_FILE, Request(precision="fp32")) == (
        "fp32 on OpenVINO: AMX, measured 1.26x ONNX Runtime", "")


@pytest.mark.parametrize("request_, message", [
    (Request(backend="tensorflow"), "backend tensorflow: one of auto, onnxruntime, openvino"),
    (Request(backend=None), "backend None: one of auto, onnxruntime, openvino"),
    (Request(precision="fp16"), "precision fp16: one of auto, fp32, bf16, int8"),
    (Request(provider="rocm"), "provider rocm: one of auto, cpu, cuda, tensorrt"),
    (Request(precision="bf16", provider="cuda"), "precision='bf16' runs on the CPU (OpenVINO), not on provider cuda"),
    (Request(backend="openvino", provider="tensorrt"), "backend='openvino' runs on the CPU, not on provider tensorrt"),
    (Request(backend="onnxruntime", precision="int8"), "precision='int8' runs on OpenVINO, not on backend="
                                                       "'onnxruntime'"),
])
def test_a_bad_request_is_one_line(request_, message):
    with pytest.raises(InputError) as raised:
        check_request(request_)
    assert str(raised.value) == message


@pytest.mark.parametrize("streams, threads, expected", [(None, None, None), (1, None, 1), (4, 4, 4), (2.0, None, 2),
                                                        (64, None, 64)])
def test_streams_are_auto_or_a_whole_number_within_the_threads(streams, threads, expected):
    assert check_streams(streams, threads) == expected


@pytest.mark.parametrize("streams, threads, message", [
    (0, None, "streams must be >= 1 and <= 64, got 0"), (65, None, "streams must be >= 1 and <= 64, got 65"),
    (1.5, None, "streams must be a whole number, got 1.5"), ("2", None, "streams must be a number, got '2'"),
    (float("nan"), None, "streams must be a finite number, got nan"),
    (3, 2, "streams=3 with threads=2: each stream needs a thread of its own")])
def test_bad_streams_are_one_line(streams, threads, message):
    with pytest.raises(InputError) as raised:
        check_streams(streams, threads)
    assert str(raised.value) == message


@pytest.mark.parametrize("cores, threads, streams", [(1, None, 1), (2, None, 2), (16, 4, 4), (16, None, 8),
                                                   (200, None, 8)])
def test_onnxruntime_runs_one_single_threaded_session_per_core_for_many_pairs_up_to_eight(cores, threads, streams):
    assert onnxruntime_streams(cores, threads) == streams


def test_the_line_says_precision_backend_and_why():
    assert Variant("openvino", "bf16", "AMX").line() == "bf16 on OpenVINO: AMX"
    assert Variant("onnxruntime", "fp32", "backend='onnxruntime'").line() == "fp32 on ONNX Runtime: backend='onnxruntime'"


def test_every_measured_kind_names_its_cpu_and_where_its_figures_are():
    from pathlib import Path

    docs = (Path(__file__).resolve().parents[3] / "docs" / "PERFORMANCE.md").read_text()
    for kind, measured in MEASURED.items():
        assert measured.openvino_f32 > 0 and measured.cpu and measured.source
        assert measured.source == "issue 22" or f"`{kind}`" in docs, kind
