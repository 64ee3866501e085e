"""The refinement head that ``dmn-adapt`` fits to a camera on top of a frozen DenseMapNet.

DenseMapNet matches at 1/8 resolution only (its images meet in one 5x5 convolution at full resolution and are
max-pooled by 8), so its disparity is a blurred, biased map with large receptive-field context. The head adds the
fine matching it lacks, at a cost of about a fifth of the network's multiply-adds:

1. *Coarse matching at 1/4 resolution.* Both gray images go through the same small feature network (a 4x4
   stride-4 patch embedding and two 3x3 convolutions, unit-length features); their correlation at every shift of
   ``cell_px`` px up to ``cells x cell_px`` px is a cost volume, which 2D convolutions, given the left features and
   DenseMapNet's disparity pooled to 1/4, turn into a distribution over the shifts; its mean is the coarse
   disparity (sub-cell precise) and its peak a first confidence.
2. *Fine refinement at full resolution.* The right image is warped by the upsampled coarse disparity, then shifted
   by each of a few px offsets; the photometric costs of those (3x3 box-filtered), the left image, the coarse and
   base disparities and the peak go through three small convolutions, which add a residual to the coarse disparity
   and correct the confidence's log-odds (which start as the peak's).

All of it is plain convolutions, slices, a softmax and grid sampling, exported to ONNX with dynamic N, H, W.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass

import torch
from torch import nn
from torch.nn import functional as F

LUMA = (0.299, 0.587, 0.114)  # BT.601, as dmn_runtime.preprocess.to_network
QUARTER = 4  # the coarse stage's resolution: 1/4
BOX = 5  # the cost volume's fixed aggregation: a 5x5 box at 1/4 resolution (20 x 20 px)
INITIAL_GAIN = 60.0  # box-summed correlation (in [-1, 1]) -> logits
INITIAL_PRIOR_WEIGHT = 0.2  # logits per px away from the base disparity
COST_GAIN = 4.0  # photometric costs (gray levels in [0, 1]) -> the fine stage's input scale
RESIDUAL_GAIN = 2.0  # the fine stage's residual output -> px
PEAK_CLAMP = 1e-4  # the peak probability is kept in [PEAK_CLAMP, 1 - PEAK_CLAMP] before its log-odds


@dataclass(frozen=True)
class HeadConfig:
    """The head's shape; stored with its weights (in the adaptation state) and in the adapted model's metadata."""
    cells: int = 48          # shifts of the cost volume: disparities 0, cell_px, ..., (cells - 1) x cell_px
    cell_px: int = 4         # a multiple of QUARTER (one shift = cell_px / 4 px at 1/4 resolution)
    features: int = 12       # channels of the matching features (at most 15: the 4x4 patch's DCT patterns)
    width: int = 16          # channels of the coarse stage's aggregation
    fine: int = 7            # channels of the fine stage (7: the head within 1.25x the fast graph's multiply-adds)
    offsets: tuple[int, ...] = (-2, -1, 0, 1, 2)  # px around the coarse disparity the fine stage compares

    @property
    def max_disparity(self) -> float:
        """px: the largest disparity the head outputs (its output is clamped to [0, this])."""
        return float(self.cells * self.cell_px)

    def as_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "HeadConfig":
        values = json.loads(text)
        return cls(**{**values, "offsets": tuple(values["offsets"])})


def conv(in_channels: int, out_channels: int, kernel: int = 3, dilation: int = 1) -> nn.Conv2d:
    return nn.Conv2d(in_channels, out_channels, kernel, padding=dilation * (kernel - 1) // 2, dilation=dilation)


def to_gray(image: torch.Tensor) -> torch.Tensor:
    """[N, 1|3, H, W] in [0, 1] -> [N, 1, H, W] in [0, 1] (RGB: BT.601 luma)."""
    if image.shape[1] == 1:
        return image
    return (image * image.new_tensor(LUMA).view(1, 3, 1, 1)).sum(1, keepdim=True)


def warp_horizontal(image: torch.Tensor, disparity: torch.Tensor) -> torch.Tensor:
    """image [N, C, H, W], disparity [N, 1, H, W] px -> image sampled at (x - d, y), bilinear, borders repeated."""
    height, width = image.shape[2], image.shape[3]
    columns = torch.arange(width, dtype=image.dtype, device=image.device).view(1, 1, 1, width)
    rows = torch.arange(height, dtype=image.dtype, device=image.device).view(1, 1, height, 1)
    grid_x = 2 * (columns - disparity) / (width - 1) - 1
    grid_y = (2 * rows / (height - 1) - 1).expand_as(grid_x)
    grid = torch.cat([grid_x, grid_y], 1).permute(0, 2, 3, 1)
    return F.grid_sample(image, grid, mode="bilinear", padding_mode="border", align_corners=True)


def dct_basis(size: int, count: int) -> torch.Tensor:
    """The first ``count`` non-constant 2D DCT-II basis patches of ``size`` x ``size``, lowest frequencies first, each
    of unit length: [count, 1, size, size]. Zero-mean, so their responses are a normalised patch's (as in NCC)."""
    n = torch.arange(size, dtype=torch.float64)
    cosines = torch.stack([torch.cos(math.pi * (n + 0.5) * k / size) for k in range(size)])  # [k, n]
    pairs = sorted(((u, v) for u in range(size) for v in range(size) if (u, v) != (0, 0)),
                   key=lambda uv: (uv[0] + uv[1], uv))
    if count > len(pairs):
        raise ValueError(f"a {size}x{size} patch has {len(pairs)} non-constant DCT patterns, not {count}")
    patches = torch.stack([torch.outer(cosines[u], cosines[v]) for u, v in pairs[:count]])
    return (patches / patches.flatten(1).norm(dim=1).view(-1, 1, 1)).unsqueeze(1).float()


def shifted(image: torch.Tensor, offset: int) -> torch.Tensor:
    """[N, C, H, W] -> the image at (x - offset, y), the edge column repeated where that leaves it."""
    if offset > 0:
        return F.pad(image[..., :-offset], (offset, 0, 0, 0), mode="replicate")
    if offset < 0:
        return F.pad(image[..., -offset:], (0, -offset, 0, 0), mode="replicate")
    return image


class RefineHead(nn.Module):
    """(left, right) [N, C, H, W] in [0, 1], base disparity [N, 1, H, W] px -> (disparity [N, 1, H, W] px in
    [0, max_disparity], coarse disparity [N, 1, H, W] px, confidence logit [N, 1, H, W]).

    Initialised to work before any training: the features are normalised zero-mean 4x4 patches (DCT patterns), the
    logits a sharpened 5x5 box sum of their correlation plus a prior around the base disparity, and every learnt
    correction (the feature convolutions, the aggregation, the fine stage) starts at zero.
    """

    def __init__(self, config: HeadConfig = HeadConfig()):
        super().__init__()
        if config.cell_px % QUARTER or config.cell_px <= 0:
            raise ValueError(f"cell_px must be a positive multiple of {QUARTER}, got {config.cell_px}")
        self.config = config
        self.step = config.cell_px // QUARTER
        self.embed = nn.Conv2d(1, config.features, QUARTER, stride=QUARTER)
        self.feature_convs = nn.Sequential(conv(config.features, config.features), nn.ReLU(),
                                           conv(config.features, config.features))
        self.aggregate = nn.Sequential(
            conv(config.cells + config.features + 1, config.width), nn.ReLU(),
            conv(config.width, config.width, dilation=2), nn.ReLU(),
            conv(config.width, config.width, dilation=4), nn.ReLU(),
            conv(config.width, config.cells, 1))
        self.refine = nn.Sequential(conv(len(config.offsets) + 4, config.fine), nn.ReLU(),
                                    conv(config.fine, config.fine, dilation=2), nn.ReLU(),
                                    conv(config.fine, 2))
        # Logits = gain x box-summed correlation - prior_weight x |shift - base| (px) + the aggregation's correction.
        self.gain = nn.Parameter(torch.tensor(INITIAL_GAIN))
        self.prior_weight = nn.Parameter(torch.tensor(INITIAL_PRIOR_WEIGHT))
        with torch.no_grad():
            self.embed.weight.copy_(dct_basis(QUARTER, config.features))
            self.embed.bias.zero_()
            for layer in (self.feature_convs[-1], self.aggregate[-1], self.refine[-1]):
                layer.weight.zero_()
                layer.bias.zero_()

    def features(self, gray: torch.Tensor) -> torch.Tensor:
        """[N, 1, H, W] in [0, 1] -> unit-length features [N, features, H // 4, W // 4]."""
        patches = self.embed(gray)
        return F.normalize(patches + self.feature_convs(F.relu(patches)), dim=1)

    def cost_volume(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """Features [N, F, h, w] of both views -> correlation [N, cells, h, w] in [-1, 1] at each shift (0 where
        the shifted right view has no pixel)."""
        span = (self.config.cells - 1) * self.step
        padded = F.pad(right, (span, 0))
        width = left.shape[3]
        return torch.cat([(left * padded[:, :, :, span - shift:span - shift + width]).sum(1, keepdim=True)
                          for shift in range(0, span + 1, self.step)], 1)

    def matching(self, left_gray: torch.Tensor, right_gray: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Gray views [N, 1, H, W] in [0, 1] -> (correlation volume [N, cells, h, w], left features [N, F, h, w]) at
        1/4 resolution: what the coarse stage matches, independent of the base and of the logits' scalars."""
        left_features = self.features(left_gray)
        return self.cost_volume(left_features, self.features(right_gray)), left_features

    def distribution(self, volume: torch.Tensor, left_features: torch.Tensor,
                     base: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``matching``'s volume and features, base disparity [N, 1, H, W] px -> (coarse disparity px, peak
        probability), [N, 1, h, w] each at 1/4 resolution."""
        config = self.config
        base_quarter = F.avg_pool2d(base, QUARTER)
        shifts = torch.arange(config.cells, dtype=base.dtype, device=base.device).view(1, -1, 1, 1) * config.cell_px
        box = F.avg_pool2d(volume, BOX, 1, BOX // 2, count_include_pad=False)
        correction = self.aggregate(torch.cat([volume, left_features, base_quarter / config.max_disparity], 1))
        logits = self.gain * box - self.prior_weight * (shifts - base_quarter).abs() + correction
        probability = torch.softmax(logits, 1)
        return (probability * shifts).sum(1, keepdim=True), probability.amax(1, keepdim=True)

    @staticmethod
    def upsampled(coarse: torch.Tensor, peak: torch.Tensor, height: int, width: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Coarse disparity and peak [N, 1, h, w] -> both at [N, 1, height, width]: x4 bilinear, then the last rows
        and columns (where height or width is not a multiple of 4) repeated."""
        low_h, low_w = coarse.shape[2], coarse.shape[3]
        both = F.pad(F.interpolate(torch.cat([coarse, peak], 1), scale_factor=QUARTER, mode="bilinear"),
                     (0, width - QUARTER * low_w, 0, height - QUARTER * low_h), mode="replicate")
        return both[:, :1], both[:, 1:]

    def forward(self, left: torch.Tensor, right: torch.Tensor,
                base: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        scale = self.config.max_disparity
        left_gray, right_gray = to_gray(left), to_gray(right)
        coarse, peak = self.upsampled(*self.distribution(*self.matching(left_gray, right_gray), base),
                                      left_gray.shape[2], left_gray.shape[3])
        # The fine stage's costs are a fixed function of the coarse map: the right view warped once by it, then
        # shifted by each offset (as warping by coarse + offset where the coarse map is locally constant).
        warped = warp_horizontal(right_gray, coarse.detach())
        costs = [F.avg_pool2d((left_gray - shifted(warped, offset)).abs(), 3, 1, 1, count_include_pad=False)
                 * COST_GAIN for offset in self.config.offsets]
        fine_in = torch.cat([left_gray - 0.5, coarse / scale, *costs, peak, base / scale], 1)
        residual, correction = self.refine(fine_in).split(1, 1)
        # The confidence starts as the coarse stage's peak probability (its log-odds), which the fine stage corrects.
        certain = peak.clamp(PEAK_CLAMP, 1 - PEAK_CLAMP)
        confidence = torch.log(certain) - torch.log(1 - certain) + correction
        return (coarse + residual * RESIDUAL_GAIN).clamp(0.0, scale), coarse, confidence
