"""EDANet (Lo et al., "Efficient Dense Modules of Asymmetric Convolution for Real-Time Semantic Segmentation", 2018).

For an input of H x W (a multiple of 8; other sizes are padded and cropped back):

- downsampler 3 -> 15 (H/2), downsampler 15 -> 60 (H/4)
- EDA block 1: 5 EDA modules, growth rate 40, dilations 1, 1, 1, 2, 2 (60 -> 260 channels)
- downsampler 260 -> 130 (H/8, conv only)
- EDA block 2: 8 EDA modules, growth rate 40, dilations 2, 2, 4, 4, 8, 8, 16, 16 (130 -> 450 channels)
- 1x1 projection 450 -> classes, bilinear upsampling x8

EDA module (dense, asymmetric): 1x1 conv to k = 40 channels, BN, ReLU; 3x1, 1x3, BN, ReLU; dilated 3x1,
dilated 1x3, BN, ReLU; dropout 0.02; the k new channels are concatenated in front of the module's input.
Downsampler: a 3x3 stride-2 conv beside a 2x2 max-pool (conv only when the channels shrink), BN, ReLU.
Convs carry biases. Parameter count at 6 classes: 683,622.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from ctem.seg.models import register
from ctem.seg.models.downsampler import ConvPoolDownsampler
from ctem.seg.models.padding import PaddedSegNet


class EDAModule(nn.Module):
    """(N, C, H, W) -> (N, C + growth, H, W): k new channels concatenated before the input."""

    def __init__(self, in_channels: int, dilation: int, growth: int = 40, dropout: float = 0.02):
        super().__init__()
        k, d = growth, dilation
        self.branch = nn.Sequential(
            nn.Conv2d(in_channels, k, 1), nn.BatchNorm2d(k), nn.ReLU(inplace=True),
            nn.Conv2d(k, k, (3, 1), padding=(1, 0)), nn.Conv2d(k, k, (1, 3), padding=(0, 1)),
            nn.BatchNorm2d(k), nn.ReLU(inplace=True),
            nn.Conv2d(k, k, (3, 1), padding=(d, 0), dilation=(d, 1)),
            nn.Conv2d(k, k, (1, 3), padding=(0, d), dilation=(1, d)),
            nn.BatchNorm2d(k), nn.ReLU(inplace=True),
            nn.Dropout2d(dropout),
        )  # fmt: skip

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.branch(x), x], dim=1)


def _eda_block(in_channels: int, dilations: tuple[int, ...], growth: int = 40) -> tuple[nn.Sequential, int]:
    """The dense block and its output channel count."""
    modules = []
    for d in dilations:
        modules.append(EDAModule(in_channels, d, growth))
        in_channels += growth
    return nn.Sequential(*modules), in_channels


class EDANet(PaddedSegNet):
    """EDANet; ``forward`` maps (N, 3, H, W) images to (N, num_classes, H, W) logits for any H, W."""

    pad_multiple = 8

    def __init__(self, num_classes: int):
        super().__init__()
        block1, c1 = _eda_block(60, (1, 1, 1, 2, 2))
        block2, c2 = _eda_block(130, (2, 2, 4, 4, 8, 8, 16, 16))
        self.encoder = nn.Sequential(
            ConvPoolDownsampler(3, 15, bn_eps=1e-5),
            ConvPoolDownsampler(15, 60, bn_eps=1e-5),
            block1,
            ConvPoolDownsampler(c1, 130, bn_eps=1e-5),
            block2,
        )
        self.project = nn.Conv2d(c2, num_classes, 1)

    def forward_padded(self, x: torch.Tensor) -> torch.Tensor:
        y = self.project(self.encoder(x))
        return F.interpolate(y, size=x.shape[-2:], mode="bilinear", align_corners=False)


@register("edanet")
def _build(num_classes: int) -> nn.Module:
    return EDANet(num_classes)
