"""Building blocks shared by several networks of the registry."""

from __future__ import annotations

import torch
import torch.nn as nn


class BNPReLU(nn.Module):
    """BatchNorm2d (eps 1e-3) then PReLU with one slope per channel ("BR" in DABNet's and CGNet's papers).

    (B, C, H, W) -> (B, C, H, W); 3C parameters (BatchNorm's weight and bias, PReLU's slopes). The attribute
    names (``bn``, ``acti``) are those of the official DABNet and CGNet code, so their weights load as they are.
    """

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.bn = nn.BatchNorm2d(channels, eps=1e-3)
        self.acti = nn.PReLU(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.acti(self.bn(x))


__all__ = ["BNPReLU"]
