"""LEDNet (Wang et al., "LEDNet: A Lightweight Encoder-Decoder Network for Real-Time Semantic Segmentation", 2019).

For an input of H x W (a multiple of 8; other sizes are padded and cropped back):

- encoder: downsampler 3 -> 32 (H/2), 3 SS-nbt(32); downsampler 32 -> 64 (H/4), 2 SS-nbt(64);
  downsampler 64 -> 128 (H/8), 8 SS-nbt(128) with dilations 1, 2, 5, 9, 2, 5, 9, 17
- decoder: attention pyramid network (APN) at H/8 giving class logits, bilinearly upsampled x8

SS-nbt (split-shuffle non-bottleneck): split the channels in halves; the left half goes through 3x1, ReLU, 1x3,
BN, ReLU, dilated 3x1, ReLU, dilated 1x3, BN; the right half through the same with 1x3 before 3x1; dropout,
concatenate, add the input, ReLU, shuffle the channels of the two halves. Downsampler: the ERFNet conv + max-pool
block. APN: a three-level pyramid (7x7, 5x5, 3x3 factorized convs, stride 2, one channel) whose upsampled sum
multiplies a 1x1 conv of the features, plus a global-average-pool branch. Convs carry biases, BatchNorm eps 1e-3.
Parameter count at 6 classes: 913,981.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from ctem.seg.models import register
from ctem.seg.models.downsampler import ConvPoolDownsampler
from ctem.seg.models.padding import PaddedSegNet

_EPS = 1e-3


def channel_shuffle(x: torch.Tensor, groups: int) -> torch.Tensor:
    """Interleave the channels of ``groups`` equal groups: (N, C, H, W) -> (N, C, H, W)."""
    n, c, h, w = x.shape
    return x.view(n, groups, c // groups, h, w).transpose(1, 2).reshape(n, c, h, w)


def _pair(channels: int, k: int, dilation: int, vertical_first: bool, *, stride: int = 1) -> list[nn.Conv2d]:
    """A (k x 1) and a (1 x k) conv (in the given order), dilated along their long axes."""
    p = (k // 2) * dilation
    v = nn.Conv2d(channels, channels, (k, 1), stride=(stride, 1), padding=(p, 0), dilation=(dilation, 1))
    h = nn.Conv2d(channels, channels, (1, k), stride=(1, stride), padding=(0, p), dilation=(1, dilation))
    return [v, h] if vertical_first else [h, v]


class SSnbt(nn.Module):
    """Split-shuffle non-bottleneck unit: (N, C, H, W) -> (N, C, H, W)."""

    def __init__(self, channels: int, dilation: int, dropout: float):
        super().__init__()
        half = channels // 2

        def branch(vertical_first: bool) -> nn.Sequential:
            a, b = _pair(half, 3, 1, vertical_first)
            c, d = _pair(half, 3, dilation, vertical_first)
            return nn.Sequential(
                a, nn.ReLU(inplace=True), b, nn.BatchNorm2d(half, eps=_EPS), nn.ReLU(inplace=True),
                c, nn.ReLU(inplace=True), d, nn.BatchNorm2d(half, eps=_EPS), nn.Dropout2d(dropout),
            )  # fmt: skip

        self.left = branch(True)
        self.right = branch(False)
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x1, x2 = x.chunk(2, dim=1)
        out = torch.cat([self.left(x1), self.right(x2)], dim=1)
        return channel_shuffle(self.act(x + out), 2)


def _conv_bn_relu(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 1), nn.BatchNorm2d(cout, eps=_EPS), nn.ReLU(inplace=True))


def _pyramid_level(cin: int, k: int, stride: int) -> list[nn.Module]:
    """k x k factorized conv cin -> 1 channel (stride on both axes), BN, ReLU."""
    p = k // 2
    return [
        nn.Conv2d(cin, 1, (k, 1), stride=(stride, 1), padding=(p, 0)),
        nn.Conv2d(1, 1, (1, k), stride=(1, stride), padding=(0, p)),
        nn.BatchNorm2d(1, eps=_EPS),
        nn.ReLU(inplace=True),
    ]


class APN(nn.Module):
    """Attention pyramid network: (N, Cin, h, w) features -> (N, classes, h, w) logits."""

    def __init__(self, in_channels: int, num_classes: int):
        super().__init__()
        self.glob = nn.Sequential(nn.AdaptiveAvgPool2d(1), _conv_bn_relu(in_channels, num_classes))
        self.mid = _conv_bn_relu(in_channels, num_classes)
        self.down1 = nn.Sequential(*_pyramid_level(in_channels, 7, 2))
        self.down2 = nn.Sequential(*_pyramid_level(1, 5, 2))
        self.down3 = nn.Sequential(*_pyramid_level(1, 3, 2), *_pyramid_level(1, 3, 1))
        self.conv2 = nn.Sequential(*_pyramid_level(1, 5, 1))
        self.conv1 = nn.Sequential(*_pyramid_level(1, 7, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x1 = self.down1(x)
        x2 = self.down2(x1)
        x3 = self.down3(x2)
        a = self.conv2(x2) + F.interpolate(x3, size=x2.shape[-2:], mode="bilinear", align_corners=False)
        a = self.conv1(x1) + F.interpolate(a, size=x1.shape[-2:], mode="bilinear", align_corners=False)
        a = F.interpolate(a, size=x.shape[-2:], mode="bilinear", align_corners=False)
        return a * self.mid(x) + self.glob(x)


class LEDNet(PaddedSegNet):
    """LEDNet; ``forward`` maps (N, 3, H, W) images to (N, num_classes, H, W) logits for any H, W."""

    pad_multiple = 8

    def __init__(self, num_classes: int):
        super().__init__()
        self.encoder = nn.Sequential(
            ConvPoolDownsampler(3, 32, _EPS),
            *[SSnbt(32, 1, 0.03) for _ in range(3)],
            ConvPoolDownsampler(32, 64, _EPS),
            *[SSnbt(64, 1, 0.03) for _ in range(2)],
            ConvPoolDownsampler(64, 128, _EPS),
            *[SSnbt(128, d, 0.3) for d in (1, 2, 5, 9, 2, 5, 9, 17)],
        )
        self.apn = APN(128, num_classes)

    def forward_padded(self, x: torch.Tensor) -> torch.Tensor:
        y = self.apn(self.encoder(x))
        return F.interpolate(y, size=x.shape[-2:], mode="bilinear", align_corners=False)


@register("lednet")
def _build(num_classes: int) -> nn.Module:
    return LEDNet(num_classes)
