"""ESNet (Wang et al., "ESNet: An Efficient Symmetric Network for Real-time Semantic Segmentation", 2019).

Symmetric encoder-decoder, for an input of H x W (a multiple of 8; other sizes are padded and cropped back):

- encoder: downsampler 3 -> 16 (H/2), 3 FCU(K=3); downsampler 16 -> 64 (H/4), 2 FCU(K=5);
  downsampler 64 -> 128 (H/8), 3 PFCU (dilations 2, 5, 9)
- decoder: upsampler 128 -> 64 (H/4), 2 FCU(K=5); upsampler 64 -> 16 (H/2), 2 FCU(K=3);
  2x2 stride-2 transposed conv 16 -> classes (H)

FCU (factorized convolution unit): Kx1, ReLU, 1xK, BN, ReLU, Kx1, ReLU, 1xK, BN, dropout, residual add, ReLU.
PFCU (parallel FCU): 3x1, ReLU, 1x3, BN, ReLU, then three parallel dilated (3x1, ReLU, 1x3, BN, dropout)
branches summed with the input, ReLU. Downsampler: the ERFNet conv + max-pool block. Upsampler: 3x3 stride-2
transposed conv, BN, ReLU. Convs carry biases, BatchNorm eps 1e-3. Parameter count at 6 classes: 1,659,762.
"""

from __future__ import annotations

import torch
import torch.nn as nn

from ctem.seg.models import register
from ctem.seg.models.downsampler import ConvPoolDownsampler
from ctem.seg.models.padding import PaddedSegNet

_EPS = 1e-3


def _factorized(channels: int, k: int, dilation: int = 1) -> tuple[nn.Conv2d, nn.Conv2d]:
    """A (k x 1) and a (1 x k) conv, dilated along their long axis, preserving the spatial size."""
    p = (k // 2) * dilation
    return (
        nn.Conv2d(channels, channels, (k, 1), padding=(p, 0), dilation=(dilation, 1), bias=True),
        nn.Conv2d(channels, channels, (1, k), padding=(0, p), dilation=(1, dilation), bias=True),
    )


class FCU(nn.Module):
    """Factorized convolution unit: (N, C, H, W) -> (N, C, H, W)."""

    def __init__(self, channels: int, k: int, dropout: float):
        super().__init__()
        c1, c2 = _factorized(channels, k)
        c3, c4 = _factorized(channels, k)
        self.branch = nn.Sequential(
            c1, nn.ReLU(inplace=True), c2, nn.BatchNorm2d(channels, eps=_EPS), nn.ReLU(inplace=True),
            c3, nn.ReLU(inplace=True), c4, nn.BatchNorm2d(channels, eps=_EPS), nn.Dropout2d(dropout),
        )  # fmt: skip
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(x + self.branch(x))


class PFCU(nn.Module):
    """Parallel factorized convolution unit: (N, C, H, W) -> (N, C, H, W)."""

    def __init__(self, channels: int, dilations: tuple[int, ...] = (2, 5, 9), dropout: float = 0.3):
        super().__init__()
        c1, c2 = _factorized(channels, 3)
        self.head = nn.Sequential(
            c1, nn.ReLU(inplace=True), c2, nn.BatchNorm2d(channels, eps=_EPS), nn.ReLU(inplace=True)
        )
        branches = []
        for d in dilations:
            a, b = _factorized(channels, 3, d)
            branches.append(
                nn.Sequential(a, nn.ReLU(inplace=True), b, nn.BatchNorm2d(channels, eps=_EPS), nn.Dropout2d(dropout))
            )
        self.branches = nn.ModuleList(branches)
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.head(x)
        out = x
        for branch in self.branches:
            out = out + branch(h)
        return self.act(out)


def _upsampler(cin: int, cout: int) -> nn.Sequential:
    """(N, cin, H, W) -> (N, cout, 2H, 2W)."""
    return nn.Sequential(
        nn.ConvTranspose2d(cin, cout, 3, stride=2, padding=1, output_padding=1, bias=True),
        nn.BatchNorm2d(cout, eps=_EPS),
        nn.ReLU(inplace=True),
    )


class ESNet(PaddedSegNet):
    """ESNet; ``forward`` maps (N, 3, H, W) images to (N, num_classes, H, W) logits for any H, W."""

    pad_multiple = 8

    def __init__(self, num_classes: int):
        super().__init__()
        self.layers = nn.Sequential(
            ConvPoolDownsampler(3, 16, _EPS),
            *[FCU(16, 3, 0.03) for _ in range(3)],
            ConvPoolDownsampler(16, 64, _EPS),
            *[FCU(64, 5, 0.03) for _ in range(2)],
            ConvPoolDownsampler(64, 128, _EPS),
            *[PFCU(128) for _ in range(3)],
            _upsampler(128, 64),
            *[FCU(64, 5, 0.0) for _ in range(2)],
            _upsampler(64, 16),
            *[FCU(16, 3, 0.0) for _ in range(2)],
        )
        self.classifier = nn.ConvTranspose2d(16, num_classes, 2, stride=2, bias=True)

    def forward_padded(self, x: torch.Tensor) -> torch.Tensor:
        return self.classifier(self.layers(x))


@register("esnet")
def _build(num_classes: int) -> nn.Module:
    return ESNet(num_classes)
