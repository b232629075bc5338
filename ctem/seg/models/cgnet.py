"""CGNet (Wu et al., "CGNet: A Light-weight Context Guided Network for Semantic Segmentation", IEEE TIP 2021).

Stage 1: three 3x3 convolutions (the first stride 2), 32 channels, concatenated with the image average-pooled
to 1/2 ("input injection"). Stage 2: a downsampling context-guided (CG) block to 64 channels at 1/4 and M - 1
CG blocks (dilation 2), concatenated with the block's first output and the image at 1/4. Stage 3: a
downsampling CG block to 128 channels at 1/8 and N - 1 CG blocks (dilation 4), concatenated with the first
output. A 1x1 convolution classifies and the logits are upsampled bilinearly to the input size.

A CG block learns the joint feature of a local feature extractor (depthwise 3x3) and a surrounding context
extractor (depthwise dilated 3x3), refined by a global context extractor (squeeze-and-excitation style
channel weights from the global average), with a residual connection. All convolutions are bias-free;
"BR" is BatchNorm (eps 1e-3) then PReLU with one slope per channel.

Registered name: ``cgnet`` (M = 3, N = 21 as in the paper's Cityscapes model; 492,978 parameters at 6
classes; ``blocks=(M, N)`` builds other depths). Input (B, 3, H, W) float, any H and W (every stride-2 step
rounds up in both the convolution and the injected average pool, so the concatenations agree at any size;
no padding is needed). Output (B, classes, H, W) logits.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from ctem.errors import CtemError
from ctem.seg.models import register
from ctem.seg.models.blocks import BNPReLU


class ConvBNPReLU(nn.Module):
    """Bias-free k x k convolution (same padding, optional stride) then :class:`BNPReLU`."""

    def __init__(self, cin: int, cout: int, kernel: int, stride: int = 1) -> None:
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, kernel, stride, kernel // 2, bias=False)
        self.br = BNPReLU(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.br(self.conv(x))


class GlobalContext(nn.Module):
    """f_glo: channel weights from the global average (FC C -> C / r, ReLU, FC -> C, sigmoid) scale the input.

    (B, C, H, W) -> (B, C, H, W).
    """

    def __init__(self, channels: int, reduction: int) -> None:
        super().__init__()
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.fc = nn.Sequential(
            nn.Linear(channels, channels // reduction),
            nn.ReLU(inplace=True),
            nn.Linear(channels // reduction, channels),
            nn.Sigmoid(),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c = x.shape[:2]
        weights = self.fc(self.pool(x).view(b, c)).view(b, c, 1, 1)
        return x * weights


def _depthwise(channels: int, dilation: int) -> nn.Conv2d:
    return nn.Conv2d(channels, channels, 3, 1, dilation, dilation=dilation, groups=channels, bias=False)


class ContextGuidedBlock(nn.Module):
    """CG block at constant resolution with a residual connection. (B, C, H, W) -> (B, C, H, W).

    1x1 conv C -> C/2 + BR, then f_loc (depthwise 3x3) and f_sur (depthwise 3x3, dilation ``dilation``)
    on it, concatenated (C), BR, f_glo, plus the input.
    """

    def __init__(self, channels: int, dilation: int, reduction: int) -> None:
        super().__init__()
        half = channels // 2
        self.reduce = ConvBNPReLU(channels, half, 1)
        self.f_loc = _depthwise(half, 1)
        self.f_sur = _depthwise(half, dilation)
        self.br = BNPReLU(channels)
        self.f_glo = GlobalContext(channels, reduction)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.reduce(x)
        joint = self.br(torch.cat([self.f_loc(y), self.f_sur(y)], dim=1))
        return x + self.f_glo(joint)


class ContextGuidedDown(nn.Module):
    """Downsampling CG block, no residual. (B, cin, H, W) -> (B, cout, ceil(H/2), ceil(W/2)).

    3x3 stride-2 conv cin -> cout + BR, then f_loc and f_sur on all ``cout`` channels, concatenated (2 cout),
    BR, 1x1 conv 2 cout -> cout, f_glo.
    """

    def __init__(self, cin: int, cout: int, dilation: int, reduction: int) -> None:
        super().__init__()
        self.down = ConvBNPReLU(cin, cout, 3, 2)
        self.f_loc = _depthwise(cout, 1)
        self.f_sur = _depthwise(cout, dilation)
        self.br = BNPReLU(2 * cout)
        self.fuse = nn.Conv2d(2 * cout, cout, 1, bias=False)
        self.f_glo = GlobalContext(cout, reduction)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.down(x)
        joint = self.br(torch.cat([self.f_loc(y), self.f_sur(y)], dim=1))
        return self.f_glo(self.fuse(joint))


class CGNet(nn.Module):
    """CGNet with ``blocks = (M, N)`` CG blocks in stages 2 and 3. (B, 3, H, W) -> (B, num_classes, H, W)."""

    def __init__(self, num_classes: int, blocks: tuple[int, int] = (3, 21)) -> None:
        super().__init__()
        m, n = blocks
        if m < 1 or n < 1:
            raise CtemError(f"cgnet needs at least one block per stage, got blocks={tuple(blocks)}")
        self.stage1 = nn.Sequential(ConvBNPReLU(3, 32, 3, 2), ConvBNPReLU(32, 32, 3), ConvBNPReLU(32, 32, 3))
        self.inject = nn.AvgPool2d(3, stride=2, padding=1)
        self.br1 = BNPReLU(32 + 3)
        self.down2 = ContextGuidedDown(32 + 3, 64, dilation=2, reduction=8)
        self.stage2 = nn.Sequential(*(ContextGuidedBlock(64, dilation=2, reduction=8) for _ in range(m - 1)))
        self.br2 = BNPReLU(128 + 3)
        self.down3 = ContextGuidedDown(128 + 3, 128, dilation=4, reduction=16)
        self.stage3 = nn.Sequential(*(ContextGuidedBlock(128, dilation=4, reduction=16) for _ in range(n - 1)))
        self.br3 = BNPReLU(256)
        self.classifier = nn.Conv2d(256, num_classes, 1, bias=False)
        for mod in self.modules():
            if isinstance(mod, nn.Conv2d):
                nn.init.kaiming_normal_(mod.weight)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        size = x.shape[-2:]
        img2 = self.inject(x)
        img4 = self.inject(img2)
        s1 = self.br1(torch.cat([self.stage1(x), img2], dim=1))
        d2 = self.down2(s1)
        s2 = self.br2(torch.cat([self.stage2(d2), d2, img4], dim=1))
        d3 = self.down3(s2)
        s3 = self.br3(torch.cat([d3, self.stage3(d3)], dim=1))
        return F.interpolate(self.classifier(s3), size=size, mode="bilinear", align_corners=False)


@register("cgnet")
def _build(num_classes: int, blocks: tuple[int, int] = (3, 21)) -> nn.Module:
    return CGNet(num_classes, blocks=tuple(blocks))
