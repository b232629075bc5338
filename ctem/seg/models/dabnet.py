"""DABNet (Li et al., "DABNet: Depth-wise Asymmetric Bottleneck for Real-time Semantic Segmentation") and the
paper's DABNet-Lite, built as the official DABNet code builds them (all convolutions bias-free).

Registered names: ``dabnet`` (3 and 6 DAB modules) and ``dabnet-lite`` (2 and 2). Both accept
``modules=(M, N)`` and ``dilations=(d1, (d2_1, ..., d2_N))`` to build any configuration of the paper's
Table IV. At 6 classes the parameter counts are 753,276 (3, 6), 563,196 (2, 4) and 394,748 (2, 2).

Input (B, 3, H, W) float, any H and W: the input is zero-padded at the bottom and right to a multiple of 4
(the stride-2 convolution and the 2x2 max-pool of the first downsampling agree in size only then; 540x960
needs no padding), and the logits are cropped back (:class:`ctem.seg.models.padding.PaddedSegNet`).
Output (B, classes, H, W) logits.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn as nn
import torch.nn.functional as F

from ctem.errors import CtemError
from ctem.seg.models import register
from ctem.seg.models.blocks import BNPReLU
from ctem.seg.models.padding import PaddedSegNet

#: block-2 dilations of the official code; a block of N modules takes the first N
BLOCK2_DILATIONS = (4, 4, 8, 8, 16, 16)


class Conv(nn.Module):
    """Bias-free convolution, optionally followed by BR."""

    def __init__(
        self,
        c_in: int,
        c_out: int,
        kernel: int | tuple[int, int],
        stride: int = 1,
        padding: int | tuple[int, int] = 0,
        dilation: int | tuple[int, int] = 1,
        groups: int = 1,
        bn_acti: bool = False,
    ) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, kernel, stride, padding, dilation=dilation, groups=groups, bias=False)
        self.bn_prelu = BNPReLU(c_out) if bn_acti else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv(x)
        return self.bn_prelu(x) if self.bn_prelu is not None else x


class DABModule(nn.Module):
    """Depth-wise asymmetric bottleneck at ``channels`` channels with dilation ``d`` (5C^2 + 18C parameters)."""

    def __init__(self, channels: int, d: int) -> None:
        super().__init__()
        half = channels // 2
        self.bn_relu_1 = BNPReLU(channels)
        self.conv3x3 = Conv(channels, half, 3, 1, padding=1, bn_acti=True)
        self.dconv3x1 = Conv(half, half, (3, 1), 1, padding=(1, 0), groups=half, bn_acti=True)
        self.dconv1x3 = Conv(half, half, (1, 3), 1, padding=(0, 1), groups=half, bn_acti=True)
        self.ddconv3x1 = Conv(half, half, (3, 1), 1, padding=(d, 0), dilation=(d, 1), groups=half, bn_acti=True)
        self.ddconv1x3 = Conv(half, half, (1, 3), 1, padding=(0, d), dilation=(1, d), groups=half, bn_acti=True)
        self.bn_relu_2 = BNPReLU(half)
        self.conv1x1 = Conv(half, channels, 1, 1, padding=0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.conv3x3(self.bn_relu_1(x))
        b1 = self.dconv1x3(self.dconv3x1(y))
        b2 = self.ddconv1x3(self.ddconv3x1(y))
        return self.conv1x1(self.bn_relu_2(b1 + b2)) + x


class DownSampling(nn.Module):
    """3x3 stride-2 conv; when the output has more channels than the input, concatenated with a 2x2 max-pool
    of the input; then BR."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.with_pool = c_in < c_out
        self.conv3x3 = Conv(c_in, c_out - c_in if self.with_pool else c_out, 3, 2, padding=1)
        self.max_pool = nn.MaxPool2d(2, stride=2) if self.with_pool else None
        self.bn_prelu = BNPReLU(c_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.conv3x3(x)
        if self.max_pool is not None:
            y = torch.cat([y, self.max_pool(x)], 1)
        return self.bn_prelu(y)


class InputInjection(nn.Module):
    """The image average-pooled (3x3, stride 2, pad 1) ``times`` times."""

    def __init__(self, times: int) -> None:
        super().__init__()
        self.pool = nn.ModuleList(nn.AvgPool2d(3, stride=2, padding=1) for _ in range(times))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for pool in self.pool:
            x = pool(x)
        return x


class DABNet(PaddedSegNet):
    """DABNet with ``modules=(M, N)`` DAB modules in its two blocks.

    ``dilation1``: the dilation of every block-1 module; ``dilations2``: one dilation per block-2 module.
    """

    pad_multiple = 4

    def __init__(
        self,
        num_classes: int,
        modules: tuple[int, int] = (3, 6),
        dilation1: int = 2,
        dilations2: Sequence[int] | None = None,
    ) -> None:
        super().__init__()
        m, n = (int(v) for v in modules)
        if m < 0 or n < 0:
            raise CtemError(f"DABNet: module counts must be non-negative, got modules=({m}, {n})")
        if dilations2 is None:
            if n > len(BLOCK2_DILATIONS):
                raise CtemError(
                    f"DABNet: {n} block-2 modules need explicit dilations2 (the default list has "
                    f"{len(BLOCK2_DILATIONS)})"
                )
            dilations2 = BLOCK2_DILATIONS[:n]
        dilations2 = tuple(int(d) for d in dilations2)
        if len(dilations2) != n:
            raise CtemError(f"DABNet: dilations2 has {len(dilations2)} entries for {n} block-2 modules")
        self.modules_mn = (m, n)
        self.dilation1 = int(dilation1)
        self.dilations2 = dilations2
        self.init_conv = nn.Sequential(
            Conv(3, 32, 3, 2, padding=1, bn_acti=True),
            Conv(32, 32, 3, 1, padding=1, bn_acti=True),
            Conv(32, 32, 3, 1, padding=1, bn_acti=True),
        )
        self.down_1 = InputInjection(1)
        self.down_2 = InputInjection(2)
        self.down_3 = InputInjection(3)
        self.bn_prelu_1 = BNPReLU(32 + 3)
        self.downsample_1 = DownSampling(32 + 3, 64)
        self.DAB_Block_1 = nn.Sequential(*(DABModule(64, self.dilation1) for _ in range(m)))
        self.bn_prelu_2 = BNPReLU(128 + 3)
        self.downsample_2 = DownSampling(128 + 3, 128)
        self.DAB_Block_2 = nn.Sequential(*(DABModule(128, d) for d in dilations2))
        self.bn_prelu_3 = BNPReLU(256 + 3)
        self.classifier = Conv(256 + 3, num_classes, 1, 1, padding=0)

    def forward_padded(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) with H, W multiples of 4 -> (B, classes, H, W) logits."""
        out0 = self.init_conv(x)
        cat0 = self.bn_prelu_1(torch.cat([out0, self.down_1(x)], 1))
        out1_0 = self.downsample_1(cat0)
        out1 = self.DAB_Block_1(out1_0)
        cat1 = self.bn_prelu_2(torch.cat([out1, out1_0, self.down_2(x)], 1))
        out2_0 = self.downsample_2(cat1)
        out2 = self.DAB_Block_2(out2_0)
        cat2 = self.bn_prelu_3(torch.cat([out2, out2_0, self.down_3(x)], 1))
        out = self.classifier(cat2)
        return F.interpolate(out, size=x.shape[-2:], mode="bilinear", align_corners=False)


def _modules_option(modules) -> tuple[int, int]:
    try:
        m, n = modules
        return int(m), int(n)
    except (TypeError, ValueError):
        raise CtemError(f"DABNet: modules must be a pair (M, N), got {modules!r}") from None


@register("dabnet")
def build_dabnet(num_classes: int, modules=(3, 6), dilation1: int = 2, dilations2=None) -> nn.Module:
    """The original DABNet: 3 and 6 DAB modules (``modules=(M, N)`` to change them)."""
    return DABNet(num_classes, _modules_option(modules), dilation1, dilations2)


@register("dabnet-lite")
def build_dabnet_lite(num_classes: int, modules=(2, 2), dilation1: int = 2, dilations2=None) -> nn.Module:
    """The paper's DABNet-Lite: 2 and 2 DAB modules, dilations 2 and 4."""
    return DABNet(num_classes, _modules_option(modules), dilation1, dilations2)
