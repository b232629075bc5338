"""ENet (Paszke et al., "ENet: A Deep Neural Network Architecture for Real-Time Semantic Segmentation", 2016).

Layout (paper Table 1), for an input of H x W (a multiple of 8; other sizes are padded and cropped back):

- initial: 3x3 stride-2 conv (13 filters) concatenated with a max-pool of the image -> 16 channels, H/2
- stage 1: downsampling bottleneck 16 -> 64 (H/4), 4 regular bottlenecks (dropout 0.01)
- stage 2: downsampling bottleneck 64 -> 128 (H/8), then regular, dilated 2, asymmetric 5, dilated 4, regular,
  dilated 8, asymmetric 5, dilated 16 (dropout 0.1)
- stage 3: stage 2 without the downsampling
- stage 4: upsampling bottleneck 128 -> 64 (H/4, max-unpooling with stage 2's indices), 2 regular bottlenecks
- stage 5: upsampling bottleneck 64 -> 16 (H/2), 1 regular bottleneck
- full convolution: 3x3 stride-2 transposed conv 16 -> classes (H)

Bottlenecks project to a quarter of their input channels, convolve, and expand back with 1x1 convs, each
followed by BatchNorm and the activation (PReLU in the encoder, ReLU in the decoder); the main branch is the
identity, a max-pool padded with zero channels (downsampling) or a 1x1 conv + max-unpool (upsampling). Convs
are bias-free. Parameter count at 6 classes: 356,188.
"""

from __future__ import annotations

import torch
import torch.nn as nn

from ctem.seg.models import register
from ctem.seg.models.padding import PaddedSegNet


def _act(prelu: bool) -> nn.Module:
    return nn.PReLU() if prelu else nn.ReLU(inplace=True)


def _conv_bn_act(cin: int, cout: int, kernel, prelu: bool, *, stride=1, padding=0, dilation=1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel, stride=stride, padding=padding, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        _act(prelu),
    )


class InitialBlock(nn.Module):
    """(N, 3, H, W) -> (N, 16, H/2, W/2): strided conv beside a max-pool of the image."""

    def __init__(self, out_channels: int = 16, prelu: bool = True):
        super().__init__()
        self.conv = nn.Conv2d(3, out_channels - 3, 3, stride=2, padding=1, bias=False)
        self.pool = nn.MaxPool2d(2, stride=2)
        self.bn = nn.BatchNorm2d(out_channels)
        self.act = _act(prelu)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(torch.cat([self.conv(x), self.pool(x)], dim=1)))


class RegularBottleneck(nn.Module):
    """(N, C, H, W) -> (N, C, H, W): residual 1x1 -> 3x3 (dilated) or 5x1+1x5 (asymmetric) -> 1x1."""

    def __init__(self, channels: int, *, dilation: int = 1, asymmetric: int = 0, dropout: float, prelu: bool):
        super().__init__()
        mid = channels // 4
        if asymmetric:
            k, p = asymmetric, asymmetric // 2
            middle: nn.Module = nn.Sequential(
                _conv_bn_act(mid, mid, (k, 1), prelu, padding=(p, 0)),
                _conv_bn_act(mid, mid, (1, k), prelu, padding=(0, p)),
            )
        else:
            middle = _conv_bn_act(mid, mid, 3, prelu, padding=dilation, dilation=dilation)
        self.branch = nn.Sequential(
            _conv_bn_act(channels, mid, 1, prelu),
            middle,
            _conv_bn_act(mid, channels, 1, prelu),
            nn.Dropout2d(dropout),
        )
        self.act = _act(prelu)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(x + self.branch(x))


class DownsamplingBottleneck(nn.Module):
    """(N, Cin, H, W) -> ((N, Cout, H/2, W/2), pooling indices)."""

    def __init__(self, in_channels: int, out_channels: int, *, dropout: float, prelu: bool):
        super().__init__()
        mid = in_channels // 4
        self.extra = out_channels - in_channels
        self.pool = nn.MaxPool2d(2, stride=2, return_indices=True)
        self.branch = nn.Sequential(
            _conv_bn_act(in_channels, mid, 2, prelu, stride=2),
            _conv_bn_act(mid, mid, 3, prelu, padding=1),
            _conv_bn_act(mid, out_channels, 1, prelu),
            nn.Dropout2d(dropout),
        )
        self.act = _act(prelu)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        main, indices = self.pool(x)
        ext = self.branch(x)
        n, _, h, w = main.shape
        main = torch.cat([main, main.new_zeros(n, self.extra, h, w)], dim=1)
        return self.act(main + ext), indices


class UpsamplingBottleneck(nn.Module):
    """(N, Cin, H, W) and pooling indices -> (N, Cout, 2H, 2W)."""

    def __init__(self, in_channels: int, out_channels: int, *, dropout: float, prelu: bool):
        super().__init__()
        mid = in_channels // 4
        self.main = nn.Sequential(nn.Conv2d(in_channels, out_channels, 1, bias=False), nn.BatchNorm2d(out_channels))
        self.unpool = nn.MaxUnpool2d(2)
        self.branch = nn.Sequential(
            _conv_bn_act(in_channels, mid, 1, prelu),
            nn.ConvTranspose2d(mid, mid, 3, stride=2, padding=1, output_padding=1, bias=False),
            nn.BatchNorm2d(mid),
            _act(prelu),
            _conv_bn_act(mid, out_channels, 1, prelu),
            nn.Dropout2d(dropout),
        )
        self.act = _act(prelu)

    def forward(self, x: torch.Tensor, indices: torch.Tensor) -> torch.Tensor:
        main = self.unpool(self.main(x), indices)
        return self.act(main + self.branch(x))


def _stage(dropout: float) -> list[nn.Module]:
    """Stages 2 and 3 (after the downsampling): the 8 bottlenecks at 128 channels."""
    spec = [dict(), dict(dilation=2), dict(asymmetric=5), dict(dilation=4),
            dict(), dict(dilation=8), dict(asymmetric=5), dict(dilation=16)]  # fmt: skip
    return [RegularBottleneck(128, dropout=dropout, prelu=True, **s) for s in spec]


class ENet(PaddedSegNet):
    """ENet; ``forward`` maps (N, 3, H, W) images to (N, num_classes, H, W) logits for any H, W."""

    pad_multiple = 8

    def __init__(self, num_classes: int):
        super().__init__()
        self.initial = InitialBlock(16, prelu=True)
        self.down1 = DownsamplingBottleneck(16, 64, dropout=0.01, prelu=True)
        self.stage1 = nn.Sequential(*[RegularBottleneck(64, dropout=0.01, prelu=True) for _ in range(4)])
        self.down2 = DownsamplingBottleneck(64, 128, dropout=0.1, prelu=True)
        self.stage2 = nn.Sequential(*_stage(0.1))
        self.stage3 = nn.Sequential(*_stage(0.1))
        self.up4 = UpsamplingBottleneck(128, 64, dropout=0.1, prelu=False)
        self.stage4 = nn.Sequential(*[RegularBottleneck(64, dropout=0.1, prelu=False) for _ in range(2)])
        self.up5 = UpsamplingBottleneck(64, 16, dropout=0.1, prelu=False)
        self.stage5 = RegularBottleneck(16, dropout=0.1, prelu=False)
        self.classifier = nn.ConvTranspose2d(16, num_classes, 3, stride=2, padding=1, output_padding=1, bias=False)

    def forward_padded(self, x: torch.Tensor) -> torch.Tensor:
        x = self.initial(x)
        x, idx1 = self.down1(x)
        x = self.stage1(x)
        x, idx2 = self.down2(x)
        x = self.stage3(self.stage2(x))
        x = self.stage4(self.up4(x, idx2))
        x = self.stage5(self.up5(x, idx1))
        return self.classifier(x)


@register("enet")
def _build(num_classes: int) -> nn.Module:
    return ENet(num_classes)
