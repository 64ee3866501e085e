import importlib

import numpy as np
import pytest

from dmn_runtime import load_model
from dmn_runtime.errors import InputError, ModelError
from dmn_runtime.registry import bundled_file

from ..helpers import EXACT, PUBLISHED_NAMES, save_contract_model, write_static_model


@pytest.mark.parametrize("stem", sorted(PUBLISHED_NAMES))
def test_shipped_models_reproduce_the_original_network(golden, stem):
    model = load_model(PUBLISHED_NAMES[stem], provider="cpu", **EXACT)
    disparity = model.predict(golden[f"{stem}_left"], golden[f"{stem}_right"])
    np.testing.assert_allclose(disparity / model.max_disparity, golden[f"{stem}_output"], rtol=0, atol=1e-4)


@pytest.mark.parametrize("name, channels, trained_on", [
    ("driving", 3, "SceneFlow Driving"), ("flying", 3, "SceneFlow FlyingThings3D (test subset)"),
    ("monkaa", 3, "SceneFlow Monkaa"), ("sintel", 3, "MPI Sintel"), ("kitti2015", 1, "KITTI 2015 (cropped 1224x200)")])
def test_bundled_models_load_by_name_with_their_metadata(name, channels, trained_on):
    meta = load_model(name).metadata
    assert (meta.name, meta.in_channels, meta.trained_on, meta.graph) == (name, channels, trained_on, "fast")


def test_an_unknown_name_is_refused():
    with pytest.raises(ModelError, match="^kitti2012: neither a bundled model"):
        load_model("kitti2012")


def test_max_disparity_override_rescales_the_output(sample_pair):
    stored, overridden = load_model("sintel"), load_model("sintel", max_disparity=100)
    np.testing.assert_allclose(overridden.predict(*sample_pair), stored.predict(*sample_pair) * 100 / 255, rtol=1e-6)


def test_a_batch_equals_single_pairs(sample_pair):
    model = load_model("driving", **EXACT)
    left, right = sample_pair
    flipped = left[:, ::-1].copy(), right[:, ::-1].copy()
    batch = model.predict_batch([left, flipped[0]], [right, flipped[1]])
    np.testing.assert_allclose(batch[0], model.predict(left, right), rtol=0, atol=1e-3)
    np.testing.assert_allclose(batch[1], model.predict(*flipped), rtol=0, atol=1e-3)


def test_scale_returns_disparity_at_the_input_size_in_input_pixels(sample_pair):
    import cv2

    model = load_model("driving")
    left, right = sample_pair
    half = model.predict(left, right, scale=0.5)
    assert half.shape == left.shape[:2]
    size = (left.shape[1] // 2, left.shape[0] // 2)
    small = model.predict(cv2.resize(left, size, interpolation=cv2.INTER_AREA),
                          cv2.resize(right, size, interpolation=cv2.INTER_AREA))
    np.testing.assert_allclose(half[::2, ::2].mean(), 2 * small.mean(), rtol=0.01)


def test_a_batch_of_mixed_sizes_is_refused():
    model = load_model("kitti2015")
    with pytest.raises(InputError, match="^a batch needs images of one size"):
        model.predict_batch([np.zeros((16, 16), np.uint8), np.zeros((16, 24), np.uint8)],
                            [np.zeros((16, 16), np.uint8), np.zeros((16, 24), np.uint8)])


def test_run_arrays_refuses_a_left_and_right_of_different_shapes():
    model = load_model("kitti2015")
    with pytest.raises(InputError) as caught:
        model.run_arrays(np.zeros((1, 1, 16, 16), np.float32), np.zeros((1, 1, 16, 24), np.float32))
    assert str(caught.value) == "left has shape (1, 1, 16, 16) but right has shape (1, 1, 16, 24)"


@pytest.mark.parametrize("lefts, rights, message", [
    (None, None, "lefts must be a sequence of images or an N x H x W[, C] array, got NoneType"),
    ([np.zeros((16, 16), np.uint8)], 5, "rights must be a sequence of images or an N x H x W[, C] array, got int"),
    ([np.zeros((16, 16), np.uint8)], [None], "an image must be a numpy array, got NoneType"),
])
def test_predict_batch_of_what_is_no_batch_is_one_input_error(lefts, rights, message):
    with pytest.raises(InputError) as caught:
        load_model("kitti2015").predict_batch(lefts, rights)
    assert str(caught.value) == message


GRAY = np.zeros((1, 1, 16, 16), np.float32)


@pytest.mark.parametrize("left, message", [
    (np.full((1, 1, 16, 16), 255, np.uint8), "left must be float32 in [0, 1] (network input; predict takes "
                                             "uint8/uint16 images), got uint8"),
    (np.full((1, 1, 16, 16), 255, np.float32), "left must lie in [0, 1] (pixels / the dtype's maximum), got values "
                                               "from 255 to 255"),
    (np.full((1, 1, 16, 16), np.nan, np.float32), "left must lie in [0, 1] (pixels / the dtype's maximum), got "
                                                  "values from nan to nan"),
    (GRAY.astype(np.float64), "left must be float32 in [0, 1] (network input; predict takes uint8/uint16 images), "
                              "got float64"),
    (np.zeros((1, 3, 16, 16), np.float32), "left must be float32 [N, 1, H, W] (N >= 1), got shape (1, 3, 16, 16)"),
    (np.zeros((1, 16, 16), np.float32), "left must be float32 [N, 1, H, W] (N >= 1), got shape (1, 16, 16)"),
    (np.zeros((0, 1, 16, 16), np.float32), "left must be float32 [N, 1, H, W] (N >= 1), got shape (0, 1, 16, 16)"),
    (np.zeros((1, 1, 4, 4), np.float32), "4x4 is below the model's minimum of 8x8"),
    (None, "left must be a numpy array, got NoneType"),
    (np.ma.masked_array(GRAY), "left is a masked array: its masked samples would be used as the values stored under "
                               "the mask; give array.filled(value)"),
])
def test_run_arrays_takes_only_network_input(left, message):
    model = load_model("kitti2015")
    right = GRAY if left is None else left  # left's problem is named before any of the pair's
    with pytest.raises(InputError) as caught:
        model.run_arrays(left, right)
    assert str(caught.value) == message


def test_run_arrays_of_network_input_equals_predict(sample_pair):
    from dmn_runtime.preprocess import prepare_pair

    model = load_model("kitti2015")
    left, right = prepare_pair(*sample_pair, 1)
    np.testing.assert_array_equal(model.run_arrays(left[None], right[None])[0], model.predict(*sample_pair))


def test_a_batch_may_be_a_stacked_array(sample_pair):
    model = load_model("driving")
    left, right = sample_pair
    batch = model.predict_batch(np.stack([left, left]), np.stack([right, right]))
    assert batch.shape == (2, 200, 1224)
    np.testing.assert_array_equal(batch[0], batch[1])


@pytest.mark.parametrize("image, message", [
    (np.zeros((3, 360, 640), np.uint8), "image of shape (3, 360, 640) looks like C x H x W; give H x W x C "
                                        "(image.transpose(1, 2, 0))"),
    (np.zeros((16, 16, 2), np.uint8), "image of shape (16, 16, 2) is not H x W gray, H x W x 3 RGB or H x W x 4 RGBA"),
    (np.zeros((16,), np.uint8), "image of shape (16,) is not H x W gray, H x W x 3 RGB or H x W x 4 RGBA"),
    (np.zeros((16, 16), np.float32), "float32 images are not supported (uint8 or uint16)"),
    # the shape first: an int64 0-d array was refused for its dtype, then as uint8 for its shape
    (np.array(3), "image of shape () is not H x W gray, H x W x 3 RGB or H x W x 4 RGBA"),
    (np.zeros((2, 2, 2, 2), np.float64), "image of shape (2, 2, 2, 2) is not H x W gray, H x W x 3 RGB or H x W x 4 "
                                         "RGBA"),
    ([[1, 2], [3, 4]], "an image must be a numpy array, got list"),
    (np.asmatrix(np.zeros((16, 16), np.uint8)), "an image must be a numpy array, got matrix"),
    (np.ma.masked_array(np.zeros((16, 16), np.uint8), mask=np.eye(16, dtype=bool)),
     "an image is a masked array: its masked samples would be used as the values stored under the mask; give "
     "array.filled(value)"),
])
def test_arrays_that_are_not_images_are_refused_by_what_they_are(image, message):
    with pytest.raises(InputError) as error:
        load_model("kitti2015").predict(image, image)
    assert str(error.value) == message


@pytest.mark.parametrize("scale, message", [
    (float("inf"), "scale must be a finite number, got inf"),
    (float("nan"), "scale must be a finite number, got nan"),
    (0, "scale must be > 0 and <= 8, got 0"),
    (-1, "scale must be > 0 and <= 8, got -1"),
    (np.float32(9), "scale must be > 0 and <= 8, got 9"),
    ("2", "scale must be a number, got '2'"),
    (True, "scale must be a number, got True"),
])
def test_a_scale_that_is_not_a_finite_number_in_range_is_refused(scale, message):
    image = np.zeros((16, 16), np.uint8)
    with pytest.raises(InputError) as error:
        load_model("kitti2015").predict(image, image, scale=scale)
    assert str(error.value) == message


@pytest.mark.parametrize("call, message", [
    (lambda model, image: model.predict(image, image, confidence="no"), "confidence must be True or False, got 'no'"),
    (lambda model, image: model.predict(image, image, confidence=1), "confidence must be True or False, got 1"),
    (lambda model, image: model.run_arrays(image, image, confidence=None), "confidence must be True or False, got "
                                                                          "None"),
    (lambda model, image: load_model("kitti2015", profile="yes"), "profile must be True or False, got 'yes'"),
    (lambda model, image: load_model("kitti2015", busy_wait=[]), "busy_wait must be True or False, got []"),
])
def test_a_flag_that_is_not_true_or_false_is_refused(call, message):
    """A truthy text or number was taken as the flag (confidence="no" gave a confidence map)."""
    with pytest.raises(InputError) as error:
        call(load_model("kitti2015"), np.zeros((16, 16), np.uint8))
    assert str(error.value) == message


def test_numpy_bool_is_a_flag():
    image = np.zeros((16, 16), np.uint8)
    model = load_model("kitti2015")
    disparity, confidence = model.predict(image, image, confidence=np.bool_(True))
    np.testing.assert_array_equal(disparity, model.predict(image, image))
    assert confidence.shape == (16, 16)


@pytest.mark.parametrize("scale", [np.float32(0.5), np.float64(0.5), 0.5])
def test_a_numpy_scale_is_a_number(scale):
    image = np.zeros((16, 16), np.uint8)
    model = load_model("kitti2015")
    np.testing.assert_array_equal(model.predict(image, image, scale=scale), model.predict(image, image, scale=0.5))


@pytest.mark.parametrize("threads, message", [
    (-1, "threads must be >= 1 and <= 256, got -1"),
    (0, "threads must be >= 1 and <= 256, got 0"),
    (5000, "threads must be >= 1 and <= 256, got 5000"),
    (2.5, "threads must be a whole number, got 2.5"),
    (True, "threads must be a number, got True"),
])
def test_threads_outside_1_to_256_are_refused(threads, message):
    with pytest.raises(InputError) as error:
        load_model("kitti2015", threads=threads)
    assert str(error.value) == message


@pytest.mark.parametrize("max_disparity, message", [
    (float("inf"), "max disparity must be a finite number, got inf"),
    (float("nan"), "max disparity must be a finite number, got nan"),
    (-5, "max disparity must be >= 0.00390625 and <= 1e+06, got -5"),
    (0.0, "max disparity must be >= 0.00390625 and <= 1e+06, got 0"),
    (1e38, "max disparity must be >= 0.00390625 and <= 1e+06, got 1e+38"),
    (np.float32(1e-30), "max disparity must be >= 0.00390625 and <= 1e+06, got 1e-30"),
    ("100", "max disparity must be a number, got '100'"),
])
def test_a_max_disparity_outside_the_range_is_refused(max_disparity, message):
    with pytest.raises(InputError) as error:
        load_model("kitti2015", max_disparity=max_disparity)
    assert str(error.value) == message


def test_numpy_threads_and_max_disparity_are_numbers(sample_pair):
    small = [image[:64, :96] for image in sample_pair]
    model = load_model("sintel", threads=np.int64(2), max_disparity=np.float32(100))
    assert model.max_disparity == 100.0
    np.testing.assert_array_equal(model.predict(*small), load_model("sintel", max_disparity=100).predict(*small))


def test_the_largest_max_disparity_keeps_the_output_finite(sample_pair):
    small = [image[:64, :96] for image in sample_pair]
    disparity = load_model("kitti2015", max_disparity=1e6).predict(*small)
    assert np.isfinite(disparity).all() and 0 < disparity.max() <= 1e6


@pytest.mark.parametrize("call", [
    lambda: load_model("kitti2015", "cpu"),
    lambda: load_model("kitti2015").predict(np.zeros((16, 16), np.uint8), np.zeros((16, 16), np.uint8), 0.5),
])
def test_options_are_keywords(call):
    with pytest.raises(TypeError):
        call()


@pytest.mark.parametrize("batch, width, height, scale, available, message", [
    (1, 8000, 8000, 1.0, 16 * 2 ** 30, "8000x8000 needs about 23.8 GiB for inference, more than the 16.0 GiB "
                                       "available; try scale=0.81"),
    (4, 1000, 1000, 0.5, 2 ** 30, "1000x1000 x 4 needs about 1.5 GiB for inference, more than the 1.0 GiB available; "
                                  "try scale=0.4"),
    (1, 100000, 100000, 1.0, 2 ** 20, "100000x100000 needs about 3725.3 GiB for inference, more than the 1 MiB "
                                      "available; the input is far too large"),
])
def test_the_memory_a_size_needs_is_estimated_and_too_much_is_refused(batch, width, height, scale, available,
                                                                        message):
    from dmn_runtime.validation.memory import check_memory

    with pytest.raises(InputError) as error:
        check_memory("inference", width, height, batch=batch, scale=scale, available=available)
    assert str(error.value) == message


def test_a_size_that_fits_passes_the_memory_check(monkeypatch):
    from dmn_runtime.validation import memory

    memory.check_memory("inference", 960, 540, available=memory.BYTES_PER_PIXEL["inference"] * 960 * 540)
    monkeypatch.setattr(memory, "available_memory", lambda: None)
    memory.check_memory("inference", 960, 540)  # unknown: not refused


@pytest.mark.parametrize("scale, message", [
    (1.0, "640x320 x 2 needs about 156 MiB for inference, more than the 78 MiB available; try scale=0.7"),
    (0.5, "320x160 x 2 needs about 39 MiB for inference, more than the 20 MiB available; try scale=0.35"),
])
def test_a_batch_is_refused_before_any_work_where_the_network_input_needs_more_than_there_is(monkeypatch, scale,
                                                                                              message):
    from dmn_runtime.validation import memory

    model = load_model("kitti2015", provider="cpu")
    needed = memory.BYTES_PER_PIXEL["inference"] * 2 * 640 * 320 * scale ** 2
    monkeypatch.setattr(memory, "available_memory", lambda: int(needed / 2))
    images = [np.zeros((320, 640), np.uint8)] * 2
    with pytest.raises(InputError) as error:
        model.prepare_batch(images, images, scale=scale)
    assert str(error.value) == message


@pytest.mark.openvino
def test_the_default_of_every_shipped_model_stays_within_the_budget_of_exact_fp32(golden):
    from dmn_runtime.backends.budget import check_accuracy

    for stem, name in sorted(PUBLISHED_NAMES.items()):
        left, right = golden[f"{stem}_left"], golden[f"{stem}_right"]
        default = load_model(name, provider="cpu")
        check_accuracy(default.predict(left, right), load_model(name, provider="cpu", **EXACT).predict(left, right),
                       f"{name}: {default.variant.line()}")


@pytest.mark.parametrize("streams", [2, None])
def test_a_profile_is_of_one_stream(streams):
    with pytest.raises(InputError) as raised:
        load_model("kitti2015", profile=True, streams=streams)
    assert str(raised.value) == f"profile times one stream, not streams={streams}"


def test_openvino_asked_for_without_the_extra_names_it(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "openvino", None)  # import openvino -> ImportError
    with pytest.raises(InputError) as raised:
        load_model("kitti2015", backend="openvino")
    assert str(raised.value) == ("backend='openvino' needs openvino, from the openvino extra "
                                 "(pip install 'densemapnet-runtime[openvino]')")
    assert load_model("kitti2015").variant.backend == "onnxruntime"  # the default, without it


def test_the_variant_and_its_streams_are_the_models():
    model = load_model("kitti2015", backend="onnxruntime", precision="fp32", streams=2, threads=2)
    assert (model.backend, model.precision, model.streams, model.variant.line()) == (
        "onnxruntime", "fp32", 2, "fp32 on ONNX Runtime: backend='onnxruntime'")
    frame = np.zeros((1, 1, 16, 16), np.float32)
    np.testing.assert_array_equal(model.run_arrays(frame, frame, 1), model.run_arrays(frame, frame))


@pytest.mark.parametrize("backend", ["onnxruntime", pytest.param("openvino", marks=pytest.mark.openvino)])
@pytest.mark.parametrize("given, probed", [("kitti2015", []), ("copy", ["copy"])])
def test_a_bundled_file_the_registry_pins_is_not_probed_at_load_and_any_other_file_is(monkeypatch, tmp_path, backend,
                                                                                      given, probed):
    module = importlib.import_module(f"dmn_runtime.backends.{backend}_session")
    checked, check = [], module.check_model
    monkeypatch.setattr(module, "check_model", lambda path, *args, **kwargs: (
        checked.append(path.stem), check(path, *args, **kwargs)))
    if given == "copy":  # the same bytes, given as a file of its own: probed like any other file
        given = tmp_path / "copy.onnx"
        given.write_bytes(bundled_file("kitti2015").read_bytes())
    load_model(given, backend=backend, precision="fp32")
    assert checked == probed


@pytest.fixture(scope="module")
def static_model(tmp_path_factory):
    return write_static_model(tmp_path_factory.mktemp("static") / "static.onnx")


@pytest.mark.onnx
def test_a_static_model_runs_its_size_and_another_size_through_scale(static_model):
    model = load_model(static_model, provider="cpu")
    image = np.full((16, 24, 3), 255, np.uint8)
    np.testing.assert_allclose(model.predict(image, image), np.full((16, 24), 100, np.float32), rtol=1e-6)
    assert model.predict(np.full((32, 48, 3), 255, np.uint8), np.full((32, 48, 3), 255, np.uint8),
                         scale=0.5).shape == (32, 48)


@pytest.mark.onnx
@pytest.mark.parametrize("call, shown", [
    (lambda model, image: model.predict(image[:, :20], image[:, :20]), "20x16"),
    (lambda model, image: model.predict_batch([image, image], [image, image]), "24x16 x 2"),
    (lambda model, image: model.predict(image, image, confidence=True), "24x16 x 2"),
    (lambda model, image: model.run_arrays(np.zeros((1, 3, 8, 8), np.float32), np.zeros((1, 3, 8, 8), np.float32)),
     "8x8"),
])
def test_a_static_model_refuses_another_shape_in_one_line_before_running(static_model, call, shown):
    model = load_model(static_model, provider="cpu")
    with pytest.raises(InputError) as caught:
        call(model, np.zeros((16, 24, 3), np.uint8))
    assert str(caught.value).startswith(f"{static_model}: a static model takes 24x16 only, got {shown} (run a model ")


@pytest.mark.onnx
def test_a_graph_that_fails_at_run_time_is_one_model_error_and_onnx_runtime_prints_nothing(edited_model, capfd):
    model = load_model(edited_model("fails_off_64"), **EXACT)
    image = np.zeros((9, 10), np.uint8)  # 90 pixels: no multiple of 64
    with pytest.raises(ModelError, match="the graph failed at 10x9"):
        model.predict(image, image)
    assert capfd.readouterr().err == ""  # ONNX Runtime's '[E:onnxruntime:, sequential_executor.cc ...]' in colour


@pytest.mark.parametrize("backend, streams, stream, message", [
    ("onnxruntime", 1, 1, "stream must be 0 (the model has 1 stream; load_model(streams=N) opens more), got 1"),
    ("onnxruntime", 1, 1.0, "stream must be 0 (the model has 1 stream; load_model(streams=N) opens more), got 1.0"),
    ("onnxruntime", 1, -1, "stream must be 0 (the model has 1 stream; load_model(streams=N) opens more), got -1"),
    pytest.param("openvino", 2, 2, "stream must be 0 to 1 (the model has 2 streams; load_model(streams=N) opens more), "
                 "got 2", marks=pytest.mark.openvino),
    pytest.param("openvino", 2, None, "stream must be 0 to 1 (the model has 2 streams; load_model(streams=N) opens "
                 "more), got None", marks=pytest.mark.openvino),
    pytest.param("openvino", 2, "0", "stream must be 0 to 1 (the model has 2 streams; load_model(streams=N) opens "
                 "more), got '0'", marks=pytest.mark.openvino),
])
def test_a_stream_outside_the_models_streams_is_one_input_error(backend, streams, stream, message):
    image = np.zeros((16, 16, 3), np.uint8)
    model = load_model("sintel", backend=backend, streams=streams)
    with pytest.raises(InputError) as raised:
        model.predict_batch([image], [image], stream=stream)
    assert str(raised.value) == message
    with pytest.raises(InputError) as raised:
        model.run_arrays(np.zeros((1, 3, 16, 16), np.float32), np.zeros((1, 3, 16, 16), np.float32), stream)
    assert str(raised.value) == message
    assert model.predict_batch([image], [image], stream=np.int64(streams - 1)).shape == (1, 16, 16)


@pytest.mark.parametrize("backend", ["onnxruntime", pytest.param("openvino", marks=pytest.mark.openvino)])
def test_threads_calling_one_stream_take_turns_and_each_gets_its_own_pair(backend):
    import threading

    model = load_model("kitti2015", backend=backend, precision="fp32")
    rng = np.random.default_rng(0)
    pairs = [(rng.integers(0, 256, (48, 64, 3), np.uint8), rng.integers(0, 256, (48, 64, 3), np.uint8))
             for _ in range(4)]
    expected = [model.predict(left, right) for left, right in pairs]
    start, got = threading.Barrier(len(pairs)), {}

    def caller(index: int) -> None:
        start.wait()
        got[index] = [model.predict(*pairs[index]) for _ in range(5)]

    threads = [threading.Thread(target=caller, args=(index,)) for index in range(len(pairs))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=120)
    assert sorted(got) == list(range(len(pairs)))
    for index, results in got.items():
        for result in results:
            np.testing.assert_array_equal(result, expected[index])


def write_difference_model(path, scale: float):
    """A graph of the contract, symbolic N, H, W, RGB, max_disparity 100: the disparity is the mean of (left -
    right) x ``scale`` px, 0 on the load probe's zeros, outside [0, 100] for pairs the probe does not show."""
    import onnx

    helper, tensor = onnx.helper, onnx.TensorProto
    ports = [helper.make_tensor_value_info(name, tensor.FLOAT, ["n", channels, "h", "w"])
             for name, channels in (("left", 3), ("right", 3), ("disparity", 1))]
    nodes = [helper.make_node("Sub", ["left", "right"], ["difference"]),
             helper.make_node("Conv", ["difference", "mean"], ["disparity"])]
    weights = [helper.make_tensor("mean", tensor.FLOAT, [1, 3, 1, 1], [scale / 3] * 3)]
    return save_contract_model(path, "difference", nodes, weights, ports)


@pytest.mark.onnx  # the graphs are made with onnx
@pytest.mark.parametrize("scale, left, right, max_disparity, message", [
    (100.0, 0, 255, None, "-100 to -100 px, outside the model's [0, 100] px"),
    (300.0, 255, 0, None, "300 to 300 px, outside the model's [0, 100] px"),
    (100.0, 255, 0, 50.0, None),  # rescaled with --max-disparity: 50 px, in range
    (100.0, 255, 0, None, None),  # the top of the range
])
def test_an_output_outside_the_contracts_range_is_refused_never_returned(tmp_path, scale, left, right, max_disparity,
                                                                          message):
    path = write_difference_model(tmp_path / "difference.onnx", scale)
    model = load_model(path, backend="onnxruntime", max_disparity=max_disparity)
    pair = np.full((32, 32, 3), left, np.uint8), np.full((32, 32, 3), right, np.uint8)
    if message is None:
        np.testing.assert_allclose(model.predict(*pair), np.full((32, 32), max_disparity or 100.0), rtol=1e-6)
        return
    with pytest.raises(ModelError) as raised:
        model.predict(*pair)
    assert str(raised.value) == f"{path}: the network's output is {message} (not DenseMapNet's scaled sigmoid?)"
