"""Fast-SCNN (Poudel et al., "Fast-SCNN: Fast Semantic Segmentation Network", BMVC 2019).

Learning to downsample (a 3x3 stride-2 convolution and two stride-2 depthwise separable convolutions: 1/8
resolution, 64 channels) feeds both the skip to the feature-fusion module and the global feature extractor:
three groups of three MobileNetV2 bottlenecks (expansion 6; 64, 96, 128 channels; strides 2, 2, 1, so 1/32)
and a pyramid pooling module (bins 1, 2, 3, 6). Feature fusion, classifier and the final bilinear upsampling
are ContextNet's (same authors); their blocks are shared with :mod:`ctem.seg.models.contextnet`.

Registered name: ``fast-scnn`` (1,136,374 parameters at 6 classes). Input (B, 3, H, W) float, any H and W
(adaptive pooling and resizing to explicit sizes join the branches, so no padding is needed). Output
(B, classes, H, W) logits.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn as nn
import torch.nn.functional as F

from ctem.seg.models import register
from ctem.seg.models.contextnet import (
    Classifier,
    FeatureFusion,
    bottleneck_stack,
    conv_bn_relu,
    depthwise_separable,
)

#: global feature extractor: (expansion t, output channels c, repeats n, stride of the first repeat s)
GLOBAL_BOTTLENECKS: tuple[tuple[int, int, int, int], ...] = ((6, 64, 3, 2), (6, 96, 3, 2), (6, 128, 3, 1))
#: pyramid pooling bins (output sizes of the adaptive average pools)
PYRAMID_BINS: tuple[int, ...] = (1, 2, 3, 6)


class PyramidPooling(nn.Module):
    """PSPNet pyramid pooling: per bin b, adaptive average pool to b x b, 1x1 conv to C/4 + BN + ReLU,
    bilinear resize back; concatenate with the input (2C channels) and fuse by 1x1 conv + BN + ReLU.

    (B, C, H, W) -> (B, cout, H, W).
    """

    def __init__(self, channels: int, cout: int, bins: Sequence[int] = PYRAMID_BINS) -> None:
        super().__init__()
        inner = channels // len(bins)
        self.stages = nn.ModuleList(
            nn.Sequential(nn.AdaptiveAvgPool2d(b), conv_bn_relu(channels, inner, 1)) for b in bins
        )
        self.project = conv_bn_relu(channels + inner * len(bins), cout, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        size = x.shape[-2:]
        parts = [x] + [F.interpolate(s(x), size=size, mode="bilinear", align_corners=True) for s in self.stages]
        return self.project(torch.cat(parts, dim=1))


class FastSCNN(nn.Module):
    """Fast-SCNN. (B, 3, H, W) -> (B, num_classes, H, W) logits."""

    def __init__(self, num_classes: int) -> None:
        super().__init__()
        self.downsample = nn.Sequential(
            conv_bn_relu(3, 32, 3, 2),
            depthwise_separable(32, 48, 2),
            depthwise_separable(48, 64, 2),
        )
        self.global_features = nn.Sequential(
            bottleneck_stack(64, GLOBAL_BOTTLENECKS),
            PyramidPooling(GLOBAL_BOTTLENECKS[-1][1], 128),
        )
        self.fusion = FeatureFusion(64, 128, 128)
        self.classifier = Classifier(128, num_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        size = x.shape[-2:]
        detail = self.downsample(x)
        context = self.global_features(detail)
        logits = self.classifier(self.fusion(detail, context))
        return F.interpolate(logits, size=size, mode="bilinear", align_corners=True)


@register("fast-scnn")
def _build(num_classes: int) -> nn.Module:
    return FastSCNN(num_classes)
