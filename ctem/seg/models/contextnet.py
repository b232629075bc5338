"""ContextNet (Poudel et al., "ContextNet: Exploring Context and Detail for Semantic Segmentation in Real-time",
BMVC 2018), with the building blocks that Fast-SCNN (same authors) shares.

Two branches: a shallow one on the full-resolution image (a 3x3 stride-2 convolution and three depthwise
separable convolutions, 1/8 resolution, 128 channels, spatial detail) and a deep one on the image downscaled
by 4 (a 3x3 stride-2 convolution and MobileNetV2 inverted-residual bottlenecks, 1/32 resolution, context).
The feature-fusion unit upsamples the deep features to the shallow ones, passes them through a depthwise
3x3 convolution and adds both after 1x1 projections; two depthwise separable convolutions and a 1x1
convolution classify; the logits are upsampled bilinearly to the input size.

Registered name: ``contextnet`` (874,886 parameters at 6 classes). Input (B, 3, H, W) float, any H and W
(the branches are joined by resizing to the shallow branch's size and the logits are resized to the input
size, so no padding is needed). Output (B, classes, H, W) logits.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn as nn
import torch.nn.functional as F

from ctem.seg.models import register

#: deep branch: (expansion t, output channels c, repeats n, stride of the first repeat s) per bottleneck group
DEEP_BOTTLENECKS: tuple[tuple[int, int, int, int], ...] = (
    (1, 32, 1, 1),
    (6, 32, 1, 1),
    (6, 48, 3, 2),
    (6, 64, 3, 2),
    (6, 96, 2, 1),
    (6, 128, 2, 1),
)


def conv_bn_relu(cin: int, cout: int, kernel: int = 3, stride: int = 1, groups: int = 1) -> nn.Sequential:
    """Bias-free ``kernel`` x ``kernel`` convolution (same padding), BatchNorm, ReLU."""
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel, stride, kernel // 2, groups=groups, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


def depthwise_separable(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    """Depthwise 3x3 (stride ``stride``) + BN + ReLU, then pointwise 1x1 ``cin`` -> ``cout`` + BN + ReLU."""
    return nn.Sequential(conv_bn_relu(cin, cin, 3, stride, groups=cin), conv_bn_relu(cin, cout, 1))


class InvertedResidual(nn.Module):
    """MobileNetV2 bottleneck: 1x1 expansion by ``t`` + BN + ReLU, depthwise 3x3 (stride) + BN + ReLU,
    linear 1x1 projection + BN; identity shortcut when stride is 1 and the channel count is kept.

    (B, cin, H, W) -> (B, cout, H / stride, W / stride) (rounded up).
    """

    def __init__(self, cin: int, cout: int, t: int, stride: int) -> None:
        super().__init__()
        hidden = cin * t
        self.shortcut = stride == 1 and cin == cout
        self.block = nn.Sequential(
            conv_bn_relu(cin, hidden, 1),
            conv_bn_relu(hidden, hidden, 3, stride, groups=hidden),
            nn.Conv2d(hidden, cout, 1, bias=False),
            nn.BatchNorm2d(cout),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.block(x)
        return x + y if self.shortcut else y


def bottleneck_stack(cin: int, settings: Sequence[tuple[int, int, int, int]]) -> nn.Sequential:
    """Groups of :class:`InvertedResidual` from (t, c, n, s) rows; only a group's first block strides."""
    layers: list[nn.Module] = []
    for t, c, n, s in settings:
        for i in range(n):
            layers.append(InvertedResidual(cin, c, t, s if i == 0 else 1))
            cin = c
    return nn.Sequential(*layers)


class FeatureFusion(nn.Module):
    """Fuse high-resolution detail (B, c_high, h, w) with low-resolution context (B, c_low, h', w').

    Context: bilinear resize to (h, w), depthwise 3x3 + BN + ReLU (``c_low`` -> ``cout`` channels, a channel
    multiplier when they differ), 1x1 conv (with bias) + BN. Detail: 1x1 conv (with bias) + BN. Sum, ReLU.
    Output (B, cout, h, w).
    """

    def __init__(self, c_high: int, c_low: int, cout: int) -> None:
        super().__init__()
        self.low_dw = conv_bn_relu(c_low, cout, 3, groups=c_low)
        self.low_proj = nn.Sequential(nn.Conv2d(cout, cout, 1), nn.BatchNorm2d(cout))
        self.high_proj = nn.Sequential(nn.Conv2d(c_high, cout, 1), nn.BatchNorm2d(cout))
        self.act = nn.ReLU(inplace=True)

    def forward(self, high: torch.Tensor, low: torch.Tensor) -> torch.Tensor:
        low = F.interpolate(low, size=high.shape[-2:], mode="bilinear", align_corners=True)
        return self.act(self.high_proj(high) + self.low_proj(self.low_dw(low)))


class Classifier(nn.Module):
    """Two depthwise separable 3x3 convolutions, dropout 0.1, 1x1 conv (with bias) to ``num_classes``."""

    def __init__(self, channels: int, num_classes: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            depthwise_separable(channels, channels),
            depthwise_separable(channels, channels),
            nn.Dropout(0.1),
            nn.Conv2d(channels, num_classes, 1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x)


class ContextNet(nn.Module):
    """ContextNet-14 (deep branch at 1/4 input resolution). (B, 3, H, W) -> (B, num_classes, H, W) logits."""

    def __init__(self, num_classes: int, context_scale: int = 4) -> None:
        super().__init__()
        self.context_scale = context_scale
        self.shallow = nn.Sequential(
            conv_bn_relu(3, 32, 3, 2),
            depthwise_separable(32, 64, 2),
            depthwise_separable(64, 128, 2),
            depthwise_separable(128, 128, 1),
        )
        self.deep = nn.Sequential(conv_bn_relu(3, 32, 3, 2), bottleneck_stack(32, DEEP_BOTTLENECKS))
        self.fusion = FeatureFusion(128, DEEP_BOTTLENECKS[-1][1], 128)
        self.classifier = Classifier(128, num_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        size = x.shape[-2:]
        detail = self.shallow(x)
        small = F.interpolate(x, scale_factor=1.0 / self.context_scale, mode="bilinear", align_corners=True)
        context = self.deep(small)
        logits = self.classifier(self.fusion(detail, context))
        return F.interpolate(logits, size=size, mode="bilinear", align_corners=True)


@register("contextnet")
def _build(num_classes: int, context_scale: int = 4) -> nn.Module:
    return ContextNet(num_classes, context_scale=context_scale)
