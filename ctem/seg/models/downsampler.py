"""The conv-plus-pool downsampling block shared by ERFNet-family networks (ESNet, LEDNet, EDANet).

A 3x3 stride-2 convolution makes ``out - in`` new channels and a 2x2 max-pool carries the ``in`` input channels
through; the two are concatenated, batch-normalised and rectified. When ``out <= in`` there is no pool branch
and the convolution makes all ``out`` channels (EDANet's third downsampler).
"""

from __future__ import annotations

import torch
import torch.nn as nn


class ConvPoolDownsampler(nn.Module):
    """(N, in, H, W) -> (N, out, H/2, W/2) for even H, W."""

    def __init__(self, in_channels: int, out_channels: int, bn_eps: float = 1e-3):
        super().__init__()
        self.with_pool = in_channels < out_channels
        conv_out = out_channels - in_channels if self.with_pool else out_channels
        self.conv = nn.Conv2d(in_channels, conv_out, 3, stride=2, padding=1, bias=True)
        self.pool = nn.MaxPool2d(2, stride=2) if self.with_pool else None
        self.bn = nn.BatchNorm2d(out_channels, eps=bn_eps)
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.conv(x)
        if self.pool is not None:
            y = torch.cat([y, self.pool(x)], dim=1)
        return self.act(self.bn(y))
