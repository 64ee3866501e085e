import numpy as np
import pytest

from dmn_runtime import load_model
from dmn_runtime.errors import InputError, ModelError

from ..helpers import PUBLISHED_NAMES


@pytest.mark.parametrize("stem", sorted(PUBLISHED_NAMES))
def test_shipped_models_reproduce_the_original_network(golden, stem):
    model = load_model(PUBLISHED_NAMES[stem], provider="cpu")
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
    model = load_model("driving")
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
    small = model.predict(cv2.resize(left, (320, 180), interpolation=cv2.INTER_AREA),
                          cv2.resize(right, (320, 180), interpolation=cv2.INTER_AREA))
    np.testing.assert_allclose(half[::2, ::2].mean(), 2 * small.mean(), rtol=0.01)


def test_a_batch_of_mixed_sizes_is_refused():
    model = load_model("kitti2015")
    with pytest.raises(InputError, match="^a batch needs images of one size"):
        model.predict_batch([np.zeros((16, 16), np.uint8), np.zeros((16, 24), np.uint8)],
                            [np.zeros((16, 16), np.uint8), np.zeros((16, 24), np.uint8)])


def test_a_batch_may_be_a_stacked_array(sample_pair):
    model = load_model("driving")
    left, right = sample_pair
    batch = model.predict_batch(np.stack([left, left]), np.stack([right, right]))
    assert batch.shape == (2, 360, 640)
    np.testing.assert_array_equal(batch[0], batch[1])


@pytest.mark.parametrize("image, message", [
    (np.zeros((3, 360, 640), np.uint8), "image of shape (3, 360, 640) looks like C x H x W; give H x W x C "
                                        "(image.transpose(1, 2, 0))"),
    (np.zeros((16, 16, 2), np.uint8), "image of shape (16, 16, 2) is not H x W gray, H x W x 3 RGB or H x W x 4 RGBA"),
    (np.zeros((16,), np.uint8), "image of shape (16,) is not H x W gray, H x W x 3 RGB or H x W x 4 RGBA"),
    (np.zeros((16, 16), np.float32), "float32 images are not supported (uint8 or uint16)"),
    ([[1, 2], [3, 4]], "an image must be a numpy array, got list"),
])
def test_arrays_that_are_not_images_are_refused_by_what_they_are(image, message):
    with pytest.raises(InputError) as error:
        load_model("kitti2015").predict(image, image)
    assert str(error.value) == message


@pytest.mark.parametrize("scale", [float("inf"), float("nan"), 0, -1, "2", True])
def test_a_scale_that_is_not_a_finite_positive_number_is_refused(scale):
    image = np.zeros((16, 16), np.uint8)
    with pytest.raises(InputError) as error:
        load_model("kitti2015").predict(image, image, scale=scale)
    assert str(error.value) == f"scale must be a finite number > 0, got {scale!r}"


@pytest.mark.parametrize("threads", [-1, 0, 5000, 2.5, True])
def test_threads_outside_1_to_256_are_refused(threads):
    with pytest.raises(InputError) as error:
        load_model("kitti2015", threads=threads)
    assert str(error.value) == f"threads must be a whole number from 1 to 256, got {threads!r}"


@pytest.mark.parametrize("max_disparity", [float("inf"), float("nan"), -5, 0.0])
def test_a_max_disparity_that_is_not_finite_and_positive_is_refused(max_disparity):
    with pytest.raises(ModelError) as error:
        load_model("kitti2015", max_disparity=max_disparity)
    assert str(error.value) == f"max disparity must be a finite number > 0, got {max_disparity!r}"


@pytest.mark.parametrize("batch, width, height, scale, available, message", [
    (1, 8000, 8000, 1.0, 16 * 2 ** 30, "8000x8000 needs about 23.8 GiB to run, more than the 16.0 GiB available; "
                                       "try --scale 0.81"),
    (4, 1000, 1000, 0.5, 2 ** 30, "1000x1000 x 4 needs about 1.5 GiB to run, more than the 1.0 GiB available; "
                                  "try --scale 0.4"),
    (1, 100000, 100000, 1.0, 2 ** 20, "100000x100000 needs about 3725.3 GiB to run, more than the 1 MiB available; "
                                      "the input is far too large"),
])
def test_the_memory_a_size_needs_is_estimated_and_too_much_is_refused(batch, width, height, scale, available,
                                                                        message):
    from dmn_runtime.model import check_memory

    with pytest.raises(InputError) as error:
        check_memory(batch, width, height, scale, available)
    assert str(error.value) == message


def test_a_size_that_fits_passes_the_memory_check():
    from dmn_runtime.model import CPU_BYTES_PER_PIXEL, check_memory

    check_memory(1, 960, 540, 1.0, CPU_BYTES_PER_PIXEL * 960 * 540)
    check_memory(1, 960, 540, 1.0, None)  # unknown: not refused
