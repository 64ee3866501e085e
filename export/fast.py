"""An exact re-arrangement of DenseMapNet's full-resolution tail, for fast inference.

The two full-resolution convolutions (the 5x5 ``refine`` over 33 channels and the 9x9 output
deconvolution over 49) spend most of their work on 32 channels that are a nearest x8 upsampling of a
1/8-resolution map. BatchNorm and ReLU are per-pixel, so they commute with that upsampling, and a KxK
convolution (K <= 17) of a x8 nearest-upsampled map is, for each output pixel, a 3x3 block
neighbourhood at 1/8 resolution with weights that depend only on the pixel's phase within its block;
phases whose taps read the same blocks get equal values (``phase_classes``), so the share of the
32 channels is computed at 1/8 resolution and gathered into place (``UpsampledConv``). What the
rewrite must keep exact:

* the zero padding that brings 8*(H//8) back to H: ZeroPadding happens *before* BatchNorm, so its rows
  hold relu(BN(0)), a constant per channel; its share is a convolution of that constant with a mask of
  the padded border, computed as one more input channel at full resolution (the middle output channel of the
  left skip conv, whose weights there are zero, takes the mask by a maximum after its ReLU: no concatenation);
* the convolutions' own zero padding at the image border, which the low-resolution convolutions get
  from their own zero padding (the blocks outside the map are zero, the crop happens in the gather).

The single-output 9x9 output conv of the rest (16 refined channels, the skip and the border) is a sum of
shifted 2x3 tiles (``OutputTiles``): 96 multiply-adds per input channel and pixel where a 9x9 kernel has 81 and
the column form it replaces had 144 (9 columns in 16 channels).

The result equals ``DenseMapNet.forward`` up to float32 summation order (verified on export).
"""
from __future__ import annotations

import itertools

import torch
from torch import nn
from torch.nn import functional as F

from dmn_export.model import POOL, DenseMapNet, pad_split

UPSAMPLED = 32  # channels of the upsampled head map inside the 33- and 49-channel inputs
# ONNX Runtime's blocked (NCHWc) CPU convolutions work in blocks of 8 (AVX2) or 16 (AVX-512) channels; a conv
# whose outputs do not fill a block falls back to a much slower kernel.
BLOCK = 16
# The output conv's tiles (rows, columns): 5 x 3 of them cover 9x9 in BLOCK channels. Measured against 3x2 tiles
# (3 x 5) and 9x1 columns on both backends (docs/PERFORMANCE.md, "Graph work").
TILE = (2, 3)


def batchnorm_affine(bn: nn.BatchNorm2d) -> tuple[torch.Tensor, torch.Tensor]:
    """Eval-mode BatchNorm as y = x * scale + shift: (scale [C], shift [C])."""
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    return scale.detach(), (bn.bias - bn.running_mean * scale).detach()


def deconv_as_conv(deconv: nn.ConvTranspose2d) -> tuple[torch.Tensor, torch.Tensor]:
    """Stride-1 ConvTranspose2d -> the equal Conv2d (weight [O, I, k, k], bias [O]): flip and swap."""
    return deconv.weight.detach().flip(2, 3).transpose(0, 1).contiguous(), deconv.bias.detach()


def tap_offsets(phase: int, size: int) -> tuple[int, ...]:
    """The neighbouring block (-1, 0, 1) each tap of a size-k kernel reads, for an output pixel at ``phase``."""
    if size % 2 == 0 or size // 2 > POOL:
        raise ValueError(f"phase decomposition needs an odd kernel of radius <= {POOL}, got {size}")
    radius = size // 2
    return tuple((phase + tap) // POOL for tap in range(-radius, radius + 1))


def phase_classes(size: int) -> list[tuple[int, ...]]:
    """Phases 0..7 grouped by the blocks their taps read; e.g. 5 groups for k = 5: (0,) (1,) (2..5) (6,) (7,)."""
    classes: dict[tuple[int, ...], list[int]] = {}
    for phase in range(POOL):
        classes.setdefault(tap_offsets(phase, size), []).append(phase)
    return [tuple(phases) for phases in classes.values()]


def class_selection(classes: list[tuple[int, ...]], size: int, offsets: tuple[int, ...],
                    dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """[len(classes), len(offsets), k] of 0/1: tap t of class c reads the block at offsets[j]."""
    selection = torch.zeros(len(classes), len(offsets), size, dtype=dtype)
    for index, phases in enumerate(classes):
        for tap, offset in enumerate(tap_offsets(phases[0], size)):
            selection[index, offsets.index(offset), tap] = 1
    return selection


class UpsampledConv(nn.Module):
    """Conv (zero padding) of a x8 nearest-upsampled map, evaluated at 1/8 resolution and gathered into place.

    Pixels whose taps read the same blocks (``phase_classes``) get equal values, so a 5x5 kernel needs 5 x 5
    distinct phases, not 64. Low-resolution convs compute them in ONNX Runtime's blocked layout, whose
    channels-last reorder is cheap; a column and a row Gather then place them at full resolution, the crop
    to H x W included. The result is a channels-last tensor seen as NCHW, which ONNX Runtime reorders
    into its blocked layout in one pass (DepthToSpace and a Pad of all 64 phases took ten times as long, and a
    Slice for the crop after constant-index gathers would add a pass over the full-resolution map).

    The gather indices are a Range of block numbers times the class count plus a constant phase -> class table,
    sliced at the crop (``_index``): int64 Mul, Add and Slice, no modulo, comparison or boolean tensor, so
    runtimes beyond ONNX Runtime take the graph with dynamic shapes (OpenCV 5 DNN, OpenVINO), and a static export
    folds them into constants (OpenCV 4 DNN, TensorRT).
    """

    def __init__(self, kernel: torch.Tensor):
        super().__init__()
        self.out_channels, size = kernel.shape[0], kernel.shape[-1]
        classes = phase_classes(size)
        self.classes = len(classes)
        phase_class = torch.empty(POOL, dtype=torch.long)
        for index, phases in enumerate(classes):
            phase_class[list(phases)] = index
        self.register_buffer("phase_class", phase_class)
        column_selection = class_selection(classes, size, (-1, 0, 1), kernel.dtype)
        # One conv per run of row classes that read the same block rows; output channels (row class, column
        # class, o), output block rows and columns -1 .. h and -1 .. w.
        runs = itertools.groupby(classes, key=lambda phases: tuple(sorted(set(tap_offsets(phases[0], size)))))
        self.row_pads = []
        for number, (offsets, members) in enumerate(runs):
            selection = class_selection(list(members), size, offsets, kernel.dtype)
            weight = torch.einsum("ajt,bdu,oitu->aboijd", selection, column_selection, kernel)
            self.register_buffer(f"weight_{number}", weight.reshape(-1, *weight.shape[3:]).contiguous())
            self.row_pads.append((1 - offsets[0], 1 + offsets[-1]))

    def _index(self, length: int, reduced: int) -> torch.Tensor:
        """Output rows (or columns) 0 .. length-1 -> their row (column) of the class map, int64 [length].

        The canvas of blocks -1 .. reduced holds, at pixel 8 * (block + 1) + phase, that block's row of the class
        of ``phase``; the upsampled map starts at canvas pixel 8, so the output starts ``before`` pixels earlier.
        """
        before, _ = pad_split(length, reduced)
        blocks = torch.arange(reduced + 2, device=self.phase_class.device)
        canvas = (blocks[:, None] * self.classes + self.phase_class).reshape(-1)
        return canvas[POOL - before:POOL - before + length]

    def forward(self, x: torch.Tensor, height: int, width: int) -> torch.Tensor:
        """x [N, I, h, w] -> [N, O, height, width]: the conv of x upsampled x8 and zero-padded as ``pad_split``."""
        batch, _, low_h, low_w = x.shape
        pieces = [F.conv2d(F.pad(x, (2, 2, top, bottom)), getattr(self, f"weight_{number}"))
                  for number, (top, bottom) in enumerate(self.row_pads)]
        # [N, block row, block column, row class, (column class, o)] -> rows and columns of the class map.
        class_map = torch.cat(pieces, 1).permute(0, 2, 3, 1).reshape(
            batch, low_h + 2, low_w + 2, self.classes, self.classes * self.out_channels).permute(0, 1, 3, 2, 4)
        class_map = class_map.reshape(batch, (low_h + 2) * self.classes, (low_w + 2) * self.classes, self.out_channels)
        columns = class_map.index_select(2, self._index(width, low_w))
        return columns.index_select(1, self._index(height, low_h)).permute(0, 3, 1, 2)


class OutputTiles(nn.Module):
    """A single-output KxK conv with zero padding, as BLOCK channels of tiles shifted into place and summed.

    Tile (i, j), of TILE's shape, holds kernel rows i*kh .. i*kh + kh - 1 and columns j*kw .. (zero beyond K).
    One conv per input tensor computes every tile's partial sums on a grid that reaches K // 2 pixels beyond the
    image (zero padding, asymmetric where the tiles overhang K), so that the next stage never reads a partial
    sum that the zero padding of a plain conv would have cut; a depthwise conv dilated by the tile shape moves
    each channel's tile to its offset (one-hot weights, no padding) and a 1x1 conv sums the channels. The inputs
    come as two tensors (the kernel's first ``split`` channels, then the rest), so none is concatenated.
    """

    def __init__(self, kernel: torch.Tensor, bias: torch.Tensor, split: int, tile: tuple[int, int] = TILE):
        super().__init__()
        size, (kh, kw) = kernel.shape[-1], tile
        rows, columns = -(-size // kh), -(-size // kw)
        count = rows * columns
        if kernel.shape[0] != 1 or count > BLOCK:
            raise ValueError(f"{kernel.shape[0]} outputs of {count} tiles of {kh}x{kw}: one output, "
                             f"at most {BLOCK} tiles")
        padded = F.pad(kernel[0], (0, columns * kw - size, 0, rows * kh - size))
        # [I, rows * kh, columns * kw] -> [tile (i, j), I, kh, kw], zero tiles up to BLOCK
        tiles = padded.reshape(-1, rows, kh, columns, kw).permute(1, 3, 0, 2, 4).reshape(count, -1, kh, kw)
        tiles = F.pad(tiles, (0, 0, 0, 0, 0, 0, 0, BLOCK - count))
        self.register_buffer("tiles_first", tiles[:, :split].contiguous())
        self.register_buffer("tiles_second", tiles[:, split:].contiguous())
        radius = size // 2
        # (left, right, top, bottom): partial sums from -radius to the last offset the shift reads
        self.padding = (radius, columns * kw - 1 - radius, radius, rows * kh - 1 - radius)
        self.dilation = (kh, kw)
        shift = kernel.new_zeros(BLOCK, 1, rows, columns)
        shift[torch.arange(count), 0, torch.arange(count) // columns, torch.arange(count) % columns] = 1
        self.register_buffer("shift", shift)
        self.register_buffer("tile_sum", kernel.new_ones(1, BLOCK, 1, 1))
        self.register_buffer("bias", bias)

    def forward(self, first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
        """[N, split, H, W] and [N, I - split, H, W] -> their concatenation's conv plus bias, [N, 1, H, W]."""
        tiles = (F.conv2d(F.pad(first, self.padding), self.tiles_first)
                 + F.conv2d(F.pad(second, self.padding), self.tiles_second))
        shifted = F.conv2d(tiles, self.shift, dilation=self.dilation, groups=BLOCK)
        return F.conv2d(shifted, self.tile_sum, self.bias)


class FastDenseMapNet(nn.Module):
    """Same contract and numbers as ``DenseMapNet``; built from a trained one (eval mode only).

    The 32 upsampled channels' shares of both full-resolution convs come from ``UpsampledConv``. Full-resolution
    work left: the three input convolutions (the left skip's with a middle output channel that takes the border
    mask), a 2->16 5x5 conv over [skip for refine, border mask], and the 9x9 output conv over those, the skip for
    the output and the 16 refined channels as ``OutputTiles`` (a single-output 9x9 conv is several times slower in
    ONNX Runtime).
    """

    def __init__(self, model: DenseMapNet):
        super().__init__()
        self.model = model.eval()
        with torch.no_grad():
            self._fold(model)

    def _fold(self, model: DenseMapNet) -> None:
        refine_scale, refine_shift = batchnorm_affine(model.refine_bn)
        output_scale, output_shift = batchnorm_affine(model.output_bn)
        output_weight, output_bias = deconv_as_conv(model.output_deconv)
        refine_weight, refine_bias = model.refine.weight.detach(), model.refine.bias.detach()
        up = slice(0, UPSAMPLED)
        # head_squeeze feeds refine_bn and output_bn: one 1x1 conv with both affines folded in, 64 channels.
        head_scale = torch.cat([refine_scale[up], output_scale[up]])
        self.register_buffer("head_weight", model.head_squeeze.weight.detach().repeat(2, 1, 1, 1)
                             * head_scale.reshape(-1, 1, 1, 1))
        self.register_buffer("head_bias", model.head_squeeze.bias.detach().repeat(2) * head_scale
                             + torch.cat([refine_shift[up], output_shift[up]]))
        # The refined map is only used through output_bn: fold that BatchNorm's scale into the refine conv.
        tail_scale, tail_shift = output_scale[UPSAMPLED + 1:], output_shift[UPSAMPLED + 1:]
        refine_weight = refine_weight * tail_scale.reshape(-1, 1, 1, 1)
        refine_bias = refine_bias * tail_scale + tail_shift
        self.refine_upsampled = UpsampledConv(refine_weight[:, up])
        self.output_upsampled = UpsampledConv(output_weight[:, up])
        # left_skip feeds refine_bn and output_bn: one conv with both affines folded in, 2 channels, and one between
        # them of zero weights and bias, whose ReLU (0) the border mask replaces by a maximum.
        skip_weight, skip_bias = model.left_skip.weight.detach(), model.left_skip.bias.detach()
        skip_scale = torch.stack([refine_scale[UPSAMPLED], torch.zeros(()), output_scale[UPSAMPLED]])
        skip_shift = torch.stack([refine_shift[UPSAMPLED], torch.zeros(()), output_shift[UPSAMPLED]])
        self.register_buffer("skip_weight", skip_weight * skip_scale.reshape(3, 1, 1, 1))
        self.register_buffer("skip_bias", skip_bias * skip_scale + skip_shift)
        self.register_buffer("border_channel", torch.tensor([0.0, 1.0, 0.0]).reshape(3, 1, 1))
        # The padded border holds relu(BN(0)) on the 32 upsampled channels: its share is a mask channel.
        refine_border = torch.einsum("oikl,i->okl", refine_weight[:, up], F.relu(refine_shift[up]))
        output_border = torch.einsum("oikl,i->okl", output_weight[:, up], F.relu(output_shift[up]))
        # Input [relu(skip for refine), border] -> 16 refined channels.
        self.register_buffer("refine_full", torch.stack([refine_weight[:, UPSAMPLED], refine_border], 1))
        self.register_buffer("refine_bias", refine_bias)
        # The 9x9 output conv over [relu(skip for refine), border, relu(skip for output)] and the 16 refined channels.
        self.output_tiles = OutputTiles(torch.cat([
            torch.zeros_like(output_border)[:, None], output_border[:, None],
            output_weight[:, UPSAMPLED:UPSAMPLED + 1], output_weight[:, UPSAMPLED + 1:]], 1), output_bias, split=3)

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """(left, right) float32 [N, C, H, W] in [0, 1] -> float32 [N, 1, H, W] in (0, 1), as DenseMapNet's."""
        model = self.model
        height, width = left.shape[2], left.shape[3]
        features = F.relu(model.head_bn(model.dense_features(left, right)))
        head_in = F.relu(F.conv2d(features, self.head_weight, self.head_bias))
        low_h, low_w = head_in.shape[2], head_in.shape[3]
        top, bottom = pad_split(height, low_h)
        left_pad, right_pad = pad_split(width, low_w)
        refine_up = self.refine_upsampled(head_in[:, :UPSAMPLED], height, width)
        output_up = self.output_upsampled(head_in[:, UPSAMPLED:], height, width)
        # The padded border (1 there, 0 on the upsampled map) from one vector per side, in the middle of three
        # channels: a static export folds the vectors into constants and computes the 3 x H x W map at run time
        # (OpenCV 4 pads no constant tensor).
        rows = F.pad(left.new_zeros(POOL * low_h), (top, bottom), value=1.0)
        columns = F.pad(left.new_zeros(POOL * low_w), (left_pad, right_pad), value=1.0)
        border = torch.maximum(rows[:, None], columns[None, :]) * self.border_channel
        # [relu(skip for refine), border, relu(skip for output)]: the skip conv's middle channel is 0.
        full = torch.maximum(F.relu(F.conv2d(left, self.skip_weight, self.skip_bias, padding=4, dilation=2)), border)
        # The 1x1 max-pool is an identity that ONNX Runtime runs in its blocked layout: the channels-last
        # map is reordered once and the add and ReLU fuse into the refine conv, instead of a transpose and
        # reorders around a plain-layout Add. The refine conv reads the first two channels of full (a third
        # input channel of zero weights cost a third of its time in ONNX Runtime).
        refined = F.relu(F.max_pool2d(refine_up, 1)
                         + F.conv2d(full[:, :2], self.refine_full, self.refine_bias, padding=2))
        output = output_up + self.output_tiles(full, refined)
        return torch.sigmoid(output)
