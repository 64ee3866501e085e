import pytest
import torch
from torch.nn import functional as F

from dmn_export.fast import FastDenseMapNet, OutputTiles, UpsampledConv, deconv_as_conv, phase_classes
from dmn_export.model import DenseMapNet, pad_to_input

from .helpers import random_state


@pytest.mark.parametrize("size, classes", [
    (1, [(0, 1, 2, 3, 4, 5, 6, 7)]),
    (5, [(0,), (1,), (2, 3, 4, 5), (6,), (7,)]),
    (9, [(0,), (1,), (2,), (3,), (4,), (5,), (6,), (7,)]),
])
def test_phase_classes_group_the_phases_whose_taps_read_the_same_blocks(size, classes):
    assert phase_classes(size) == classes


@pytest.mark.parametrize("size", [1, 3, 5, 9, 17])
@pytest.mark.parametrize("low, full", [((4, 5), (32, 40)), ((4, 5), (36, 43)), ((3, 6), (31, 55)), ((2, 2), (16, 23))],
                         ids=["aligned", "padded", "odd-padding", "small"])
def test_upsampled_conv_equals_the_convolution_of_the_upsampled_padded_map(size, low, full):
    torch.manual_seed(size)
    kernel = torch.randn(4, 3, size, size, dtype=torch.float64)
    x = torch.randn(2, 3, *low, dtype=torch.float64)
    expected = F.conv2d(pad_to_input(F.interpolate(x, scale_factor=8, mode="nearest"), *full), kernel,
                        padding=size // 2)
    torch.testing.assert_close(UpsampledConv(kernel)(x, *full), expected, rtol=0, atol=1e-12)


def test_phase_decomposition_refuses_kernels_wider_than_a_block():
    with pytest.raises(ValueError, match="radius <= 8, got 19"):
        UpsampledConv(torch.zeros(1, 1, 19, 19))


@pytest.mark.parametrize("size, tile", [(9, (2, 3)), (9, (3, 2)), (9, (9, 1)), (9, (3, 3)), (5, (2, 3)), (5, (5, 1)),
                                        (3, (2, 2)), (1, (1, 1))])
@pytest.mark.parametrize("height, width", [(8, 8), (13, 21), (20, 9)])
def test_output_tiles_equal_the_single_output_convolution_of_the_concatenation(size, tile, height, width):
    torch.manual_seed(size * 10 + tile[0])
    kernel, bias = torch.randn(1, 5, size, size, dtype=torch.float64), torch.randn(1, dtype=torch.float64)
    first, second = torch.randn(2, 2, height, width, dtype=torch.float64), torch.randn(2, 3, height, width,
                                                                                         dtype=torch.float64)
    expected = F.conv2d(torch.cat([first, second], 1), kernel, bias, padding=size // 2)
    tiles = OutputTiles(kernel, bias, split=2, tile=tile)
    torch.testing.assert_close(tiles(first, second), expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("outputs, size, message", [
    (1, 17, "1 outputs of 54 tiles of 2x3: one output, at most 16 tiles"),
    (2, 9, "2 outputs of 15 tiles of 2x3: one output, at most 16 tiles")])
def test_output_tiles_refuse_more_tiles_than_a_block_or_a_second_output(outputs, size, message):
    with pytest.raises(ValueError, match=message):
        OutputTiles(torch.zeros(outputs, 3, size, size), torch.zeros(outputs), split=1)


def test_deconv_as_conv_is_the_same_operator():
    deconv = torch.nn.ConvTranspose2d(4, 2, 9, padding=4)
    weight, bias = deconv_as_conv(deconv)
    x = torch.randn(1, 4, 20, 23)
    torch.testing.assert_close(F.conv2d(x, weight, bias, padding=4), deconv(x), rtol=0, atol=1e-5)


@pytest.fixture(scope="module", params=[1, 3], ids=["gray", "rgb"])
def trained_pair(request):
    model = DenseMapNet(request.param)
    model.load_state_dict(random_state(request.param))
    return model.eval(), FastDenseMapNet(model).eval()


@pytest.mark.parametrize("height", range(16, 24))
@pytest.mark.parametrize("width", [8, 27, 36])
def test_fast_graph_matches_the_layer_for_layer_network(trained_pair, height, width):
    model, fast = trained_pair
    left, right = torch.rand(2, model.in_channels, height, width), torch.rand(2, model.in_channels, height, width)
    with torch.no_grad():
        torch.testing.assert_close(fast(left, right), model(left, right), rtol=0, atol=2e-6)
