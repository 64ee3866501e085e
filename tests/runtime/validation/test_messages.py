"""A library's error as one line of ours: whole sentences, no terminal escapes, its cause after it."""
import pytest

from dmn_runtime.validation.messages import library_reason

# torch.onnx.export's step-one header, as torch 2.13 writes it (colours, a list it introduces, a summary).
TORCH_STEP_ONE = ("Failed to export the model with torch.export. \x1b[96mThis is step 1/3\x1b[0m of exporting the "
                  "model to ONNX. Next steps:\n- Modify the model code for `torch.export.export` to succeed.\n\n## Summary")


def _caused(error: Exception, cause: Exception) -> Exception:
    error.__cause__ = cause
    return error


@pytest.mark.parametrize("error, limit, reason", [
    pytest.param(_caused(RuntimeError(TORCH_STEP_ONE), AttributeError("module 'torch._dynamo' has no attribute 'exc'")),
                 300, "Failed to export the model with torch.export. This is step 1/3 of exporting the model to ONNX. "
                      "(module 'torch._dynamo' has no attribute 'exc')", id="torch_export"),
    pytest.param(RuntimeError(TORCH_STEP_ONE), 60, "Failed to export the model with torch.export.",
                 id="whole_sentences"),
    pytest.param(ValueError("word " * 20), 30, "word word word word word word ...", id="one_long_sentence"),
    pytest.param(ValueError("\x1b]0;title\x07bad\tfile"), 300, "bad\\tfile", id="osc_and_control"),
    pytest.param(ValueError(), 300, "ValueError", id="no_text"),
    pytest.param(RuntimeError("Exception from src/inference/src/cpp/core.cpp:117:\nException from src/inference/src/"
                              "dev/plugin.cpp:54:\nInfer Request is busy\n\n"), 300, "Infer Request is busy",
                 id="openvino_places_skipped"),
    pytest.param(RuntimeError("OpenCV(4.12.0) /io/opencv/modules/dnn/src/onnx/onnx_importer.cpp:1061: error: "
                              "(-2:Unspecified error) Node [Conv] parse error. Blob w not found"), 40,
                 "(-2:Unspecified error) Node [Conv] ...", id="opencv_place_skipped"),
    pytest.param(RuntimeError("ray::_Runner.run() (pid=4711, ip=10.0.0.1)\n  File \"/x/ray_engine.py\", line 3, in "
                              "run\nValueError: no such pair"), 300, "ValueError: no such pair", id="ray_task_skipped"),
    pytest.param(RuntimeError("Exception from src/a.cpp:1:\n" + "long " * 60), 50,
                 "long long long long long long long long long long ...", id="openvino_cut_at_a_word"),
])
def test_a_library_reason_is_whole_sentences_without_escapes(error, limit, reason):
    assert library_reason(error, limit) == reason


@pytest.mark.parametrize("given, api, command", [
    (("scale", 0.38), "scale=0.38", "--scale 0.38"),
    (("max_disparity", 192.0), "max_disparity=192", "--max-disparity 192"),
    (("precision", "int8"), "precision='int8'", "--precision int8"),
    (("streams", None), "streams=None", "--streams auto"),
    (("streams", 3), "streams=3", "--streams 3"),
    (("backend",), "backend", "--backend"),
])
def test_an_option_in_advice_is_the_apis_argument_or_within_a_command_its_flag(given, api, command):
    from dmn_runtime.validation.messages import option, to_commands

    with to_commands():
        assert option(*given) == command
    assert option(*given) == api  # and the API's again after the command
