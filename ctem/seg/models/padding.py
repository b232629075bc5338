"""Any-size input for networks that need the input size to be a multiple of their total stride.

Many segmentation networks downsample by 8 or 16 and concatenate or unpool feature maps of matching sizes, so
an input of 540 rows (not a multiple of 8 or 16) breaks them or returns logits of the wrong size. The shared
rule: pad the image at the bottom and right with zeros up to the next multiple, run the network, crop the logits
back to the input size. Labels are never resized.

Use it by subclassing :class:`PaddedSegNet` (set ``pad_multiple``, implement ``forward_padded``). Padding is
functional (``F.pad``), so ptflops counts the network at the padded size and counts nothing for the padding
itself.
"""

from __future__ import annotations

import abc

import torch
import torch.nn as nn
import torch.nn.functional as F

from ctem.errors import CtemError


def padded_size(size: int, multiple: int) -> int:
    """Smallest multiple of ``multiple`` that is >= ``size``."""
    return -(-size // multiple) * multiple


def pad_to_multiple(x: torch.Tensor, multiple: int) -> torch.Tensor:
    """Zero-pad ``x`` (N, C, H, W) at the bottom and right so that H and W are multiples of ``multiple``."""
    if x.dim() != 4:
        raise CtemError(f"segmentation input must be a batch N x C x H x W, got shape {tuple(x.shape)}")
    h, w = x.shape[-2:]
    ph, pw = padded_size(h, multiple) - h, padded_size(w, multiple) - w
    if ph == 0 and pw == 0:
        return x
    return F.pad(x, (0, pw, 0, ph))


def crop_to(y: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Crop logits ``y`` (N, K, H', W') with H' >= height, W' >= width to (N, K, height, width) from the top left."""
    if y.shape[-2] < height or y.shape[-1] < width:
        raise CtemError(
            f"network output {tuple(y.shape[-2:])} is smaller than its input {(height, width)}; cannot crop"
        )
    return y[..., :height, :width]


class PaddedSegNet(nn.Module, abc.ABC):
    """Base class: ``forward(x)`` pads x to ``pad_multiple``, calls ``forward_padded`` and crops to x's size.

    Subclasses set ``pad_multiple`` (class or instance attribute) and implement ``forward_padded(x)`` for inputs
    whose height and width are multiples of it; it must return logits of at least the padded size.
    """

    pad_multiple: int = 1

    @abc.abstractmethod
    def forward_padded(self, x: torch.Tensor) -> torch.Tensor:
        """(N, C, Hp, Wp) with Hp, Wp multiples of ``pad_multiple`` -> (N, K, >=Hp, >=Wp) logits."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) image -> (N, K, H, W) logits, for any H, W."""
        h, w = x.shape[-2:]
        return crop_to(self.forward_padded(pad_to_multiple(x, self.pad_multiple)), h, w)
