import os

import numpy as np
from ...helpers import onnx
import pytest

from dmn_runtime.errors import InputError, ModelError, ProviderError
from dmn_runtime.model import load_model
from dmn_runtime.registry import bundled_file
from dmn_runtime.backends.onnxruntime_session import AVAILABLE_PROVIDERS, OnnxRuntimeSession
from dmn_runtime.backends.session import SessionChoice


@pytest.mark.parametrize("found, note, expected", [("", "", ""), ("", "b", "b"), ("a", "", "a"), ("a", "b", "a; b")])
def test_the_callers_note_follows_the_provider_choices(monkeypatch, found, note, expected):
    from dmn_runtime.backends import onnxruntime_session

    monkeypatch.setattr(onnxruntime_session, "AVAILABLE_PROVIDERS", ("cpu", "cuda"))  # auto tries cuda first
    monkeypatch.setattr(OnnxRuntimeSession, "_cuda_or_cpu", staticmethod(
        lambda path, *args: (SessionChoice("cpu", found), onnxruntime_session._open(path, "cpu", *args))))
    session = OnnxRuntimeSession(bundled_file("kitti2015"), provider="auto", note=note)
    assert session.choice == SessionChoice("cpu", expected)


def test_cpu_is_used_and_reported():
    session = OnnxRuntimeSession(bundled_file("kitti2015"), provider="cpu", threads=1)
    assert (session.provider, session.choice.note) == ("cpu", "")


@pytest.mark.skipif("cuda" in AVAILABLE_PROVIDERS, reason="this onnxruntime has CUDA")
def test_auto_without_cuda_is_cpu_without_a_note():
    session = OnnxRuntimeSession(bundled_file("kitti2015"))
    assert (session.provider, session.choice.note) == ("cpu", "")


@pytest.mark.skipif("cuda" in AVAILABLE_PROVIDERS, reason="this onnxruntime has CUDA")
@pytest.mark.parametrize("provider", ["cuda", "tensorrt"])
def test_asking_for_a_gpu_provider_that_is_missing_fails_instead_of_falling_back(provider):
    with pytest.raises(ProviderError, match=f"^{provider}: requested, but this onnxruntime build has no "
                                            ".*; install onnxruntime-gpu for cuda/tensorrt\\)$"):
        OnnxRuntimeSession(bundled_file("kitti2015"), provider=provider)


def test_an_unknown_provider_is_refused_at_the_door():
    with pytest.raises(InputError, match="^provider rocm: one of auto, cpu, cuda, tensorrt$"):
        load_model("kitti2015", provider="rocm")


def test_buffers_are_kept_across_frames_of_one_size_and_results_are_not_aliased():
    session = OnnxRuntimeSession(bundled_file("kitti2015"), provider="cpu")
    zeros, ones = np.zeros((1, 1, 16, 24), np.float32), np.ones((1, 1, 16, 24), np.float32)
    first = session.run(zeros, zeros)
    buffer = session._bindings[0]._outputs[0]
    second = session.run(ones, ones)
    assert session._bindings[0]._outputs[0] is buffer and session._bindings[0].buffers_shape == (1, 1, 16, 24)
    assert not np.array_equal(first, second)
    np.testing.assert_array_equal(first, session.run(zeros, zeros))
    assert session.run(np.zeros((2, 1, 8, 8), np.float32), np.zeros((2, 1, 8, 8), np.float32)).shape == (2, 1, 8, 8)


def test_a_model_without_metadata_is_refused(model_without_metadata):
    with pytest.raises(ModelError, match="bare.onnx: not a DenseMapNet model: metadata lacks format_version, name, "
                                         "in_channels, max_disparity, max_disparity_source, max_disparity_certain, "
                                         "trained_on, native_resolution, input_normalization, color_order, "
                                         "source_file, source_sha256, license$"):
        OnnxRuntimeSession(model_without_metadata)


@pytest.mark.parametrize("content, message", [
    (b"\x08\x07garbage", "cannot be loaded by ONNX Runtime"),
    (b"", "cannot be loaded by ONNX Runtime"),
])
def test_a_corrupt_model_file_is_refused(tmp_path, content, message):
    (tmp_path / "m.onnx").write_bytes(content)
    with pytest.raises(ModelError, match=message):
        OnnxRuntimeSession(tmp_path / "m.onnx")


@pytest.mark.parametrize("name, error, message", [
    ("nope.onnx", ModelError, "{folder}/nope.onnx: neither a bundled model (driving, flying, monkaa, sintel, "
                              "kitti2015, synthetic) nor an existing file"),
    ("fifo.onnx", InputError, "{folder}/fifo.onnx: is a FIFO, not a regular file"),
])
def test_a_model_path_that_is_no_regular_file_is_refused_at_the_door_before_it_is_opened(tmp_path, name, error,
                                                                                          message):
    os.mkfifo(tmp_path / "fifo.onnx")
    with pytest.raises(error) as raised:
        load_model(tmp_path / name, backend="onnxruntime")
    assert str(raised.value) == message.format(folder=tmp_path)


def write_graph(path, output_shape, input_shape):
    """A one-node graph left -> disparity with the bundled driving model's metadata."""
    from dmn_runtime.contract import ModelMetadata

    properties = {p.key: p.value for p in onnx.load(bundled_file("driving")).metadata_props}
    meta = ModelMetadata.from_properties(properties, "driving")
    value = lambda name, shape: onnx.helper.make_tensor_value_info(name, onnx.TensorProto.FLOAT, shape)  # noqa: E731
    nodes = [onnx.helper.make_node("Add", ["left", "right"], ["sum"]),
             onnx.helper.make_node("Identity", ["sum"], ["disparity"])]
    graph = onnx.helper.make_graph(nodes, "g", [value("left", list(input_shape)), value("right", list(input_shape))],
                                   [value("disparity", list(output_shape))])
    proto = onnx.helper.make_model(graph, opset_imports=[onnx.helper.make_opsetid("", 13)])
    proto.ir_version = 8
    onnx.helper.set_model_props(proto, meta.to_properties())
    onnx.save(proto, path)
    return path


@pytest.mark.onnx
def test_a_model_of_another_signature_is_refused(tmp_path):
    node = onnx.helper.make_node("Identity", ["x"], ["y"])
    value = lambda name: onnx.helper.make_tensor_value_info(name, onnx.TensorProto.FLOAT, [1])  # noqa: E731
    proto = onnx.helper.make_model(onnx.helper.make_graph([node], "g", [value("x")], [value("y")]),
                                   opset_imports=[onnx.helper.make_opsetid("", 18)])
    proto.ir_version = 8
    onnx.helper.set_model_props(proto, {p.key: p.value for p in onnx.load(bundled_file("driving")).metadata_props})
    onnx.save(proto, tmp_path / "other.onnx")
    with pytest.raises(ModelError, match=r"graph has inputs \['x'\] and outputs \['y'\], expected left, right"):
        OnnxRuntimeSession(tmp_path / "other.onnx")


@pytest.mark.onnx
@pytest.mark.parametrize("output_shape, input_shape, shown", [
    (("n", 3, "h", "w"), ("n", 3, "h", "w"), "disparity has shape [n, 3, h, w], expected [N, 1, H, W]"),
    (("n", 1, 64, 64), ("n", 3, 64, 64), "left has shape [n, 3, 64, 64], expected [N, 3, H, W]"),
    (("n", 1, "h", "w"), ("n", 1, "h", "w"), "left has shape [n, 1, h, w], expected [N, 3, H, W]"),
    (("n", 1, "h", "w"), ("n", "h", "w"), "left has shape [n, h, w], expected [N, 3, H, W]"),
])
def test_a_graph_of_the_wrong_shape_is_refused_when_loaded(tmp_path, output_shape, input_shape, shown):
    path = write_graph(tmp_path / "m.onnx", output_shape, input_shape)
    with pytest.raises(ModelError) as error:
        OnnxRuntimeSession(path)
    assert str(error.value) == f"{path}: {shown} with symbolic N, H, W"


@pytest.mark.parametrize("busy_wait, spinning", [(True, "1"), (False, "0")])
def test_busy_wait_decides_whether_idle_intra_op_threads_spin(busy_wait, spinning):
    session = OnnxRuntimeSession(bundled_file("kitti2015"), provider="cpu", busy_wait=busy_wait)
    options = session._session.get_session_options()
    assert options.get_session_config_entry("session.intra_op.allow_spinning") == spinning


@pytest.mark.parametrize("threads, streams, each", [(4, 2, 2), (3, 2, 1), (2, 1, 2), (None, 1, 0)])
def test_streams_are_sessions_that_share_the_threads_out(threads, streams, each):
    session = OnnxRuntimeSession(bundled_file("kitti2015"), provider="cpu", threads=threads, streams=streams)
    assert session.streams == len(session._bindings) == streams
    assert [binding._session.get_session_options().intra_op_num_threads for binding in session._bindings] == [
        each] * streams  # 0: ONNX Runtime's default


def test_auto_streams_on_the_cpu_are_one_single_threaded_session_per_core():
    from dmn_runtime.backends.choice import onnxruntime_streams
    from dmn_runtime.cpu import this_cpu

    session = OnnxRuntimeSession(bundled_file("kitti2015"), provider="cpu", streams=None)
    assert session.streams == onnxruntime_streams(this_cpu().cores, None)


def test_every_stream_gives_the_same_disparity():
    session = OnnxRuntimeSession(bundled_file("kitti2015"), provider="cpu", threads=2, streams=2)
    frame = np.random.default_rng(1).random((1, 1, 24, 40), dtype=np.float32)
    np.testing.assert_array_equal(session.run(frame, frame, 1), session.run(frame, frame, 0))
