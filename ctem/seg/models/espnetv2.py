"""ESPNetv2 (Mehta et al., "ESPNetv2: A Light-weight, Power Efficient, and General Purpose Convolutional Neural
Network", CVPR 2019), segmentation network.

Encoder: the paper's classification backbone up to level 4 (1/16 resolution). Its unit is the EESP block
(reduce -> split -> transform -> merge): a grouped 1x1 convolution (K = 4 groups) to C/K channels, K parallel
depthwise 3x3 convolutions with dilations chosen from the level's receptive-field limit, hierarchical
feature fusion (each branch adds the previous branch's output), concatenation, BN + PReLU, a grouped 1x1
convolution + BN, a residual connection when the shapes agree, PReLU. Downsampling concatenates a strided
EESP block with a 3x3 average pool of its input and adds the image, average-pooled to the same scale, through
a 3x3 conv + BN + PReLU and a 1x1 conv + BN ("input reinforcement").

Decoder: level 4 projected to level 3's width, upsampled and concatenated with level 3, an EESP block and a
pyramid module (depthwise 3x3 convolutions on the features average-pooled 1-4 times, upsampled and fused by a
1x1 conv), class logits at 1/8, then twice: upsample x2, concatenate the encoder's level 2 (then level 1),
1x1 projection to the classes; a final x2 bilinear upsampling. All convolutions are bias-free, BN has the
default eps.

Registered name: ``espnetv2`` (width scale s = 2, as the paper's segmentation results use; 1,245,922
parameters at 6 classes; ``scale`` in {0.5, 1, 1.5, 2} builds the other widths). The reference
implementation's 1,246,402 include 480 PReLU slopes of its three strided EESP blocks that its forward pass
never uses (the downsampler applies its own PReLU); they are left out here. Input (B, 3, H, W) float, any
H and W: zero-padded at the bottom and right to a multiple of 16 (the four stride-2 levels are undone by
exact x2 upsamplings) and the logits cropped back. Output (B, classes, H, W) logits.
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from ctem.errors import CtemError
from ctem.seg.models import register
from ctem.seg.models.padding import PaddedSegNet

#: the input is padded to a multiple of this (total stride of the encoder)
SIZE_MULTIPLE = 16
#: EESP blocks after the downsampling of levels 3 and 4
LEVEL_REPEATS = (3, 7)
#: receptive-field limits (largest effective kernel of an EESP branch), by stage: the downsampling to level 2,
#: the downsampling to level 3, level 3's blocks and the downsampling to level 4, level 4's blocks and the decoder
RECEPTIVE_LIMITS = (13, 11, 9, 7)
#: parallel branches (and 1x1 groups) of every EESP block
BRANCHES = 4
#: pyramid levels of the decoder's pooling module
PYRAMID_LEVELS = 4


class BR(nn.Module):
    """BatchNorm2d then PReLU with one slope per channel. Shape-preserving."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.bn = nn.BatchNorm2d(channels)
        self.act = nn.PReLU(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(x))


def conv(cin: int, cout: int, kernel: int, stride: int = 1, groups: int = 1, dilation: int = 1) -> nn.Conv2d:
    """Bias-free convolution with same padding."""
    return nn.Conv2d(cin, cout, kernel, stride, dilation * (kernel // 2), dilation=dilation, groups=groups, bias=False)


class CBR(nn.Sequential):
    """Convolution (bias-free, same padding) then :class:`BR`."""

    def __init__(self, cin: int, cout: int, kernel: int, stride: int = 1, groups: int = 1) -> None:
        super().__init__(conv(cin, cout, kernel, stride, groups), BR(cout))


class CB(nn.Sequential):
    """Convolution (bias-free, same padding) then BatchNorm2d."""

    def __init__(self, cin: int, cout: int, kernel: int, stride: int = 1, groups: int = 1) -> None:
        super().__init__(conv(cin, cout, kernel, stride, groups), nn.BatchNorm2d(cout))


def branch_dilations(branches: int, receptive_limit: int) -> list[int]:
    """Dilations of the EESP branches: branch i would see a (3 + 2i) kernel; past the limit it falls back to 3;
    sorted ascending, a k-wide effective kernel is a 3x3 with dilation (k - 1) / 2."""
    sizes = sorted(3 + 2 * i if 3 + 2 * i <= receptive_limit else 3 for i in range(branches))
    return [(k - 1) // 2 for k in sizes]


class EESP(nn.Module):
    """Extremely efficient spatial pyramid block. (B, cin, H, W) -> (B, cout, H / stride, W / stride).

    With ``activate=False`` (the downsampling use) the merged features are returned before the residual and
    the final PReLU.
    """

    def __init__(
        self, cin: int, cout: int, stride: int = 1, branches: int = BRANCHES, receptive_limit: int = 7,
        activate: bool = True,
    ) -> None:
        super().__init__()
        if cout % branches:
            raise CtemError(f"EESP output channels {cout} must be divisible by the {branches} branches")
        width = cout // branches
        self.reduce = CBR(cin, width, 1, groups=branches)
        self.branches = nn.ModuleList(
            conv(width, width, 3, stride, groups=width, dilation=d) for d in branch_dilations(branches, receptive_limit)
        )
        self.merge_br = BR(cout)
        self.expand = CB(cout, cout, 1, groups=branches)
        self.activate = activate
        self.residual = activate and stride == 1 and cin == cout
        self.act = nn.PReLU(cout) if activate else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.reduce(x)
        outs: list[torch.Tensor] = []
        for branch in self.branches:
            out = branch(y)
            outs.append(out if not outs else out + outs[-1])
        y = self.expand(self.merge_br(torch.cat(outs, dim=1)))
        if not self.activate:
            return y
        if self.residual:
            y = y + x
        return self.act(y)


class Downsampler(nn.Module):
    """Strided EESP (cin -> cout - cin) concatenated with the 3x3 average pool of the input (cin), plus the
    reinforcing image, then PReLU. (B, cin, H, W), image (B, 3, H/2, W/2) -> (B, cout, H/2, W/2)."""

    def __init__(self, cin: int, cout: int, receptive_limit: int) -> None:
        super().__init__()
        self.eesp = EESP(cin, cout - cin, stride=2, receptive_limit=receptive_limit, activate=False)
        self.pool = nn.AvgPool2d(3, stride=2, padding=1)
        self.reinforce = nn.Sequential(CBR(3, 3, 3), CB(3, cout, 1))
        self.act = nn.PReLU(cout)

    def forward(self, x: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
        y = torch.cat([self.pool(x), self.eesp(x)], dim=1)
        return self.act(y + self.reinforce(image))


class PyramidModule(nn.Module):
    """Features average-pooled (3x3, stride 2) 1..L times, each through a depthwise 3x3 conv and upsampled
    back; concatenated with the input ((L + 1) C) and fused by 1x1 conv + BN + PReLU. (B, C, H, W) ->
    (B, cout, H, W)."""

    def __init__(self, channels: int, cout: int, levels: int = PYRAMID_LEVELS) -> None:
        super().__init__()
        self.pool = nn.AvgPool2d(3, stride=2, padding=1)
        self.stages = nn.ModuleList(conv(channels, channels, 3, groups=channels) for _ in range(levels))
        self.project = CBR(channels * (levels + 1), cout, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        size = x.shape[-2:]
        parts = [x]
        y = x
        for stage in self.stages:
            y = self.pool(y)
            parts.append(F.interpolate(stage(y), size=size, mode="bilinear", align_corners=True))
        return self.project(torch.cat(parts, dim=1))


def level_channels(scale: float) -> list[int]:
    """Output channels of encoder levels 1-4 for width scale ``scale`` (the classification network's rule)."""
    base = 32
    base_s = math.ceil(int(base * scale) / BRANCHES) * BRANCHES
    return [min(base, base_s)] + [base_s * 2**i for i in range(1, 4)]


def _up(x: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    return F.interpolate(x, size=like.shape[-2:], mode="bilinear", align_corners=True)


class ESPNetV2(PaddedSegNet):
    """ESPNetv2 segmentation network. (B, 3, H, W) -> (B, num_classes, H, W) logits."""

    pad_multiple = SIZE_MULTIPLE

    def __init__(self, num_classes: int, scale: float = 2.0) -> None:
        super().__init__()
        if scale not in (0.5, 1.0, 1.5, 2.0):
            raise CtemError(f"espnetv2 width scale must be one of 0.5, 1, 1.5, 2; got {scale}")
        c1, c2, c3, c4 = level_channels(scale)
        r_a, r_b, r_c, r_d = RECEPTIVE_LIMITS
        self.image_pool = nn.AvgPool2d(3, stride=2, padding=1)
        self.level1 = CBR(3, c1, 3, 2)
        self.level2 = Downsampler(c1, c2, r_a)
        self.level3_down = Downsampler(c2, c3, r_b)
        self.level3 = nn.Sequential(*(EESP(c3, c3, receptive_limit=r_c) for _ in range(LEVEL_REPEATS[0])))
        self.level4_down = Downsampler(c3, c4, r_c)
        self.level4 = nn.Sequential(*(EESP(c4, c4, receptive_limit=r_d) for _ in range(LEVEL_REPEATS[1])))

        p = 0.1 if scale <= 0.5 else 0.2
        self.project4 = CBR(c4, c3, 1)
        self.context = nn.Sequential(EESP(2 * c3, c3, receptive_limit=r_d), PyramidModule(c3, c3))
        self.classify3 = nn.Sequential(nn.Dropout2d(p), conv(c3, num_classes, 1))
        self.br3 = BR(num_classes)
        self.merge2 = CBR(c2 + num_classes, num_classes, 1)
        self.merge1 = nn.Sequential(nn.Dropout2d(p), conv(c1 + num_classes, num_classes, 1))
        for mod in self.modules():
            if isinstance(mod, nn.Conv2d):
                nn.init.kaiming_normal_(mod.weight, mode="fan_out")

    def forward_padded(self, x: torch.Tensor) -> torch.Tensor:
        img2 = self.image_pool(x)
        img4 = self.image_pool(img2)
        img8 = self.image_pool(img4)
        img16 = self.image_pool(img8)
        l1 = self.level1(x)
        l2 = self.level2(l1, img4)
        l3 = self.level3(self.level3_down(l2, img8))
        l4 = self.level4(self.level4_down(l3, img16))

        y = self.context(torch.cat([l3, _up(self.project4(l4), l3)], dim=1))
        y = self.br3(self.classify3(y))
        y = self.merge2(torch.cat([l2, _up(y, l2)], dim=1))
        y = self.merge1(torch.cat([l1, _up(y, l1)], dim=1))
        return _up(y, x)


@register("espnetv2")
def _build(num_classes: int, scale: float = 2.0) -> nn.Module:
    return ESPNetV2(num_classes, scale=scale)
