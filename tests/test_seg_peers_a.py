"""Peer networks ENet, ESNet, LEDNet, EDANet: sizes against the reference implementations, any input size, training.

Reference parameter counts and GMac (ptflops convention, 6 classes) are the figures measured on the public
reference implementations (../shared/reference/NOTES.md section 2).
"""

from __future__ import annotations

import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F
from seg_fixtures import peer_gmac, peer_model

from ctem.errors import CtemError
from ctem.seg.models import build, names
from ctem.seg.models.padding import crop_to, pad_to_multiple
from ctem.seg.profile import complexity_gmac, count_parameters

NUM_CLASSES = 6
# name: (reference parameters, reference GMac, height at which the GMac were measured; width 960)
REFERENCE = {
    "enet": (356_886, 4.09, 544),
    "esnet": (1_658_226, 24.10, 540),
    "lednet": (913_981, 11.42, 540),
    "edanet": (683_622, 8.837, 540),
}
MODELS = list(REFERENCE)


def _model(name: str) -> nn.Module:
    return peer_model(name, NUM_CLASSES)


def _gmac(name: str, height: int, width: int = 960) -> float:
    return peer_gmac(name, NUM_CLASSES, height, width)


def test_registered():
    assert set(MODELS) <= set(names())


@pytest.mark.parametrize("name", MODELS)
def test_parameter_count_matches_reference(name):
    expected = REFERENCE[name][0]
    assert count_parameters(_model(name)) == pytest.approx(expected, rel=0.01)


@pytest.mark.parametrize(
    ("name", "per_class"),
    [("enet", 16 * 9), ("esnet", 16 * 4 + 1), ("lednet", 2 * (128 + 1) + 2 * 2), ("edanet", 450 + 1)],
)
def test_parameter_count_grows_with_classes_by_the_classifier_only(name, per_class):
    # Only the last layer depends on the class count; its weights per class are fixed by the architecture.
    assert count_parameters(build(name, NUM_CLASSES + 1)) - count_parameters(build(name, NUM_CLASSES)) == per_class


@pytest.mark.parametrize("name", MODELS)
def test_complexity_matches_reference_at_540x960(name):
    # ENet's reference was measured at 544 rows, the size our 540-row input is padded to.
    expected = REFERENCE[name][1]
    assert _gmac(name, 540) == pytest.approx(expected, rel=0.03)


def test_enet_complexity_at_540_is_that_of_the_padded_544():
    assert _gmac("enet", 540) == pytest.approx(_gmac("enet", 544), rel=1e-12)


def test_complexity_convention_counts_modules_once_and_not_interpolate():
    # 3->4 1x1 conv with bias on 8x8: 8*8*4*(3+1) MACs; ReLU module: 8*8*4; F.interpolate: not counted.
    class Tiny(nn.Module):
        def __init__(self):
            super().__init__()
            self.conv, self.act = nn.Conv2d(3, 4, 1), nn.ReLU()

        def forward(self, x):
            return F.interpolate(self.act(self.conv(x)), scale_factor=2, mode="bilinear")

    assert complexity_gmac(Tiny(), 8, 8) * 1e9 == pytest.approx(8 * 8 * 4 * 4 + 8 * 8 * 4)


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("size", [(540, 960), (544, 960), (97, 131)])
def test_output_has_input_size(name, size):
    x = torch.randn(1, 3, *size, generator=torch.Generator().manual_seed(1))
    x0 = x.clone()
    with torch.no_grad():
        y = _model(name)(x)
    assert y.shape == (1, NUM_CLASSES, *size)
    assert torch.isfinite(y).all()
    assert torch.equal(x, x0), "the forward pass modified its input"


def _fixed_batch(h: int = 60, w: int = 68) -> tuple[torch.Tensor, torch.Tensor]:
    """Two images whose label is learnable from the pixels: class = colour of blocky regions."""
    g = torch.Generator().manual_seed(3)
    coarse = torch.randint(0, NUM_CLASSES, (2, 1, (h + 11) // 12, (w + 11) // 12), generator=g)
    label = F.interpolate(coarse.float(), scale_factor=12, mode="nearest")[:, 0, :h, :w].long()
    palette = torch.rand(NUM_CLASSES, 3, generator=g) * 2 - 1
    image = palette[label].permute(0, 3, 1, 2) + 0.1 * torch.randn(2, 3, h, w, generator=g)
    label[:, :3, :3] = 255  # a few ignored pixels
    return image.contiguous(), label


@pytest.mark.parametrize("name", MODELS)
def test_one_training_step_lowers_the_loss(name):
    torch.manual_seed(0)
    model = build(name, NUM_CLASSES).train()
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    images, labels = _fixed_batch()

    def loss() -> torch.Tensor:
        torch.manual_seed(5)  # the same dropout masks before and after the step
        return F.cross_entropy(model(images), labels, ignore_index=255)

    before = loss()
    optimizer.zero_grad()
    before.backward()
    optimizer.step()
    with torch.no_grad():
        after = loss()
    assert torch.isfinite(before)
    assert after.item() < before.item()


def test_pad_to_multiple_pads_bottom_right_with_zeros_and_crop_restores():
    x = torch.randn(2, 3, 97, 131)
    p = pad_to_multiple(x, 8)
    assert p.shape == (2, 3, 104, 136)
    assert torch.equal(p[..., :97, :131], x)
    assert p[..., 97:, :].abs().sum() == 0 and p[..., :, 131:].abs().sum() == 0
    assert pad_to_multiple(p, 8) is p
    assert torch.equal(crop_to(p, 97, 131), x)


def test_padding_rejects_bad_shapes():
    with pytest.raises(CtemError, match="N x C x H x W"):
        pad_to_multiple(torch.zeros(3, 16, 16), 8)
    with pytest.raises(CtemError, match="smaller than its input"):
        crop_to(torch.zeros(1, 6, 8, 8), 9, 8)
