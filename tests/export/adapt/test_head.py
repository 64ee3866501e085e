import numpy as np
import onnx
import onnxruntime
import pytest
import torch

from dmn_export.adapt.data import prepare_pair
from dmn_export.adapt.head import HeadConfig, RefineHead, dct_basis, to_gray, warp_horizontal
from dmn_export.adapt.onnx_head import adapted_graph
from dmn_export.training.synthetic_stereo import render_sample
from dmn_runtime.backends.flops import graph_macs
from dmn_runtime.contract import CONFIDENCE_NAME, OUTPUT_NAME
from dmn_runtime.model import load_model
from dmn_runtime.registry import bundled_file


def epe(disparity: np.ndarray, truth: np.ndarray) -> float:
    return float(np.abs(disparity - truth).mean())


def perturbed_head(seed: int = 0) -> RefineHead:
    """A head whose zero-initialised corrections are random, so that every branch of the graph counts."""
    torch.manual_seed(seed)
    head = RefineHead().eval()
    for layer in (head.feature_convs[-1], head.aggregate[-1], head.refine[-1]):
        torch.nn.init.normal_(layer.weight, std=0.05)
    return head


def test_the_dct_patterns_are_orthonormal_and_zero_mean():
    patterns = dct_basis(4, 15).flatten(1).double()
    assert torch.allclose(patterns @ patterns.T, torch.eye(15, dtype=torch.float64), atol=1e-6)
    assert torch.allclose(patterns.sum(1), torch.zeros(15, dtype=torch.float64), atol=1e-6)


@pytest.mark.parametrize(("config", "message"), [
    (HeadConfig(cell_px=6), "cell_px must be a positive multiple of 4, got 6"),
    (HeadConfig(features=16), "a 4x4 patch has 15 non-constant DCT patterns, not 16"),
])
def test_a_head_of_an_impossible_shape_is_refused(config, message):
    with pytest.raises(ValueError, match=message):
        RefineHead(config)


def test_the_config_round_trips_through_its_json():
    config = HeadConfig(cells=32, cell_px=8, offsets=(-1, 0, 1))
    assert HeadConfig.from_json(config.as_json()) == config and config.max_disparity == 256.0


def test_the_luma_is_bt601_and_the_warp_samples_at_x_minus_d():
    image = torch.rand(1, 3, 4, 6)
    assert torch.allclose(to_gray(image)[0, 0], 0.299 * image[0, 0] + 0.587 * image[0, 1] + 0.114 * image[0, 2])
    ramp = torch.arange(6.0).view(1, 1, 1, 6).expand(1, 1, 4, 6)
    warped = warp_horizontal(ramp, torch.full((1, 1, 4, 6), 2.0))
    assert torch.allclose(warped[0, 0, 0], torch.tensor([0.0, 0.0, 0.0, 1.0, 2.0, 3.0]))


@pytest.mark.parametrize(("batch", "height", "width"), [(1, 8, 8), (2, 13, 21), (1, 37, 45), (1, 64, 200)])
def test_the_head_keeps_the_input_size_and_its_range(batch, height, width):
    head = perturbed_head()
    left, right = torch.rand(batch, 1, height, width), torch.rand(batch, 1, height, width)
    with torch.no_grad():
        disparity, coarse, logit = head(left, right, torch.rand(batch, 1, height, width) * 50)
    for output in (disparity, coarse, logit):
        assert output.shape == (batch, 1, height, width) and torch.isfinite(output).all()
    assert 0 <= float(disparity.min()) and float(disparity.max()) <= head.config.max_disparity


def test_before_any_training_the_head_matches():
    """The initialised head (normalised patches, box-summed correlation, a prior around the base) already matches
    where the scene has texture: on this procedural scene it removes most of the base's error (2.57 -> 0.49 px)."""
    scene = render_sample(np.random.default_rng([99, 0]), 128, 256, 64, channels=3)
    base = load_model("synthetic", provider="cpu").predict(scene.left, scene.right)
    pair = prepare_pair("scene", scene.left, scene.right, base, base)
    with torch.no_grad():
        disparity = RefineHead()(pair.left, pair.right, pair.base)[0][0, 0].numpy()
    assert epe(disparity, scene.disparity) < 0.5 * epe(base, scene.disparity)


@pytest.fixture(scope="module")
def adapted_file(tmp_path_factory):
    head = perturbed_head(1)
    proto = adapted_graph(onnx.load(bundled_file("kitti2015")), head, 1)
    onnx.checker.check_model(proto, full_check=True)
    path = tmp_path_factory.mktemp("adapted") / "adapted.onnx"
    onnx.save(proto, path)
    return path, head


@pytest.mark.parametrize(("batch", "height", "width"), [(1, 8, 8), (2, 13, 21), (1, 36, 64), (1, 97, 131)])
def test_the_onnx_nodes_compute_what_the_torch_head_computes(adapted_file, batch, height, width):
    path, head = adapted_file
    rng = np.random.default_rng(height)
    left = rng.random((batch, 1, height, width), dtype=np.float32)
    right = np.roll(left, -3, axis=3)
    base = onnxruntime.InferenceSession(str(bundled_file("kitti2015")), providers=["CPUExecutionProvider"])
    base_disparity = base.run(None, {"left": left, "right": right})[0]
    with torch.no_grad():
        expected, _, logit = head(*(torch.from_numpy(x) for x in (left, right, base_disparity)))
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    disparity, confidence = session.run([OUTPUT_NAME, CONFIDENCE_NAME], {"left": left, "right": right})
    assert np.abs(disparity - expected.numpy()).max() < 1e-4 * head.config.max_disparity
    assert np.abs(confidence - torch.sigmoid(logit).numpy()).max() < 1e-5


def test_the_adapted_graph_stays_within_a_quarter_more_multiply_adds_than_its_base(adapted_file):
    path, _ = adapted_file
    base, adapted = (graph_macs(file, 1, 1, 436, 1024) for file in (bundled_file("kitti2015"), path))
    assert adapted <= 1.25 * base
