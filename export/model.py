"""DenseMapNet in PyTorch, layer for layer as in Atienza (ICRA 2018) and the published Keras code.

Runs at any H, W >= 8: after the 1/8-resolution network, the upsampled map is zero-padded back to
H x W (``pad_to_input``), which is the original ``ZeroPadding2D((2, 0))`` at H % 8 == 4 and no padding
at H % 8 == 0, so the published weights keep their meaning at their native sizes.
"""
from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

# Keras' BatchNormalization default; PyTorch's is 1e-5 and would shift every normalised activation.
KERAS_BATCHNORM_EPS = 1e-3
DROPOUT = 0.2
POOL = 8
CORRESPONDENCE_FILTERS = 32
DENSE_BLOCKS = 4


def batchnorm(channels: int) -> nn.BatchNorm2d:
    return nn.BatchNorm2d(channels, eps=KERAS_BATCHNORM_EPS)


def conv_same(in_channels: int, out_channels: int, kernel_size: int, dilation: int = 1) -> nn.Conv2d:
    """Keras ``padding='same'`` for odd kernels: symmetric padding of dilation * (k - 1) / 2."""
    return nn.Conv2d(in_channels, out_channels, kernel_size,
                     padding=dilation * (kernel_size - 1) // 2, dilation=dilation)


def pad_split(total: int, reduced: int) -> tuple[int, int]:
    """Rows (or columns) to add (before, after) so that 8 * reduced grows back to total."""
    remainder = total - POOL * reduced
    return remainder // 2, remainder - remainder // 2


def pad_to_input(x: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """[N, C, 8h, 8w] -> [N, C, height, width], zeros split as ``pad_split`` says."""
    top, bottom = pad_split(height, x.shape[2] // POOL)
    left, right = pad_split(width, x.shape[3] // POOL)
    return F.pad(x, (left, right, top, bottom))


class DenseBlock(nn.Module):
    """BN-ReLU-1x1(64)-BN-ReLU-5x5(16, dilation d)-Dropout; the caller concatenates its output."""

    def __init__(self, in_channels: int, dilation: int):
        super().__init__()
        self.bn_in = batchnorm(in_channels)
        self.squeeze = conv_same(in_channels, 64, 1)
        self.bn_mid = batchnorm(64)
        self.conv = conv_same(64, 16, 5, dilation)
        self.dropout = nn.Dropout(DROPOUT)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """features float32 [N, in_channels, H, W] -> the block's 16 new features, float32 [N, 16, H, W]."""
        y = self.squeeze(F.relu(self.bn_in(x)))
        return self.dropout(self.conv(F.relu(self.bn_mid(y))))


class DenseMapNet(nn.Module):
    """(left, right) float32 [N, C, H, W] in [0, 1] -> normalised disparity float32 [N, 1, H, W] in (0, 1)."""

    def __init__(self, in_channels: int = 3):
        super().__init__()
        if in_channels not in (1, 3):
            raise ValueError(f"in_channels must be 1 or 3, got {in_channels}")
        self.in_channels = in_channels
        self.left_features = conv_same(in_channels, 16, 5)
        self.left_skip = conv_same(in_channels, 1, 5, dilation=2)
        self.stereo_features = conv_same(2 * in_channels, 32, 5)
        self.stereo_bn = batchnorm(32)
        self.correspondence = nn.ModuleList(
            conv_same(32, CORRESPONDENCE_FILTERS, 5, dilation) for dilation in range(1, 5))
        self.correspondence_dropout = nn.Dropout(DROPOUT)
        correspondence_out = 32 + 4 * CORRESPONDENCE_FILTERS
        self.dense_blocks = nn.ModuleList(
            DenseBlock(16 + correspondence_out + 16 * index, dilation=index + 1)
            for index in range(DENSE_BLOCKS))
        dense_out = 16 + correspondence_out + 16 * DENSE_BLOCKS
        self.head_bn = batchnorm(dense_out)
        self.head_squeeze = conv_same(dense_out, 32, 1)
        self.refine_bn = batchnorm(33)
        self.refine = conv_same(33, 16, 5)
        self.output_bn = batchnorm(49)
        # Keras' Conv2DTranspose(9, 'same', stride 1) is this ConvTranspose2d with padding 4.
        self.output_deconv = nn.ConvTranspose2d(49, 1, 9, padding=4)

    def dense_features(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """(left, right) [N, C, H, W] in [0, 1] -> dense network output [N, 240, H // 8, W // 8]."""
        x = F.max_pool2d(self.left_features(left), POOL)
        x8 = F.relu(self.stereo_bn(F.max_pool2d(self.stereo_features(torch.cat([left, right], 1)), POOL)))
        y = x8
        for conv in self.correspondence:
            # Keras prepends each correspondence map: concat([a, y]).
            y = torch.cat([self.correspondence_dropout(conv(x8)), y], 1)
        for block in self.dense_blocks:
            x = torch.cat([x, y], 1)
            y = block(x)
        return torch.cat([x, y], 1)

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """(left, right) float32 [N, C, H, W] in [0, 1] -> float32 [N, 1, H, W] in [0, 1], disparity / max."""
        return torch.sigmoid(self.logits(left, right))

    def logits(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """(left, right) [N, C, H, W] in [0, 1] -> the output before its sigmoid [N, 1, H, W] (for stable losses)."""
        height, width = left.shape[2], left.shape[3]
        head = self.head_squeeze(F.relu(self.head_bn(self.dense_features(left, right))))
        x = pad_to_input(F.interpolate(head, scale_factor=POOL, mode="nearest"), height, width)
        x = torch.cat([x, self.left_skip(left)], 1)
        y = self.refine(F.relu(self.refine_bn(x)))
        x = torch.cat([x, y], 1)
        return self.output_deconv(F.relu(self.output_bn(x)))
